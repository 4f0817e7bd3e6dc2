"""One number per curve: the area under the degree curve, its increase, the 50 % failure point."""

from __future__ import annotations

import math

import numpy as np
import pytest

from occluders import robustness as rb
from occluders.robustness.scores import area, first_crossing, format_scores, table_scores
from occluders.robustness.table import Row, Table


def _table(curves, failures, degrees=(0.0, 0.2, 0.4)):
    rows = []
    for kind, means in curves.items():
        for d, m, f in zip(degrees, means, failures[kind], strict=True):
            if m is not None:
                rows.append(Row(kind, d, "error", m, 0.0, 4, 4))
            rows.append(Row(kind, d, "failure", f, 0.0, 4, 4))
    return Table(tuple(rows))


def test_known_curves():
    t = _table({"a": [1.0, 2.0, 4.0], "b": [1.0, 1.0, 1.0]},
               {"a": [0.0, 0.25, 0.75], "b": [0.0, 0.0, 0.0]})  # fmt: skip
    a, b, mean = t.scores()
    assert a.area == pytest.approx(((1 + 2) / 2 * 0.2 + (2 + 4) / 2 * 0.2) / 0.4)  # 2.25
    assert a.increase == pytest.approx(1.25)
    assert a.failure50 == pytest.approx(0.3)  # halfway between 25 % at 0.2 and 75 % at 0.4
    assert (b.area, b.increase, b.failure50) == (1.0, 0.0, math.inf)
    assert mean.kind == "mean" and mean.area == pytest.approx((2.25 + 1) / 2)
    assert mean.failure50 == math.inf  # the kinds' mean rate: 0, 12.5 %, 37.5 %
    assert all(math.isnan(s.area_low) for s in (a, b, mean))  # no per-case values: no interval
    text = format_scores((a, b, mean))
    assert "none" in text.splitlines()[2] and "+125%" in text.splitlines()[1]


def test_mean_failure_point_is_that_of_the_mean_rate():
    t = _table({"a": [1.0, 1.0, 1.0], "b": [1.0, 1.0, 1.0]},
               {"a": [0.0, 0.5, 1.0], "b": [0.0, 0.0, 0.5]})  # fmt: skip
    a, b, mean = t.scores()
    assert (a.failure50, b.failure50) == (0.2, 0.4)
    # mean rate: 0, 0.25, 0.75 -> 50 % at 0.3
    assert mean.failure50 == pytest.approx(0.3)


def test_a_curve_with_a_hole_is_scored_over_the_others():
    t = _table({"a": [1.0, 3.0, None]}, {"a": [0.0, 0.5, 1.0]})  # every case failed at 0.4
    (a,) = t.scores()
    assert (a.degrees, a.evaluated) == (2, 3)
    assert a.area == pytest.approx(2.0) and a.increase == pytest.approx(1.0)
    assert "(2 of 3 degrees)" in format_scores((a,))


def test_area_and_crossing_helpers():
    assert area(np.array([0.5]), np.array([[3.0]]))[0] == 3.0
    assert first_crossing(np.array([0.0, 0.5]), np.array([0.6, 0.9])) == 0.0
    assert first_crossing(np.array([0.0, 0.5]), np.array([0.1, 0.2])) == math.inf


# --- From an evaluation: the intervals --------------------------------------------------------

H = W = 32
BOX = (4, 6, 28, 26)
KP = np.array([[6.5, 8.5], [12.5, 14.5], [20.5, 18.5], [25.5, 23.5]])


def predict(images):
    out = []
    for im in images:
        p = KP + np.array([0.0, 1.0])  # 1 px off when it sees the keypoint
        hidden = (im[KP[:, 1].astype(int), KP[:, 0].astype(int)] == 0).all(-1)
        p[hidden, 0] += 10.0
        out.append(None if hidden.all() else p)
    return out


@pytest.fixture(scope="module")
def evaluated():
    rng = np.random.default_rng(4)
    samples = [
        rb.Sample(rng.integers(1, 256, (H, W, 3), dtype=np.uint8), BOX, KP, KP) for _ in range(12)
    ]
    return rb.evaluate(predict, samples, rb.keypoint_error, ["circles", "bars"],
                       [0, 0.2, 0.4, 0.6], progress=False)  # fmt: skip


def test_scores_from_cases_match_the_rows_and_have_intervals(evaluated):
    scores = evaluated.scores()
    from_rows = Table(evaluated.rows).scores()  # the same table without its cases
    for s, r in zip(scores, from_rows, strict=True):
        assert (s.kind, s.area, s.increase) == (r.kind, r.area, r.increase)
        assert s.increase > 0
        assert s.failure50 == r.failure50
        assert s.area_low <= s.area <= s.area_high
        assert s.failure50_low <= s.failure50 <= s.failure50_high
    assert scores[-1].area == pytest.approx(np.mean([s.area for s in scores[:-1]]))
    assert evaluated.scores() == scores  # seeded: the same intervals every time
    none = evaluated.scores(bootstrap=0)
    assert all(math.isnan(s.area_low) for s in none)
    assert [s.area for s in none] == [s.area for s in scores]


def test_the_summary_ends_with_the_scores(evaluated):
    last = evaluated.summary().split("\n\n")[-1]
    assert last.startswith("scores of error") and "95% interval" in last
    assert len(last.splitlines()) == 1 + 2 + 1  # header, two kinds, their mean


def test_bad_arguments(evaluated):
    with pytest.raises(ValueError, match="no rows of metric 'nope'"):
        evaluated.scores("nope")
    with pytest.raises(ValueError, match="bootstrap must be a non-negative int"):
        table_scores(evaluated, bootstrap=-1)
