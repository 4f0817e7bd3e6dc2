"""The public names: every one in ``occluders.__all__`` exists, and the fills are among them."""

import numpy as np

import occluders as occ
from occluders.core import fill


def test_every_public_name_exists():
    missing = [name for name in occ.__all__ if not hasattr(occ, name)]
    assert not missing


def test_fill_classes_are_public_at_the_top():
    for name in ("Fill", "FillArea", "Normalized", "Blur", "GaussianNoise"):
        assert getattr(occ, name) is getattr(fill, name)
    assert occ.IMAGENET_MEAN == fill.IMAGENET_MEAN and occ.FILL_NAMES == fill.FILL_NAMES


def test_a_top_level_fill_paints_what_its_definition_says():
    image = np.full((64, 64, 3), 200, np.uint8)
    out = occ.Circles(fill=occ.Normalized(0.0))(image, (8, 8, 56, 56), degree=0.3, rng=1)
    expected = np.floor(np.asarray(occ.IMAGENET_MEAN) * 255 + 0.5).astype(np.uint8)
    assert out.mask.any()
    assert (out.image[out.mask.astype(bool)] == expected).all()


def test_an_occluder_gives_its_parsed_fill():
    kind = occ.Circles(fill="white")
    assert kind.fill == "white"  # what it was given
    assert isinstance(kind.parsed_fill, occ.Fill) and kind.parsed_fill.spec == "white"


def test_the_people_names_are_public_at_the_top():
    from occluders.bank import skeleton
    from occluders.core import skeletons
    from occluders.kinds import people

    for name in ("People", "PeopleOcclusion", "PastedPerson"):
        assert getattr(occ, name) is getattr(people, name)
    assert occ.Skeleton is skeleton.Skeleton is skeletons.Skeleton
    assert occ.SKELETONS["coco"] is skeletons.COCO and occ.SKELETONS["h36m"] is skeletons.H36M
    assert issubclass(occ.PeopleOcclusion, occ.Occlusion) and issubclass(occ.People, occ.Objects)
    assert occ.make_occluder.__module__ and "people" in occ.kind_names()


def test_objects_give_their_segment_table(tmp_path):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from bankgen import write_bank

    write_bank(tmp_path / "bank")
    kind = occ.Objects(tmp_path / "bank")
    table = kind.segment_table
    assert table.shape == (len(kind.bank), 4) and table.dtype == np.float64
    np.testing.assert_array_equal(table[:, 0], kind.bank.column("opaque"))
    np.testing.assert_array_equal(table[:, 3], kind.bank.column("inradius"))


def test_aiming_at_joints_is_public_at_the_top():
    from occluders.core import aim, skeletons

    assert occ.Aim is aim.Aim and occ.joint_region is aim.joint_region
    assert occ.Skeleton is skeletons.Skeleton and occ.SKELETONS is skeletons.SKELETONS
    for name in ("Aim", "joint_region", "Skeleton", "SKELETONS"):
        assert name in occ.__all__
    assert sorted(occ.SKELETONS) == ["coco", "h36m"]


def test_the_clip_names_are_public_at_the_top():
    from occluders import video

    for name in ("ClipOccluder", "ClipOcclusion", "ClipWarning", "Ramp", "occlude_clip"):
        assert getattr(occ, name) is getattr(video, name) and name in occ.__all__
    assert issubclass(occ.ClipWarning, UserWarning)
