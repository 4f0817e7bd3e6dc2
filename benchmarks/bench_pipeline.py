"""The share of occlusion in a top-down pose data pipeline, per kind, against CoarseDropout.

Each sample goes through the steps a top-down pose loader runs on the CPU: decode a JPEG photo
of about 1000 px (OpenCV, BGR to RGB), crop the person with a random affine (scale 0.75-1.25,
rotation +-30 degrees) to 256x256, a random horizontal flip and colour jitter (brightness,
contrast, saturation), the occlusion, and the conversion to normalised float32 (HWC to CHW).
One thread (OpenCV, BLAS and OpenMP). Every variant runs on the same photos, the passes of all
variants taken in turn (benchmarks/harness.py), and the occlusion step is also timed alone on the
same crops, so its share of the pipeline is measured in the same run.

    python benchmarks/bench_pipeline.py [--photos 64] [--repeats 5] [--bank BANK]

Occlusion follows the paper's training policy at p = 1 (every sample is occluded, a degree drawn
uniformly in [0, 0.7]); with the usual p = 0.5 its share is about half. ``--bank`` adds
``occ.Objects`` on a segment bank (see ``occluders bank from-voc``).
"""

from __future__ import annotations

import argparse
import math

import albumentations as A
import cv2
import harness  # noqa: F401 (first: pins threads before numpy and OpenCV load)
import numpy as np
from harness import BOX, SIDE, environment, load_average, time_interleaved
from skimage import data

import occluders as occ

PHOTO_SIDE = 1000
MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)


def make_photos(n: int, seed: int) -> list[tuple[bytes, tuple[float, float, float, float]]]:
    """JPEG photos (quality 90) of 1000 px on the longer side, each with a person box."""
    rng = np.random.default_rng(seed)
    sources = [data.astronaut(), data.coffee(), data.chelsea(), data.rocket()]
    photos = []
    for i in range(n):
        src = sources[i % len(sources)]
        h, w = src.shape[:2]
        f = PHOTO_SIDE / max(h, w) * rng.uniform(1.0, 1.1)
        big = cv2.resize(src, (round(w * f), round(h * f)), interpolation=cv2.INTER_CUBIC)
        y0 = int(rng.integers(0, big.shape[0] - round(PHOTO_SIDE * h / max(h, w)) + 1))
        x0 = int(rng.integers(0, big.shape[1] - round(PHOTO_SIDE * w / max(h, w)) + 1))
        big = big[
            y0 : y0 + round(PHOTO_SIDE * h / max(h, w)), x0 : x0 + round(PHOTO_SIDE * w / max(h, w))
        ]
        ok, jpeg = cv2.imencode(
            ".jpg", cv2.cvtColor(big, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90]
        )
        assert ok
        bh, bw = big.shape[:2]
        pw, ph = rng.uniform(0.3, 0.5) * bw, rng.uniform(0.6, 0.9) * bh
        px, py = rng.uniform(0, bw - pw), rng.uniform(0, bh - ph)
        photos.append((jpeg.tobytes(), (px, py, px + pw, py + ph)))
    return photos


def crop_matrix(box, rng: np.random.Generator) -> np.ndarray:
    """The affine map of a top-down crop: the box (random scale and rotation) onto BOX."""
    x0, y0, x1, y1 = box
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    side = max(x1 - x0, y1 - y0) * rng.uniform(0.75, 1.25)
    scale = (BOX[2] - BOX[0]) / side
    angle = rng.uniform(-30, 30)
    m = cv2.getRotationMatrix2D((cx, cy), angle, scale)
    m[:, 2] += (SIDE / 2 - cx, SIDE / 2 - cy)
    return m


