"""The segment bank format: writing, opening, validation, views, pickling and the split."""

from __future__ import annotations

import dataclasses
import json
import pickle
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from occluders.bank import (
    COLUMNS,
    BankError,
    BankWriter,
    CutOptions,
    SegmentBank,
    assign_split,
    cut_segment,
    format_counts,
    segment_geometry,
    split_bank,
)
from occluders.cli import main


def _disk_rgba(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    yy, xx = np.mgrid[:h, :w]
    inside = (yy - h / 2) ** 2 / (h / 2) ** 2 + (xx - w / 2) ** 2 / (w / 2) ** 2 <= 1
    rgba = np.zeros((h, w, 4), np.uint8)
    rgba[..., :3] = rng.integers(0, 256, 3, dtype=np.uint8)
    rgba[..., 3] = np.where(inside, 255, 0)
    return rgba


def write_bank(path: Path, specs, seed: int = 0) -> list[np.ndarray]:
    """specs: (image_id, class_name) per segment; returns the stored arrays."""
    rng = np.random.default_rng(seed)
    arrays = []
    with BankWriter(path, "test", {"seed": seed}) as w:
        for k, (image_id, cls) in enumerate(specs):
            rgba = _disk_rgba(rng, int(rng.integers(5, 30)), int(rng.integers(5, 30)))
            assert w.add(
                segment_id=f"test/{image_id}/{k}",
                image_id=image_id,
                object_index=k,
                class_name=cls,
                box=(1, 2, 1 + rgba.shape[1], 2 + rgba.shape[0]),
                area=int((rgba[..., 3] > 0).sum()),
                rgba=rgba,
            )
            arrays.append(rgba)
        w.commit({"note": "test"})
    return arrays


SPECS = [("a", "cat"), ("a", "dog"), ("b", "cat"), ("c", "bird"), ("d", "cat"), ("e", "dog")]


@pytest.fixture
def bank_path(tmp_path):
    path = tmp_path / "bank"
    arrays = write_bank(path, SPECS)
    return path, arrays


def test_roundtrip_and_indexing(bank_path):
    path, arrays = bank_path
    bank = SegmentBank(path)
    assert len(bank) == len(SPECS)
    for i, a in enumerate(arrays):
        assert np.array_equal(bank[i], a)
    assert np.array_equal(bank[-1], arrays[-1])
    for i, a in enumerate(arrays):  # the same pixels read without the map, as private copies
        assert np.array_equal(bank.read(i), a) and not np.shares_memory(bank.read(i), bank[i])
    order = [2, 0, 2, len(arrays) - 1]
    many = bank.read_many(order)  # in the given order, repeats allowed, private copies
    assert all(np.array_equal(m, arrays[j]) for m, j in zip(many, order, strict=True))
    assert not any(np.shares_memory(m, bank[j]) for m, j in zip(many, order, strict=True))
    cats = SegmentBank(path, classes="cat")  # view indices, not bank rows
    assert np.array_equal(cats.read_many([1])[0], arrays[2])
    assert cats.read_many([]) == []
    for bad in ([3], [-1]):
        with pytest.raises(IndexError, match="segment indices"):
            cats.read_many(bad)
    assert [x.shape for x in bank] == [a.shape for a in arrays]
    assert not bank[0].flags.writeable
    with pytest.raises(ValueError):
        bank[0][0, 0, 0] = 1
    with pytest.raises(IndexError):
        bank[len(SPECS)]
    with pytest.raises(TypeError):
        bank["0"]
    r = bank.record(1)
    assert (r.image_id, r.class_name, r.object_index, r.split) == ("a", "dog", 1, "")
    assert r.box == (1, 2, 1 + r.width, 2 + r.height)
    for f in dataclasses.fields(r):
        value = getattr(r, f.name)
        assert type(value) is {"str": str, "int": int, "float": float}[f.type], f.name
        assert value == bank.column(f.name)[1], f.name
    assert bank.class_names == ("bird", "cat", "dog")
    assert bank.counts() == {("bird", ""): 1, ("cat", ""): 3, ("dog", ""): 2}
    assert bank.meta["source"] == "test" and bank.meta["options"] == {"seed": 0}
    assert json.loads((path / "report.json").read_text()) == {"note": "test"}
    header = (path / "manifest.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == COLUMNS
    sub = bank[2:4]
    assert isinstance(sub, SegmentBank) and len(sub) == 2
    assert np.array_equal(sub[0], arrays[2])


def test_pixels_are_a_standard_npy(bank_path):
    path, arrays = bank_path
    flat = np.load(path / "pixels.npy")
    assert flat.dtype == np.uint8 and flat.ndim == 1
    assert flat.size == sum(a.size for a in arrays)
    assert np.array_equal(flat[: arrays[0].size].reshape(arrays[0].shape), arrays[0])


def test_filters(bank_path):
    path, arrays = bank_path
    bank = SegmentBank(path, classes="cat")
    assert len(bank) == 3 and bank.class_names == ("cat",)
    assert np.array_equal(bank[1], arrays[2])
    both = SegmentBank(path).filter(classes=["cat", "bird"])
    assert [r.class_name for r in both.records()] == ["cat", "cat", "bird", "cat"]
    with pytest.raises(ValueError, match="not in bank"):
        SegmentBank(path, classes=["unicorn"])
    with pytest.raises(ValueError, match="no train/test split"):
        SegmentBank(path, split="train")
    with pytest.raises(ValueError, match="split must be"):
        SegmentBank(path, split="val")
    assert np.array_equal(bank.column("object_index"), [0, 2, 4])
    with pytest.raises(ValueError, match="unknown column"):
        bank.column("nope")


def test_pickle_reopens_instead_of_copying(bank_path):
    path, arrays = bank_path
    bank = SegmentBank(path, classes="dog")
    data = pickle.dumps(bank)
    assert len(data) < 2000  # the path and the row numbers, not the pixels
    back = pickle.loads(data)
    assert len(back) == 2 and np.array_equal(back[1], arrays[5])


def test_writer_is_atomic(tmp_path):
    path = tmp_path / "bank"
    with pytest.raises(RuntimeError), BankWriter(path, "test") as w:
        w.add(
            segment_id="x",
            image_id="x",
            object_index=0,
            class_name="c",
            box=(0, 0, 5, 5),
            area=25,
            rgba=np.full((5, 5, 4), 255, np.uint8),
        )
        raise RuntimeError("interrupted")
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []
    write_bank(path, SPECS[:2])
    old = (path / "manifest.csv").read_bytes()
    with pytest.raises(RuntimeError), BankWriter(path, "test"):
        raise RuntimeError("interrupted")
    assert (path / "manifest.csv").read_bytes() == old  # the old bank is untouched
    write_bank(path, SPECS)  # a finished build replaces it
    assert len(SegmentBank(path)) == len(SPECS)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bank"]


def test_writer_rejects_bad_segments(tmp_path):
    with BankWriter(tmp_path / "b", "test") as w:
        kwargs = dict(image_id="i", object_index=0, class_name="c", box=(0, 0, 4, 4), area=1)
        with pytest.raises(ValueError, match="uint8"):
            w.add(segment_id="a", rgba=np.zeros((4, 4, 3), np.uint8), **kwargs)
        assert not w.add(segment_id="a", rgba=np.zeros((4, 4, 4), np.uint8), **kwargs)
        assert w.add(segment_id="b", rgba=np.full((4, 4, 4), 255, np.uint8), **kwargs)
        with pytest.raises(ValueError, match="duplicate"):
            w.add(segment_id="b", rgba=np.full((4, 4, 4), 255, np.uint8), **kwargs)
        w.commit()
    assert len(SegmentBank(tmp_path / "b")) == 1


def test_empty_bank_opens(tmp_path):
    with BankWriter(tmp_path / "e", "test") as w:
        w.commit()
    bank = SegmentBank(tmp_path / "e")
    assert len(bank) == 0 and list(bank) == [] and bank.counts() == {}


def _corrupt(path: Path, how: str) -> None:
    if how == "no meta":
        (path / "bank.json").unlink()
    elif how == "no pixels":
        (path / "pixels.npy").unlink()
    elif how == "short pixels":
        data = (path / "pixels.npy").read_bytes()
        (path / "pixels.npy").write_bytes(data[:-10])
    elif how == "extra row":
        with open(path / "manifest.csv", "a") as f:
            f.write(open(path / "manifest.csv").read().splitlines()[-1] + "\n")
    elif how == "bad int":
        text = (path / "manifest.csv").read_text().splitlines()
        cells = text[1].split(",")
        cells[COLUMNS.index("height")] = "tall"
        text[1] = ",".join(cells)
        (path / "manifest.csv").write_text("\n".join(text) + "\n")
    elif how == "bad size":
        text = (path / "manifest.csv").read_text().splitlines()
        cells = text[1].split(",")
        cells[COLUMNS.index("width")] = str(int(cells[COLUMNS.index("width")]) + 1)
        text[1] = ",".join(cells)
        (path / "manifest.csv").write_text("\n".join(text) + "\n")
    elif how == "bad split":
        text = (path / "manifest.csv").read_text().replace(",test,", ",val,")
        text = text.replace(",,0,", ",val,0,", 1)
        (path / "manifest.csv").write_text(text)
    elif how == "missing column":
        lines = (path / "manifest.csv").read_text().splitlines()
        lines[0] = lines[0].replace("class_name", "label")
        (path / "manifest.csv").write_text("\n".join(lines) + "\n")
    elif how == "version":
        meta = json.loads((path / "bank.json").read_text())
        meta["version"] = 99
        (path / "bank.json").write_text(json.dumps(meta))


@pytest.mark.parametrize(
    "how, message",
    [
        ("no meta", "bank.json is missing"),
        ("no pixels", "pixels.npy"),
        ("short pixels", "pixels.npy"),
        ("extra row", "rows"),
        ("bad int", "must be an integer"),
        ("bad size", "do not tile"),
        ("bad split", "split"),
        ("missing column", "class_name"),
        ("version", "version"),
    ],
)
def test_validation_on_open(bank_path, how, message):
    path, _ = bank_path
    _corrupt(path, how)
    with pytest.raises(BankError, match=message):
        SegmentBank(path)


def test_not_a_bank(tmp_path):
    with pytest.raises(BankError, match="not a directory"):
        SegmentBank(tmp_path / "nothing")
    with pytest.raises(BankError, match=r"bank\.json"):
        SegmentBank(tmp_path)


def test_cut_segment_crops_bleeds_softens_and_scales():
    rgb = np.zeros((60, 80, 3), np.uint8)
    rgb[...] = (0, 0, 255)  # blue background
    mask = np.zeros((60, 80), np.uint8)
    mask[10:40, 20:70] = 1
    rgb[10:40, 20:70] = (200, 50, 0)
    out, box = cut_segment(rgb, mask, CutOptions(scale=1.0, border=8, border_opacity=0.75))
    assert box == (20, 10, 70, 40) and out.shape == (30, 50, 4)
    a = out[..., 3]
    assert a[15, 25] == 255 and a[0, 25] == 192 and a[15, 0] == 192  # crop edges soften too
    assert set(np.unique(a).tolist()) == {192, 255}
    assert (a == 192).sum() < 0.5 * a.size and (a[4:-4, 4:-4] == 255).all()
    # a non-rectangular mask: transparent pixels get the nearest object colour, never blue
    mask[:] = 0
    mask[10:40, 20:30] = 1
    mask[30:40, 20:70] = 1
    out, box = cut_segment(rgb, mask, CutOptions(scale=1.0, border=0))
    assert (out[..., 3] == 0).any()
    assert (out[..., 2] == 0).all() and (out[..., 0] == 200).all()
    half, _ = cut_segment(rgb, mask, CutOptions(scale=0.5))
    assert half.shape == (15, 25, 4)
    assert (half[..., 2] == 0).all()  # no halo from the background after resizing
    assert cut_segment(rgb, np.zeros_like(mask), CutOptions()) is None
    with pytest.raises(ValueError):
        CutOptions(scale=-1)


def test_segment_geometry():
    a = np.zeros((20, 30), np.uint8)
    a[5:15, 3:27] = 255
    opaque, ax, ay, r = segment_geometry(a)
    assert opaque == 240
    assert a[ay, ax] == 255 and 4.5 <= r <= 5.5
    a[:] = 100  # opacity below 0.5 everywhere
    assert segment_geometry(a)[0] == 0


# -- split ---------------------------------------------------------------------------------------


def _split_rows(n_images: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    classes = ["cat"] * 5 + ["dog"] * 3 + ["cow"] * 2 + ["rare"]
    rows = []
    for i in range(n_images):
        for _ in range(int(rng.integers(1, 4))):
            rows.append(("voc2012", f"img{i:04d}", classes[int(rng.integers(len(classes)))]))
    return rows


def test_split_separates_images_and_stratifies():
    rows = _split_rows(600)
    src, ids, cls = zip(*rows, strict=True)
    split = assign_split(src, ids, cls, 0.2, seed=0)
    per_image: dict[str, set[str]] = {}
    for image_id, s in zip(ids, split, strict=True):
        per_image.setdefault(image_id, set()).add(s)
    assert all(len(v) == 1 for v in per_image.values())  # no image in both splits
    counts = Counter(zip(cls, split, strict=True))
    for c in ("cat", "dog", "cow", "rare"):
        total = counts[(c, "train")] + counts[(c, "test")]
        assert abs(counts[(c, "test")] / total - 0.2) < 0.06, c
    assert 0.18 < split.count("test") / len(split) < 0.22


def test_split_is_stable_and_order_independent():
    rows = _split_rows(300)
    src, ids, cls = zip(*rows, strict=True)
    split = dict(zip(range(len(rows)), assign_split(src, ids, cls, 0.2, 7), strict=True))
    order = np.random.default_rng(1).permutation(len(rows)).tolist()
    shuffled = assign_split(
        [src[i] for i in order], [ids[i] for i in order], [cls[i] for i in order], 0.2, 7
    )
    assert all(shuffled[k] == split[i] for k, i in enumerate(order))
    assert assign_split(src, ids, cls, 0.2, 7) == list(split.values())
    other = assign_split(src, ids, cls, 0.2, 8)
    assert other != list(split.values())  # the seed matters
    assert set(assign_split(src, ids, cls, 0.0, 0)) == {"train"}
    assert set(assign_split(src, ids, cls, 1.0, 0)) == {"test"}
    with pytest.raises(ValueError, match="test_fraction"):
        assign_split(src, ids, cls, 1.5, 0)
    with pytest.raises(TypeError, match="seed"):
        assign_split(src, ids, cls, 0.2, "0")


def test_split_bank_rewrites_only_the_manifest(tmp_path, capsys):
    path = tmp_path / "bank"
    specs = [(f"img{i // 2}", "cat" if i % 3 else "dog") for i in range(60)]
    write_bank(path, specs)
    pixels = (path / "pixels.npy").read_bytes()
    counts = split_bank(path, 0.25, seed=3)
    assert (path / "pixels.npy").read_bytes() == pixels
    train, test = SegmentBank(path, split="train"), SegmentBank(path, split="test")
    assert len(train) + len(test) == 60
    assert {r.image_id for r in train.records()}.isdisjoint(r.image_id for r in test.records())
    assert counts == SegmentBank(path).counts()
    manifest = (path / "manifest.csv").read_bytes()
    split_bank(path, 0.25, seed=3)
    assert (path / "manifest.csv").read_bytes() == manifest  # the same on a re-run
    assert main(["bank", "split", str(path), "--test-fraction", "0.25", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "train" in out and "test" in out and "cat" in out
    assert (path / "manifest.csv").read_bytes() == manifest
    assert main(["bank", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "60 segments" in out and "dog" in out
    assert SegmentBank(path, split="test", classes="dog").class_names == ("dog",)


def test_format_counts():
    text = format_counts({("cat", "train"): 3, ("cat", "test"): 1, ("dog", "train"): 2})
    lines = text.splitlines()
    assert lines[0].split() == ["class", "train", "test", "total"]
    assert lines[1].split() == ["cat", "3", "1", "4"]
    assert lines[-1].split() == ["total", "5", "1", "6"]


def test_a_border_wider_than_the_segment_softens_all_of_it_with_a_bounded_kernel(monkeypatch):
    # An erosion whose ellipse reaches past the array from every pixel leaves nothing, so any
    # larger border gives the same alpha: the kernel is never built larger than that.
    import cv2

    from occluders.bank import cut

    hard = np.zeros((20, 30), bool)
    hard[3:17, 4:26] = True
    widest = cut.soft_alpha(hard, 2 * 30 + 1, 0.75)
    assert set(np.unique(widest)) == {0, 192}
    sizes = []
    build = cv2.getStructuringElement

    def recording(shape, ksize):
        sizes.append(ksize)
        return build(shape, ksize)

    monkeypatch.setattr(cut.cv2, "getStructuringElement", recording)
    np.testing.assert_array_equal(cut.soft_alpha(hard, 100_000, 0.75), widest)
    assert sizes == [(61, 61)]
