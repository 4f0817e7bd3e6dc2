"""Degree precision over random boxes and targets: the contract's sampling, with more draws.

Boxes of 64 to 320 pixels a side inside a 320x320 image, targets uniform in [lo, hi]; for each kind
the share of draws within 0.005 of the target, the 99th percentile and the largest error, and the
mean and largest number of rasterisations the controller used.

    python benchmarks/bench_precision.py [--draws 5000] [--lo 0.05] [--hi 0.7] [--tolerance 0.002]
"""

from __future__ import annotations

import argparse

import numpy as np

import occluders as occ
from occluders.core import control

SIDE = 320


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=5000)
    parser.add_argument("--lo", type=float, default=0.05)
    parser.add_argument("--hi", type=float, default=0.7)
    parser.add_argument("--tolerance", type=float, default=occ.DEFAULT_TOLERANCE)
    parser.add_argument("--seed", type=int, default=2018)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    cases = []
    for i in range(args.draws):
        bw, bh = rng.integers(64, SIDE, 2, endpoint=True)
        x0 = int(rng.integers(0, SIDE - bw, endpoint=True))
        y0 = int(rng.integers(0, SIDE - bh, endpoint=True))
        cases.append(
            ((x0, y0, x0 + int(bw), y0 + int(bh)), float(rng.uniform(args.lo, args.hi)), i)
        )
    image = np.full((SIDE, SIDE, 3), 127, np.uint8)

    evaluations = []
    solve = control.solve

    def counting(*a, **k):
        solution = solve(*a, **k)
        evaluations.append(solution.evaluations)
        return solution

    import occluders.core.occluder

    occluders.core.occluder.solve = counting  # count rasterisations without changing the result

    tol = args.tolerance
    kinds = [cls(tolerance=tol) for cls in (occ.Circles, occ.Rectangle, occ.Rectangles, occ.Bars)]
    print(
        f"# {args.draws} draws per kind, boxes 64..{SIDE} px a side, targets U({args.lo}, "
        f"{args.hi}), tolerance {tol:g}, seed {args.seed}"
    )
    print()
    print(
        "| kind | share ≤ 0.005 | share ≤ tolerance | p99 error | max error | "
        "rasterisations: mean | max |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for kind in [*kinds, occ.Mixture(kinds)]:
        evaluations.clear()
        errors = np.array(
            [abs(kind(image, box, degree=d, rng=s).degree - d) for box, d, s in cases]
        )
        within = np.mean(errors <= tol + 1e-12)
        print(
            f"| {kind.name} | {np.mean(errors <= 0.005):.2%} | {within:.2%} "
            f"| {np.quantile(errors, 0.99):.4f} | {errors.max():.4f} | "
            f"{np.mean(evaluations):.2f} | {max(evaluations)} |"
        )


if __name__ == "__main__":
    main()
