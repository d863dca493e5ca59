"""The shipped docs stay true to the code: generated tables match, links resolve, no note outside the repo
is cited."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
_BLOCK = re.compile(r"<!-- generated: docs/gen_tables.py (\w+) -->\n(.*?)<!-- end generated -->", re.S)


def _gen_tables():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("gen_tables", DOCS / "gen_tables.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _blocks() -> list[tuple[str, str, str]]:
    out = []
    for md in sorted(DOCS.glob("*.md")):
        out += [(md.name, name, body) for name, body in _BLOCK.findall(md.read_text())]
    return out


def test_every_generated_table_kind_appears() -> None:
    assert {name for _, name, _ in _blocks()} == {"joints", "obs", "topics"}


@pytest.mark.parametrize(("doc", "name", "body"), _blocks(), ids=[f"{d}:{n}" for d, n, _ in _blocks()])
def test_generated_tables_match_the_code(doc: str, name: str, body: str) -> None:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        _gen_tables().TABLES[name]()
    assert body.strip() == buf.getvalue().strip(), (
        f"docs/{doc}: the '{name}' table is stale; regenerate it with "
        f"`PYTHONPATH=. python docs/gen_tables.py {name}` and paste it between the markers"
    )


def test_relative_links_resolve() -> None:
    for md in [*DOCS.glob("*.md"), ROOT / "README.md"]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", md.read_text()):
            if "://" in target:
                continue
            assert (md.parent / target).exists(), f"{md.relative_to(ROOT)} links to missing {target}"


def test_docs_cite_nothing_outside_the_repository() -> None:
    for md in DOCS.glob("*.md"):
        text = md.read_text()
        assert not re.search(r"DESIGN(\.md)? §|G1_FACTS|STYLE\.md", text), f"docs/{md.name} cites a design note"
