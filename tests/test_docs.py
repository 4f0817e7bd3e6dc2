"""The documentation's code runs, and the API page covers every public name."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import occluders as occ

ROOT = Path(__file__).resolve().parents[1]
DOCS_WITH_CODE = ["README.md", "docs/concepts.md", "docs/robustness.md", "docs/sensitivity.md"]


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


@pytest.mark.parametrize("doc", DOCS_WITH_CODE)
def test_code_blocks_run(doc, tmp_path, monkeypatch):
    """A page's python blocks run in order in one namespace, as a reader would run them."""
    monkeypatch.chdir(tmp_path)
    blocks = python_blocks(ROOT / doc)
    assert blocks, f"{doc} has no python blocks"
    namespace = {"__name__": "__docs__"}
    for block in blocks:
        exec(compile(block, doc, "exec"), namespace)


def test_api_reference_covers_every_public_name():
    """The API pages are generated from ``occluders``: every public name has a docstring."""
    assert "::: occluders\n" in (ROOT / "docs" / "api" / "occluders.md").read_text()
    undocumented = [
        name
        for name in occ.__all__
        if name != "__version__"
        and callable(getattr(occ, name))
        and not (getattr(occ, name).__doc__ or "").strip()
    ]
    assert not undocumented
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in sorted((ROOT / "docs").rglob("*.md")):
        assert page.relative_to(ROOT / "docs").as_posix() in nav, f"{page} is not in the nav"


def test_docs_link_to_existing_files():
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", doc.read_text()):
            if "://" in target:
                continue
            assert (doc.parent / target).exists(), f"{doc.name} links to missing {target}"
