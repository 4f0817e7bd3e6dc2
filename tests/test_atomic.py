"""Atomic writes: an interrupted write leaves the old file or none, never a partial one."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from occluders.atomic import atomic_path, write_image


def test_write_image_roundtrip(tmp_path):
    img = np.arange(60, dtype=np.uint8).reshape(4, 5, 3)
    path = write_image(tmp_path / "x.png", img)
    np.testing.assert_array_equal(np.asarray(Image.open(path)), img)
    write_image(tmp_path / "g.png", img[..., :1])
    assert np.asarray(Image.open(tmp_path / "g.png")).shape == (4, 5)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.png", "x.png"]


def test_interrupted_write_keeps_old_file(tmp_path):
    target = tmp_path / "out.png"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("interrupted")
    assert target.read_bytes() == b"old"
    assert list(tmp_path.iterdir()) == [target]


def test_interrupted_write_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt), atomic_path(tmp_path / "new.png") as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_permissions_like_a_new_file(tmp_path):
    import os
    import stat

    old = os.umask(0o027)
    try:
        write_image(tmp_path / "new.png", np.zeros((2, 2), np.uint8))
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "new.png").stat().st_mode) == 0o640
    (tmp_path / "kept.png").write_bytes(b"x")
    os.chmod(tmp_path / "kept.png", 0o604)
    write_image(tmp_path / "kept.png", np.zeros((2, 2), np.uint8))
    assert stat.S_IMODE((tmp_path / "kept.png").stat().st_mode) == 0o604


def test_write_image_errors(tmp_path):
    with pytest.raises(ValueError, match="cannot tell an image format"):
        write_image(tmp_path / "x.unknown", np.zeros((2, 2), np.uint8))
    with pytest.raises(ValueError, match="image must be uint8"):
        write_image(tmp_path / "x.png", np.zeros((2, 2), np.float32))
