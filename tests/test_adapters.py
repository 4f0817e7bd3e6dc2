"""occluders.adapters: what every adapter shares (keys, the occluder argument, visibility)."""

from __future__ import annotations

import numpy as np
import pytest

import occluders as occ
from occluders import adapters
from occluders.adapters import check_kind, lower_visibility, occluder_config


def test_lower_visibility_follows_cocos_rule_and_keeps_its_input():
    values = np.array([2, 1, 0, 2], np.int64)
    covered = np.array([True, True, True, False])
    out = lower_visibility(values, covered, None, "v")
    assert out.tolist() == [1, 1, 0, 2] and values.tolist() == [2, 1, 0, 2]
    assert lower_visibility(values, covered, 0, "v").tolist() == [0, 0, 0, 2]
    flags = np.array([True, True, False, False])
    assert lower_visibility(flags, covered, None, "v").tolist() == [False, False, False, False]
    assert lower_visibility(flags, covered, 1, "v").tolist() == [True, True, False, False]
    with pytest.raises(ValueError, match="occluded_value"):
        lower_visibility(values, covered, 0.5, "the field 'v'")


def test_the_output_keys_are_defined_once():
    assert adapters.OUTPUT_KEYS == (
        "occlusion_mask", "occlusion_degree", "occlusion_box_degree", "occlusion_target",
        "occlusion_boxes", "keypoints_occluded", "keypoints_aimed",
    )  # fmt: skip


def test_check_kind_names_what_is_wrong():
    check_kind("mixture", bank="/b", kind_params={"circles": {}}, fill="white")
    check_kind(occ.Circles(), kind_params={})
    with pytest.raises(TypeError, match=r"kind must be a kind name.*or an occluder object"):
        check_kind(3)
    with pytest.raises(ValueError, match="bank and fill apply only to kinds given by name"):
        check_kind(occ.Bars(), bank="/b", fill="white")


def test_occluder_config_rebuilds_an_equal_occluder():
    mix = occ.Mixture([occ.Rectangles(count=(2, 3)), occ.Bars(fill=occ.core.fill.Blur(2.0))])
    config = occluder_config(mix)
    assert config["kind"] == ["rectangles", "bars"] and config["bank"] is None
    rebuilt = occ.build_occluder(config["kind"], config["bank"], "black", config["kind_params"])
    assert repr(rebuilt.kinds[0]) == repr(mix.kinds[0])
    assert type(rebuilt.kinds[1]._fill) is occ.core.fill.Blur
