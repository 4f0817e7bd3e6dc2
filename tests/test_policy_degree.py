"""One reading of a requested degree: occluders.core.policy.parse_degree, for every entry point."""

from __future__ import annotations

import numpy as np
import pytest

import occluders as occ
from occluders.core import policy
from occluders.core.policy import DegreeSpec, parse_degree


def test_parse_degree_reads_numbers_ranges_and_callables():
    assert parse_degree(0.3) == (0.3, 0.3) and parse_degree([0, 1]) == (0.0, 1.0)

    def draw(rng: np.random.Generator) -> float:
        return 0.2

    assert parse_degree(draw) is draw
    with pytest.raises(TypeError, match="degree as a callable draws from a numpy Generator"):
        parse_degree(draw, per_sample=True)


@pytest.mark.parametrize(
    ("degree", "error", "match"),
    [((0.1, 0.2, 0.3), ValueError, r"range \(lo, hi\) of two numbers; got 3 values"),
     ((0.5, 0.2), ValueError, "lo <= hi"),
     ((0.1, 1.5), ValueError, r"degree\[1\] must be in \[0, 1\]"),
     (1.5, ValueError, r"degree must be in \[0, 1\]"),
     ("half", TypeError, "degree must be")],
)  # fmt: skip
def test_the_policy_and_the_batch_refuse_a_degree_alike(degree, error, match):
    with pytest.raises(error, match=match):
        occ.RandomOcclusion("circles", degree=degree)
    torch = pytest.importorskip("torch")
    from occluders.torch import occlude_batch

    images, boxes = torch.zeros(2, 3, 16, 16, dtype=torch.uint8), [[0, 0, 16, 16]] * 2
    with pytest.raises(error, match=match):
        occlude_batch(images, boxes, degree=degree, kind="circles")


def test_one_degree_spec_for_the_engine_and_the_batch():
    torch_batch = pytest.importorskip("occluders.torch.batch")
    assert torch_batch.DegreeSpec is DegreeSpec is policy.DegreeSpec
