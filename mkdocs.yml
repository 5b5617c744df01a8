# The documentation site: `make docs` builds it with --strict into site/ (gitignored).
site_name: handpose
site_description: The object posture that minimizes grasp contact forces (Ito et al. 2009), with friction, hands, a physics check and a planner.
docs_dir: docs
site_dir: site
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/modules.py
  - docs/hooks/roles.py
theme:
  name: material
  font: false            # no web fonts: the site reads offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Command line: cli.md
  - Python guide: python.md
  - The paper and the model: paper.md
  - Friction and margins: friction.md
  - Physics check: check.md
  - Plan: plan.md
  - Batch: batch.md
  - Hands: hands.md
  - Surfaces: surfaces.md
  - Views: views.md
  - JSON output: json.md
  - Performance: performance.md
  - Architecture: architecture.md
  - API reference: api.md
