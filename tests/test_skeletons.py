"""One Skeleton for aiming and for people banks: names, groups, flip pairs, serialisation."""

from __future__ import annotations

import pickle

import pytest

import occluders as occ
from occluders.core.skeletons import COCO, H36M, Skeleton


@pytest.mark.parametrize("skeleton", [COCO, H36M], ids=["coco", "h36m"])
def test_built_in_flips_swap_left_and_right(skeleton):
    index = skeleton.flip_index
    for i, name in enumerate(skeleton.joints):
        other = skeleton.joints[index[i]]
        if "left" in name:
            assert other == name.replace("left", "right")
        elif "right" in name:
            assert other == name.replace("right", "left")
        else:
            assert other == name
    assert Skeleton.from_names(skeleton.name, skeleton.joints) is skeleton
    for group, members in skeleton.groups.items():
        if group.startswith("left_"):  # a left group mirrors to the right one
            assert sorted(index[list(members)]) == list(skeleton.groups["right_" + group[5:]])


@pytest.mark.parametrize("skeleton", [COCO, H36M], ids=["coco", "h36m"])
def test_a_skeleton_pickles_hashes_and_round_trips_as_json_data(skeleton):
    assert pickle.loads(pickle.dumps(skeleton)) == skeleton
    assert Skeleton.from_dict(skeleton.as_dict()) == skeleton
    assert {skeleton, pickle.loads(pickle.dumps(skeleton))} == {skeleton}
    assert occ.SKELETONS[skeleton.name] is skeleton
    without_groups = {k: v for k, v in skeleton.as_dict().items() if k != "groups"}
    plain = Skeleton.from_dict(without_groups)
    assert plain.joints == skeleton.joints and not plain.groups


@pytest.mark.parametrize(
    ("groups", "match"),
    [
        ({"legs": [0, 5]}, "groups"),
        ({"legs": []}, "groups"),
        ({"a": [0]}, "distinct"),
    ],
)
def test_bad_groups_are_refused_naming_groups(groups, match):
    with pytest.raises(ValueError, match=match):
        Skeleton("s", ("a", "b"), groups=groups)


def test_aiming_reads_a_skeleton_of_ones_own():
    hand = Skeleton("hand", ("wrist", "thumb", "index"), groups={"fingers": (1, 2)})
    assert occ.Aim("fingers", skeleton=hand).indices == (1, 2)
