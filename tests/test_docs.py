"""The documentation's code runs, and the API page covers every public name."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from docblocks import blocks, run_page

import occluders as occ

ROOT = Path(__file__).resolve().parents[1]
DOCS_WITH_CODE = [
    "README.md",
    "docs/concepts.md",
    "docs/joints.md",
    "docs/objects.md",
    "docs/people.md",
    "docs/robustness.md",
    "docs/sensitivity.md",
    "docs/video.md",
]
"""Pages whose code needs nothing optional. The albumentations, torch, MMPose and Ultralytics
pages run in those plug-ins' tests, with the same harness (tests/docblocks.py)."""


@pytest.mark.parametrize("doc", DOCS_WITH_CODE)
def test_code_blocks_run(doc, tmp_path, monkeypatch):
    """A page's python blocks run in order in one namespace, as a reader would run them."""
    monkeypatch.chdir(tmp_path)
    run_page(doc, name="__docs__")


def test_every_page_with_python_code_is_run_by_a_test():
    run_by_plugins = {"docs/albumentations.md", "docs/torch.md", "docs/mmpose.md",
                      "docs/ultralytics.md"}  # fmt: skip
    pages = ["README.md", *(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))]
    with_code = {p for p in pages if any(lang == "python" for lang, _ in blocks(p))}
    assert with_code == set(DOCS_WITH_CODE) | run_by_plugins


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


def test_sphinx_roles_of_the_docstrings_become_cross_references():
    import importlib.util

    spec = importlib.util.spec_from_file_location("mkdocs_hooks", ROOT / "mkdocs_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    html = (
        "See :class:<code>~occluders.Occluder</code>, :func:<code>occluders.build_occluder()"
        "</code> and :data:<code>MISS_WARNING</code>."
    )
    out = hooks.on_page_content(html, None, None, None)
    assert ":class:" not in out and ":func:" not in out and ":data:" not in out
    assert '<autoref identifier="occluders.Occluder" optional><code>Occluder</code>' in out
    assert '<autoref identifier="occluders.build_occluder" optional>' in out
    assert "<code>occluders.build_occluder()</code>" in out