def jitter(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random horizontal flip, then brightness, contrast and saturation jitter of 0.2."""
    if rng.random() < 0.5:
        image = cv2.flip(image, 1)
    contrast, brightness = rng.uniform(0.8, 1.2), rng.uniform(-0.2, 0.2) * 255
    image = cv2.convertScaleAbs(image, alpha=contrast, beta=brightness)
    grey = cv2.cvtColor(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)
    s = rng.uniform(0.8, 1.2)
    return cv2.addWeighted(image, s, grey, 1 - s, 0)


def to_float(image: np.ndarray) -> np.ndarray:
    """Normalised float32, channels first."""
    x = (image.astype(np.float32) * (1 / 255) - MEAN) / STD
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bank", default=None, help="segment bank for occ.Objects")
    args = parser.parse_args()
    photos = make_photos(args.photos, args.seed)
    policy = dict(degree=(0.0, 0.7), p=1.0)
    kinds: dict[str, object] = {
        "none": None,
        "A.CoarseDropout(num_holes_range=(1, 8))": A.CoarseDropout(num_holes_range=(1, 8), p=1.0),
        "occ.Circles": occ.RandomOcclusion(occ.Circles(), **policy),
        "occ.Rectangle": occ.RandomOcclusion(occ.Rectangle(), **policy),
        "occ.Rectangles": occ.RandomOcclusion(occ.Rectangles(), **policy),
        "occ.Bars": occ.RandomOcclusion(occ.Bars(), **policy),
        "occ.Mixture (the four)": occ.RandomOcclusion(
            occ.Mixture(list(occ.GEOMETRIC_KINDS)), **policy
        ),
    }
    if args.bank:
        kinds["occ.Objects"] = occ.RandomOcclusion(occ.Objects(args.bank), **policy)

    def occlude(kind, image, rng):
        if kind is None:
            return image
        if isinstance(kind, A.BasicTransform):
            return kind(image=image)["image"]
        return kind(image, BOX, rng=rng).image

    def decode(jpeg: bytes) -> np.ndarray:
        bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def pipeline(kind):
        rng = np.random.default_rng(args.seed)

        def run(sample, i):
            jpeg, box = sample
            crop = cv2.warpAffine(
                decode(jpeg), crop_matrix(box, rng), (SIDE, SIDE), flags=cv2.INTER_LINEAR
            )
            return to_float(occlude(kind, jitter(crop, rng), rng))

        return run

    def occlusion_only(kind):
        rng = np.random.default_rng(args.seed)
        return lambda crop, i: occlude(kind, crop, rng)

    for kind in kinds.values():
        if isinstance(kind, A.BasicTransform):
            kind.set_random_seed(args.seed)
    # The crops the occlusion step sees, for timing it alone.
    rng = np.random.default_rng(args.seed)
    crops = [
        jitter(cv2.warpAffine(decode(j), crop_matrix(b, rng), (SIDE, SIDE)), rng) for j, b in photos
    ]
    steps = {
        "decode": lambda s, i: decode(s[0]),
    }
    print(environment())
    print(f"# load average before: {load_average()}")
    samples = list(photos)
    full = time_interleaved({name: pipeline(k) for name, k in kinds.items()}, samples, args.repeats)
    alone = time_interleaved(
        {name: occlusion_only(k) for name, k in kinds.items() if k is not None}, crops, args.repeats
    )
    decode_rate, _ = time_interleaved(steps, samples, args.repeats)["decode"]
    print(f"# load average after: {load_average()}")
    h, w = cv2.imdecode(np.frombuffer(photos[0][0], np.uint8), cv2.IMREAD_COLOR).shape[:2]
    kib = np.mean([len(j) for j, _ in photos]) / 1024
    print(
        f"# {len(photos)} JPEG photos (first {w}x{h}, mean {kib:.0f} KiB), crops {SIDE}x{SIDE}, "
        f"degree U(0, 0.7) at p = 1, median of {args.repeats} passes, 1 thread"
    )
    print(f"# JPEG decode alone: {1e6 / decode_rate:,.0f} µs per photo")
    print()
    print("| occlusion | pipeline samples/s | pipeline µs/sample | occlusion µs | share |")
    print("|---|---:|---:|---:|---:|")
    for name in kinds:
        rate, _ = full[name]
        if name == "none":
            print(f"| {name} | {rate:,.0f} | {1e6 / rate:,.0f} | – | – |")
            continue
        us = 1e6 / alone[name][0]
        print(f"| {name} | {rate:,.0f} | {1e6 / rate:,.0f} | {us:,.0f} | {us / (1e6 / rate):.1%} |")
    assert math.isfinite(decode_rate)


if __name__ == "__main__":
    main()
