"""occluders.torch.Occlude with an occluder object, and the adapters' shared output keys."""

from __future__ import annotations

import pickle

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

from torchvision import tv_tensors as tv  # noqa: E402

import occluders as occ  # noqa: E402
from occluders import adapters  # noqa: E402
from occluders.torch import DEGREE_KEY, FLAGS_KEY, OCCLUSION_MASK_KEY, Occlude  # noqa: E402

H, W = 96, 128
BOX = (10, 8, 70, 88)


def _sample():
    g = torch.Generator().manual_seed(0)
    image = torch.randint(1, 255, (3, H, W), generator=g, dtype=torch.uint8)
    boxes = tv.BoundingBoxes([BOX], format="XYXY", canvas_size=(H, W))
    points = tv.KeyPoints([[20.5, 20.5], [120.5, 90.5]], canvas_size=(H, W))
    return {"image": tv.Image(image), "boxes": boxes, "keypoints": points}


def _seeded(kind, seed=0, **kwargs):
    g = torch.Generator().manual_seed(seed)
    return Occlude(kind, p=1.0, return_mask=True, generator=g, **kwargs)


def test_an_occluder_object_is_applied_as_it_is():
    out = _seeded(occ.Circles(count=(2, 4), fill="white"), degree=0.3)(_sample())
    mask = out[OCCLUSION_MASK_KEY].as_subclass(torch.Tensor)
    assert abs(float(out[DEGREE_KEY][0]) - 0.3) <= 0.005
    assert bool((out["image"][:, mask] == 255).all())
    params = {"circles": {"count": [2, 4], "fill": "white"}}
    named = _seeded("circles", degree=0.3, kind_params=params)(_sample())
    assert torch.equal(out["image"], named["image"])


def test_kind_takes_a_mixture_object():
    mix = occ.Mixture([occ.Bars(fill="white"), occ.Rectangle(fill="white")])
    t = Occlude(kind=mix, degree=0.3, p=1.0)
    assert t._policy.occluder is mix


@pytest.mark.parametrize(
    ("extra", "named"),
    [({"bank": "/banks/voc"}, "bank"), ({"kind_params": {"circles": {}}}, "kind_params"),
     ({"fill": "white"}, "fill")],
)  # fmt: skip
def test_an_occluder_object_with_name_arguments_is_refused(extra, named):
    with pytest.raises(ValueError, match=rf"occluder object.*{named} apply only to kinds given"):
        Occlude(occ.Circles(), **extra)


def test_the_repr_shows_the_occluder_object_and_it_pickles():
    t = Occlude(occ.Bars(count=(1, 2)), degree=0.2, people="all")
    assert repr(t).startswith("Occlude(kind=Bars(count=(1, 2),") and "people=all" in repr(t)
    u = pickle.loads(pickle.dumps(t))
    assert repr(u._policy.occluder) == repr(t._policy.occluder)


def test_the_output_keys_are_the_shared_ones():
    assert OCCLUSION_MASK_KEY is adapters.OCCLUSION_MASK_KEY
    assert DEGREE_KEY is adapters.DEGREE_KEY and FLAGS_KEY is adapters.FLAGS_KEY
    out = _seeded("circles", degree=0.3)(_sample())
    assert out[OCCLUSION_MASK_KEY].dtype == torch.bool and out[FLAGS_KEY].dtype == torch.bool
