"""Robustness on regions: the degree of each case is measured on the sample's person mask."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import occluders as occ
from occluders import robustness as rb
from occluders.cli.robustness import load_dataset
from occluders.core.occlusion import degree_of_occlusion, region_box
from occluders.robustness.cases import as_samples

H, W = 120, 100
BOX = (10, 8, 90, 112)


def _region() -> np.ndarray:
    yy, xx = np.mgrid[:H, :W]
    return ((xx + 0.5 - 50) / 38) ** 2 + ((yy + 0.5 - 60) / 50) ** 2 <= 1


def _samples(with_box: bool = True) -> list[rb.Sample]:
    rng = np.random.default_rng(0)
    region = _region()
    keypoints = np.array([[50.5, 20.5], [30.5, 60.5], [70.5, 60.5], [50.5, 100.5]])
    return [
        rb.Sample(
            rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
            BOX if with_box else None,
            keypoints,
            target=keypoints,
            region=region,
        )
        for _ in range(3)
    ]


@pytest.mark.parametrize("with_box", [True, False])
def test_cases_are_occluded_on_the_region(with_box):
    samples = _samples(with_box)
    region = samples[0].region
    seen = 0
    for case, res in rb.occluded_test_set(samples, ("circles", "rectangle"), (0.0, 0.2, 0.5)):
        assert res.region is not None
        np.testing.assert_array_equal(res.region, region)
        assert case.degree == res.degree
        assert res.degree == pytest.approx(degree_of_occlusion(res.mask, res.box, region))
        if case.requested > 0:
            assert abs(res.degree - case.requested) <= 0.005
            seen += 1
        else:
            assert res.degree == 0.0 and not res.mask.any()
        if not with_box:  # the shapes are placed over the region's bounding box
            assert res.box == region_box(region)
    assert seen == 2 * 2 * 3


def test_a_region_case_is_the_occluders_own_call():
    sample = _samples()[0]
    occluder = occ.Circles()
    case, res = next(iter(rb.occluded_test_set([sample], {"c": occluder}, (0.3,), seed=4)))
    again = occluder(sample.image, BOX, degree=0.3, rng=case.seed, region=sample.region)
    np.testing.assert_array_equal(res.mask, again.mask)
    assert res.degree == again.degree


def test_evaluate_reports_the_regions_degree():
    samples = _samples()

    def predict(images):
        return [s.target for s in samples[: len(images)]]

    def error(prediction, sample):
        return float(np.abs(prediction - sample.target).mean())

    table = rb.evaluate(
        predict, samples, error, kinds=("bars",), degrees=(0.0, 0.4), bootstrap=10, seed=1
    )
    cases = [c for c in table.cases if c.requested > 0]
    assert len(cases) == 3
    region = samples[0].region
    for c in cases:
        res = next(
            r for k, r in rb.occluded_test_set(samples, ("bars",), (0.4,), seed=1)
            if k.sample == c.sample
        )  # fmt: skip
        assert c.degree == res.degree == pytest.approx(res.mask[region].mean())


def test_a_region_given_as_a_mapping_or_0_1_integers():
    sample = _samples()[0]
    as_int = sample.region.astype(np.uint8)
    mapped = rb.as_sample({"image": sample.image, "bbox": BOX, "region": as_int})
    assert mapped.region.dtype == np.bool_
    np.testing.assert_array_equal(mapped.region, sample.region)
    assert as_int.dtype == np.uint8 and as_int.max() == 1  # not modified


@pytest.mark.parametrize(
    ("region", "error", "words"),
    [
        (np.ones((H, W + 1), np.bool_), ValueError, "shape"),
        ([[True]], TypeError, "numpy array"),
        (np.zeros((H, W), np.bool_), ValueError, "at least one pixel"),
        (np.full((H, W), 2, np.uint8), ValueError, "only 0 and 1"),
    ],
)
def test_bad_regions_are_refused_naming_the_sample(region, error, words):
    sample = _samples()[0]
    with pytest.raises(error, match=rf"sample 1: .*region.*{words}|sample 1: .*{words}.*region"):
        as_samples([sample, {"image": sample.image, "bbox": BOX, "region": region}])


def test_a_region_outside_the_box_is_refused():
    sample = _samples()[0]
    with pytest.raises(ValueError, match="outside the box"):
        rb.as_sample({"image": sample.image, "bbox": (20, 20, 60, 60), "region": sample.region})


def test_normalising_by_the_box_uses_the_regions_box_without_a_bbox():
    sample = _samples(with_box=False)[0]
    x0, y0, x1, y1 = region_box(sample.region)
    assert rb.sample_scale("height", sample) == y1 - y0
    assert rb.sample_scale("diagonal", sample) == pytest.approx(np.hypot(y1 - y0, x1 - x0))


def test_the_command_line_dataset_reads_a_region_mask(tmp_path):
    sample = _samples()[0]
    cv2.imwrite(str(tmp_path / "a.png"), sample.image[..., ::-1])
    cv2.imwrite(str(tmp_path / "a_mask.png"), sample.region.astype(np.uint8) * 255)
    (tmp_path / "data.json").write_text(
        json.dumps([{"image": "a.png", "bbox": list(BOX), "region": "a_mask.png"}])
    )
    (loaded,) = load_dataset(tmp_path / "data.json")
    np.testing.assert_array_equal(loaded.region, sample.region)
