"""MkDocs hook: the architecture page's module table, generated from the source tree."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src" / "handpose"
MARKER = "<!-- handpose-modules -->"


def module_table(src: Path = SRC) -> str:
    """A Markdown table: every module of the package and the first line of its docstring."""
    rows = ["| module | what it holds |", "|---|---|"]
    for path in sorted(src.rglob("*.py")):
        parts = path.relative_to(src).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        name = ".".join(("handpose", *parts))
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
        first = doc.strip().splitlines()[0] if doc.strip() else ""
        rows.append(f"| `{name}` | {first.replace('|', '/').replace('``', '`')} |")
    return "\n".join(rows)


def on_page_markdown(markdown: str, **kwargs: object) -> str:
    """Replace the marker with the current module table."""
    return markdown.replace(MARKER, module_table()) if MARKER in markdown else markdown
