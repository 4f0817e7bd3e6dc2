"""Each geometric kind declares its parameters once (``PARAMS``), and everything else follows.

The constructor's signature, its docstring's defaults, ``repr``, what adapters serialise, the
parameter table of docs/concepts.md and the parity kinds of the batched layouts are all checked
against that one declaration.
"""

from __future__ import annotations

import inspect
import re
import sys
from pathlib import Path

import pytest

import occluders as occ
from occluders.core.params import Param

GEOMETRIC = (occ.Circles, occ.Rectangle, occ.Rectangles, occ.Bars)
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("cls", GEOMETRIC, ids=lambda c: c.__name__)
def test_the_signature_is_the_declaration(cls):
    assert cls.PARAMS and all(isinstance(p, Param) for p in cls.PARAMS)
    sig = inspect.signature(cls)
    names = [p.name for p in cls.PARAMS]
    assert list(sig.parameters) == [*names, "fill", "tolerance"]
    for p in cls.PARAMS:
        assert sig.parameters[p.name].default == p.default, p.name
        assert p.check(p.default, p.name) == getattr(cls(), p.name)


def _docstring_default(doc: str, name: str) -> object:
    """The value after "Default" in the numpydoc entry of parameter ``name``."""
    entry = re.search(rf"^    {name} : .*?\n((?:        .*\n)+)", doc, re.M)
    assert entry, f"no entry for {name}"
    text = " ".join(entry.group(1).split())
    found = re.search(r"Default (?:``)?(\(.*?\))(?:``)?\.", text)
    assert found, f"no default in the entry of {name}: {text}"
    return eval(found.group(1))


@pytest.mark.parametrize("cls", GEOMETRIC, ids=lambda c: c.__name__)
def test_the_docstring_gives_the_declared_defaults(cls):
    for p in cls.PARAMS:
        assert _docstring_default(cls.__doc__, p.name) == pytest.approx(p.default), p.name


@pytest.mark.parametrize("cls", GEOMETRIC, ids=lambda c: c.__name__)
def test_repr_and_serialised_arguments_follow_the_declaration(cls):
    from occluders.adapters import occluder_config

    kind = cls()
    assert list(kind._params()) == [*(p.name for p in cls.PARAMS), "fill", "tolerance"]
    assert eval(repr(kind), vars(occ)) is not None and repr(eval(repr(kind), vars(occ))) == repr(
        kind
    )
    (config,) = occluder_config(kind)["kind_params"].values()
    assert list(config) == [*(p.name for p in cls.PARAMS), "fill", "tolerance"]


@pytest.mark.parametrize("cls", GEOMETRIC, ids=lambda c: c.__name__)
def test_every_declared_parameter_is_checked_by_name(cls):
    for p in cls.PARAMS:
        with pytest.raises((ValueError, TypeError), match=p.name):
            cls(**{p.name: (3, 1)})  # a reversed range


def test_the_concepts_table_shows_the_declared_defaults():
    text = (ROOT / "docs" / "concepts.md").read_text()
    section = text[text.index("| kind | sampled per image |") :]
    rows = re.findall(r"^\| `((?:Circles|Rectangle|Rectangles|Bars)\(.*?\))` \|", section, re.M)
    assert {row.split("(")[0] for row in rows} == {cls.__name__ for cls in GEOMETRIC}
    for row in rows:
        shown = eval(row, vars(occ))
        assert repr(shown) == repr(type(shown)()), row  # the row's values are the defaults
        assert [p.name for p in type(shown).PARAMS] == re.findall(r"(\w+)=", row), row


def test_the_parity_kinds_change_every_declared_parameter():
    pytest.importorskip("torch")
    sys.path.insert(0, str(Path(__file__).parent))
    from test_parity import KINDS

    for cls in GEOMETRIC:
        changed = {
            p.name
            for kind in KINDS
            if type(kind) is cls
            for p in cls.PARAMS
            if getattr(kind, p.name) != p.check(p.default, p.name)
        }
        assert changed == {p.name for p in cls.PARAMS}, cls.__name__
