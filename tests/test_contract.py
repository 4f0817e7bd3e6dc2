"""The degree contract, measured over many random draws for every kind and the mixture.

For boxes of at least 64x64 pixels inside the image and targets in [0.05, 0.7], every kind
achieves |degree - target| <= 0.005 in at least 99% of draws and never misses by more than
0.02. Above 0.7 every kind here can still cover the whole box, so the same hard bound holds.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

import occluders as occ
from occluders.core import control

KINDS = {
    "circles": occ.Circles(),
    "rectangle": occ.Rectangle(),
    "rectangles": occ.Rectangles(),
    "bars": occ.Bars(),
    "mixture": occ.Mixture(["circles", "rectangle", "rectangles", "bars"]),
}
SIDE = 320

# A miss beyond 0.02 warns (occ.DegreeWarning); in the contract's range none may happen.
pytestmark = pytest.mark.filterwarnings("error::occluders.DegreeWarning")


def draws(n: int, lo: float, hi: float, seed: int):
    rng = np.random.default_rng(seed)
    for i in range(n):
        bw, bh = rng.integers(64, SIDE, 2, endpoint=True)
        x0 = int(rng.integers(0, SIDE - bw, endpoint=True))
        y0 = int(rng.integers(0, SIDE - bh, endpoint=True))
        yield (x0, y0, x0 + int(bw), y0 + int(bh)), float(rng.uniform(lo, hi)), i


@pytest.fixture(scope="module")
def image():
    return np.full((SIDE, SIDE, 3), 127, np.uint8)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_contract_in_range(kind, image):
    errors = np.array(
        [
            abs(KINDS[kind](image, box, degree=d, rng=seed).degree - d)
            for box, d, seed in draws(1500, 0.05, 0.7, seed=zlib.crc32(kind.encode()))
        ]
    )
    assert np.mean(errors <= 0.005) >= 0.99
    assert errors.max() <= 0.02


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("degree", [0.05, 0.06])
def test_contract_at_the_smallest_box_and_degree(kind, degree, image):
    # A 64x64 box at 5%: about 200 pixels, where a bar a pixel thick already adds some 70.
    errors = np.array(
        [
            abs(KINDS[kind](image, (0, 0, 64, 64), degree=degree, rng=seed).degree - degree)
            for seed in range(300)
        ]
    )
    assert np.mean(errors <= 0.005) >= 0.99, np.sort(errors)[-10:]
    assert errors.max() <= 0.02


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_above_range_gets_close(kind, image):
    errors = [
        abs(KINDS[kind](image, box, degree=d, rng=seed).degree - d)
        for box, d, seed in draws(300, 0.7, 1.0, seed=7)
    ]
    assert max(errors) <= 0.02


@pytest.mark.parametrize("kind", ["circles", "rectangle", "rectangles", "bars"])
def test_evaluations_are_bounded(kind, image, monkeypatch):
    seen = []
    solve = control.solve

    def counting(*args, **kwargs):
        solution = solve(*args, **kwargs)
        seen.append(solution.evaluations)
        return solution

    monkeypatch.setattr("occluders.core.occluder.solve", counting)
    occluder = type(KINDS[kind])(tolerance=0.0)  # never satisfied: runs to the bounds
    for box, d, seed in draws(100, 0.05, 1.0, seed=3):
        occluder(image, box, degree=d, rng=seed)
    bound = control.MAX_COARSE_EVALS + control.MAX_FINE_EVALS + control.MAX_TOP_UP_EVALS
    assert max(seen) <= bound + 2  # and step 3's draw at max_scale, and the final one


@pytest.mark.parametrize("tolerance", [0.0, 0.001, 0.01])
def test_tolerance_is_honoured(tolerance, image):
    errors = np.array(
        [
            abs(occ.Circles(tolerance=tolerance)(image, box, degree=d, rng=s).degree - d)
            for box, d, s in draws(300, 0.05, 0.7, seed=11)
        ]
    )
    assert np.mean(errors <= max(tolerance, 0.0005)) >= 0.97
    assert errors.max() <= max(tolerance, 0.005)


def test_a_topped_up_box_continues_the_shapes_drawn_outside_it():
    # Step 3 keeps the state below the target inside the box and adds pixels to it; outside the
    # box the shapes are drawn at that state's scale, so bars do not change width at its edge.
    box, image = (16, 16, 80, 80), np.zeros((96, 96), np.uint8)
    topped = 0
    for seed in range(100):
        layout = occ.Bars().layout(np.random.default_rng(seed), box)
        mask = np.zeros(image.shape, np.uint8)
        solution = control.solve(layout, box, 0.05, occ.DEFAULT_TOLERANCE, mask)
        # Drawn as the controller draws: the whole shapes into the image-sized mask.
        drawn = np.zeros(image.shape, np.uint8)
        for i, shape in enumerate(layout.shapes):
            scale = solution.fine_scale if i == layout.fine else solution.scale
            shape.draw(drawn, scale)
        in_box = drawn[16:80, 16:80]
        inside = np.zeros(image.shape, bool)
        inside[16:80, 16:80] = True
        np.testing.assert_array_equal(mask[~inside], drawn[~inside])
        assert (mask[16:80, 16:80] >= in_box).all()  # only pixels added
        topped += int((mask[16:80, 16:80] != in_box).any())
        assert abs(solution.covered - 0.05 * 64 * 64) <= occ.DEFAULT_TOLERANCE * 64 * 64
    assert topped > 0  # the case is exercised
