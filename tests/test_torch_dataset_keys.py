"""OccludedDataset's item adapters name keys with *_key, and take the shared output keys."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import occluders as occ  # noqa: E402
from occluders import adapters  # noqa: E402
from occluders.torch import DictItems, OccludedDataset  # noqa: E402

POLICY = occ.RandomOcclusion(occ.Circles(), degree=0.3, p=1.0)


def _items():
    image = np.full((64, 48, 3), 200, np.uint8)
    return [{"img": image, "person": (8, 8, 40, 60), "joints": np.array([[20.0, 30.0]])}]


def test_dict_items_name_their_keys_with_key():
    adapter = DictItems(image_key="img", bbox_key="person", keypoints_key="joints")
    item = OccludedDataset(_items(), POLICY, seed=0, adapter=adapter)[0]
    assert item[adapters.OCCLUSION_MASK_KEY].dtype == np.bool_
    assert abs(item[adapters.DEGREE_KEY] - 0.3) <= 0.005
    assert item[adapters.FLAGS_KEY].shape == (1,)
    mask = item[adapters.OCCLUSION_MASK_KEY]
    assert mask[8:60, 8:40].mean() == item[adapters.DEGREE_KEY]


def test_the_default_output_keys_are_the_shared_ones():
    d = DictItems()
    assert (d.mask_key, d.degree_key, d.flags_key) == (
        adapters.OCCLUSION_MASK_KEY, adapters.DEGREE_KEY, adapters.FLAGS_KEY,
    )  # fmt: skip
    assert (d.image_key, d.bbox_key, d.keypoints_key) == ("image", "bbox", "keypoints")


@pytest.mark.parametrize(("old", "new"), [("image", "image_key"), ("bbox", "bbox_key"),
                                          ("keypoints", "keypoints_key")])  # fmt: skip
def test_the_0_1_names_are_deprecated_spellings(old, new):
    with pytest.warns(DeprecationWarning, match=rf"DictItems\({new}=\.\.\.\)"):
        adapter = DictItems(**{old: "x"})
    assert getattr(adapter, new) == "x" and adapter == DictItems(**{new: "x"})
    with pytest.warns(DeprecationWarning, match=rf"DictItems\.{new}"):
        assert getattr(adapter, old) == "x"


def test_old_names_read_the_same_items():
    with pytest.warns(DeprecationWarning):
        old = DictItems(image="img", bbox="person", keypoints="joints")
    new = DictItems(image_key="img", bbox_key="person", keypoints_key="joints")
    a = OccludedDataset(_items(), POLICY, seed=0, adapter=old)[0]
    b = OccludedDataset(_items(), POLICY, seed=0, adapter=new)[0]
    assert (a["img"] == b["img"]).all() and a[new.degree_key] == b[new.degree_key]


def test_dict_items_refuse_an_unknown_keyword_and_pickle():
    with pytest.raises(TypeError, match="unexpected keyword argument 'box'"):
        DictItems(box="b")
    adapter = DictItems(bbox_key="person")
    assert pickle.loads(pickle.dumps(adapter)) == adapter


def test_the_dataset_takes_an_occluder_object_of_ones_own():
    class Stripes(occ.Occluder):
        name = "stripes"

        def layout(self, rng, box):
            return occ.Circles().layout(rng, box)

    ds = OccludedDataset(_items(), Stripes(), seed=0, adapter=DictItems("img", "person"))
    assert isinstance(ds.occlusion, occ.RandomOcclusion) and isinstance(
        ds.occlusion.occluder, Stripes
    )
