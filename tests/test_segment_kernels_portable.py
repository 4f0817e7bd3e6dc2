"""The other builds of the segment kernels give the installed build's bits.

Machines without AVX2 (and compilers other than GCC on x86-64) run the kernels' portable loops,
and installs without a C compiler their numpy version. This compiles the same source with
``-DOCC_PORTABLE``, and compares it and the numpy version with the installed module on random
segments, placements and canvases.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import shlex
import shutil
import subprocess
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from occluders.kinds import _segment_kernels as K
from occluders.kinds import _segment_kernels_numpy

SOURCE = Path(K.__file__).resolve().parent / "_segment_kernels.c"


@pytest.fixture(scope="module")
def portable(tmp_path_factory):
    cc = shlex.split(sysconfig.get_config_var("CC") or "cc")
    if shutil.which(cc[0]) is None or not SOURCE.exists():
        pytest.skip("no C compiler or no kernel source to build the portable variant")
    out = tmp_path_factory.mktemp("portable") / (
        "_segment_kernels" + sysconfig.get_config_var("EXT_SUFFIX")
    )
    include = sysconfig.get_paths()["include"]
    cmd = [*cc, "-O2", "-fwrapv", "-shared", "-fPIC", "-DOCC_PORTABLE", f"-I{include}"]
    subprocess.run([*cmd, str(SOURCE), "-o", str(out)], check=True)
    loader = importlib.machinery.ExtensionFileLoader("portable._segment_kernels", str(out))
    spec = importlib.util.spec_from_file_location(
        "portable._segment_kernels", str(out), loader=loader
    )
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def _case(rng):
    h, w = (int(v) for v in rng.integers(1, 60, 2))
    rgba = rng.integers(0, 256, (h, w, 4)).astype(np.uint8)
    rgba[..., 3] = np.where(rng.random((h, w)) < 0.3, 0, rgba[..., 3])  # transparent holes
    k = float(np.exp(rng.uniform(np.log(0.3), np.log(4.0))))
    angle = 0.0 if rng.random() < 0.7 else float(rng.uniform(-0.2, 0.2))
    ax, ay = float(rng.uniform(0, w)), float(rng.uniform(0, h))
    ky = k * float(rng.uniform(0.9, 1.1))
    cx, cy = float(rng.uniform(-20, 100)), float(rng.uniform(-20, 90))
    args = (ax, ay, k, ky, cx, cy, angle, bool(rng.random() < 0.5))
    return rgba, args


def test_numpy_version_gives_the_same_bits():
    _same_bits(_segment_kernels_numpy, 150)


def test_portable_build_gives_the_same_bits(portable):
    assert Path(portable.__file__) != Path(K.__file__)
    _same_bits(portable, 300)


def _same_bits(other, cases):
    """Compare ``other`` with the installed module on ``cases`` random cases."""
    rng = np.random.default_rng(0)
    for _ in range(cases):
        rgba, args = _case(rng)
        assert other.geometry(rgba, *args) == K.geometry(rgba, *args)
        base = (rng.random((70, 80)) < 0.2).astype(np.uint8)
        for mode in (0, 1):
            a, b = base.copy(), base.copy()
            assert other.cover(a, 5, 3, mode, rgba, *args) == K.cover(b, 5, 3, mode, rgba, *args)
            assert np.array_equal(a, b)
        image = rng.integers(0, 256, (80, 90, 3)).astype(np.uint8)
        bgr = bool(rng.random() < 0.5)
        a, b = image.copy(), image.copy()
        ma, mb = np.zeros((80, 90), np.uint8), np.zeros((80, 90), np.uint8)
        other.paste(a, ma, bgr, rgba, *args)
        K.paste(b, mb, bgr, rgba, *args)
        assert np.array_equal(a, b) and np.array_equal(ma, mb)
        alpha_a, alpha_b = np.empty((50, 60), np.uint8), np.empty((50, 60), np.uint8)
        rgb_a, rgb_b = np.empty((50, 60, 3), np.uint8), np.empty((50, 60, 3), np.uint8)
        other.sample(alpha_a, rgb_a, 10, 8, bgr, rgba, *args)
        K.sample(alpha_b, rgb_b, 10, 8, bgr, rgba, *args)
        assert np.array_equal(alpha_a, alpha_b) and np.array_equal(rgb_a, rgb_b)
        # a group of it at a scale that may reach its reduced levels
        seg = [(rgba, args[0], args[1], args[2], args[4], args[5], args[7])]
        scale = float(np.exp(rng.uniform(np.log(0.02), np.log(2.0))))
        a, b = base.copy(), base.copy()
        assert other.Group(seg).cover(a, 5, 3, 0, scale) == K.Group(seg).cover(b, 5, 3, 0, scale)
        assert np.array_equal(a, b)
        a, b = image.copy(), image.copy()
        other.Group(seg).paste(a, None, bgr, scale)
        K.Group(seg).paste(b, None, bgr, scale)
        assert np.array_equal(a, b)
        half_a = np.empty(((rgba.shape[0] + 1) // 2, (rgba.shape[1] + 1) // 2, 4), np.uint8)
        half_b = np.empty_like(half_a)
        other.halve(rgba, half_a)
        K.halve(rgba, half_b)
        assert np.array_equal(half_a, half_b)
