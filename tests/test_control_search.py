"""The controller's search is one algorithm: per image and batched, it takes the same steps."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pytest

from occluders.core import control, search
from occluders.core.search import NUMPY, PYTHON, SearchState

torch = pytest.importorskip("torch")

from occluders.torch import batch_control  # noqa: E402

AREA = 5000.0


def staircase(x: float, width: float, rise: float) -> tuple[float, float]:
    """A monotone staircase: ``rise`` pixels per step of ``width`` in x, capped at the box."""
    level = math.floor(x / width)
    return min(level * rise, AREA), float(level)


def to_y(c):
    # Monotone on [0, AREA], and only + - * /: exact alike on floats, numpy and torch.
    return c * AREA / (2.0 * AREA - c)


# Targets below, inside and beyond the staircase's reach; tolerances from none to loose.
TARGETS = [37.0, 250.3, 1234.5, 2999.9, 4100.0, 4999.0, 6000.0]
TOLS = [0.5, 0.5, 3.0, 0.5, 40.0, 0.5, 0.5]
WIDTHS = [1.0, 7.5, 0.3, 2.0, 11.0, 0.25, 3.0]
RISES = [10.0, 93.0, 4.0, 61.0, 300.0, 1.0, 50.0]
X_MAX = [500.0, 600.0, 700.0, 800.0, 900.0, 5000.0, 400.0]


def _scalar_steps(i: int, levels: bool, budget: int) -> list[float]:
    def count(x):
        c, level = staircase(x, WIDTHS[i], RISES[i])
        return c, (level if levels else math.nan)

    st = SearchState.start(
        PYTHON, to_y, target=TARGETS[i], tol=TOLS[i], start=min(to_y(TARGETS[i]), X_MAX[i]),
        x_max=X_MAX[i], lo=(0.0, 0.0), level_lo=0.0 if levels else math.nan,
    )  # fmt: skip
    steps = []
    for _ in range(budget):
        steps.append(st.x)
        c, level = count(st.x)
        st.record(c)
        st.advance(c, level)  # also on the last step, as the batched search does
        if st.done:
            break
    return steps


def _batched_steps(xp, ops, levels: bool, budget: int) -> list[list[float]]:
    arr = (lambda v: np.array(v, np.float64)) if xp is np else (
        lambda v: torch.tensor(v, dtype=torch.float64)
    )  # fmt: skip
    target, tol, x_max = arr(TARGETS), arr(TOLS), arr(X_MAX)
    width, rise = arr(WIDTHS), arr(RISES)
    zero = target * 0.0
    st = SearchState.start(
        ops, to_y, target=target, tol=tol, start=ops.minimum(to_y(target), x_max), x_max=x_max,
        lo=(zero, zero), level_lo=zero if levels else zero + math.nan,
    )  # fmt: skip
    steps: list[list[float]] = [[] for _ in TARGETS]
    for _ in range(budget):
        active = ops.logical_not(st.done)
        if not bool(active.any()):
            break
        for i in range(len(TARGETS)):
            if bool(active[i]):
                steps[i].append(float(st.x[i]))
        level = xp.floor(st.x / width)
        count = ops.minimum(level * rise, zero + AREA)
        st.record(count, active)
        st.advance(count, level if levels else zero + math.nan, active)
    return steps


@pytest.mark.parametrize("levels", [False, True])
@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_the_search_takes_the_same_steps_per_image_and_batched(backend, levels):
    # B = 7 searches as vectors, and each alone on Python floats, fed one staircase count
    # function: every sample's sequence of points is the scalar search's, bit for bit.
    xp, ops = (np, NUMPY) if backend == "numpy" else (torch, batch_control.TORCH)
    budget = search.MAX_COARSE_EVALS
    batched = _batched_steps(xp, ops, levels, budget)
    scalar = [_scalar_steps(i, levels, budget) for i in range(len(TARGETS))]
    assert batched == scalar
    assert max(len(s) for s in scalar) == budget  # a search ran to the budget
    assert min(len(s) for s in scalar) < budget  # and some stopped on a rule before it


def test_the_driver_is_the_shared_search():
    # search() (per image, the kinds' fine-tuning) counts where the shared state says.
    for i in range(len(TARGETS)):
        seen: list[float] = []

        def evaluate(x, i=i, seen=seen):
            seen.append(x)
            return staircase(x, WIDTHS[i], RISES[i])[0]

        found = search.search(
            evaluate, target=TARGETS[i], tol=TOLS[i], start=min(to_y(TARGETS[i]), X_MAX[i]),
            x_max=X_MAX[i], max_evals=search.MAX_COARSE_EVALS, lo=(0.0, 0.0), to_y=to_y,
        )  # fmt: skip
        assert seen == _scalar_steps(i, False, search.MAX_COARSE_EVALS)
        counts = [staircase(x, WIDTHS[i], RISES[i])[0] for x in seen]
        errors = [abs(c - TARGETS[i]) for c in counts]
        assert found.evaluations == len(seen) and found.last_x == seen[-1]
        assert found.x == seen[errors.index(min(errors))] and found.covered == min(
            counts, key=lambda c: abs(c - TARGETS[i])
        )


def test_the_driver_with_levels_is_the_shared_search_with_levels():
    # search(level=...) stops on a bracket one level wide, as the batched search does.
    for i in range(len(TARGETS)):
        seen: list[float] = []

        def evaluate(x, i=i, seen=seen):
            seen.append(x)
            return staircase(x, WIDTHS[i], RISES[i])[0]

        def level(x, i=i):
            return staircase(x, WIDTHS[i], RISES[i])[1]

        found = search.search(
            evaluate, target=TARGETS[i], tol=TOLS[i], start=min(to_y(TARGETS[i]), X_MAX[i]),
            x_max=X_MAX[i], max_evals=search.MAX_COARSE_EVALS, lo=(0.0, 0.0), to_y=to_y,
            level=level,
        )  # fmt: skip
        assert seen == _scalar_steps(i, True, search.MAX_COARSE_EVALS)
        assert found.evaluations == len(seen)
    # Without levels the same staircase takes more counts somewhere.
    with_levels = [len(_scalar_steps(i, True, 99)) for i in range(len(TARGETS))]
    without = [len(_scalar_steps(i, False, 99)) for i in range(len(TARGETS))]
    assert all(a <= b for a, b in zip(with_levels, without, strict=True))
    assert sum(with_levels) < sum(without)


def test_the_search_stops_on_each_rule():
    # Within the tolerance: at once.
    f = search.search(lambda x: int(x), target=100.0, tol=0.5, start=100.0, x_max=1e3, max_evals=9)
    assert (f.x, f.covered, f.evaluations) == (100.0, 100, 1)
    # Below the target at x_max: the layout cannot cover more.
    f = search.search(lambda x: min(int(x), 50), target=80.0, tol=0.5, start=60.0, x_max=60.0,
                      max_evals=9)  # fmt: skip
    assert (f.covered, f.evaluations) == (50, 1)
    # A bracket collapsed onto one step of the staircase: far fewer counts than the budget.
    f = search.search(lambda x: 0 if x < 1.0 else 100, target=50.0, tol=0.5, start=0.5,
                      x_max=2.0, max_evals=1000)  # fmt: skip
    assert f.covered in (0, 100) and f.evaluations < 100


def _outward_steps():
    # No count lands above the target before x_max: the secant, capped at SECANT_CAP times
    # the spacing of its two points, and never beyond x_max.
    seen = []

    def evaluate(x):
        seen.append(x)
        return 0 if x < 1e6 else 10

    search.search(evaluate, target=5.0, tol=0.5, start=1.0, x_max=1e4, max_evals=9)
    return seen


def test_the_outward_secant_is_capped():
    seen = _outward_steps()
    assert seen[:3] == [1.0, 1.0 + search.SECANT_CAP * 1.0, 17.0 + search.SECANT_CAP * 16.0]
    assert seen[-1] == 1e4 and len(seen) < 9  # stopped at x_max


def test_top_up_point_is_one_rule():
    assert search.top_up_point(PYTHON, 1.0, 2.0, 30, 20) == (1.5, True)
    assert search.top_up_point(PYTHON, 1.0, 2.0, 20, 20)[1] is False  # b is the target
    a = 1.0
    assert search.top_up_point(PYTHON, a, math.nextafter(a, 2.0), 30, 20)[1] is False
    assert search.top_up_point(PYTHON, 1.0, 2.0, 30, 20, 4.0, 5.0)[1] is False  # one step
    m, go = search.top_up_point(
        NUMPY, np.array([1.0, 1.0, 1.0]), np.array([2.0, 2.0, 2.0]), np.array([30.0, 20.0, 30.0]),
        np.array([20.0, 20.0, 20.0]), np.array([0.0, 0.0, 4.0]), np.array([3.0, 3.0, 5.0]),
    )  # fmt: skip
    assert m.tolist() == [1.5, 1.5, 1.5] and go.tolist() == [True, False, False]


def test_positional_arguments_still_work_with_a_deprecation_warning():
    def evaluate(x):
        return staircase(x, 2.0, 61.0)[0]

    keyword = search.search(evaluate, target=2999.9, tol=0.5, start=1500.0, x_max=800.0,
                            max_evals=10, to_y=to_y)  # fmt: skip
    with pytest.warns(DeprecationWarning, match=r"keyword-only.*search\(evaluate, target="):
        positional = control.search(evaluate, to_y, 2999.9, 0.5, (0.0, 0), None, 800.0, 800.0, 10)
    assert positional == search.search(
        evaluate, target=2999.9, tol=0.5, start=800.0, x_max=800.0, max_evals=10, to_y=to_y
    )
    assert keyword.evaluations >= 1
    with pytest.raises(TypeError, match="target, tol"):
        search.search(evaluate, start=1.0, x_max=2.0, max_evals=3)


def test_one_set_of_constants():
    # The per-image controller and the batched one read the very same constants.
    assert control.MAX_COARSE_EVALS is search.MAX_COARSE_EVALS
    assert control.MAX_FINE_EVALS is search.MAX_FINE_EVALS
    assert control.MAX_TOP_UP_EVALS is search.MAX_TOP_UP_EVALS
    assert control.FINE_MAX_FACTOR is search.FINE_MAX_FACTOR
    assert batch_control.MAX_COARSE_EVALS is search.MAX_COARSE_EVALS
    assert batch_control.MAX_TOP_UP_EVALS is search.MAX_TOP_UP_EVALS
    with pytest.warns(DeprecationWarning, match="MAX_COARSE_EVALS"):
        assert batch_control.MAX_EVALS == search.MAX_COARSE_EVALS
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(AttributeError):
            batch_control.NO_SUCH_NAME  # noqa: B018


@dataclass
class _Columns:
    """A batched layout of one band of columns: ``floor(scale)`` whole columns of its box.

    Its count is a staircase of a box's height per step (a layout without levels), and it
    records every scale the controller counts, per sample.
    """

    boxes: torch.Tensor
    ids: torch.Tensor
    log: dict

    COUNTING = "itself"  # it counts its own coverage (cover_in_box)

    @property
    def counts(self):
        return torch.ones(len(self.boxes), dtype=torch.int64)

    exponent = 1.0

    @property
    def nominal(self):
        return (self.boxes[:, 3] - self.boxes[:, 1]).to(torch.float64)

    @property
    def max_scale(self):
        return (self.boxes[:, 2] - self.boxes[:, 0]).to(torch.float64)

    def select(self, index):
        return _Columns(self.boxes[index], self.ids[index], self.log)

    def cover_in_box(self, scale):
        for i, s in zip(self.ids.tolist(), scale.tolist(), strict=True):
            self.log.setdefault(i, []).append(s)
        columns = torch.floor(scale.double()).clamp(min=0.0)
        return torch.minimum(columns, self.max_scale) * self.nominal

    def cover(self, scale, height, width):
        xs = torch.arange(width)[None, None, :]
        ys = torch.arange(height)[None, :, None]
        b = self.boxes.to(torch.int64)
        x1 = b[:, 0] + torch.floor(scale.double()).to(torch.int64)
        return (
            (xs >= b[:, 0, None, None]) & (xs < torch.minimum(x1, b[:, 2])[:, None, None])
            & (ys >= b[:, 1, None, None]) & (ys < b[:, 3, None, None])
        )  # fmt: skip


def test_the_batched_controller_steps_as_the_per_image_search():
    # The batched controller, on a layout of columns (a staircase of 40 pixels a step), counts
    # each sample at the points the per-image search counts at for that sample alone, and
    # then bisects its bracket by the same rule as the per-image top-up.
    boxes = torch.tensor([[0, 0, 50, 40], [5, 3, 45, 43], [10, 10, 60, 50]], dtype=torch.float64)
    target = torch.tensor([210.0, 1001.0, 40.0 * 33 + 7], dtype=torch.float64)
    log: dict = {}
    layout = _Columns(boxes, torch.arange(3), log)
    solution = batch_control.solve(layout, target, 0.0, 64, 64)
    for i in range(3):
        height = float(boxes[i, 3] - boxes[i, 1])
        width = float(boxes[i, 2] - boxes[i, 0])
        area = height * width
        model = batch_control._Model(np.float64(area), np.float64(1.0))
        seen: list[float] = []

        def evaluate(x, height=height, width=width, seen=seen):
            scale = float(np.float32(max(x * (1.0 / height), 0.0) ** 1.0))
            seen.append(scale)
            return min(math.floor(scale), width) * height

        found = search.search(
            evaluate, target=float(target[i]), tol=0.5, start=min(float(model(target[i])),
            height * width), x_max=height * width, max_evals=search.MAX_COARSE_EVALS,
            to_y=lambda c, model=model: float(model(np.float64(c))),
        )  # fmt: skip
        steps = log[i][: found.evaluations]
        assert steps == seen, i
        # Then the top-up's bisection, in float32 scales, from the search's bracket.
        want = math.floor(float(target[i]) + 0.5)
        counts = [min(math.floor(x), width) * height for x in seen]
        a = np.float32(max(x for x, c in zip(seen, counts, strict=True) if c < float(target[i])))
        b = np.float32(min(x for x, c in zip(seen, counts, strict=True) if c >= float(target[i])))
        bisection, n_high = [], math.inf
        for _ in range(search.MAX_TOP_UP_EVALS):
            m, go = search.top_up_point(PYTHON, a, b, n_high, want)
            if not go:
                break
            bisection.append(float(m))
            covered = min(math.floor(m), width) * height
            a, b, n_high = (a, m, covered) if covered >= want else (m, b, n_high)
        assert log[i][found.evaluations :] == bisection, i
        assert 1 <= len(bisection) <= search.MAX_TOP_UP_EVALS
        assert int(solution.counts[i]) == want
        mask = solution.masks[i]
        assert int(mask.sum()) == want
        # The result is the columns below the target plus part of the next column only.
        x0 = int(boxes[i, 0])
        full = want // int(height)
        columns = mask.any(0).nonzero()[:, 0].tolist()
        assert columns == list(range(x0, x0 + full + (want % int(height) > 0)))
