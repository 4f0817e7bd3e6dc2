"""occlude_batch speaks the adapters' vocabulary: kind names (with a bank), lists, objects."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders.kinds.geometric import GEOMETRIC_KINDS  # noqa: E402
from occluders.torch import occlude_batch  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _batch(b: int, seed: int, h: int = 80, w: int = 90):
    g = torch.Generator().manual_seed(seed)
    images = torch.randint(0, 256, (b, 3, h, w), generator=g, dtype=torch.uint8)
    boxes = torch.tensor([[5, 4, w - 6, h - 3]] * b)
    return images, boxes


@pytest.fixture(scope="module")
def bank_path(tmp_path_factory):
    """A small bank of ellipses, stars, rectangles and rings."""
    import vocgen

    from occluders.voc import VocRules, extract_voc

    root = tmp_path_factory.mktemp("vocabularyvoc")
    vocgen.make_devkit(root, 12, seed=3, size=(240, 180), special=False)
    out = root / "bank"
    rules = VocRules(
        include_truncated=True, include_difficult=True, exclude_classes=(), min_area=300
    )
    extract_voc(root, out, rules, workers=1)
    return out


def test_mixture_with_a_bank_includes_objects_as_the_per_image_mixture_does(bank_path):
    images, boxes = _batch(60, 1)
    res = occlude_batch(images, boxes, degree=0.3, kind="mixture", bank=bank_path,
                        generator=_gen(2))  # fmt: skip
    assert set(res.kinds) == {*GEOMETRIC_KINDS, "objects"}
    assert torch.all((res.degrees - 0.3).abs() <= 0.005)
    # The very occluder build_occluder makes of the names, drawn alike.
    same = occ.build_occluder("mixture", bank_path)
    twin = occlude_batch(images, boxes, degree=0.3, kind=same, generator=_gen(2))
    assert twin.kinds == res.kinds
    assert torch.equal(twin.images, res.images) and torch.equal(twin.masks, res.masks)


def test_mixture_without_a_bank_is_the_geometric_kinds():
    images, boxes = _batch(40, 3)
    res = occlude_batch(images, boxes, degree=0.3, kind="mixture", generator=_gen(4))
    assert set(res.kinds) == set(GEOMETRIC_KINDS)


def test_objects_by_name_with_a_bank(bank_path):
    images, boxes = _batch(6, 5)
    res = occlude_batch(images, boxes, degree=0.3, kind="objects", bank=bank_path,
                        generator=_gen(6))  # fmt: skip
    twin = occlude_batch(images, boxes, degree=0.3, kind=occ.Objects(bank_path),
                         generator=_gen(6))  # fmt: skip
    assert res.kinds == ("objects",) * 6 and torch.equal(res.images, twin.images)


def test_a_list_of_names_is_a_uniform_mixture():
    images, boxes = _batch(30, 7)
    res = occlude_batch(images, boxes, degree=0.3, kind=["circles", "bars"], generator=_gen(8))
    mix = occ.Mixture([occ.Circles(), occ.Bars()])
    twin = occlude_batch(images, boxes, degree=0.3, kind=mix, generator=_gen(8))
    assert set(res.kinds) == {"circles", "bars"} and res.kinds == twin.kinds
    assert torch.equal(res.images, twin.images)


def test_an_occluder_object_with_a_bank_is_refused(bank_path):
    images, boxes = _batch(2, 9)
    with pytest.raises(ValueError, match=r"occluder object.*bank= only builds kinds from names"):
        occlude_batch(images, boxes, degree=0.3, kind=occ.Circles(), bank=bank_path)


def test_a_kind_of_ones_own_is_refused_by_name():
    class Mine(occ.Occluding):
        def _occlude(self, image, box, degree, rng):  # pragma: no cover - never called
            raise AssertionError

    images, boxes = _batch(2, 10)
    with pytest.raises(TypeError, match=r"geometric kinds.*got Mine"):
        occlude_batch(images, boxes, degree=0.3, kind=Mine())
