"""occluders.torch.occlude_batch(region=): the degree of each sample's region, batched."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.core import control  # noqa: E402
from occluders.core.occlusion import degree_of_occlusion  # noqa: E402
from occluders.torch import BatchOcclusion, occlude_batch  # noqa: E402

H, W = 150, 170
KINDS = ["circles", "rectangle", "rectangles", "bars", "mixture", "objects"]

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    """A generated bank of four opaque ellipses (tests/bankgen.py)."""
    from bankgen import write_bank

    path = tmp_path_factory.mktemp("regionbank") / "bank"
    write_bank(path)
    return path


def _kind(name, bank_path):
    if name == "objects":
        return occ.Objects(bank_path)
    if name == "mixture":  # the geometric kinds and objects
        return occ.build_occluder("mixture", bank_path)
    return name


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _blob(rng: np.random.Generator, h: int = H, w: int = W) -> np.ndarray:
    """A random region of at least 4,096 pixels: an ellipse, or a union of 2-4 discs."""
    yy, xx = np.mgrid[:h, :w]
    while True:
        if rng.random() < 0.5:
            a, b = rng.uniform(36, 80), rng.uniform(36, 70)
            cx, cy = rng.uniform(a / 2, w - a / 2), rng.uniform(b / 2, h - b / 2)
            t = rng.uniform(0, math.pi)
            u = (xx + 0.5 - cx) * math.cos(t) + (yy + 0.5 - cy) * math.sin(t)
            v = -(xx + 0.5 - cx) * math.sin(t) + (yy + 0.5 - cy) * math.cos(t)
            region = (u / a) ** 2 + (v / b) ** 2 <= 1
        else:
            region = np.zeros((h, w), np.bool_)
            for _ in range(rng.integers(2, 5)):
                cx, cy, r = rng.uniform(30, w - 30), rng.uniform(30, h - 30), rng.uniform(20, 45)
                region |= (xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2 <= r * r
        if region.sum() >= 4096:
            return region


def _bbox(region: np.ndarray) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(region)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def _batch(b: int, seed: int):
    """Images, regions, boxes wider than the regions (some past the image) and targets."""
    rng = np.random.default_rng(seed)
    regions = np.stack([_blob(rng) for _ in range(b)])
    boxes = []
    for region in regions:
        x0, y0, x1, y1 = _bbox(region)
        pad = rng.integers(0, 12, 4)
        boxes.append((x0 - pad[0], y0 - pad[1], x1 + pad[2], y1 + pad[3]))
    targets = torch.from_numpy(rng.uniform(0.05, 0.7, b))
    images = torch.from_numpy(rng.integers(1, 256, (b, 3, H, W), dtype=np.uint8))
    return images, torch.from_numpy(regions), torch.tensor(boxes), targets


def _check(res: BatchOcclusion, regions: torch.Tensor, tolerance: float = 0.002) -> np.ndarray:
    """Degrees exactly on the regions, box degrees on the boxes; returns abs(degree - target)."""
    masks, regs = res.masks.numpy(), regions.numpy().astype(bool)
    boxes = [tuple(int(v) for v in box) for box in res.boxes.tolist()]
    errors = []
    for i, (mask, region, box) in enumerate(zip(masks, regs, boxes, strict=True)):
        pixels = int(region.sum())
        covered = int(np.count_nonzero(mask[region]))
        assert float(res.degrees[i]) == np.float32(covered / pixels), i
        assert float(res.degrees[i]) == np.float32(degree_of_occlusion(mask, box, region))
        assert float(res.box_degrees[i]) == np.float32(degree_of_occlusion(mask, box)), i
        requested = float(res.targets[i])
        # Never more than 0.02 beyond what the region's pixel grid allows.
        assert not control.misses(covered, pixels, requested, tolerance), (i, covered, pixels)
        errors.append(abs(covered / pixels - requested))
    assert res.box_degrees.dtype == torch.float32 and res.box_degrees.shape == res.degrees.shape
    assert res.regions is not None and torch.equal(res.regions, regions.bool())
    return np.array(errors)


# -- the degree contract -------------------------------------------------------------------------


@pytest.mark.parametrize("with_box", [True, False], ids=["box", "no-box"])
@pytest.mark.parametrize("name", KINDS)
def test_degree_contract_on_regions(bank_path, name, with_box):
    kind = _kind(name, bank_path)
    errors = []
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        for seed in range(2):
            images, regions, boxes, targets = _batch(100, seed)
            res = occlude_batch(
                images, boxes if with_box else None, region=regions, degree=targets, kind=kind,
                generator=_gen(seed),
            )  # fmt: skip
            errors.append(_check(res, regions))
            expected = [occ.clip_box(tuple(bx), (H, W)) for bx in boxes.tolist()]
            if not with_box:
                expected = [_bbox(r) for r in regions.numpy()]
            assert [tuple(bx) for bx in res.boxes.tolist()] == expected
    errors = np.concatenate(errors)
    assert np.mean(errors <= 0.005) >= 0.99, np.sort(errors)[-5:]


def test_tolerance_zero_reaches_each_regions_target_to_the_pixel():
    images, regions, boxes, targets = _batch(40, 3)
    pixels = regions.sum((1, 2)).double()
    for cls in (occ.Circles, occ.Rectangles, occ.Bars, occ.Rectangle):
        res = occlude_batch(
            images, boxes, region=regions, degree=targets, kind=cls(tolerance=0), generator=_gen(1)
        )
        counts = (res.masks & regions).sum((1, 2)).double()
        assert torch.equal(counts, torch.floor(targets * pixels + 0.5)), cls


# -- what the masks cover ------------------------------------------------------------------------


def test_masks_extend_past_the_region_but_only_the_region_counts():
    images, regions, boxes, _ = _batch(30, 4)
    clipped = occ_boxes(boxes)
    inside = torch.zeros_like(regions)
    for i, (x0, y0, x1, y1) in enumerate(clipped):
        inside[i, y0:y1, x0:x1] = True
    for kind, leaves_box in (("circles", True), ("bars", True), ("rectangles", False),
                             ("rectangle", False)):  # fmt: skip
        res = occlude_batch(images, boxes, region=regions, degree=0.4, kind=kind, generator=_gen(2))
        outside_region = res.masks & ~regions
        assert bool((outside_region & inside).any()), kind  # shapes over the box, not counted
        assert bool((res.masks & ~inside).any()) == leaves_box, kind
        assert (res.box_degrees != res.degrees).any()
        assert [tuple(b) for b in res.boxes.tolist()] == clipped
        # The image changes under the mask and only there.
        changed = (res.images != images).any(1)
        assert not bool((changed & ~res.masks).any())


def occ_boxes(boxes: torch.Tensor) -> list[tuple[int, int, int, int]]:
    return [occ.clip_box(tuple(b), (H, W)) for b in boxes.tolist()]


def test_the_top_up_adds_pixels_of_the_region_only():
    from occluders.torch.batch_control import rasterise, solve
    from occluders.torch.batch_layouts import RectLayout
    from occluders.torch.batch_regions import BatchRegion

    _, regions, boxes, targets = _batch(60, 5)
    clipped = torch.tensor(occ_boxes(boxes), dtype=torch.float64)
    # A rectangle's side adds a whole row or column: the search alone rarely lands on the
    # target count.
    layout = RectLayout.draw(occ.Rectangles(count=2), clipped, _gen(6))
    region = BatchRegion.of(regions)
    pixels = regions.sum((1, 2)).double()
    # Tolerance 0: only the top-up reaches the target to the pixel.
    solution = solve(layout, targets * pixels, 0.0, H, W, region=region)
    counts = (solution.masks & regions).sum((1, 2)).double()
    assert torch.equal(solution.counts, counts)
    assert torch.equal(counts, torch.floor(targets * pixels + 0.5))
    drawn = rasterise(layout, solution.scale, H, W)
    extra = solution.masks & ~drawn
    assert int(solution.tuned.sum()) >= 30
    assert bool(extra[solution.tuned].any())
    assert not bool((extra & ~regions).any())  # the top-up's pixels are the region's


def test_a_region_with_holes_and_several_runs_per_row(bank_path):
    # A ring around a hole, and two discs: rows of one, two and three runs.
    yy, xx = np.mgrid[:H, :W]
    d = np.hypot(xx + 0.5 - 85, yy + 0.5 - 75)
    ring = (d <= 60) & (d >= 25)
    ring |= np.hypot(xx + 0.5 - 160, yy + 0.5 - 20) <= 9  # a third run on some rows
    regions = torch.from_numpy(np.stack([ring] * 40))
    images = torch.zeros((40, 3, H, W), dtype=torch.uint8)
    targets = torch.linspace(0.05, 0.7, 40, dtype=torch.float64)
    for kind in ("circles", "rectangles", "bars", _kind("mixture", bank_path)):
        res = occlude_batch(images, None, region=regions, degree=targets, kind=kind,
                            generator=_gen(3))  # fmt: skip
        errors = _check(res, regions)
        assert np.mean(errors <= 0.005) >= 0.95, kind
        assert bool((res.masks & ~regions).any())  # over the hole too, not counted


def _naive_runs(mask: np.ndarray) -> list[tuple[int, int, int]]:
    runs = []
    for y, row in enumerate(mask):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], row.astype(np.int8), [0]])))
        runs += [(y, int(a), int(b)) for a, b in zip(edges[0::2], edges[1::2], strict=True)]
    return runs


@pytest.mark.parametrize("torch_ops", [False, True], ids=["cpu-ops", "torch-ops"])
def test_row_runs_are_the_rows_runs(torch_ops):
    from occluders.torch.batch_regions import row_runs

    rng = np.random.default_rng(0)
    masks = rng.random((6, 9, 13)) < 0.5
    masks[0] = False  # no pixel at all
    masks[1] = False
    masks[1, 3, 4:9] = True  # one run
    masks[2, :, 0] = masks[2, :, -1] = True  # runs at both edges
    masks[3] = True  # every row one whole run
    rows, starts, ends = row_runs(torch.from_numpy(masks), torch_ops)
    assert rows.dtype == starts.dtype == ends.dtype == torch.float32
    for i, mask in enumerate(masks):
        real = (ends[i] > starts[i]).numpy()
        found = (t[i][real].int().tolist() for t in (rows, starts, ends))
        got = sorted(zip(*found, strict=True))
        assert got == _naive_runs(mask), i
        assert bool((starts[i][~real] == 0).all() and (ends[i][~real] == 0).all())
    one = row_runs(torch.ones((2, 4, 1), dtype=torch.bool), torch_ops)  # one column
    assert one[1].tolist() == [[0.0] * 4] * 2 and one[2].tolist() == [[1.0] * 4] * 2


@pytest.mark.parametrize("torch_ops", [False, True], ids=["cpu-ops", "torch-ops"])
def test_counts_in_boxes_count_each_masks_pixels_in_its_box(torch_ops):
    from occluders.torch.batch_regions import counts_in_boxes

    g = _gen(0)
    masks = torch.rand((7, 30, 41), generator=g) < 0.4
    boxes = torch.tensor([[0, 0, 41, 30], [3, 4, 5, 6], [40, 29, 41, 30], [10, 0, 30, 30],
                          [0, 10, 41, 11], [5, 5, 35, 25], [1, 2, 3, 29]])  # fmt: skip
    got = counts_in_boxes(masks, boxes, torch_ops)
    assert got.dtype == torch.float64
    rows = zip(masks, boxes.tolist(), strict=True)
    want = [int(m[y0:y1, x0:x1].sum()) for m, (x0, y0, x1, y1) in rows]
    assert got.tolist() == want
    assert counts_in_boxes(masks[:0], boxes[:0], torch_ops).shape == (0,)


def test_the_search_on_the_device_is_the_search_on_the_host_on_regions(bank_path, monkeypatch):
    # On the CPU the controller's arithmetic runs in numpy, on a GPU in torch: the same steps.
    from occluders.torch import batch, batch_control

    images, regions, boxes, targets = _batch(32, 14)
    for kind in ("circles", "rectangles", "rectangle", "bars", _kind("mixture", bank_path)):
        host = occlude_batch(images, boxes, region=regions, degree=targets, kind=kind,
                             generator=_gen(5))  # fmt: skip
        with monkeypatch.context() as m:
            m.setattr(batch, "solve", lambda *a, region: batch_control._solve(*a, torch, region))
            device = occlude_batch(images, boxes, region=regions, degree=targets, kind=kind,
                                   generator=_gen(5))  # fmt: skip
        assert torch.equal(host.masks, device.masks), kind
        assert torch.equal(host.degrees, device.degrees) and torch.equal(host.images, device.images)
        assert torch.equal(host.box_degrees, device.box_degrees)


CUDA = pytest.mark.skipif(
    not torch.cuda.is_available(), reason="needs a CUDA GPU (torch.cuda.is_available() is False)"
)


@CUDA
@pytest.mark.parametrize("name", KINDS)
def test_degree_contract_on_regions_on_cuda(bank_path, name):
    from occluders.torch.batch_regions import row_runs

    images, regions, _, targets = _batch(100, 15)
    res = occlude_batch(
        images.cuda(), None, region=regions.cuda(), degree=targets.cuda(),
        kind=_kind(name, bank_path), generator=torch.Generator("cuda").manual_seed(0),
    )  # fmt: skip
    cpu = BatchOcclusion(**{
        f.name: (v.cpu() if isinstance(v := getattr(res, f.name), torch.Tensor) else v)
        for f in dataclasses.fields(res)
    })  # fmt: skip
    errors = _check(cpu, regions)
    assert np.mean(errors <= 0.005) >= 0.99
    for a, b in zip(row_runs(regions.cuda()), row_runs(regions), strict=True):
        assert torch.equal(a.cpu(), b)


# -- boxes and regions ---------------------------------------------------------------------------


def test_without_boxes_the_shapes_are_placed_over_each_regions_bounding_box():
    images, regions, _, targets = _batch(16, 7)
    bboxes = torch.tensor([_bbox(r) for r in regions.numpy()])
    a = occlude_batch(
        images, None, region=regions, degree=targets, kind="mixture", generator=_gen(3)
    )
    b = occlude_batch(images, bboxes, region=regions, degree=targets, kind="mixture",
                      generator=_gen(3))  # fmt: skip
    c = occlude_batch(images, region=regions, degree=targets, kind="mixture", generator=_gen(3))
    for other in (b, c):
        assert torch.equal(a.boxes, bboxes) and torch.equal(other.boxes, bboxes)
        assert torch.equal(a.masks, other.masks) and torch.equal(a.images, other.images)
        assert torch.equal(a.degrees, other.degrees) and a.kinds == other.kinds


@pytest.mark.parametrize("name", KINDS)
def test_a_region_of_the_whole_box_is_the_box_path(bank_path, name):
    kind = _kind(name, bank_path)
    images, _, boxes, targets = _batch(24, 8)
    regions = torch.zeros((24, H, W), dtype=torch.bool)
    for i, (x0, y0, x1, y1) in enumerate(occ_boxes(boxes)):
        regions[i, y0:y1, x0:x1] = True
    a = occlude_batch(images, boxes, degree=targets, kind=kind, generator=_gen(4))
    for bx in (boxes, None):
        b = occlude_batch(images, bx, region=regions, degree=targets, kind=kind, generator=_gen(4))
        assert torch.equal(a.boxes, b.boxes)
        assert torch.equal(a.masks, b.masks) and torch.equal(a.images, b.images)
        assert torch.equal(a.degrees, b.degrees) and torch.equal(b.box_degrees, b.degrees)


@pytest.mark.parametrize("name", ["rectangle", "mixture"])
def test_samples_whose_region_is_their_box_are_occluded_as_on_the_box(name):
    # Elsewhere the single rectangle is sized with rounded sides, as its product counts
    # nothing on a region; where the region is the box, it is sized as for the box.
    images, regions, boxes, targets = _batch(24, 13)
    whole = torch.arange(24) % 2 == 0
    for i, (x0, y0, x1, y1) in enumerate(occ_boxes(boxes)):
        if whole[i]:
            regions[i] = False
            regions[i, y0:y1, x0:x1] = True
    a = occlude_batch(images, boxes, degree=targets, kind=name, generator=_gen(4))
    b = occlude_batch(images, boxes, region=regions, degree=targets, kind=name, generator=_gen(4))
    _check(b, regions)
    assert torch.equal(a.masks[whole], b.masks[whole])
    assert torch.equal(a.degrees[whole], b.degrees[whole])
    assert not torch.equal(a.masks[~whole], b.masks[~whole])


def test_without_a_region_box_degrees_are_the_degrees():
    images, _, boxes, _ = _batch(8, 9)
    res = occlude_batch(images, boxes, degree=0.3, kind="circles", generator=_gen(5))
    assert res.regions is None
    assert torch.equal(res.box_degrees, res.degrees)


def test_a_region_outside_its_box_is_refused_naming_the_sample():
    images = torch.zeros((3, 3, H, W), dtype=torch.uint8)
    regions = torch.zeros((3, H, W), dtype=torch.bool)
    regions[:, 50:100, 50:100] = True
    boxes = torch.tensor([[40, 40, 110, 110], [50, 50, 99, 100], [0, 0, W, H]])
    with pytest.raises(ValueError, match=r"region\[1\] has 50 of its 2500 pixels outside the box "
                                         r"\(50, 50, 99, 100\)"):  # fmt: skip
        occlude_batch(images, boxes, region=regions, degree=0.3, kind="circles")
    far = torch.tensor([[40, 40, 110, 110], [0, 0, 10, 10], [120, 120, 900, 900]])
    with pytest.raises(ValueError, match=r"region\[1\] has 2500 of its 2500 pixels outside"):
        occlude_batch(images, far, region=regions, degree=0.0, kind="bars")
    # Inside the box (clipped first; it may be larger) is accepted.
    res = occlude_batch(images, [[40, 40, 400, 110]] * 3, region=regions, degree=0.3,
                        kind="circles")  # fmt: skip
    assert res.boxes.tolist() == [[40, 40, W, 110]] * 3


def _bad_regions():
    good = torch.zeros((2, H, W), dtype=torch.bool)
    good[:, 50:100, 50:100] = True
    return [
        ("shape", torch.ones((2, H, W + 1), dtype=torch.bool), ValueError, "shape"),
        ("batch", torch.ones((3, H, W), dtype=torch.bool), ValueError, "(B, H, W) = (2, "),
        ("one image", torch.ones((H, W), dtype=torch.bool), ValueError, "shape"),
        ("4-d", torch.ones((2, 1, H, W), dtype=torch.bool), ValueError, "shape"),
        ("float", good.float(), TypeError, "dtype"),
        ("float array", good.numpy().astype(np.float32), TypeError, "dtype"),
        ("not 0/1", good.to(torch.uint8) * 2, ValueError, "only 0 and 1"),
        ("negative", -good.to(torch.int64), ValueError, "only 0 and 1"),
        ("list", good.tolist(), TypeError, "torch.Tensor or a numpy array"),
    ]


@pytest.mark.parametrize(
    "label, region, error, words", _bad_regions(), ids=[r[0] for r in _bad_regions()]
)
def test_bad_regions_are_refused_naming_region(label, region, error, words):
    images = torch.zeros((2, 3, H, W), dtype=torch.uint8)
    for boxes in ([[0, 0, W, H]] * 2, None):
        for degree in (0.3, 0.0):
            with pytest.raises(error, match="region") as info:
                occlude_batch(images, boxes, region=region, degree=degree, kind="circles")
            assert words in str(info.value)


def test_no_boxes_and_no_region_is_refused():
    images = torch.zeros((2, 3, H, W), dtype=torch.uint8)
    with pytest.raises(TypeError, match=r"boxes .* region"):
        occlude_batch(images, None, degree=0.3, kind="circles")


def test_an_empty_region_is_refused_as_per_image():
    # Per image, a region must have a pixel (occluders.core.occlusion.check_region); so must
    # each sample's, whatever the degree.
    images = torch.zeros((3, 3, H, W), dtype=torch.uint8)
    regions = torch.zeros((3, H, W), dtype=torch.bool)
    regions[0, 10:20, 10:20] = True
    regions[1, 30:40, 30:40] = True
    with pytest.raises(ValueError, match="region must have at least one pixel"):
        occ.Circles()(np.zeros((H, W, 3), np.uint8), region=regions[2].numpy(), degree=0.3)
    for boxes in (None, [[0, 0, W, H]] * 3):
        for degree in (0.3, 0.0):
            with pytest.raises(
                ValueError, match=r"region\[2\] must have at least one pixel \(it is all False\)"
            ):
                occlude_batch(images, boxes, region=regions, degree=degree, kind="circles")


def test_an_empty_batch_passes_through_with_a_region():
    images = torch.zeros((0, 3, H, W), dtype=torch.uint8)
    regions = torch.zeros((0, H, W), dtype=torch.bool)
    for boxes in (None, [], torch.zeros((0, 4))):
        res = occlude_batch(images, boxes, region=regions, degree=0.3, kind="circles")
        assert res.images.shape == images.shape and res.masks.shape == (0, H, W)
        assert res.degrees.shape == res.box_degrees.shape == (0,)
        assert res.regions is not None and res.regions.shape == (0, H, W)
        assert res.boxes.shape == (0, 4)


# -- inputs ---------------------------------------------------------------------------------------


def test_integer_and_numpy_regions_give_the_bool_tensors_result_and_nothing_is_modified():
    images, regions, boxes, targets = _batch(12, 10)
    keep = (images.clone(), regions.clone(), boxes.clone(), targets.clone())
    a = occlude_batch(images, boxes, region=regions, degree=targets, kind="bars", generator=_gen(6))
    others = [
        regions.to(torch.uint8),
        regions.to(torch.int64),
        regions.numpy(),
        regions.numpy().astype(np.uint8),
        np.asfortranarray(regions.numpy()),
        regions.transpose(1, 2).contiguous().transpose(1, 2),  # not contiguous
    ]
    for other in others:
        before = other.copy() if isinstance(other, np.ndarray) else other.clone()
        b = occlude_batch(images, boxes, region=other, degree=targets, kind="bars",
                          generator=_gen(6))  # fmt: skip
        assert torch.equal(a.masks, b.masks) and torch.equal(a.degrees, b.degrees)
        assert b.regions.dtype == torch.bool and torch.equal(b.regions, regions)
        if isinstance(other, np.ndarray):
            np.testing.assert_array_equal(other, before)
        else:
            assert torch.equal(other, before)
    for kept, now in zip(keep, (images, regions, boxes, targets), strict=True):
        assert torch.equal(kept, now)


def test_a_seeded_generator_makes_it_reproducible():
    images, regions, boxes, targets = _batch(16, 11)

    def run(seed):
        return occlude_batch(images, boxes, region=regions, degree=targets, kind="mixture",
                             generator=_gen(seed))  # fmt: skip

    a, b, c = run(7), run(7), run(8)
    assert torch.equal(a.masks, b.masks) and torch.equal(a.images, b.images)
    assert torch.equal(a.degrees, b.degrees) and a.kinds == b.kinds
    assert not torch.equal(a.masks, c.masks)


# -- the per-image path ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", [occ.Circles(), occ.Rectangles(), occ.Bars(), occ.Rectangle()],
                         ids=lambda k: type(k).__name__)  # fmt: skip
def test_the_distributions_agree_with_the_per_image_path(kind):
    # A person-like region: the ellipse inscribed in the box. The shapes are placed over the
    # box in both paths, so at the same region degree they cover as much of the box.
    n, box = 150, (25, 15, 145, 135)
    yy, xx = np.mgrid[:H, :W]
    region = ((xx + 0.5 - 85) / 60) ** 2 + ((yy + 0.5 - 75) / 60) ** 2 <= 1
    image = np.zeros((H, W, 3), np.uint8)
    per_image = [kind(image, box, region=region, degree=0.3, rng=i) for i in range(n)]
    res = occlude_batch(
        torch.zeros((n, 3, H, W), dtype=torch.uint8), [box] * n, region=np.stack([region] * n),
        degree=0.3, kind=kind, generator=_gen(9),
    )  # fmt: skip
    np.testing.assert_allclose(
        res.degrees.double().mean(), np.mean([r.degree for r in per_image]), atol=0.002
    )

    def agree(batched, numpy_):  # the means within 4 standard errors of their difference
        se = math.hypot(np.std(batched), np.std(numpy_)) / math.sqrt(n)
        assert abs(np.mean(batched) - np.mean(numpy_)) <= 4 * se, (
            np.mean(batched),
            np.mean(numpy_),
        )

    agree(res.box_degrees.double().numpy(), [r.box_degree for r in per_image])
    # The pixels covered outside the region, in the box.
    agree((res.masks.numpy() & ~region).sum((1, 2)), [(r.mask & ~region).sum() for r in per_image])


# -- warnings -----------------------------------------------------------------------------------


def test_a_miss_warns_naming_the_regions_pixel_count(monkeypatch):
    from occluders.torch import batch as batch_module

    images, regions, boxes, _ = _batch(4, 12)
    real = batch_module.solve

    def loses_two(*args, **kwargs):  # samples 1 and 3 end with nothing drawn
        s = real(*args, **kwargs)
        masks, counts = s.masks.clone(), s.counts.clone()
        masks[[1, 3]] = False
        counts[[1, 3]] = 0.0
        return dataclasses.replace(s, masks=masks, counts=counts)

    monkeypatch.setattr(batch_module, "solve", loses_two)
    degree = torch.tensor([0.4, 0.3, 0.4, 0.5], dtype=torch.float64)
    with pytest.warns(occ.DegreeWarning) as record:
        occlude_batch(images, boxes, region=regions, degree=degree, kind="circles")
    assert len(record) == 1
    message = str(record[0].message)
    pixels = int(regions[3].sum())
    box = occ_boxes(boxes)[3]
    assert "occlude_batch: 2 of 4 samples missed their target degree" in message
    assert "sample 3, reached 0.0000 instead of 0.5000" in message
    assert f"in the region of {pixels} pixels (box {box})" in message
    assert record[0].filename == __file__
    monkeypatch.setattr(batch_module, "solve", real)
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        occlude_batch(images, boxes, region=regions, degree=degree, kind="circles")


def test_a_tiny_region_ends_at_its_closest_count_without_a_warning():
    images = torch.zeros((20, 3, 16, 16), dtype=torch.uint8)
    regions = torch.zeros((20, 16, 16), dtype=torch.bool)
    regions[:, 5:8, 5:8] = True
    with warnings.catch_warnings():
        warnings.simplefilter("error", occ.DegreeWarning)
        for kind in ("circles", "rectangle", "rectangles", "bars"):
            res = occlude_batch(images, None, region=regions, degree=0.3, kind=kind,
                                generator=_gen(1))  # fmt: skip
            assert torch.all(res.degrees == np.float32(3 / 9)), kind
