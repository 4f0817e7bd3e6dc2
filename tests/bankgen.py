"""One generator of corrupt segment banks: a small valid bank, and many ways to break it.

Each corruption is ``(name, file, where, mutate)``: ``mutate(path)`` breaks the bank at ``path``
in place; opening it must raise ``BankError`` naming ``file`` (and, where ``where`` is given, the
manifest row and column).
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from occluders.bank import COLUMNS, BankWriter

Mutate = Callable[[Path], None]
SIZES = [(12, 9), (7, 15), (20, 20), (9, 11)]


def disk(h: int, w: int, colour: tuple[int, int, int]) -> np.ndarray:
    """An RGBA ellipse filling an h x w box."""
    yy, xx = np.mgrid[:h, :w]
    inside = ((yy + 0.5 - h / 2) / (h / 2)) ** 2 + ((xx + 0.5 - w / 2) / (w / 2)) ** 2 <= 1
    rgba = np.zeros((h, w, 4), np.uint8)
    rgba[..., :3] = colour
    rgba[..., 3] = np.where(inside, 255, 0)
    return rgba


def write_bank(path: Path, tag: int = 0, sizes=SIZES) -> list[np.ndarray]:
    """Write a bank whose segments' colour is ``tag``; return the stored arrays."""
    arrays = []
    with BankWriter(path, "test", {"tag": tag}) as w:
        for k, (h, w_) in enumerate(sizes):
            rgba = disk(h, w_, (tag % 256, k, 255 - tag % 256))
            w.add(
                segment_id=f"test/{tag}/{k}",
                image_id=f"img{k // 2}",
                object_index=k,
                class_name=f"class{tag}",
                box=(3, 4, 3 + w_, 4 + h),
                area=int((rgba[..., 3] > 0).sum()),
                rgba=rgba,
            )
            arrays.append(rgba)
        w.commit({"tag": tag})
    return arrays


# ---------------------------------------------------------------------------------------------
# editing helpers


def _rows(path: Path) -> list[list[str]]:
    return list(csv.reader(io.StringIO((path / "manifest.csv").read_text(), newline="")))


def _write_rows(path: Path, rows: list[list[str]]) -> None:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    (path / "manifest.csv").write_text(buf.getvalue())


def set_cell(row: int, column: str, value: str) -> Mutate:
    def mutate(path: Path) -> None:
        rows = _rows(path)
        rows[row + 1][COLUMNS.index(column)] = value
        _write_rows(path, rows)

    return mutate


def edit_rows(fn: Callable[[list[list[str]]], None]) -> Mutate:
    def mutate(path: Path) -> None:
        rows = _rows(path)
        fn(rows)
        _write_rows(path, rows)

    return mutate


def set_meta(**changes) -> Mutate:
    def mutate(path: Path) -> None:
        meta = json.loads((path / "bank.json").read_text())
        for k, v in changes.items():
            if v is _DELETE:
                meta.pop(k, None)
            else:
                meta[k] = v
        (path / "bank.json").write_text(json.dumps(meta))

    return mutate


_DELETE = object()


def write_file(name: str, data: bytes) -> Mutate:
    def mutate(path: Path) -> None:
        (path / name).write_bytes(data)

    return mutate


def remove(name: str) -> Mutate:
    return lambda path: (path / name).unlink()


def make_dir(name: str) -> Mutate:
    def mutate(path: Path) -> None:
        (path / name).unlink()
        (path / name).mkdir()

    return mutate


def make_fifo(name: str) -> Mutate:
    def mutate(path: Path) -> None:
        (path / name).unlink()
        os.mkfifo(path / name)

    return mutate


def patch_pixels(pos: int, data: bytes) -> Mutate:
    def mutate(path: Path) -> None:
        raw = bytearray((path / "pixels.npy").read_bytes())
        raw[pos : pos + len(data)] = data
        (path / "pixels.npy").write_bytes(bytes(raw))

    return mutate


def flip_byte(pos: int) -> Mutate:
    def mutate(path: Path) -> None:
        raw = bytearray((path / "pixels.npy").read_bytes())
        raw[pos] ^= 0x5A
        (path / "pixels.npy").write_bytes(bytes(raw))

    return mutate


def resize_pixels(delta: int) -> Mutate:
    def mutate(path: Path) -> None:
        raw = (path / "pixels.npy").read_bytes()
        (path / "pixels.npy").write_bytes(raw[:delta] if delta < 0 else raw + b"\0" * delta)

    return mutate


