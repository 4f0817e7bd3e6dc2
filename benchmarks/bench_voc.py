"""Segment banks and object occluders: extraction time, open time, worker memory, throughput.

Everything runs on generated data (no Pascal VOC download): ``tests/vocgen.py`` writes a devkit
of VOC 2012's segmented size (2,913 segmented images of 500x375 with 1-4 objects each, and
14,212 unsegmented annotation files), packs it as a tar too, and the benchmark measures

1. ``occluders bank from-voc`` on the folder (``--workers 1`` and ``--workers 2``) and on the tar;
2. opening the bank (``SegmentBank(path)``, median of 20 opens in one process);
3. the memory each torch DataLoader worker adds while occluding images with ``occ.Objects``
   (RSS growth, and anonymous memory from ``/proc/self/smaps_rollup``);
4. images/second, single-threaded, on 256x256 uint8 crops with a box of 80% of each side:
   ``occ.Objects`` at degree 0.3 (default tolerance 0.002, and 0.005, the contract's bound)
   against the paper's reference pasting (re-implemented from its
   description: 1-7 objects, size U(0.2, 1) x min(H, W) / 256 of the stored segment, centre
   uniform over the image, float alpha blend, truncation to uint8) and albumentations'
   CoarseDropout (1-8 holes), in the same run, their passes taken in turn; a plain OpenCV
   pasting of 1-7 segments without degree control (one ``cv2.resize`` and one uint8 OpenCV
   blend each, corner uniform in the image), the least a Python pasting built on OpenCV calls
   does; and ``occ.Objects`` on the numpy version of the kernels (installs without a C
   compiler);
5. where an ``occ.Objects`` occlusion spends its time (layout and reads, controller and renders,
   paste).

    python benchmarks/bench_voc.py [--work DIR] [--images 2913] [--skip-extract]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import vocgen
from harness import BOX, SIDE, load_average, make_images, time_interleaved, time_passes

import occluders as occ
from occluders.bank import SegmentBank
from occluders.kinds.objects import Objects


def timed(cmd: list[str]) -> float:
    """Wall time of a command in seconds (it must succeed)."""
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


# -- the paper's pasting, re-implemented from its description ---------------------------------


def _resize_by_factor(im: np.ndarray, factor: float) -> np.ndarray | None:
    h, w = im.shape[:2]
    size = (int(np.round(w * factor)), int(np.round(h * factor)))
    if size[0] < 1 or size[1] < 1:
        return None  # the original crashes here; its copies skip the occluder
    interp = cv2.INTER_LINEAR if factor > 1.0 else cv2.INTER_AREA
    return cv2.resize(im, size, interpolation=interp)


def _paste_over(src: np.ndarray, dst: np.ndarray, center: np.ndarray) -> None:
    h_dst, w_dst = dst.shape[:2]
    h_src, w_src = src.shape[:2]
    raw_start = np.round(center).astype(int) - np.array([w_src, h_src]) // 2
    raw_end = raw_start + np.array([w_src, h_src])
    start = np.clip(raw_start, 0, [w_dst, h_dst])
    end = np.clip(raw_end, 0, [w_dst, h_dst])
    region_dst = dst[start[1] : end[1], start[0] : end[0]]
    s0, s1 = start - raw_start, end - raw_start
    region_src = src[s0[1] : s1[1], s0[0] : s1[0]]
    alpha = region_src[..., 3:].astype(np.float32) / 255.0
    region_dst[...] = alpha * region_src[..., :3] + (1.0 - alpha) * region_dst  # truncates


def reference_occlude(im: np.ndarray, segments: list[np.ndarray], rng: np.random.Generator):
    """The paper's object pasting: 1-7 random segments, uniformly placed, alpha-blended."""
    result = im.copy()
    h, w = im.shape[:2]
    factor = min(w, h) / 256
    for _ in range(int(rng.integers(1, 8))):
        seg = segments[int(rng.integers(len(segments)))]
        seg = _resize_by_factor(seg, rng.uniform(0.2, 1.0) * factor)
        if seg is None:
            continue
        _paste_over(seg, result, rng.uniform([0, 0], [w, h]))
    return result


def _blend_u8(region: np.ndarray, rgba: np.ndarray) -> None:
    """``region = (rgb a + region (255 - a)) / 255`` in uint8, with OpenCV's arithmetic."""
    a3 = cv2.merge((rgba[..., 3], rgba[..., 3], rgba[..., 3]))
    total = cv2.add(
        cv2.multiply(rgba[..., :3], a3, dtype=cv2.CV_16U),
        cv2.multiply(region, cv2.bitwise_not(a3), dtype=cv2.CV_16U),
    )
    region[...] = cv2.convertScaleAbs(total, alpha=1.0 / 255.0)


