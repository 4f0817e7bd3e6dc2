"""``"mixture"`` is the paper's mixture in robustness runs too: objects join when there is a bank.

As in :func:`occluders.build_occluder` and the transforms: the geometric kinds, plus the objects
kind when a bank is given (its test split), one drawn per case. ``"mixture+objects"`` still works
for one release, with a DeprecationWarning. Reports name the kinds a mixture drew.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from occluders import robustness as rb
from occluders.bank import split_bank

H = W = 48
BOX = (4, 4, 44, 44)


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    from bankgen import write_bank

    path = tmp_path_factory.mktemp("mixture") / "bank"
    write_bank(path)
    split_bank(path, test_fraction=0.5)
    return path


def _same(prediction, clean):
    return abs(prediction - clean)


def _samples(n=8):
    rng = np.random.default_rng(0)
    return [rb.Sample(rng.integers(1, 256, (H, W, 3), dtype=np.uint8), BOX) for _ in range(n)]


def _kinds(mixture):
    return [k.name for k in mixture.kinds]


def test_mixture_is_the_geometric_kinds_without_a_bank():
    ((label, mixture),) = rb.resolve_kinds("mixture")
    assert label == "mixture"
    assert _kinds(mixture) == list(rb.GEOMETRIC_KINDS)


def test_mixture_adds_the_objects_of_the_test_split_with_a_bank(bank):
    ((label, mixture),) = rb.resolve_kinds("mixture", bank=bank)
    assert label == "mixture"
    assert _kinds(mixture) == [*rb.GEOMETRIC_KINDS, "objects"]
    assert mixture.kinds[-1].split == "test"  # objects the model was not trained on
    # The run draws objects in some cases, and says so per case.
    table = rb.evaluate(lambda ims: [0.0] * len(ims), _samples(), change=_same, kinds="mixture",
                        degrees=(0, 0.3), bank=bank, bootstrap=0, progress=False)  # fmt: skip
    drawn = {c.drawn for c in table.cases if c.requested > 0}
    assert "objects" in drawn and drawn <= {*rb.GEOMETRIC_KINDS, "objects"}


def test_mixture_plus_objects_is_deprecated_and_draws_the_same_kinds(bank):
    with pytest.warns(DeprecationWarning, match=r"'mixture\+objects' is deprecated.*'mixture'"):
        ((label, old),) = rb.resolve_kinds("mixture+objects", bank=bank)
    assert label == "mixture+objects"  # the label, so its seeds, stay those of earlier runs
    ((_, new),) = rb.resolve_kinds("mixture", bank=bank)
    assert repr(old) == repr(new)
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="bank"):
        rb.resolve_kinds("mixture+objects")


def test_the_mixture_names_match_the_kinds_they_draw(bank):
    assert set(rb.MIXTURE_KINDS) == {"mixture", "mixture+objects"}
    assert tuple(rb.MIXTURE_KINDS["mixture"]) == (*rb.GEOMETRIC_KINDS, "objects")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rb.resolve_kinds(["mixture", "circles"], bank=bank)


def test_the_summary_names_the_kinds_a_mixture_drew(bank):
    table = rb.evaluate(lambda ims: [0.0] * len(ims), _samples(), change=_same, kinds="mixture",
                        degrees=(0, 0.3), bank=bank, bootstrap=0, progress=False)  # fmt: skip
    drawn = sorted({c.drawn for c in table.cases if c.drawn})
    assert table.drawn_kinds() == {"mixture": tuple(drawn)}
    assert f"mixture drew: {', '.join(drawn)}" in table.summary(bootstrap=0)
    plain = rb.evaluate(lambda ims: [0.0] * len(ims), _samples(2), change=_same, kinds="circles",
                        degrees=(0, 0.3), bootstrap=0, progress=False)  # fmt: skip
    assert plain.drawn_kinds() == {} and "drew" not in plain.summary(bootstrap=0)
