"""The README and the docs site: every example runs as printed, every link resolves, nothing is left out.

Code-block conventions (docs/architecture.md, "Tests, lint and CI"):
- ```python blocks run in order, one namespace per page, in a temporary folder;
- ```console blocks: each ``$ handpose ...`` line runs through the CLI; the lines printed under
  it must appear in its output, in order (``...`` stands for lines left out);
- ```sh blocks: each line is a ``handpose ...`` command, run through the CLI;
- ```toml blocks parse, and a scene loads; ``<!-- file: NAME -->`` before one writes it as NAME;
- ``<!-- no-run -->`` before a block: not run (``make``, the live viewer, a Dask cluster);
  ```text blocks are prose.
A page's blocks share one temporary folder holding ``examples/`` and ``objects/``, as the
repository's root does for a reader.
"""

from __future__ import annotations

import ast
import importlib.util
import re
import shlex
import sys
import unicodedata
from dataclasses import dataclass
from pathlib import Path

import pytest

import handpose
from handpose.cli import build_parser
from handpose.exceptions import HandposeWarning
from handpose.io.scene import load_scene
from tests.conftest import ROOT, run_cli

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]
README_LIMIT = 10 * 1024  # [bytes]: the README is what a newcomer reads first
ASSET_LIMIT = 100 * 1024  # [bytes] per picture committed under docs/assets
RUN = {"python", "console", "sh", "toml"}
KNOWN = RUN | {"text", ""}
FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,})(?P<lang>[\w-]*)[ \t]*(?P<rest>[^`]*)$")
MARK = re.compile(r"^\s*<!--\s*(?P<what>no-run|file:\s*(?P<name>[\w.-]+))\s*-->\s*$")


@dataclass(frozen=True)
class Block:
    """One fenced code block of a page."""

    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    text: str
    run: bool
    file: str | None

    @property
    def where(self) -> str:
        """The block's page and line, for messages."""
        page = self.page.relative_to(ROOT) if self.page.is_relative_to(ROOT) else self.page
        return f"{page}:{self.line}"


def blocks(page: Path) -> list[Block]:
    """The fenced code blocks of a page, with the marker of the line before each."""
    lines = page.read_text(encoding="utf-8").splitlines()
    found, k = [], 0
    while k < len(lines):
        m = FENCE.match(lines[k])
        if not m:
            k += 1
            continue
        indent, fence, start = m["indent"], m["fence"], k
        body = []
        k += 1
        while k < len(lines) and not (
            lines[k].strip().startswith(fence) and lines[k].strip().strip("`") == ""
        ):
            body.append(lines[k][len(indent) :] if lines[k].startswith(indent) else lines[k].lstrip())
            k += 1
        if k == len(lines):
            raise AssertionError(f"{page}:{start + 1}: unclosed code block")
        k += 1
        before = next((lines[j] for j in range(start - 1, -1, -1) if lines[j].strip()), "")
        mark = MARK.match(before)
        found.append(
            Block(
                page=page,
                line=start + 1,
                lang=m["lang"],
                text="\n".join(body) + "\n",
                run=not (mark and mark["what"] == "no-run"),
                file=mark["name"] if mark and mark["name"] else None,
            )
        )
    return found


def commands(block: Block) -> list[tuple[str, list[str]]]:
    """The commands of a shell block, each with the output lines printed under it (console)."""
    out: list[tuple[str, list[str]]] = []
    pending = ""
    for raw in block.text.splitlines():
        if block.lang == "console":
            if raw.startswith("$ "):
                out.append((raw[2:], []))
            elif out:
                out[-1][1].append(raw.rstrip())
            elif raw.strip():
                raise AssertionError(f"{block.where}: console output before any '$ ' command")
            continue
        line = pending + raw.strip()
        if line.endswith("\\"):
            pending = line[:-1] + " "
            continue
        pending = ""
        if line and not line.startswith("#"):
            out.append((line, []))
    return out


def split_command(line: str, where: str) -> list[str]:
    """The argv of a printed command, refusing what a shell would read otherwise."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    lexer.commenters = "#"
    tokens = list(lexer)
    bad = [t for t in tokens if t and set(t) <= set("();<>|&")]
    assert not bad, f"{where}: '{line}' holds shell punctuation {bad} (quote it, or mark the block no-run)"
    assert tokens and tokens[0] == "handpose", (
        f"{where}: '{line}' is not a handpose command: mark its block <!-- no-run --> if it must not run"
    )
    return tokens[1:]


def expect_output(printed: list[str], stdout: str, where: str, line: str) -> None:
    """Every printed output line appears in the real output, in the printed order.

    A zero's sign is not compared: ``-0.0000`` and ``+0.0000`` are the same printed value
    (which one a rounding gives depends on the BLAS kernel).
    """
    actual = [_unsigned_zeros(a.rstrip()) for a in stdout.splitlines()]
    k = 0
    for want in printed:
        if want.strip() in ("", "..."):
            continue
        want = _unsigned_zeros(want)
        while k < len(actual) and actual[k] != want:
            k += 1
        assert k < len(actual), f"{where}: '$ {line}' did not print\n  {want}\nit printed:\n{stdout}"
        k += 1


def _unsigned_zeros(line: str) -> str:
    return re.sub(r"[-+](0\.0+)(?![0-9])", r"\1", line)


def run_block(block: Block, folder: Path, namespace: dict) -> None:
    """Run one block as a reader would, in the page's folder."""
    if block.lang == "python":
        exec(compile(block.text, block.where, "exec"), namespace)  # noqa: S102 - our own docs
    elif block.lang in ("console", "sh"):
        for line, printed in commands(block):
            args = split_command(line, block.where)
            done = run_cli(*args, cwd=folder, timeout=600)
            assert done.returncode == 0, (
                f"{block.where}: '{line}' exited {done.returncode}\n{done.stderr[-3000:]}"
            )
            expect_output(printed, done.stdout, block.where, line)
    elif block.lang == "toml":
        data = tomllib.loads(block.text)
        if block.file:
            (folder / block.file).write_text(block.text, encoding="utf-8")
        if "object" in data or "contacts" in data:
            path = folder / (block.file or "_block.toml")
            path.write_text(block.text, encoding="utf-8")
            load_scene(path)


def _page_id(page: Path) -> str:
    return str(page.relative_to(ROOT))


def test_pages_have_code_blocks_of_known_kinds():
    """Every block is of a kind the runner knows, and the README has runnable ones."""
    for page in PAGES:
        for b in blocks(page):
            assert b.lang in KNOWN, f"{b.where}: code block of unknown kind '{b.lang}' ({sorted(KNOWN)})"
    readme = [b for b in blocks(ROOT / "README.md") if b.run and b.lang in RUN]
    assert {b.lang for b in readme} >= {"python", "console", "sh"}


def test_no_run_blocks_are_few():
    """The blocks exempted from running are the handful that cannot run in a test."""
    skipped = [b.where for page in PAGES for b in blocks(page) if not b.run]
    assert len(skipped) <= 8, skipped


def _runnable(page: Path) -> list[Block]:
    return [b for b in blocks(page) if b.run and b.lang in RUN]


@pytest.mark.slow
@pytest.mark.parametrize("page", [p for p in PAGES if _runnable(p)], ids=_page_id)
def test_examples_run_as_printed(page, tmp_path, monkeypatch):
    """Every runnable block of the page runs as printed, in order; a failing command fails the test."""
    runnable = _runnable(page)
    for name in ("examples", "objects"):
        (tmp_path / name).symlink_to(ROOT / name, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__docs__"}
    for b in runnable:
        run_block(b, tmp_path, namespace)


def test_runner_fails_on_a_failing_command(tmp_path):
    """A printed command that fails, or whose printed output differs, fails the runner."""
    page = tmp_path / "page.md"
    bad = Block(page, 1, "sh", "handpose solve --object no_such_object\n", True, None)
    with pytest.raises(AssertionError, match="exited 2"):
        run_block(bad, tmp_path, {})
    wrong = Block(page, 1, "console", "$ handpose objects\nbox        a sphere\n", True, None)
    with pytest.raises(AssertionError, match="did not print"):
        run_block(wrong, tmp_path, {})
    with pytest.raises(handpose.UnknownName):
        run_block(
            Block(page, 1, "python", "import handpose\nhandpose.load_object('nope')\n", True, None),
            tmp_path,
            {},
        )
    with pytest.raises(handpose.InputError):
        run_block(Block(page, 1, "toml", "object = 'box'\ncolour = 1\n", True, None), tmp_path, {})
    with pytest.raises(AssertionError, match="not a handpose command"):
        split_command("make demo", "page.md:1")
    with pytest.raises(AssertionError, match="punctuation"):
        split_command("handpose solve --contacts 0,0,0;1,0,0;0,1,0", "page.md:1")


def test_block_parser_reads_markers_and_indented_fences(tmp_path):
    """Markers apply to the next block; fences inside lists are found; inline fences are not."""
    page = tmp_path / "p.md"
    page.write_text(
        "text with ```` ```python ```` inline\n\n<!-- no-run -->\n```sh\nmake demo\n```\n\n"
        "- item\n\n  <!-- file: s.toml -->\n  ```toml\n  a = 1\n  ```\n\n```python\nx = 1\n```\n"
    )
    found = blocks(page)
    assert [(b.lang, b.run, b.file) for b in found] == [
        ("sh", False, None),
        ("toml", True, "s.toml"),
        ("python", True, None),
    ]
    assert found[1].text == "a = 1\n"


def test_readme_is_short():
    """The README holds what a newcomer needs first: at most 10 KB, the rest is the site."""
    size = (ROOT / "README.md").stat().st_size
    assert size <= README_LIMIT, f"README.md is {size} bytes (at most {README_LIMIT}): move detail to docs/"


def test_pictures_are_small():
    """Pictures committed for the docs stay small."""
    for path in (DOCS / "assets").iterdir():
        assert path.stat().st_size <= ASSET_LIMIT, f"{path.name}: {path.stat().st_size} bytes"


def _slug(text: str) -> str:
    """A heading's anchor, as Python-Markdown's toc (MkDocs) and GitHub make it for plain headings."""
    text = re.sub(r"`([^`]*)`", r"\1", text)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode()
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def _anchors(page: Path) -> set[str]:
    prose = _prose(page)
    return {_slug(m[1]) for m in re.finditer(r"^#{1,6}\s+(.*?)\s*#*$", prose, re.M)}


def _prose(page: Path) -> str:
    """The page without its fenced code blocks (links there are not links)."""
    kept, fence = [], None
    for line in page.read_text(encoding="utf-8").splitlines():
        m = FENCE.match(line)
        if fence is None and m:
            fence = m["fence"]
        elif fence is not None and line.strip().startswith(fence) and not line.strip().strip("`"):
            fence = None
        elif fence is None:
            kept.append(line)
    return "\n".join(kept)


def _links(page: Path) -> list[str]:
    prose = re.sub(r"`+[^`\n]*`+", "", _prose(page))
    return re.findall(r"!?\[[^\]]*\]\(([^)\s]+)\)", prose)


def test_relative_links_resolve():
    """Every relative link of the README and the docs points at an existing file, and heading."""
    checked = 0
    for page in PAGES:
        for target in _links(page):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):
                continue  # an absolute URL
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            where = f"{page.relative_to(ROOT)}: link '{target}'"
            assert dest.is_file(), f"{where}: no such file"
            assert dest.is_relative_to(ROOT), where
            if page.is_relative_to(DOCS):
                assert dest.is_relative_to(DOCS), f"{where}: leaves the site (docs/)"
            if anchor:
                assert dest.suffix == ".md" and anchor in _anchors(dest), f"{where}: no such heading"
            checked += 1
    assert checked > 20


def test_every_page_is_in_the_site_navigation():
    """Every docs page is in mkdocs.yml's nav, and every nav entry exists."""
    nav = set(re.findall(r"^\s*-\s[^:]+:\s*(\S+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(), re.M))
    pages = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")}
    assert nav == pages


def test_readme_links_every_page():
    """The README links into every page of the site."""
    linked = {(ROOT / t.partition("#")[0]).resolve() for t in _links(ROOT / "README.md")}
    missing = [p.name for p in DOCS.rglob("*.md") if p.resolve() not in linked]
    assert not missing, missing


def test_api_reference_documents_every_exported_name():
    """docs/api.md documents each name of handpose.__all__, each through the top-level package."""
    text = (DOCS / "api.md").read_text()
    documented = re.findall(r"^::: handpose\.(\S+)\s*$", text, re.M)
    assert sorted(documented) == sorted(set(documented)), "a name documented twice"
    assert set(documented) == set(handpose.__all__)
    for name in documented:
        assert hasattr(handpose, name), name


def test_cli_reference_names_every_command_and_option():
    """docs/cli.md names every subcommand and every option of each."""
    import argparse

    text = (DOCS / "cli.md").read_text()
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in sub.choices.items():
        assert f"handpose {name}" in text, name
        for action in command._actions:
            for option in action.option_strings:
                assert f"{option}" in text, f"handpose {name} {option}"


def test_architecture_module_table_lists_every_module():
    """The architecture page's generated table names every module of the package."""
    spec = importlib.util.spec_from_file_location("docs_hook_modules", DOCS / "hooks" / "modules.py")
    assert spec is not None and spec.loader is not None
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    src = ROOT / "src" / "handpose"
    table = hook.module_table(src)
    page = hook.on_page_markdown((DOCS / "architecture.md").read_text())
    assert hook.MARKER not in page and table in page
    for path in src.rglob("*.py"):
        parts = path.relative_to(src).with_suffix("").parts
        name = ".".join(("handpose", *(parts[:-1] if parts[-1] == "__init__" else parts)))
        doc = ast.get_docstring(ast.parse(path.read_text()))
        assert f"| `{name}` | " in table and doc, name


def _named(text: str, key: str) -> bool:
    return any(f"`{key}{end}" in text for end in ("`", "[]`", ": "))


@pytest.mark.slow
def test_json_page_names_every_field(tmp_path):
    """docs/json.md names every field of a checked hand solve's document and of a plan's."""
    text = (DOCS / "json.md").read_text()
    with pytest.warns(HandposeWarning, match="min_norm"):  # the box's stiffness search finds no posture
        sol = handpose.check(handpose.solve(handpose.Scene(object="box", hand="allegro_right", mu=0.5)))
    doc = sol.to_dict()
    fields = {
        "": doc,
        "object": doc["object"],
        "object.hull": doc["object"]["hull"],
        "contacts[]": doc["contacts"][0],
        "posture": doc["posture"],
        "forces[]": doc["forces"][0],
        "hand": doc["hand"],
        "hand.fingertips[]": doc["hand"]["fingertips"][0],
        "check": doc["check"],
        "check.cases[]": doc["check"]["cases"][0],
    }
    plan = handpose.plan(handpose.Scene(object="egg"), top=1, candidates=50, seed=0).to_dict()
    fields |= {"plan": plan, "plan.settings": plan["settings"], "plan.stages": plan["stages"]}
    fields["plan.grasps[]"] = plan["grasps"][0]
    missing = [f"{where}.{key}" for where, part in fields.items() for key in part if not _named(text, key)]
    assert not missing, f"docs/json.md does not name {missing}"


def test_role_hook_shows_sphinx_roles_as_code():
    """The site's docstring hook turns ``:func:`x``` (rendered ``:func:<code>x</code>``) into code."""
    spec = importlib.util.spec_from_file_location("docs_hook_roles", DOCS / "hooks" / "roles.py")
    assert spec is not None and spec.loader is not None
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    html = "see :func:<code>handpose.solve</code> and :class:<code>Plan</code>, not :note:"
    assert hook.on_page_content(html) == "see <code>handpose.solve</code> and <code>Plan</code>, not :note:"


def test_list_items_after_nested_blocks_start_a_new_item():
    """A list after a paragraph, or an item after a nested (4-space) block, follows a blank line.

    Without it Python-Markdown (the site) reads the item as a continuation of the paragraph,
    while GitHub starts a new item: the two renderings differ.
    """
    for page in PAGES:
        previous, fence = "", False
        for k, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            if FENCE.match(line) or (fence and line.strip().startswith("```")):
                fence = not fence
            elif not fence and re.match(r"^(- |\d+\. )", line):
                where = f"{page.relative_to(ROOT)}:{k}: add a blank line before the item"
                assert not re.match(r"^ {4,}\S", previous), where
                assert not re.match(r"^[^\s\-|#<]", previous) or re.match(r"^\d+\. ", previous), where
            previous = line
