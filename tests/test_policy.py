"""The mixture and the training-time policy."""

from __future__ import annotations

import collections

import numpy as np
import pytest

import occluders as occ

BOX = (20, 20, 200, 220)


def test_mixture_picks_by_weight(photo):
    mix = occ.Mixture([occ.Circles(), "bars", occ.Rectangle()], weights=[2, 1, 0])
    counts = collections.Counter(mix(photo, BOX, degree=0.2, rng=s).kind for s in range(600))
    assert set(counts) == {"circles", "bars"}
    # 2:1 split: circles ~400 of 600, sd ~11.5
    assert 340 <= counts["circles"] <= 460


def test_mixture_uniform_by_default_and_meets_degree(photo):
    mix = occ.Mixture(["circles", "rectangle", "rectangles", "bars"])
    results = [mix(photo, BOX, degree=0.35, rng=s) for s in range(400)]
    counts = collections.Counter(r.kind for r in results)
    assert set(counts) == {"circles", "rectangle", "rectangles", "bars"}
    assert min(counts.values()) >= 70  # 100 expected each, sd ~8.7
    assert all(abs(r.degree - 0.35) <= 0.005 for r in results)


def test_huge_weights_keep_their_proportions(photo):
    mixture = occ.Mixture(["circles", "bars", "rectangle"], weights=[1e308, 1e308, 1])
    rng = np.random.default_rng(0)
    names = [mixture.pick(rng).name for _ in range(400)]
    assert names.count("rectangle") == 0 and 150 < names.count("circles") < 250


def test_nested_mixture(photo):
    inner = occ.Mixture(["circles"])
    res = occ.Mixture([inner])(photo, BOX, degree=0.3, rng=0)
    assert res.kind == "circles"


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"kinds": []}, TypeError, "non-empty sequence"),
        ({"kinds": "circles"}, TypeError, "non-empty sequence"),
        ({"kinds": [3]}, TypeError, "kinds must be an occluder"),
        ({"kinds": ["squares"]}, ValueError, "unknown occluder kind"),
        ({"kinds": ["bars"], "weights": [1, 2]}, ValueError, "one entry per kind"),
        ({"kinds": ["bars"], "weights": [-1]}, ValueError, "non-negative"),
        ({"kinds": ["bars"], "weights": [0]}, ValueError, "positive sum"),
        ({"kinds": ["bars"], "weights": ["1"]}, TypeError, "weights must be numbers"),
        ({"kinds": ["bars"], "weights": 1.0}, TypeError, "weights must be a sequence"),
    ],
)
def test_mixture_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        occ.Mixture(**kwargs)


def test_kind_names_mean_what_they_mean_everywhere(photo):
    # As occluders.build_occluder builds them for the albumentations and torchvision Occlude.
    mixed = occ.RandomOcclusion("mixture", degree=0.3, p=1.0).occluder
    assert isinstance(mixed, occ.Mixture)
    assert [k.name for k in mixed.kinds] == list(occ.GEOMETRIC_KINDS)
    listed = occ.RandomOcclusion(["circles", "bars"], degree=0.3, p=1.0)
    assert [k.name for k in listed.occluder.kinds] == ["circles", "bars"]
    res = listed(photo, BOX, rng=0)
    assert res.kind in {"circles", "bars"} and abs(res.degree - 0.3) <= 0.005
    inner = occ.Mixture(["mixture"]).kinds[0]
    assert [k.name for k in inner.kinds] == list(occ.GEOMETRIC_KINDS)


def test_policy_probability(photo):
    policy = occ.RandomOcclusion(occ.Circles(), degree=(0.2, 0.4), p=0.5)
    results = [policy(photo, BOX, rng=s) for s in range(400)]
    applied = [r for r in results if r.kind != "none"]
    assert 160 <= len(applied) <= 240  # binomial(400, 0.5): sd 10
    for r in results:
        if r.kind == "none":
            assert not r.mask.any() and r.degree == 0.0 and r.requested == 0.0
            np.testing.assert_array_equal(r.image, photo)
        else:
            assert 0.2 - 0.005 <= r.degree <= 0.4 + 0.005
            assert 0.2 <= r.requested <= 0.4