def replace_header(text: str) -> Mutate:
    def mutate(path: Path) -> None:
        raw = (path / "pixels.npy").read_bytes()
        body = text.ljust(117) + "\n"
        head = b"\x93NUMPY\x01\x00" + len(body).to_bytes(2, "little") + body.encode("latin1")
        (path / "pixels.npy").write_bytes(head + raw[128:])

    return mutate


def _npz(path: Path) -> None:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("pixels.npy", (path / "pixels.npy").read_bytes())
    (path / "pixels.npy").write_bytes(buf.getvalue())


def _empty_bank_declaring(nbytes: int) -> Mutate:
    def mutate(path: Path) -> None:
        rows = _rows(path)
        _write_rows(path, rows[:1])
        meta = json.loads((path / "bank.json").read_text())
        meta.update(count=0, nbytes=0)
        (path / "bank.json").write_text(json.dumps(meta))
        replace_header(
            f"{{'descr': '|u1', 'fortran_order': False, 'shape': ({nbytes},), }}"
            f" # build {meta['build']}"
        )(path)
        (path / "pixels.npy").write_bytes((path / "pixels.npy").read_bytes()[:128])

    return mutate


# ---------------------------------------------------------------------------------------------
# the corruptions

INT_COLUMNS = (
    "object_index", "x0", "y0", "x1", "y1", "height", "width", "area", "offset", "opaque",
    "anchor_x", "anchor_y",
)  # fmt: skip
BAD_INTS = ("99999999999999999999", str(2**64 + 7), "-5", "1.5", "", "abc", "1e3", " 7", "0x10")
BAD_FLOATS = ("nan", "inf", "-inf", "1e308", "1e400", "-1", "0", "0.5", "99999", "abc", "")


