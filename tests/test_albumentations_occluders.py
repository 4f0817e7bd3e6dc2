"""occluders.albumentations.Occlude with an occluder object, and the bbox_key spelling."""

from __future__ import annotations

import os

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")
os.environ.setdefault("ALBUMENTATIONS_OFFLINE", "1")
os.environ.setdefault("ALBUMENTATIONS_NO_TELEMETRY", "1")

import json
import warnings

import albumentations as A
import numpy as np
import pytest

import occluders as occ
from occluders import adapters
from occluders.albumentations import OCCLUSION_MASK_KEY, Occlude

IMAGE = np.random.default_rng(0).integers(1, 256, (100, 90, 3), dtype=np.uint8)
BOX = [(10, 10, 80, 95)]


def _run(t, seed=3, **data):
    pipeline = A.Compose([t], bbox_params=A.BboxParams("pascal_voc"), seed=seed)
    return pipeline(image=IMAGE, bboxes=BOX, **data), pipeline.transforms[0]


class Stripes(occ.Occluder):
    """An unregistered kind of one's own: horizontal stripes the controller sizes."""

    name = "stripes"

    def layout(self, rng, box):
        return occ.Circles().layout(rng, box)


def test_an_occluder_object_is_applied_as_it_is():
    out, t = _run(Occlude(occ.Circles(count=(2, 4), fill="white"), degree=0.3, p=1.0))
    res = t.get_applied_params()["occlusion"]
    assert res.kind == "circles" and abs(res.degree - 0.3) <= 0.005
    assert (out["image"][res.mask] == 255).all() and (
        out["image"][~res.mask] == IMAGE[~res.mask]
    ).all()
    by_name, _ = _run(
        Occlude(
            "circles",
            degree=0.3,
            p=1.0,
            kind_params={"circles": {"count": [2, 4], "fill": "white"}},
        )
    )
    np.testing.assert_array_equal(out["image"], by_name["image"])


def test_kind_takes_a_mixture_object_and_a_kind_of_ones_own():
    mix = occ.Mixture([occ.Bars(), occ.Rectangle()])
    kinds = {
        _run(Occlude(kind=mix, degree=0.3, p=1.0), seed=s)[1].get_applied_params()["occlusion"].kind
        for s in range(12)
    }
    assert kinds == {"bars", "rectangle"}
    _, t = _run(Occlude(kind=Stripes(), degree=0.2, p=1.0))
    assert t.get_applied_params()["occlusion"].kind == "stripes"


@pytest.mark.parametrize(
    ("extra", "named"),
    [({"bank": "/banks/voc"}, "bank"), ({"kind_params": {"circles": {}}}, "kind_params"),
     ({"fill": "white"}, "fill")],
)  # fmt: skip
def test_an_occluder_object_with_name_arguments_is_refused(extra, named):
    with pytest.raises(
        ValueError, match=rf"occluder object.*{named} apply only to kinds given by name"
    ):
        Occlude(occ.Circles(), **extra)


def test_an_occluder_object_is_saved_by_its_names_and_restored():
    t = Occlude(occ.Mixture([occ.Circles(count=(2, 4)), occ.Bars(fill="white")]), degree=0.3, p=1.0)
    saved = json.loads(json.dumps(A.to_dict(t)))
    assert saved["transform"]["kind"] == ["circles", "bars"]
    assert saved["transform"]["kind_params"]["circles"]["count"] == [2, 4]
    restored = A.from_dict(saved)
    assert repr(restored._policy.occluder) == repr(t._policy.occluder)
    for seed in range(3):
        a, _ = _run(t, seed=seed)
        b, _ = _run(restored, seed=seed)
        np.testing.assert_array_equal(a["image"], b["image"])


@pytest.mark.parametrize(
    ("occluder", "why"),
    [(occ.Mixture([occ.Circles(), occ.Bars()], weights=[2, 1]), "a weighted Mixture"),
     (Stripes(), "the unregistered kind Stripes"),
     (occ.Mixture([occ.Circles(), occ.Circles(count=2)]),
      "a Mixture listing the kind 'circles' twice")],
)  # fmt: skip
def test_an_occluder_without_a_name_form_is_refused_by_to_dict(occluder, why):
    t = Occlude(occluder, p=1.0)
    with pytest.raises(ValueError, match=rf"cannot be saved by name: it is {why}"):
        A.to_dict(t)
    assert repr(occluder) in repr(t)  # repr shows the object, saved or not


def test_bbox_key_names_the_key_of_the_person_box():
    t = Occlude(kind="rectangle", degree=0.4, p=1.0, bbox_key="person_box")
    out = A.Compose([t], seed=0)(image=IMAGE, person_box=(20, 30, 60, 90))
    res = t.get_applied_params()["occlusion"]
    assert res.box == (20, 30, 60, 90) and out["image"].shape == IMAGE.shape
    assert A.to_dict(t)["transform"]["bbox_key"] == "person_box"
    assert "bbox" not in A.to_dict(t)["transform"]


def test_bbox_is_the_deprecated_spelling_of_bbox_key():
    with pytest.warns(DeprecationWarning, match=r"Occlude\(bbox_key=\.\.\.\)"):
        t = Occlude(kind="rectangle", degree=0.4, p=1.0, bbox="person_box")
    assert t.bbox_key == "person_box"
    with pytest.warns(DeprecationWarning, match=r"Occlude\.bbox_key"):
        assert t.bbox == "person_box"
    new = Occlude(kind="rectangle", degree=0.4, p=1.0, bbox_key="person_box")
    a = A.Compose([t], seed=0)(image=IMAGE, person_box=(20, 30, 60, 90))["image"]
    b = A.Compose([new], seed=0)(image=IMAGE, person_box=(20, 30, 60, 90))["image"]
    np.testing.assert_array_equal(a, b)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        A.to_dict(t)  # saves bbox_key, without touching the deprecated attribute
    with pytest.raises(ValueError, match="pass bbox_key only"), pytest.warns(DeprecationWarning):
        Occlude(bbox="a", bbox_key="b")


def test_a_pipeline_saved_with_bbox_loads_with_a_warning():
    saved = A.to_dict(Occlude(bbox_key="person_box"))
    saved["transform"]["bbox"] = saved["transform"].pop("bbox_key")
    with pytest.warns(DeprecationWarning, match="bbox_key"):
        t = A.from_dict(saved)
    assert t.bbox_key == "person_box"


def test_the_output_keys_are_the_shared_ones():
    assert OCCLUSION_MASK_KEY is adapters.OCCLUSION_MASK_KEY
    out, _ = _run(Occlude("circles", degree=0.3, p=1.0, return_mask=True))
    assert out[OCCLUSION_MASK_KEY].dtype == np.uint8  # albumentations' mask targets are uint8


def test_an_objects_occluder_is_saved_with_its_bank(tmp_path):
    from bankgen import write_bank

    write_bank(tmp_path / "bank")
    mix = occ.Mixture([occ.Objects(tmp_path / "bank", count=(1, 2), bgr=True), occ.Circles()])
    saved = json.loads(json.dumps(A.to_dict(Occlude(mix, degree=0.3, p=1.0))))
    assert saved["transform"]["bank"] == str(tmp_path / "bank")
    assert saved["transform"]["kind_params"]["objects"]["bgr"] is True
    assert repr(A.from_dict(saved)._policy.occluder) == repr(mix)
