"""Occlude on either distribution of the albumentations module: albumentations or AlbumentationsX.

The other test_albumentations*.py files run unchanged on both; these check what differs: how the
distribution is installed and chosen, and the places where AlbumentationsX changed the interface
(per-call parameters, masks given a channel axis inside ``A.Compose``, instances bound to rows).
"""

from __future__ import annotations

import os

# Offline: albumentations checks for updates at import; AlbumentationsX also sends telemetry.
os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import importlib.metadata
import subprocess
import sys
import threading
from pathlib import Path

import albumentations as A
import numpy as np
import pytest

import occluders as occ
from occluders.albumentations import ALBUMENTATIONSX, OCCLUSION_MASK_KEY, Occlude

ROOT = Path(__file__).resolve().parent.parent
IMAGE = np.random.default_rng(0).integers(1, 256, (96, 120, 3), dtype=np.uint8)
# AlbumentationsX reads the last axis of an array it expects to be (H, W, C) as channels: a mask
# added as (H, W) to an image 512 pixels wide or more breaks its warps (OpenCV's channel limit).
WIDE = np.random.default_rng(1).integers(1, 256, (80, 600, 3), dtype=np.uint8)
ONLY_X = pytest.mark.skipif(not ALBUMENTATIONSX, reason="AlbumentationsX only")


def _installed(name):
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


# -- the distribution ------------------------------------------------------------------------------


def test_the_core_leaves_the_choice_of_distribution_to_extras():
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {d.split(">")[0].split("=")[0].split("<")[0].strip() for d in project["dependencies"]}
    # A plain dependency on either would have pip install it over the other one's files.
    assert not names & {"albumentations", "albumentationsx"}
    extras = project["optional-dependencies"]
    assert extras["albumentations"] == ["albumentations>=2.0.8,<2.1"]
    assert extras["albumentationsx"][0] == "albumentationsx>=2.5,<2.6"
    assert any(d.startswith("torch") for d in extras["albumentationsx"])  # imported, undeclared
    dev = " ".join(extras["dev"])
    assert "occluders[albumentations," in dev and "albumentationsx" not in dev


def test_exactly_one_distribution_is_installed_and_the_flag_names_it():
    versions = {name: _installed(name) for name in ("albumentations", "albumentationsx")}
    # Both at once means one overwrote the other's files in the same folder.
    assert sum(v is not None for v in versions.values()) == 1, versions
    if ALBUMENTATIONSX:
        assert versions["albumentationsx"].startswith("2.5.")
    else:
        assert versions["albumentations"] == "2.0.8"


def test_without_the_module_the_import_error_names_both_extras():
    blocked = "albumentations"
    code = f"""
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == {blocked!r} or name.startswith({blocked!r} + "."):
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
sys.meta_path.insert(0, Block())
import occluders.albumentations
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode != 0
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("ModuleNotFoundError: occluders.albumentations needs"), last
    assert "pip install 'occluders[albumentations]' (albumentations 2.0.8, MIT" in last
    assert "pip install 'occluders[albumentationsx]' (AlbumentationsX 2.5, AGPL-3.0" in last


# -- the occlusion mask inside A.Compose ------------------------------------------------------


@pytest.mark.parametrize("skipped", [False, True], ids=["applied", "skipped"])
def test_the_occlusion_mask_moves_with_later_transforms_and_comes_back_hw(skipped):
    t = Occlude(kind="rectangle", degree=0.4, p=0.0 if skipped else 1.0, return_mask=True)
    pipeline = A.Compose(
        [t, A.Affine(translate_px={"x": (7, 7), "y": (5, 5)}, p=1.0), A.HorizontalFlip(p=1.0)],
        bbox_params=A.BboxParams("pascal_voc", label_fields=["labels"]),
        additional_targets={OCCLUSION_MASK_KEY: "mask"},
        seed=0,
    )
    out = pipeline(image=WIDE, bboxes=np.array([[20, 10, 590, 75]]), labels=[1])
    mask = out[OCCLUSION_MASK_KEY]
    assert mask.shape == WIDE.shape[:2] and mask.dtype == np.uint8
    if skipped:
        assert not mask.any()
        return
    expected = np.zeros(WIDE.shape[:2], bool)
    expected[5:, 7:] = t.get_applied_params()["occlusion"].mask[:-5, :-7]
    np.testing.assert_array_equal(mask.astype(bool), np.fliplr(expected))
    # The image moved the same way: its occluded (black) pixels are the mask's.
    np.testing.assert_array_equal((out["image"] == 0).all(axis=2) & mask.astype(bool), mask > 0)


def test_two_occludes_add_to_one_mask_under_a_later_transform():
    first = Occlude(kind="circles", degree=0.2, p=1.0, return_mask=True)
    second = Occlude(kind="bars", degree=0.2, p=1.0, bbox_key="person_box")
    pipeline = A.Compose(
        [first, second, A.VerticalFlip(p=1.0)],
        additional_targets={OCCLUSION_MASK_KEY: "mask"},
        seed=1,
    )
    out = pipeline(image=WIDE, person_box=(300, 20, 560, 80))
    union = (
        first.get_applied_params()["occlusion"].mask | second.get_applied_params()["occlusion"].mask
    )
    assert out[OCCLUSION_MASK_KEY].shape == WIDE.shape[:2]
    np.testing.assert_array_equal(out[OCCLUSION_MASK_KEY].astype(bool), np.flipud(union))


# -- per-call parameters -------------------------------------------------------------------------


@ONLY_X
def test_applied_params_are_each_threads_own_last_call():
    # AlbumentationsX runs one pipeline in several threads at once; each reads its own call.
    t = Occlude(kind="rectangle", degree=0.3, p=1.0)
    pipeline = A.Compose([t], bbox_params=A.BboxParams("pascal_voc"), seed=0)
    boxes = [(0, 0, 50, 40), (60, 40, 120, 96)]
    barrier = threading.Barrier(2)
    seen = {}

    def work(i):
        pipeline(image=IMAGE, bboxes=np.array([boxes[i]]))
        barrier.wait()  # both calls are done before either reads
        seen[i] = t.get_applied_params()["occlusion"].box

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert seen == {0: boxes[0], 1: boxes[1]}


@ONLY_X
def test_bound_instances_keep_their_rows_and_masks_are_painted_per_box():
    masks = np.zeros((2, 96, 120), np.uint8)
    masks[0, 10:60, 10:50] = 1
    masks[1, 30:90, 60:110] = 1
    boxes = [[10, 10, 50, 60], [60, 30, 110, 90]]
    t = Occlude(kind="rectangle", degree=0.5, p=1.0, people="all", fill_mask=0)
    pipeline = A.Compose(
        [t],
        bbox_params=A.BboxParams("pascal_voc"),
        instance_binding=["masks", "bboxes"],
        seed=0,
    )
    out = pipeline(
        image=IMAGE, instances=[{"mask": m, "bbox": b} for m, b in zip(masks, boxes, strict=True)]
    )
    occlusions = t.get_applied_params()["occlusions"]
    assert [o.box for o in occlusions] == [tuple(b) for b in boxes]
    assert len(out["instances"]) == 2
    for instance, mask, box, o in zip(out["instances"], masks, boxes, occlusions, strict=True):
        np.testing.assert_allclose(instance["bbox"], box, atol=1e-4)  # the same row, unmoved
        np.testing.assert_array_equal(instance["mask"], np.where(o.mask, 0, mask))
        # Each mask fills its box, so half of it is painted over.
        assert abs(instance["mask"].sum() / mask.sum() - 0.5) <= occ.DEFAULT_TOLERANCE
