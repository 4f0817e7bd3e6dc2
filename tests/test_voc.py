"""VOC extraction: the paper's rules, options, corrupt files, determinism, tar input, atomicity."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).parent))

import vocgen

from occluders.bank import BankError, BuildError, SegmentBank
from occluders.cli import main
from occluders.voc import VocRules, extract_voc, open_devkit, parse_annotation
from occluders.voc.annotation import AnnotationError

RAW = VocRules(scale=1.0, border=0)  # full resolution, hard edges: masks comparable exactly


@pytest.fixture(scope="module")
def devkit(tmp_path_factory):
    root = tmp_path_factory.mktemp("voc")
    images = vocgen.make_devkit(root, 24, seed=1, unsegmented=3)
    tar = vocgen.make_tar(root, root / "VOCtrainval_11-May-2012.tar")
    return root, images, tar


@pytest.fixture(scope="module")
def raw_bank(devkit, tmp_path_factory):
    root, _images, _ = devkit
    out = tmp_path_factory.mktemp("banks") / "raw"
    report = extract_voc(root, out, RAW, workers=1)
    return out, report


def _labels(root: Path, image_id: str) -> np.ndarray:
    path = root / "VOCdevkit" / "VOC2012" / "SegmentationObject" / f"{image_id}.png"
    return np.asarray(Image.open(path))


def _jpeg(root: Path, image_id: str) -> np.ndarray:
    path = root / "VOCdevkit" / "VOC2012" / "JPEGImages" / f"{image_id}.jpg"
    return np.asarray(Image.open(path).convert("RGB"))


def test_an_object_numbered_255_is_not_the_void_band(tmp_path):
    # The PNG numbers objects 1..254; 255 is the void band. An annotation listing 255 objects
    # or more must not take the void band for its 255th.
    vocgen.make_devkit(tmp_path, 1, seed=1, size=(120, 90), special=False)
    voc = tmp_path / "VOCdevkit" / "VOC2012"
    xml = next((voc / "Annotations").iterdir())
    text = xml.read_text()
    first = text.index("<object>")
    one = text[first : text.index("</object>") + len("</object>")]
    xml.write_text(text[:first] + one * 256 + text[text.rindex("</object>") + 9 :])
    png = voc / "SegmentationObject" / (xml.stem + ".png")
    labels = np.asarray(Image.open(png)).copy()
    labels[:40, 60:] = 255  # a wide void band
    Image.fromarray(labels).save(png)  # an 8-bit (L) PNG of instance ids
    report = extract_voc(tmp_path, tmp_path / "bank", RAW, workers=1)
    indices = [r.object_index for r in SegmentBank(tmp_path / "bank").records()]
    assert indices and max(indices) < 254
    assert report.skipped["numbered 255 or more (the PNG's void label)"] == 256 - 254


def test_kept_set_boxes_and_areas(devkit, raw_bank):
    _root, images, _ = devkit
    bank = SegmentBank(raw_bank[0])
    expected = vocgen.expected_voc(images)
    records = {r.segment_id: r for r in bank.records()}
    assert set(records) == set(expected)
    for sid, obj in expected.items():
        r = records[sid]
        assert r.class_name == obj.name
        assert r.object_index == obj.index
        assert r.area == obj.area  # instance pixels, the void band excluded
        assert r.box == obj.box  # the tight box of the instance mask, not the XML box
        assert (r.height, r.width) == (obj.box[3] - obj.box[1], obj.box[2] - obj.box[0])
        assert r.source == "voc2012" and r.split == ""
    # the hand-made cases
    assert "voc2012/2007_000001/0" in records  # the cat is kept ...
    for i in (1, 2, 3):  # ... the person, the difficult dog and the truncated car are not
        assert f"voc2012/2007_000001/{i}" not in records
    assert {"voc2012/2007_000002/0", "voc2012/2007_000002/1"} <= set(records)  # overlapping
    assert records["voc2012/2007_000003/0"].x0 == 0  # on the left border
    assert records["voc2012/2007_000003/1"].x1 == 160  # on the right/bottom border
    assert not any(s.startswith("voc2012/2007_00000" + k) for s in records for k in "5678")


def test_masks_colours_and_void_band(devkit, raw_bank):
    root, _images, _ = devkit
    bank = SegmentBank(raw_bank[0])
    for i, r in enumerate(bank.records()):
        labels = _labels(root, r.image_id)
        x0, y0, x1, y1 = r.box
        inst = labels[y0:y1, x0:x1] == r.object_index + 1
        rgba = bank[i]
        assert np.array_equal(rgba[..., 3], np.where(inst, 255, 0))  # 255-band pixels excluded
        assert not (rgba[..., 3] > 0)[labels[y0:y1, x0:x1] == 255].any()
        rgb = _jpeg(root, r.image_id)[y0:y1, x0:x1].astype(int)
        assert np.array_equal(rgba[..., :3][inst], rgb[inst])  # object pixels are the photo's
        # transparent pixels hold the nearest object colour, not the background
        far = ~inst
        if far.any():
            _, (iy, ix) = ndimage.distance_transform_edt(~inst, return_indices=True)
            assert np.array_equal(rgba[..., :3][far], rgb[iy, ix][far])


def test_overlap_takes_the_png_not_the_xml_box(devkit, raw_bank):
    _root, images, _ = devkit
    sheep = next(o for im in images if im.image_id == "2007_000002" for o in im.objects)
    bank = SegmentBank(raw_bank[0])
    r = next(r for r in bank.records() if r.segment_id == "voc2012/2007_000002/0")
    # the horse covers half of the sheep, so its area is what remains visible
    assert r.area == sheep.area < np.pi * 0.3 * 120 * 0.3 * 120


def test_soft_border_and_half_scale(devkit, tmp_path):
    root, _images, _ = devkit
    extract_voc(root, tmp_path / "soft", VocRules(scale=1.0), workers=1)
    bank = SegmentBank(tmp_path / "soft")
    for i in range(len(bank)):
        a = bank[i][..., 3]
        assert set(np.unique(a).tolist()) <= {0, 192, 255}
        inside = a > 0
        depth = ndimage.distance_transform_edt(np.pad(inside, 1))[1:-1, 1:-1]
        assert (depth[a == 192] <= 5).all()  # the band is about 4 px deep
        assert (depth[a == 255] >= 4).all()
        if inside.sum() > 400:
            assert (a == 192).any()
    extract_voc(root, tmp_path / "half", workers=1)  # the paper's defaults
    half = SegmentBank(tmp_path / "half")
    assert len(half) == len(bank)
    for i in range(len(half)):
        r, full = half.record(i), bank.record(i)
        assert r.segment_id == full.segment_id and r.area == full.area
        assert (r.height, r.width) == (
            max(int(np.floor(full.height * 0.5 + 0.5)), 1),
            max(int(np.floor(full.width * 0.5 + 0.5)), 1),
        )
        assert half[i].dtype == np.uint8 and half[i].shape == (r.height, r.width, 4)


def test_report_lists_corrupt_files(raw_bank):
    out, report = raw_bank
    problems = dict(report.problems)
    assert problems["SegmentationObject/2007_000006.png"].startswith("unreadable PNG")
    assert problems["JPEGImages/2007_000007.jpg"] == "missing file"
    assert problems["Annotations/2007_000008.xml"].startswith("malformed XML")
    assert len(problems) == 3
    data = json.loads((out / "report.json").read_text())
    assert data["problem_files"] == 3
    assert {p["file"] for p in data["problems"]} == set(problems)
    assert data["segments"] == len(SegmentBank(out))
    skipped = data["skipped_objects"]
    assert skipped["excluded class (person)"] >= 1
    assert skipped["difficult"] >= 1 and skipped["truncated"] >= 1
    assert skipped["smaller than min_area"] >= 1  # the bottle of 2007_000003
    assert skipped["no pixels in SegmentationObject"] >= 1  # the chair of 2007_000004
    assert skipped["image not segmented"] >= 4  # 2007_000005 and the three extra files


@pytest.mark.parametrize(
    "rules, kwargs",
    [
        (VocRules(include_truncated=True), {"include_truncated": True}),
        (VocRules(include_difficult=True), {"include_difficult": True}),
        (VocRules(exclude_classes=()), {"exclude": ()}),
        (VocRules(keep_classes=("cat", "dog")), {"keep": ("cat", "dog")}),
        (VocRules(min_area=1500), {"min_area": 1500}),
        (VocRules(min_area=1, scale=1.0, border=0), {"min_area": 1}),  # nothing lost to scaling
    ],
)
def test_each_rule_has_an_option(devkit, tmp_path, rules, kwargs):
    root, images, _ = devkit
    extract_voc(root, tmp_path / "b", rules, workers=1)
    got = {r.segment_id for r in SegmentBank(tmp_path / "b").records()}
    assert got == set(vocgen.expected_voc(images, **kwargs))


def test_rules_validate():
    with pytest.raises(ValueError, match="unknown VOC class"):
        VocRules(keep_classes=("cta",))
    with pytest.raises(ValueError, match="min_area"):
        VocRules(min_area=0)
    with pytest.raises(ValueError, match="scale"):
        VocRules(scale=0)
    with pytest.raises(ValueError, match="border"):
        VocRules(border=-1)


def test_roots_and_tar_give_identical_manifests(devkit, raw_bank, tmp_path):
    root, _, tar = devkit
    reference = (raw_bank[0] / "manifest.csv").read_bytes()
    pixels = (raw_bank[0] / "pixels.npy").read_bytes()
    sources = (root, root / "VOCdevkit", root / "VOCdevkit" / "VOC2012", tar, root)
    for i, src in enumerate(sources):
        out = tmp_path / ("again" if i == len(sources) - 1 else f"b{i}")
        for _ in range(2 if out.name == "again" else 1):  # the re-run replaces the bank
            extract_voc(src, out, RAW, workers=2 if i % 2 else 1)
        assert (out / "manifest.csv").read_bytes() == reference
        assert (out / "pixels.npy").read_bytes() == pixels


def test_devkit_reading(devkit, tmp_path):
    root, _, tar = devkit
    d, t = open_devkit(root), open_devkit(tar)
    assert d.annotation_ids() == t.annotation_ids()
    rel = "JPEGImages/2007_000001.jpg"
    assert d.read(rel) == t.read(rel)
    with pytest.raises(FileNotFoundError):
        t.read("JPEGImages/2007_000007.jpg")
    with pytest.raises(ValueError, match="no VOC devkit"):
        open_devkit(tmp_path)
    with pytest.raises(FileNotFoundError):
        open_devkit(tmp_path / "missing")
    (tmp_path / "junk.tar").write_bytes(b"not a tar at all" * 100)
    with pytest.raises(ValueError, match="tar"):
        open_devkit(tmp_path / "junk.tar")


def test_annotation_parsing():
    xml = b"""<annotation><segmented>1</segmented>
      <object><name>person</name><truncated>1</truncated>
        <part><name>head</name></part></object>
      <object><name>dog</name><difficult>1</difficult></object>
      <object><name>cat</name></object></annotation>"""
    ann = parse_annotation(xml, "x")
    assert ann.segmented
    assert [(o.index, o.name, o.difficult, o.truncated) for o in ann.objects] == [
        (0, "person", False, True),
        (1, "dog", True, False),
        (2, "cat", False, False),
    ]
    with pytest.raises(AnnotationError, match="malformed"):
        parse_annotation(b"<annotation><object>", "x")
    with pytest.raises(AnnotationError, match="name"):
        parse_annotation(b"<annotation><object></object></annotation>", "x")


def test_cli_extract_strict_and_exit_codes(devkit, tmp_path, capsys):
    root, images, _ = devkit
    out = tmp_path / "bank"
    assert main(["bank", "from-voc", str(root), "--out", str(out), "--workers", "1"]) == 0
    captured = capsys.readouterr()
    assert "3 file(s) skipped" in captured.err
    assert "JPEGImages/2007_000007.jpg: missing file" in captured.err
    assert "segments" in captured.out
    before = (out / "manifest.csv").read_bytes()
    # --strict fails, and leaves the existing bank as it was
    code = main(["bank", "from-voc", str(root), "--out", str(out), "--workers", "1", "--strict",
                 "--min-area", "1"])  # fmt: skip
    assert code == 1
    assert "--strict" in capsys.readouterr().err
    assert (out / "manifest.csv").read_bytes() == before
    with pytest.raises(BuildError):
        extract_voc(root, tmp_path / "strict", strict=True, workers=1)
    assert not (tmp_path / "strict").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".strict")]
    # options reach the rules
    code = main(["bank", "from-voc", str(root), "--out", str(tmp_path / "o"), "--workers", "1",
                 "--exclude-classes", "--keep-classes", "person", "cat", "--min-area", "1",
                 "--include-truncated", "--include-difficult", "--scale", "1",
                 "--border", "0"])  # fmt: skip
    assert code == 0
    got = {r.segment_id for r in SegmentBank(tmp_path / "o").records()}
    assert got == set(
        vocgen.expected_voc(
            images,
            exclude=(),
            keep=("cat", "person"),
            min_area=1,
            include_truncated=True,
            include_difficult=True,
        )
    )
    assert main(["bank", "from-voc", str(root), "--out", str(tmp_path / "e"),
                 "--keep-classes", "cta"]) == 2  # fmt: skip
    assert "unknown VOC class" in capsys.readouterr().err


def test_out_must_be_a_bank_or_new(devkit, tmp_path):
    root, _, _ = devkit
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("precious")
    with pytest.raises(ValueError, match="not a segment bank"):
        extract_voc(root, tmp_path / "mine", workers=1)
    assert (tmp_path / "mine" / "thesis.tex").read_text() == "precious"


_SLOW_EXTRACT = textwrap.dedent(
    """
    import sys, time
    import occluders.voc.extract as ex
    from occluders.cli import main
    work = ex.extract_image
    def slow(*args):
        time.sleep(0.05)
        return work(*args)
    ex.extract_image = slow
    sys.exit(main(["bank", "from-voc", sys.argv[1], "--out", sys.argv[2], "--workers", "1",
                   "--no-progress"]))
    """
)


def _kill_midway(root: Path, out: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_EXTRACT, str(root), str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:  # wait until pixels are being written
            parts = list(out.parent.glob(f".{out.name}.partial-*/pixels.npy"))
            if parts and parts[0].stat().st_size > 128 + 4000:
                break
            assert proc.poll() is None, "the extraction finished before it could be killed"
            time.sleep(0.01)
        else:
            raise AssertionError("the extraction never started writing")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()


def test_killed_extraction_leaves_old_bank_or_none(devkit, tmp_path):
    root, _, _ = devkit
    out = tmp_path / "bank"
    _kill_midway(root, out)
    with pytest.raises(BankError, match="no segment bank"):
        SegmentBank(out)
    partial = next(tmp_path.glob(".bank.partial-*"))
    with pytest.raises(BankError, match="leftover of an interrupted build"):
        SegmentBank(partial)  # the half-written build does not open either
    extract_voc(root, out, RAW, workers=1)  # a later run cleans up the dead run's leftovers
    assert not partial.exists()
    before = (out / "manifest.csv").read_bytes()
    _kill_midway(root, out)
    assert (out / "manifest.csv").read_bytes() == before
    assert len(SegmentBank(out)) == before.count(b"\n") - 1


def test_truncated_tar(devkit, tmp_path):
    _, _, tar = devkit
    data = tar.read_bytes()
    cut = tmp_path / "cut.tar"
    cut.write_bytes(data[: int(len(data) * 0.9)])
    try:
        report = extract_voc(cut, tmp_path / "b", RAW, workers=1)
    except ValueError as e:  # the member index itself cannot be read
        assert "tar" in str(e)
    else:  # or the files past the cut are reported
        assert report.problems


def test_progress_bar(devkit, tmp_path, capsys):
    root, _, _ = devkit
    extract_voc(root, tmp_path / "b", RAW, workers=1, progress=True)
    err = capsys.readouterr().err
    assert "extracting voc2012" in err and "img" in err


def test_source_name_from_folder_tar_or_own_devkit(devkit, tmp_path):
    from occluders.voc import Devkit
    from occluders.voc.extract import _source_name

    root, _, tar = devkit
    assert _source_name(open_devkit(root)) == "voc2012"
    assert _source_name(open_devkit(tar)) == "voc2012"
    (tmp_path / "VOC2007" / "Annotations").mkdir(parents=True)
    assert _source_name(open_devkit(tmp_path / "VOC2007")) == "voc2007"

    class InMemory(Devkit):
        description = "in memory"

        def annotation_ids(self):
            return []

        def read(self, relpath):
            raise FileNotFoundError(relpath)

    assert _source_name(InMemory()) == "voc2012"