def opencv_pasting(im, segments: list[np.ndarray], rng: np.random.Generator):
    """Plain OpenCV pasting of 1-7 segments: one resize and one uint8 blend each, no degree."""
    result = im.copy()
    h, w = im.shape[:2]
    factor = min(w, h) / 256
    for _ in range(int(rng.integers(1, 8))):
        seg = _resize_by_factor(segments[int(rng.integers(len(segments)))],
                                rng.uniform(0.2, 1.0) * factor)  # fmt: skip
        if seg is None:
            continue
        x, y = (int(v) for v in rng.integers(0, [w, h]))
        sh, sw = min(seg.shape[0], h - y), min(seg.shape[1], w - x)
        _blend_u8(result[y : y + sh, x : x + sw], seg[:sh, :sw])
    return result


# -- throughput --------------------------------------------------------------------------------


def throughput(bank_path: Path, n_images: int, repeats: int, degree: float) -> None:
    """Print the throughput table."""
    import albumentations as A

    cv2.setNumThreads(1)
    bank = SegmentBank(bank_path)
    segments = [np.array(s) for s in bank]  # the reference keeps a list of arrays in memory
    images = make_images(n_images, 0)
    coarse = A.CoarseDropout(num_holes_range=(1, 8), p=1.0)
    coarse.set_random_seed(0)
    ref_rng, plain_rng = np.random.default_rng(0), np.random.default_rng(0)

    def occluding(occluder: Objects):
        rng = np.random.default_rng(0)
        return lambda im, i: occluder(im, BOX, degree=degree, rng=rng).image

    ours = {
        f"occ.Objects(bank), degree {degree}": Objects(bank),
        # what the contract asks; the default is 0.002
        f"occ.Objects(bank, tolerance=0.005), degree {degree}": Objects(bank, tolerance=0.005),
    }
    fns = {
        "copy (floor)": lambda im, i: im.copy(),
        "A.CoarseDropout(num_holes_range=(1, 8))": lambda im, i: coarse(image=im)["image"],
        "paper's pasting (re-implemented)": lambda im, i: reference_occlude(im, segments, ref_rng),
        "plain OpenCV pasting: 1-7 resizes + uint8 blends, no degree": (
            lambda im, i: opencv_pasting(im, segments, plain_rng)
        ),
        **{name: occluding(occluder) for name, occluder in ours.items()},
    }
    rows = []
    for name, (rate, sd) in time_interleaved(fns, images, repeats).items():
        errors = None
        if name in ours:
            errors = np.array(
                [abs(ours[name](im, BOX, degree=degree, rng=i).degree - degree)
                 for i, im in enumerate(images)]
            )  # fmt: skip
        rows.append((name, rate, sd, errors))
    # What installs without a C compiler run: the same kernels in numpy (the same bits).
    import occluders.kinds._segment_kernels_numpy as numpy_kernels
    import occluders.kinds.objects as objects_module

    compiled, objects_module._kernels = objects_module._kernels, numpy_kernels
    try:
        rate, sd = time_passes(occluding(Objects(bank)), images, repeats)
    finally:
        objects_module._kernels = compiled
    rows.append((f"occ.Objects(bank) on the numpy kernels, degree {degree}", rate, sd, None))
    rate_of = {name: rate for name, rate, _, _ in rows}
    ref = rate_of["paper's pasting (re-implemented)"]
    cd = rate_of["A.CoarseDropout(num_holes_range=(1, 8))"]
    h, w, area = bank.column("height"), bank.column("width"), bank.column("area")
    print(
        f"# {len(images)} images {SIDE}x{SIDE} uint8, box {BOX}, median of {repeats} passes "
        f"(taken in turn, but for the numpy kernels' row after them), 1 thread; bank of "
        f"{len(bank)} segments, median stored size {np.median(h):.0f}x"
        f"{np.median(w):.0f} px, median object area {np.median(area):.0f} px of its source image"
    )
    print()
    print(
        "| transform | images/s | ± sd | × paper's pasting | × CoarseDropout "
        "| max abs(degree error) | share ≤ 0.005 |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, r, s, e in rows:
        err, share = ("–", "–") if e is None else (f"{e.max():.4f}", f"{np.mean(e <= 0.005):.1%}")
        print(f"| {name} | {r:,.0f} | {s:,.0f} | {r / ref:.2f} | {r / cd:.2f} | {err} | {share} |")


def breakdown(bank_path: Path, n_images: int, repeats: int, degree: float) -> None:
    """Print where an ``occ.Objects`` occlusion spends its time, in microseconds per image.

    Timers are put around the steps ``Objects._occlude`` calls: the layout (random draws and
    reading the segments; of it, the reads), the controller (``solve``; of it, the renders of
    the layout, each one compiled call) and the paste of all segments (one compiled call);
    "call" is the rest of ``objects(...)`` (validation, the copy of the image, the result).
    """
    import occluders.kinds.objects as objects_module

    objects = Objects(SegmentBank(bank_path))
    images = make_images(n_images, 0)
    clock = time.perf_counter
    parts = dict.fromkeys(("layout", "reads", "solve", "renders", "paste", "count"), 0.0)

    def timed(fn, key, count=False):
        def wrapper(*args, **kwargs):
            t = clock()
            out = fn(*args, **kwargs)
            parts[key] += clock() - t
            if count:
                parts["count"] += 1
            return out

        return wrapper

    drawer = objects_module._Drawer
    originals = (objects_module.solve, drawer.draw, drawer.paste)
    objects._layout = timed(objects._layout, "layout")
    objects.bank.read_many_at = timed(objects.bank.read_many_at, "reads")
    objects_module.solve = timed(originals[0], "solve")
    drawer.draw = timed(originals[1], "renders", count=True)
    drawer.paste = timed(originals[2], "paste")
    try:
        rng = np.random.default_rng(0)
        for im in images[:50]:
            objects(im, BOX, degree=degree, rng=rng)
        for k in parts:
            parts[k] = 0.0
        t = clock()
        for _ in range(repeats):
            for im in images:
                objects(im, BOX, degree=degree, rng=rng)
        total = (clock() - t) / (repeats * len(images)) * 1e6
    finally:
        objects_module.solve, drawer.draw, drawer.paste = originals
    per = {k: v / (repeats * len(images)) * 1e6 for k, v in parts.items()}
    renders = parts["count"] / (repeats * len(images))
    rest = total - per["layout"] - per["solve"] - per["paste"]
    print(
        f"occ.Objects at degree {degree}, microseconds per image (timers add a little): "
        f"total {total:.0f} = layout {per['layout']:.0f} (reads {per['reads']:.0f}) + solve "
        f"{per['solve']:.0f} (renders {per['renders']:.0f}) + paste {per['paste']:.0f} + call "
        f"{rest:.0f}; {renders:.2f} renders per image"
    )


# -- bank open time and worker memory -----------------------------------------------------------


def open_time(bank_path: Path) -> None:
    """Print the median time of opening the bank."""
    times = []
    for _ in range(20):
        t0 = time.perf_counter()
        bank = SegmentBank(bank_path)
        times.append(time.perf_counter() - t0)
    cold = timed(
        [sys.executable, "-c", f"import occluders.bank as b; b.SegmentBank({str(bank_path)!r})"]
    )
    print(
        f"open SegmentBank ({len(bank)} segments, {bank.nbytes / 2**20:.1f} MiB): median "
        f"{statistics.median(times) * 1e3:.1f} ms in-process; a fresh interpreter importing "
        f"occluders and opening it: {cold:.2f} s"
    )


def _memory() -> tuple[float, float]:
    """(RSS, anonymous) memory of this process in MiB, from /proc/self/smaps_rollup.

    Anonymous memory is what a process allocates or copies for itself (heap, copy-on-write
    copies); the rest of RSS is file pages, such as the bank's memory-mapped pixels, which the
    page cache holds once for every process.
    """
    rss = anon = 0.0
    with open("/proc/self/smaps_rollup") as f:
        for line in f:
            key, _, rest = line.partition(":")
            if key == "Rss":
                rss = int(rest.split()[0]) / 1024
            elif key == "Anonymous":
                anon = int(rest.split()[0]) / 1024
    return rss, anon


class _OccludedImages:
    """Occludes one image per index (or only copies it: the baseline); returns a checksum."""

    def __init__(self, objects: Objects | None, n: int) -> None:
        self.objects, self.n = objects, n
        self.image = make_images(1, 1)[0]

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> int:
        if self.objects is None:
            out = self.image.copy()
        else:
            out = self.objects(self.image, BOX, degree=0.3, rng=i).image
        return int(out[128, 128, 0])  # keep nothing: memory is what the worker itself holds


_START: dict[int, tuple[float, float]] = {}


def _worker_init(_) -> None:
    _START[os.getpid()] = _memory()


def _collate(batch):
    # Runs in the worker: its memory at its start and now.
    return (os.getpid(), _START.get(os.getpid()), _memory())


def _loader_growth(objects: Objects | None, workers: int, per_worker: int) -> list[tuple]:
    """Per worker: (RSS growth, anonymous growth) in MiB over ``per_worker`` images."""
    from torch.utils.data import DataLoader

    loader = DataLoader(
        _OccludedImages(objects, workers * per_worker),
        batch_size=1,
        num_workers=workers,
        worker_init_fn=_worker_init,
        collate_fn=_collate,
        multiprocessing_context="fork",
    )
    last = {}
    for pid, start, now in loader:
        last[pid] = (now[0] - start[0], now[1] - start[1])
    return list(last.values())


def worker_memory(bank_path: Path, workers: int, per_worker: int) -> None:
    """Print what each DataLoader worker adds while occluding images from the bank.

    Growth is measured inside each worker, from its start to after its last image: RSS, split
    into file pages (shared libraries' code the worker runs for the first time, any mapped bank
    pages; the page cache holds them once for all processes) and anonymous memory (what the
    worker allocates or copies for itself). A baseline loader whose dataset only copies the
    image is measured the same way.
    """
    import torch

    torch.set_num_threads(1)
    bank = SegmentBank(bank_path)
    objects = Objects(bank)
    base = _loader_growth(None, workers, per_worker)
    grow = _loader_growth(objects, workers, per_worker)
    print(
        f"DataLoader (fork), {workers} workers x {per_worker} images each, bank "
        f"{bank.nbytes / 2**20:.1f} MiB; growth per worker, mean over workers (MiB):"
    )
    for label, rows in (("baseline (copy only)", base), ("occ.Objects(bank)", grow)):
        rss = statistics.mean(r for r, _ in rows)
        anon = statistics.mean(a for _, a in rows)
        print(f"  {label}: RSS +{rss:.1f} = file pages (shared library code, bank) "
              f"+{rss - anon:.1f} and anonymous +{anon:.1f}")  # fmt: skip


# -- extraction -----------------------------------------------------------------------------------


def extraction(work: Path, n_images: int, skip: bool) -> Path:
    """Generate the devkit (once) and time the extraction; return the bank path."""
    root = work / "devkit"
    tar = work / "VOCtrainval_generated.tar"
    if not (root / "VOCdevkit").exists():
        t0 = time.perf_counter()
        vocgen.make_devkit(
            root,
            n_images,
            seed=0,
            size=(500, 375),
            special=False,
            unsegmented=14212 * n_images // 2913,
        )
        vocgen.make_tar(root, tar)
        print(f"generated the devkit in {time.perf_counter() - t0:.1f} s")
    bank = work / "bank"
    if skip and bank.exists():
        return bank
    exe = [sys.executable, "-m", "occluders.cli", "bank", "from-voc"]
    for label, src, w in (
        ("folder, --workers 2", root, 2),
        ("folder, --workers 1", root, 1),
        ("tar, --workers 2", tar, 2),
    ):
        out = work / f"bank_{w}" if "tar" not in label else work / "bank_tar"
        t = timed([*exe, str(src), "--out", str(out), "--workers", str(w), "--no-progress"])
        print(f"bank from-voc ({n_images} segmented images, {label}): {t:.1f} s")
        print(f"  load average after: {load_average()}")
    same = (work / "bank_2" / "manifest.csv").read_bytes() == (
        work / "bank_tar" / "manifest.csv"
    ).read_bytes()
    same &= (work / "bank_2" / "manifest.csv").read_bytes() == (
        work / "bank_1" / "manifest.csv"
    ).read_bytes()
    print(f"manifests identical across --workers 1, 2 and the tar: {same}")
    if bank.exists():
        import shutil

        shutil.rmtree(bank)
    os.rename(work / "bank_2", bank)
    return bank


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default=None, help="folder for the generated data (kept)")
    parser.add_argument("--images", type=int, default=2913)
    parser.add_argument("--throughput-images", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2, help="DataLoader workers")
    parser.add_argument("--skip-extract", action="store_true", help="reuse WORK/bank")
    args = parser.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="bench_voc_"))
    work.mkdir(parents=True, exist_ok=True)
    print(
        f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
        f"{platform.python_version()}, numpy {np.__version__}, OpenCV {cv2.__version__}, "
        f"occluders {occ.__version__}; load average at start {load_average()}"
    )
    bank = extraction(work, args.images, args.skip_extract)
    open_time(bank)
    worker_memory(bank, args.workers, 400)
    throughput(bank, args.throughput_images, args.repeats, 0.3)
    breakdown(bank, args.throughput_images, args.repeats, 0.3)
    print(f"# load average at end {load_average()}")


if __name__ == "__main__":
    main()