def test_policy_degree_distribution_is_uniform(photo):
    policy = occ.RandomOcclusion("rectangle", degree=(0.1, 0.7), p=1.0)
    targets = np.array([policy(photo, BOX, rng=s).requested for s in range(500)])
    assert 0.1 <= targets.min() and targets.max() <= 0.7
    hist, _ = np.histogram(targets, bins=6, range=(0.1, 0.7))
    assert hist.min() >= 55  # 83 expected per bin


def test_policy_p_bounds_and_fixed_degree(photo):
    never = occ.RandomOcclusion("bars", degree=0.3, p=0.0)
    always = occ.RandomOcclusion("bars", degree=0.3, p=1.0)
    assert all(never(photo, BOX, rng=s).kind == "none" for s in range(50))
    assert all(abs(always(photo, BOX, rng=s).degree - 0.3) <= 0.005 for s in range(50))


def test_policy_callable_degree(photo):
    policy = occ.RandomOcclusion("circles", degree=lambda rng: 0.25, p=1.0)
    assert abs(policy(photo, BOX, rng=0).degree - 0.25) <= 0.005
    bad = occ.RandomOcclusion("circles", degree=lambda rng: 2.0, p=1.0)
    with pytest.raises(ValueError, match=r"degree\(rng\) must be in"):
        bad(photo, BOX, rng=0)


def test_policy_is_deterministic_and_validates_even_when_skipping(photo):
    policy = occ.RandomOcclusion("circles", p=0.5)
    a, b = policy(photo, BOX, rng=9), policy(photo, BOX, rng=9)
    np.testing.assert_array_equal(a.image, b.image)
    never = occ.RandomOcclusion("circles", p=0.0)
    with pytest.raises(ValueError, match="does not overlap"):
        never(photo, (300, 300, 400, 400), rng=0)
    with pytest.raises(TypeError, match="image dtype"):
        never(photo.astype(np.int32), rng=0)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"p": 1.5}, ValueError, "p must be in"),
        ({"p": "half"}, TypeError, "p must be a number"),
        ({"degree": (0.5, 0.2)}, ValueError, "lo <= hi"),
        ({"degree": (0.1, 1.2)}, ValueError, r"degree\[1\] must be in"),
        ({"degree": (0.1, 0.2, 0.3)}, ValueError, r"range \(lo, hi\) of two numbers; got 3"),
        ({"degree": "0.3"}, TypeError, "degree must be a number, a pair"),
        ({"occluder": 5}, TypeError, "occluder must be an occluder"),
        ({"occluder": "squares"}, ValueError, "unknown occluder kind 'squares'"),
        ({"occluder": "objects"}, ValueError, r"^occluder='objects': .*bank.*Objects\(bank\)"),
        ({"occluder": ["circles", 3]}, TypeError, "kind names"),
    ],
)
def test_policy_errors(kwargs, error, match):
    kwargs = {"occluder": "circles", **kwargs}
    with pytest.raises(error, match=match):
        occ.RandomOcclusion(**kwargs)


def test_fairness_same_degree_distribution_for_every_kind(photo):
    """The paper's fairness rule: all kinds get the same distribution of occluded pixels."""
    degrees = {}
    for kind in ("circles", "rectangle", "rectangles", "bars"):
        policy = occ.RandomOcclusion(kind, degree=(0.0, 0.7), p=1.0)
        degrees[kind] = np.array([policy(photo, BOX, rng=s).degree for s in range(200)])
    ref = degrees["circles"]
    for values in degrees.values():
        # Same seeds draw the same targets, whatever the kind: degrees agree draw by draw.
        assert np.abs(values - ref).max() <= 0.01