def corruptions() -> Iterator[tuple[str, str, tuple[int, str] | None, Mutate]]:
    """Yield ``(name, file, (row, column) or None, mutate)`` for every corruption."""
    m, b, p = "manifest.csv", "bank.json", "pixels.npy"
    for col in INT_COLUMNS:
        for v in BAD_INTS:
            if col == "object_index" and v == "-5":
                v = "-2"
            yield f"{col}={v!r}", m, (1, col), set_cell(1, col, v)
    for v in BAD_FLOATS:
        yield f"inradius={v!r}", m, (2, "inradius"), set_cell(2, "inradius", v)
    geometry = [
        ("width overflows", "width", str(22 + 2**58)),
        ("height overflows", "height", str(2**62)),
        ("height 0", "height", "0"),
        ("width 0", "width", "0"),
        ("width too large", "width", str(2**21)),
        ("anchor_x outside", "anchor_x", "9"),
        ("anchor_y outside", "anchor_y", "12"),
        ("opaque 0", "opaque", "0"),
        ("opaque over h*w", "opaque", "109"),
        ("x1 <= x0", "x1", "3"),
        ("y1 <= y0", "y1", "4"),
        ("area 0", "area", "0"),
        ("offset past the end", "offset", str(10**9)),
        ("offset -1", "offset", "-1"),
        ("object_index -2", "object_index", "-2"),
        ("empty segment_id", "segment_id", ""),
        ("empty class_name", "class_name", ""),
        ("empty source", "source", ""),
        ("empty image_id", "image_id", ""),
        ("split val", "split", "val"),
        ("split TRAIN", "split", "TRAIN"),
    ]
    for name, col, v in geometry:
        yield name, m, (0, col), set_cell(0, col, v)
    yield "offset overlaps", m, None, set_cell(1, "offset", "0")
    yield "duplicate segment_id", m, (2, "segment_id"), set_cell(2, "segment_id", "test/0/0")

    def swap_offsets(rows):
        o = COLUMNS.index("offset")
        rows[1][o], rows[2][o] = rows[2][o], rows[1][o]

    yield "offsets swapped", m, None, edit_rows(swap_offsets)
    yield "extra row", m, None, edit_rows(lambda r: r.append(list(r[1])))
    yield "missing row", m, None, edit_rows(lambda r: r.pop())
    yield "extra field", m, None, edit_rows(lambda r: r[2].append("x"))
    yield "missing field", m, None, edit_rows(lambda r: r[2].pop())
    yield "missing column", m, None, edit_rows(lambda r: r[0].__setitem__(4, "label"))

    def repeat_column(rows):
        rows[0].append("x0")
        for row in rows[1:]:
            row.append("1")

    yield "repeated column", m, None, edit_rows(repeat_column)
    yield "only a header", m, None, edit_rows(lambda r: r.__delitem__(slice(1, None)))
    yield "field over 128 KiB", m, None, set_cell(0, "class_name", "c" * (1 << 18))
    yield "empty manifest", m, None, write_file(m, b"")
    yield "manifest not UTF-8", m, None, write_file(m, b"\xff\xfe" + b"segment_id\n" * 3)
    yield "unterminated quote", m, None, write_file(m, b'segment_id,"abc\n')
    yield "binary manifest", m, None, write_file(m, bytes(range(256)) * 4)
    yield "manifest missing", m, None, remove(m)
    yield "manifest is a directory", m, None, make_dir(m)
    yield "manifest is a FIFO", m, None, make_fifo(m)
    yield "meta missing", b, None, remove(b)
    yield "meta empty", b, None, write_file(b, b"")
    yield "meta not JSON", b, None, write_file(b, b"{format: bank}")
    yield "meta not UTF-8", b, None, write_file(b, b'{"format": "\xff"}')
    yield "meta deeply nested", b, None, write_file(b, b"[" * 200000 + b"]" * 200000)
    nested = b'{"a":' * 100000 + b"1" + b"}" * 100000
    yield "meta deeply nested object", b, None, write_file(b, nested)
    yield "meta a list", b, None, write_file(b, b"[1, 2]")
    yield "meta over 1 MiB", b, None, write_file(b, b" " * (2 << 20) + b"{}")
    yield "meta is a directory", b, None, make_dir(b)
    yield "meta is a FIFO", b, None, make_fifo(b)
    yield "format other", b, None, set_meta(format="something-else")
    yield "format missing", b, None, set_meta(format=_DELETE)
    yield "version 99", b, None, set_meta(version=99)
    yield "version string", b, None, set_meta(version="2")
    yield "version true", b, None, set_meta(version=True)
    yield "count -1", b, None, set_meta(count=-1)
    yield "count string", b, None, set_meta(count="4")
    yield "count true", b, None, set_meta(count=True)
    yield "count 2**70", b, None, set_meta(count=2**70)
    yield "count float", b, None, set_meta(count=4.0)
    yield "count wrong", b, None, set_meta(count=3)
    yield "count missing", b, None, set_meta(count=_DELETE)
    yield "nbytes wrong", b, None, set_meta(nbytes=100)
    yield "nbytes -1", b, None, set_meta(nbytes=-1)
    yield "nbytes huge", b, None, set_meta(nbytes=2**80)
    yield "build missing", b, None, set_meta(build=_DELETE)
    yield "build not hex", b, None, set_meta(build="z" * 32)
    yield "build other build", p, None, set_meta(build="0" * 32)
    yield "build a number", b, None, set_meta(build=12)
    yield "options a list", b, None, set_meta(options=[1])
    yield "source a number", b, None, set_meta(source=3)
    yield "pixels missing", p, None, remove(p)
    yield "pixels empty", p, None, write_file(p, b"")
    yield "pixels 10 bytes", p, None, write_file(p, b"\x93NUMPY\x01\x00\x76\x00")
    yield "pixels an npz", p, None, _npz
    yield "pixels is a directory", p, None, make_dir(p)
    yield "pixels is a FIFO", p, None, make_fifo(p)
    yield (
        "pixels is /dev/zero",
        p,
        None,
        lambda path: ((path / p).unlink(), (path / p).symlink_to("/dev/zero")),
    )
    for pos in (0, 1, 5, 6, 7, 8, 9, 10, 12, 20, 40, 55, 60, 126, 127):
        yield f"header byte {pos} flipped", p, None, flip_byte(pos)
    yield "pixels truncated by 1", p, None, resize_pixels(-1)
    yield (
        "pixels truncated to the header",
        p,
        None,
        resize_pixels(-sum(h * w * 4 for h, w in SIZES)),
    )
    yield "pixels extended", p, None, resize_pixels(7)
    d = "{'descr': %s, 'fortran_order': %s, 'shape': %s, }"
    yield "dtype <u2", p, None, replace_header(d % ("'<u2'", "False", "(2,)"))
    yield "dtype object", p, None, replace_header(d % ("'|O'", "False", "(2,)"))
    yield "2-D shape", p, None, replace_header(d % ("'|u1'", "False", "(2, 3)"))
    yield "fortran order", p, None, replace_header(d % ("'|u1'", "True", "(2,)"))
    yield "header code", p, None, replace_header("__import__('os').system('false')")
    yield "empty bank declaring 64 GiB", p, None, _empty_bank_declaring(64 << 30)
    yield "empty bank declaring 2**62", p, None, _empty_bank_declaring(2**62)


def copy_bank(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst
