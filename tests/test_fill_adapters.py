"""The fills through every entry point: both transforms, MMPose's, the CLI, and serialisation."""

from __future__ import annotations

import json

import numpy as np
import pytest

import occluders as occ
from occluders.cli import main
from occluders.core import fill as F

BOX = (10, 8, 110, 92)


def image(seed=0):
    return np.random.default_rng(seed).integers(0, 256, (100, 120, 3), dtype=np.uint8)


def blurred(img, sigma):
    """The whole image under Blur(sigma) (the per-image definition, tested on its own)."""
    h, w = img.shape[:2]
    region = F.FillArea((0, 0, w, h), (0, 0, w, h), np.ones((h, w), np.uint8))
    return F.Blur(sigma).paint(img, region, np.random.default_rng(0))


def test_albumentations_blur_and_a_saved_normalized_fill():
    A = pytest.importorskip("albumentations")
    from occluders.albumentations import OCCLUSION_MASK_KEY, Occlude

    img = image()
    t = A.Compose([Occlude(kind="circles", degree=0.4, p=1.0, fill=F.Blur(2.0), bbox_key="person",
                           return_mask=True)], seed=0)  # fmt: skip
    out = t(image=img, person=BOX)
    mask = out[OCCLUSION_MASK_KEY].astype(bool)
    assert abs(occ.degree_of_occlusion(mask, BOX) - 0.4) <= 0.005
    np.testing.assert_array_equal(out["image"][mask], blurred(img, 2.0)[mask])
    np.testing.assert_array_equal(out["image"][~mask], img[~mask])

    fill = F.Normalized(0.0)
    t = A.Compose([Occlude(kind="rectangles", degree=0.3, p=1.0, fill=fill, bbox_key="person")],
                  seed=3)  # fmt: skip
    saved = json.loads(json.dumps(A.to_dict(t)))
    assert saved["transform"]["transforms"][0]["fill"] == fill.spec
    loaded = A.from_dict(saved)
    loaded.set_random_seed(3)
    t.set_random_seed(3)
    np.testing.assert_array_equal(loaded(image=img, person=BOX)["image"],
                                  t(image=img, person=BOX)["image"])  # fmt: skip


def test_albumentations_refuses_a_bad_fill_by_name():
    pytest.importorskip("albumentations")
    from occluders.albumentations import Occlude

    with pytest.raises(ValueError, match="fill must be one of 'black'"):
        Occlude(kind="circles", fill="plasma")


def test_torchvision_transform_with_a_fill_object():
    torch = pytest.importorskip("torch")
    tv_tensors = pytest.importorskip("torchvision.tv_tensors")
    from occluders.torch.transforms import Occlude

    img = image()
    x = tv_tensors.Image(torch.from_numpy(img).permute(2, 0, 1).contiguous())
    boxes = tv_tensors.BoundingBoxes([BOX], format="XYXY", canvas_size=(100, 120))
    t = Occlude(kind="bars", degree=0.3, p=1.0, fill=F.Normalized(0.0), return_mask=True)
    torch.manual_seed(0)
    out = t({"image": x, "boxes": boxes})
    mask = out["occlusion_mask"].numpy().reshape(100, 120).astype(bool)
    got = out["image"].permute(1, 2, 0).numpy()[mask]
    expected = np.floor(np.array(F.IMAGENET_MEAN) * 255 + 0.5)
    assert mask.any() and (got == expected).all()
    t = Occlude(kind="circles", degree=0.3, p=1.0, fill="random_per_shape", return_mask=True)
    out = t({"image": x, "boxes": boxes})
    assert out["occlusion_degree"].item() == pytest.approx(0.3, abs=0.005)


def test_mmpose_transform_with_a_blur():
    pytest.importorskip("mmengine")
    pytest.importorskip("mmcv.transforms")
    import occluders.mmpose as mm

    img = image()
    results = {
        "img": img.copy(),
        "bbox": np.array([BOX], np.float32),
        "keypoints": np.array([[[30.0, 30.0], [80.0, 60.0]]], np.float32),
        "keypoints_visible": np.ones((1, 2), np.float32),
    }
    out = mm.OccluderOcclude(kind="circles", degree=0.5, prob=1.0, fill="blur", seed=0)(results)
    mask = out[mm.OCCLUSION_MASK_KEY]
    sigma = F.Blur().sigma_for(BOX)
    np.testing.assert_array_equal(out["img"][mask], blurred(img, sigma)[mask])


def test_preview_one_row_per_kind_and_fill(tmp_path, capsys):
    out = tmp_path / "fills.png"
    args = ["preview", "--kinds", "circles", "bars", "--fill", "black", "blur",
            "random_per_shape", "--degrees", "0.3", "--cell", "64", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    assert "6 row(s) of kind and fill x 1 degree(s)" in capsys.readouterr().out
    from PIL import Image

    with Image.open(out) as grid:
        width, height = grid.size
    one = tmp_path / "one.png"
    assert main(["preview", "--kinds", "circles", "--degrees", "0.3", "--cell", "64",
                 "--out", str(one)]) == 0  # fmt: skip
    with Image.open(one) as single:
        # six rows, and a wider label column for "bars random_per_shape"
        assert height > 5 * single.size[1] * 0.8 and width > single.size[0]


@pytest.mark.parametrize("command", ["preview", "robustness", "sensitivity"])
def test_a_bad_fill_is_an_argument_error_that_lists_the_fills(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--fill", "plasma"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --fill: a fill is one of black, white, mean, box_mean" in err
    assert "got 'plasma'" in err
