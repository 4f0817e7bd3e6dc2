"""People banks: person segments with their keypoints, from COCO and from folders; the format."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import peoplegen as pg
from bankgen import write_bank

import occluders as occ
from occluders.bank import (
    KEYPOINTS,
    OBJECT_VERSION,
    VERSION,
    BankError,
    BankWriter,
    SegmentBank,
    Skeleton,
    merge_banks,
    split_bank,
)
from occluders.cli import main
from occluders.core.skeletons import COCO
from occluders.folder import extract_folder_people, read_keypoints_file


@pytest.fixture(scope="module")
def cutouts(tmp_path_factory):
    return pg.write_cutouts(tmp_path_factory.mktemp("cutouts") / "people", n=5)


@pytest.fixture(scope="module")
def folder_bank(cutouts, tmp_path_factory):
    folder, keypoints, _ = cutouts
    out = tmp_path_factory.mktemp("fb") / "bank"
    extract_folder_people(folder, keypoints, out, workers=1)
    return out


# ---------------------------------------------------------------------------------------------
# the skeleton


def test_coco_flip_swaps_left_and_right():
    index = COCO.flip_index
    assert len(COCO) == 17 and index[0] == 0  # the nose stays
    for i, name in enumerate(COCO.joints):
        other = COCO.joints[index[i]]
        assert other == name.replace("left", "right") if "left" in name else True
        assert index[index[i]] == i
    assert Skeleton.from_names("coco", COCO.joints) is COCO
    mine = Skeleton.from_names("hand3", ["LeftHand", "head", "RightHand"])
    assert mine.flip_pairs == ((0, 2),)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("bad name", ["a"], ()), "skeleton name"),
        (("s", [], ()), "1 to"),
        (("s", ["a", "a"], ()), "distinct"),
        (("s", ["a", "b"], [(0, 2)]), "flip_pairs"),
        (("s", ["a", "b", "c"], [(0, 1), (1, 2)]), "flip_pairs"),
        (("s", ["a", "b"], [("0", "1")]), "pairs of ints"),
    ],
)
def test_a_bad_skeleton_is_refused_naming_the_field(args, match):
    with pytest.raises((TypeError, ValueError), match=match):
        Skeleton(*args[:2], flip_pairs=args[2])


# ---------------------------------------------------------------------------------------------
# the format


def test_a_people_bank_round_trips(tmp_path):
    path = pg.write_people_bank(tmp_path / "bank")
    bank = SegmentBank(path)
    assert bank.skeleton == COCO and bank.meta["version"] == VERSION == 3
    assert bank.meta["skeleton"]["name"] == "coco"
    assert (path / KEYPOINTS).is_file()
    for i, (h, w) in enumerate(pg.SIZES):
        rgba, kp = pg.figure(h, w)
        np.testing.assert_array_equal(bank[i], rgba)
        got = bank.keypoints(i)
        assert got.shape == (17, 3) and got.dtype == np.float64
        if i == 1:
            assert np.isnan(got[4, :2]).all() and got[4, 2] == 0 and got[10, 2] == 1
            kp[4], kp[10, 2] = got[4], 1
        np.testing.assert_allclose(got, kp, rtol=0, atol=1e-5)  # float32 on disk
        for j, (x, y, v) in enumerate(got):  # each keypoint's pixel is its own colour
            if v > 0:
                assert pg.stored_colour(bank[i], x, y) == pg.keypoint_colour(j)
    got = bank.keypoints(0)
    got[0] = 99  # a new array: the bank's keypoints are not changed
    assert bank.keypoints(0)[0, 0] != 99
    assert "people, skeleton 'coco'" in repr(bank)


def test_a_people_bank_splits_into_train_and_test_of_disjoint_source_images(tmp_path):
    path = pg.write_people_bank(tmp_path / "bank", pg.SIZES * 3, images=9)
    before = SegmentBank(path)
    want = {before.record(i).segment_id: before.keypoints(i) for i in range(len(before))}
    split_bank(path, test_fraction=0.3, seed=1)
    train, test = SegmentBank(path, split="train"), SegmentBank(path, split="test")
    assert len(train) and len(test) and len(train) + len(test) == len(before)
    images = [{r.image_id for r in view.records()} for view in (train, test)]
    assert not images[0] & images[1]
    for view in (train, test):
        assert view.skeleton == COCO
        for i in range(len(view)):
            np.testing.assert_array_equal(view.keypoints(i), want[view.record(i).segment_id])
        np.testing.assert_array_equal(
            view.keypoints_at(np.arange(len(view))), [view.keypoints(i) for i in range(len(view))]
        )
    assert len(occ.People(path, split="test").bank) == len(test)


def test_an_object_bank_is_written_and_read_as_before(tmp_path):
    write_bank(tmp_path / "objects")
    bank = SegmentBank(tmp_path / "objects")
    assert bank.meta["version"] == OBJECT_VERSION == 2 and "skeleton" not in bank.meta
    assert bank.skeleton is None and not (tmp_path / "objects" / KEYPOINTS).exists()
    with pytest.raises(ValueError, match="object bank"):
        bank.keypoints(0)
    # A version-1 bank (no build id) still opens.
    meta = json.loads((tmp_path / "objects" / "bank.json").read_text())
    del meta["build"]
    meta["version"] = 1
    (tmp_path / "objects" / "bank.json").write_text(json.dumps(meta))
    raw = (tmp_path / "objects" / "pixels.npy").read_bytes()
    head = raw[:128].decode("latin1").split(" # build")[0].ljust(127) + "\n"
    (tmp_path / "objects" / "pixels.npy").write_bytes(head.encode("latin1") + raw[128:])
    assert len(SegmentBank(tmp_path / "objects")) == 4


def test_objects_take_a_people_bank_and_people_refuse_an_object_bank(tmp_path):
    people = pg.write_people_bank(tmp_path / "people")
    write_bank(tmp_path / "objects")
    image = np.full((120, 120, 3), 40, np.uint8)
    res = occ.Objects(people)(image, bbox=(20, 20, 100, 100), degree=0.3, rng=0)
    assert abs(res.degree - 0.3) <= 0.005 and type(res) is occ.Occlusion
    with pytest.raises(ValueError, match=r"object bank .*People needs a people bank"):
        occ.People(tmp_path / "objects")


def test_a_writer_checks_the_keypoints(tmp_path):
    rgba, kp = pg.figure()
    common = dict(segment_id="s", image_id="i", object_index=0, class_name="person",
                  box=(0, 0, rgba.shape[1], rgba.shape[0]), area=10, rgba=rgba)  # fmt: skip
    with BankWriter(tmp_path / "a", "test") as w, pytest.raises(ValueError, match="object bank"):
        w.add(**common, keypoints=kp)
    with BankWriter(tmp_path / "b", "test", skeleton="coco") as w:
        with pytest.raises(ValueError, match="need their keypoints"):
            w.add(**common)
        with pytest.raises(ValueError, match="17 keypoints"):
            w.add(**common, keypoints=kp[:5])
        bad = kp.copy()
        bad[0, 2] = 3
        with pytest.raises(ValueError, match="visibility"):
            w.add(**common, keypoints=bad)
        bad = kp.copy()
        bad[0, 0] = np.inf
        with pytest.raises(ValueError, match="finite"):
            w.add(**common, keypoints=bad)
    with pytest.raises(ValueError, match="not a known skeleton"):
        BankWriter(tmp_path / "c", "test", skeleton="coco18")


def _keypoints_file(path: Path, mutate) -> None:
    raw = bytearray((path / KEYPOINTS).read_bytes())
    mutate(raw)
    (path / KEYPOINTS).write_bytes(bytes(raw))


def _other_build(raw: bytearray) -> None:
    at = bytes(raw).index(b"# build ") + len(b"# build ")
    raw[at : at + 1] = b"0" if raw[at : at + 1] != b"0" else b"1"


def _meta(path: Path, **changes) -> None:
    meta = json.loads((path / "bank.json").read_text())
    meta.update(changes)
    (path / "bank.json").write_text(json.dumps(meta))


CORRUPTIONS = {
    "keypoints missing": (lambda p: (p / KEYPOINTS).unlink(), "keypoints.npy"),
    "keypoints truncated": (
        lambda p: (p / KEYPOINTS).write_bytes((p / KEYPOINTS).read_bytes()[:-4]),
        "keypoints.npy",
    ),
    "keypoints extended": (
        lambda p: (p / KEYPOINTS).write_bytes((p / KEYPOINTS).read_bytes() + b"\0" * 12),
        "keypoints.npy",
    ),
    "keypoints of another build": (
        lambda p: _keypoints_file(p, _other_build),
        "different builds",
    ),
    "keypoints float64": (
        lambda p: _keypoints_file(p, lambda r: r.__setitem__(slice(22, 25), b"<f8")),
        "float32",
    ),
    "a visibility of 3": (
        lambda p: _keypoints_file(
            p, lambda r: r.__setitem__(slice(128 + 8, 128 + 12), np.float32(3).tobytes())
        ),
        "visibility",
    ),
    "a labelled keypoint at infinity": (
        lambda p: _keypoints_file(
            p, lambda r: r.__setitem__(slice(128, 132), np.float32(np.inf).tobytes())
        ),
        "not finite",
    ),
    "no skeleton": (
        lambda p: (lambda m: (m.pop("skeleton"), (p / "bank.json").write_text(json.dumps(m))))(
            json.loads((p / "bank.json").read_text())
        ),
        "must record its skeleton",
    ),
    "a skeleton of 16": (
        lambda p: _meta(
            p,
            skeleton={"name": "coco", "joints": list(COCO.joints[:16]), "flip_pairs": []},
        ),
        "a skeleton of 16 keypoints",
    ),
    "a skeleton that is a string": (lambda p: _meta(p, skeleton="coco"), "skeleton"),
}


@pytest.mark.parametrize("name", sorted(CORRUPTIONS))
def test_a_corrupt_people_bank_is_refused_naming_the_file(tmp_path, name):
    path = pg.write_people_bank(tmp_path / "bank")
    mutate, match = CORRUPTIONS[name]
    mutate(path)
    with pytest.raises(BankError, match=match):
        SegmentBank(path)


def test_a_build_replaces_a_people_bank_with_an_object_bank(tmp_path):
    path = pg.write_people_bank(tmp_path / "bank")
    write_bank(path)
    assert SegmentBank(path).skeleton is None and not (path / KEYPOINTS).exists()


# ---------------------------------------------------------------------------------------------
# sources: a folder of cut-outs with a keypoints file


def test_folder_people_keep_their_keypoints_on_their_pixels(cutouts, folder_bank):
    _, _, truth = cutouts
    bank = SegmentBank(folder_bank)
    assert bank.skeleton == COCO and len(bank) == len(truth)
    assert bank.class_names == ("crowd", "person")
    for i, rec in enumerate(bank.records()):
        kp = truth[rec.image_id + ".png"]
        got = bank.keypoints(i)
        # Cropped to the opaque pixels: the keypoints move with the crop.
        np.testing.assert_allclose(got[:, :2], kp[:, :2] - [rec.x0, rec.y0], atol=1e-4)
        for j, (x, y, _v) in enumerate(got):
            assert pg.stored_colour(bank[i], x, y) == pg.keypoint_colour(j)


def test_folder_people_at_half_scale(cutouts, tmp_path):
    from occluders.folder import FolderRules

    folder, keypoints, truth = cutouts
    extract_folder_people(folder, keypoints, tmp_path / "b", FolderRules(scale=0.5), workers=1)
    bank = SegmentBank(tmp_path / "b")
    for i, rec in enumerate(bank.records()):
        kp = truth[rec.image_id + ".png"]
        sx, sy = rec.width / (rec.x1 - rec.x0), rec.height / (rec.y1 - rec.y0)
        np.testing.assert_allclose(
            bank.keypoints(i)[:, :2], (kp[:, :2] - [rec.x0, rec.y0]) * [sx, sy], atol=1e-4
        )


def test_a_folder_people_build_reports_what_it_skips(cutouts, tmp_path):
    folder, keypoints, truth = cutouts
    work = tmp_path / "people"
    shutil.copytree(folder, work)
    data = json.loads(keypoints.read_text())
    first = sorted(truth)[0]
    del data["keypoints"][first]
    data["keypoints"]["ghost.png"] = [0] * 51
    listing = tmp_path / "k.json"
    listing.write_text(json.dumps(data))
    report = extract_folder_people(work, listing, tmp_path / "b", workers=1)
    assert report.skipped == {"no keypoints": 1}
    assert ("ghost.png", "listed in the keypoints file but missing") in report.problems
    assert report.segments == len(truth) - 1


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("{", "cannot parse"),
        ('{"keypoints": {}}', "exactly 'skeleton' and 'keypoints'"),
        ('{"skeleton": "coco18", "keypoints": {"a.png": []}}', "not a known skeleton"),
        ('{"skeleton": "coco", "keypoints": {}}', "non-empty object"),
        ('{"skeleton": "coco", "keypoints": {"a.png": [1, 2, 2]}}', r"keypoints\['a.png'\]"),
        ('{"skeleton": "coco", "keypoints": {"a.png": "x"}}', r"keypoints\['a.png'\]"),
        ('{"skeleton": {"name": "x"}, "keypoints": {"a.png": [1, 2, 2]}}', "skeleton"),
    ],
)
def test_a_bad_keypoints_file_is_refused_naming_the_entry(tmp_path, content, match):
    path = tmp_path / "k.json"
    path.write_text(content)
    with pytest.raises((TypeError, ValueError), match=match):
        read_keypoints_file(path)
    with pytest.raises(FileNotFoundError, match="keypoints file"):
        read_keypoints_file(tmp_path / "missing.json")


def test_a_custom_skeleton_in_the_keypoints_file(cutouts, tmp_path):
    folder, _, truth = cutouts
    skeleton = {"name": "three", "joints": ["head", "left_hand", "right_hand"],
                "flip_pairs": [[1, 2]]}  # fmt: skip
    data = {
        "skeleton": skeleton,
        "keypoints": {n: kp[[0, 9, 10]].tolist() for n, kp in truth.items()},
    }
    path = tmp_path / "k.json"
    path.write_text(json.dumps(data))
    extract_folder_people(folder, path, tmp_path / "b", workers=1)
    bank = SegmentBank(tmp_path / "b")
    assert bank.skeleton == Skeleton(
        "three", ("head", "left_hand", "right_hand"), flip_pairs=((1, 2),)
    )
    assert bank.keypoints(0).shape == (3, 3)


def test_sharded_people_builds_merge_into_the_single_build(cutouts, folder_bank, tmp_path):
    folder, keypoints, _ = cutouts
    shards = []
    for i in range(2):
        shards.append(tmp_path / f"s{i}")
        extract_folder_people(folder, keypoints, shards[-1], workers=1, shard=(i, 2))
    merge_banks(tmp_path / "merged", shards)
    for name in ("manifest.csv", "pixels.npy", "bank.json", KEYPOINTS):
        assert (tmp_path / "merged" / name).read_bytes() == (folder_bank / name).read_bytes()


# ---------------------------------------------------------------------------------------------
# sources: COCO person keypoints


@pytest.fixture(scope="module")
def coco_people(tmp_path_factory):
    pytest.importorskip("pycocotools")
    return pg.make_coco_people(tmp_path_factory.mktemp("coco_people"))


def test_coco_people_keep_their_keypoints(coco_people, tmp_path):
    from occluders.coco import CocoPeopleRules, extract_coco_people

    path, images, truth = coco_people
    report = extract_coco_people(
        path, images, tmp_path / "b", CocoPeopleRules(scale=1.0, border=0), workers=1
    )
    bank = SegmentBank(tmp_path / "b")
    assert bank.skeleton == COCO and bank.class_names == ("person",)
    assert {r.object_index for r in bank.records()} == set(truth)
    for i, rec in enumerate(bank.records()):
        _file_name, kp = truth[rec.object_index]
        got = bank.keypoints(i)
        labelled = kp[:, 2] > 0
        np.testing.assert_array_equal(got[:, 2], kp[:, 2])
        assert np.isnan(got[~labelled, :2]).all()  # COCO's 0, 0, 0 is not a position
        np.testing.assert_allclose(got[labelled, :2], kp[labelled, :2] - [rec.x0, rec.y0],
                                   atol=1e-4)  # fmt: skip
        for j in np.flatnonzero(labelled):
            assert pg.stored_colour(bank[i], *got[j, :2]) == pg.keypoint_colour(j)
    assert report.skipped == {"crowd": 1, "fewer than min_keypoints": 1, "not a person": 1}
    (where, why), = report.problems  # fmt: skip
    assert where.startswith("annotation 6 ") and "17 keypoints" in why


def test_coco_people_at_the_default_scale_and_the_cli(coco_people, tmp_path, capsys):
    path, images, truth = coco_people
    out = tmp_path / "b"
    assert main(["bank", "from-coco", str(path), str(images), "--people", "--out", str(out),
                 "--workers", "1", "--no-progress"]) == 0  # fmt: skip
    bank = SegmentBank(out)
    assert bank.meta["options"]["people"] is True and bank.meta["options"]["scale"] == 0.5
    for i, rec in enumerate(bank.records()):
        kp = truth[rec.object_index][1]
        sx, sy = rec.width / (rec.x1 - rec.x0), rec.height / (rec.y1 - rec.y0)
        ok = kp[:, 2] > 0
        np.testing.assert_allclose(
            bank.keypoints(i)[ok, :2], (kp[ok, :2] - [rec.x0, rec.y0]) * [sx, sy], atol=1e-4
        )
    capsys.readouterr()
    assert main(["bank", "info", str(out)]) == 0
    assert "people bank: keypoints of skeleton coco (17 keypoints, 8 flip pairs)" in (
        capsys.readouterr().out
    )
    assert main(["bank", "from-coco", str(path), str(images), "--people", "--out",
                 str(tmp_path / "c"), "--keep-classes", "person"]) == 2  # fmt: skip
    assert "cannot be given with --people" in capsys.readouterr().err
    assert main(["bank", "from-coco", str(path), str(images), "--out", str(tmp_path / "d"),
                 "--min-keypoints", "3"]) == 2  # fmt: skip
    assert "add --people" in capsys.readouterr().err
    assert main(["bank", "from-coco", str(path), str(images), "--people", "--out",
                 str(tmp_path / "e"), "--category", "dog"]) == 2  # fmt: skip
    assert "'dog' is not a category" in capsys.readouterr().err


def test_the_folder_cli_builds_a_people_bank(cutouts, folder_bank, tmp_path, capsys):
    folder, keypoints, _ = cutouts
    out = tmp_path / "b"
    assert main(["bank", "from-folder", str(folder), "--keypoints", str(keypoints), "--out",
                 str(out), "--workers", "1", "--no-progress"]) == 0  # fmt: skip
    assert (out / KEYPOINTS).read_bytes() == (folder_bank / KEYPOINTS).read_bytes()
    assert main(["bank", "from-folder", str(folder), "--keypoints", str(keypoints), "--out",
                 str(keypoints)]) == 2  # fmt: skip
    assert "--keypoints" in capsys.readouterr().err
