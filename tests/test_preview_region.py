"""occluders preview --region MASK and preview_grid(region=): the degree of the person's mask."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import occluders as occ
from occluders.cli import main
from occluders.preview import preview_grid

GREY = np.full((80, 60, 3), 128, np.uint8)
BOX = (10, 10, 50, 70)
YELLOW = np.array([255, 220, 0])


def _region() -> np.ndarray:
    yy, xx = np.mgrid[:80, :60]
    return ((xx + 0.5 - 30) / 18) ** 2 + ((yy + 0.5 - 40) / 28) ** 2 <= 1


def _count(image, colour, tol=12):
    return int((np.abs(image.astype(int) - colour).max(axis=2) <= tol).sum())


def test_each_cell_is_the_occluders_call_on_the_region():
    region = _region()
    occluder = occ.Circles()
    results = []

    def recording(*args, **kwargs):
        results.append(occluder(*args, **kwargs))
        return results[-1]

    grid = preview_grid(GREY, BOX, [("c", recording)], [0.4], seed=2, cell=60, region=region)
    plain = preview_grid(GREY, BOX, [("c", occluder)], [0.4], seed=2, cell=60)
    assert grid.shape == plain.shape
    (res,) = results
    again = occluder(GREY, BOX, degree=0.4, rng=np.random.default_rng((2, 0, 0)), region=region)
    np.testing.assert_array_equal(res.mask, again.mask)
    assert res.degree == again.degree == pytest.approx(res.mask[region].mean())
    # The region's outline is drawn in yellow, in that cell only.
    assert _count(grid[50:110, 110:155], YELLOW, tol=40) > 40
    assert _count(plain, YELLOW, tol=40) == 0


def test_the_caption_reports_the_regions_degree(monkeypatch):
    captions = []
    import occluders.preview as preview

    real = preview._text
    monkeypatch.setattr(
        preview, "_text", lambda c, t, *a, **k: (captions.append(t), real(c, t, *a, **k))
    )
    preview_grid(GREY, BOX, [("r", occ.Rectangle())], [0.3], cell=60, region=_region())
    (caption,) = [t for t in captions if t.startswith("region")]
    res = occ.Rectangle()(
        GREY, BOX, degree=0.3, rng=np.random.default_rng((0, 0, 0)), region=_region()
    )
    assert caption == f"region {res.degree:.1%}, box {res.box_degree:.1%}"
    assert res.box_degree != res.degree


def test_cli_reads_a_region_mask(tmp_path, capsys):
    image, mask, out = tmp_path / "im.png", tmp_path / "mask.png", tmp_path / "grid.png"
    cv2.imwrite(str(image), GREY)
    cv2.imwrite(str(mask), _region().astype(np.uint8) * 255)
    args = ["preview", str(image), "--bbox", *map(str, BOX), "--region", str(mask)]
    assert main([*args, "--kinds", "bars", "--cell", "60", "--out", str(out)]) == 0
    grid = cv2.imread(str(out))[..., ::-1]
    assert _count(grid, YELLOW, tol=40) > 40
    # Without --bbox the region's bounding box places the shapes.
    assert main(["preview", str(image), "--region", str(mask), "--out", str(out)]) == 0


@pytest.mark.parametrize(
    ("mask", "message"),
    [
        (np.full((81, 60), 255, np.uint8), "the image's size"),
        (np.zeros((80, 60), np.uint8), "at least one pixel"),
        (np.pad(np.full((20, 20), 255, np.uint8), ((0, 60), (0, 40))), "outside the box"),
    ],
)
def test_cli_refuses_bad_region_masks(tmp_path, capsys, mask, message):
    image, path = tmp_path / "im.png", tmp_path / "mask.png"
    cv2.imwrite(str(image), GREY)
    cv2.imwrite(str(path), mask)
    args = ["preview", str(image), "--bbox", "30", "30", "50", "70", "--region", str(path)]
    assert main([*args, "--out", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert "--region" in err and message in err


def test_cli_refuses_to_write_over_the_region_mask(tmp_path, capsys):
    mask = tmp_path / "mask.png"
    cv2.imwrite(str(mask), _region().astype(np.uint8) * 255)
    assert main(["preview", "--region", str(mask), "--out", str(mask)]) == 2
    assert "--region" in capsys.readouterr().err


def test_the_docs_region_figure_is_made_as_the_docs_say(tmp_path, capsys):
    from pathlib import Path

    from PIL import Image

    from occluders.preview import DEFAULT_IMAGE_BOX, default_image

    root = Path(__file__).resolve().parents[1]
    person = np.asarray(Image.open(root / "docs/images/astronaut_person.png")) != 0
    image, box = default_image()
    assert box == DEFAULT_IMAGE_BOX == (18, 12, 368, 512)
    # The mask is GrabCut's foreground inside the astronaut's box, as docs/concepts.md says.
    x0, y0, x1, y1 = box
    grab = np.zeros(image.shape[:2], np.uint8)
    cv2.setRNGSeed(0)
    cv2.grabCut(
        image[..., ::-1].copy(), grab, (x0, y0, x1 - x0, y1 - y0), None, None, 5,
        cv2.GC_INIT_WITH_RECT,
    )  # fmt: skip
    fresh = (grab == cv2.GC_FGD) | (grab == cv2.GC_PR_FGD)
    assert (fresh & person).sum() / (fresh | person).sum() >= 0.99
    out = tmp_path / "preview_region.jpg"
    args = ["--region", str(root / "docs/images/astronaut_person.png"), "--show-mask"]
    assert main(["preview", *args, "--out", str(out), "--no-progress"]) == 0
    assert out.stat().st_size > 0
