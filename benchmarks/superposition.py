"""Superposition bandwidth: the room picture I(u) = sum_n u_n B_n as a fraction of memory bandwidth.

The sum reads every basis byte once, so it is memory-bound; the reference for the machine's
bandwidth is a plain numpy sum over the same bytes (``planes.sum(axis=1)``: one streaming
pass, no arithmetic to speak of). Printed, for a final-quality camera view (960 x 540) and
60 fixtures (373 MB of float32 bases), each as GB/s and as a ratio to that reference:

* ``pictures.compose_planes`` -- planar (3, N, H*W) storage, one GEMV per channel (ours);
* the interleaved (N, H, W, 3) einsum the demo used before (issue 19: 13 % of bandwidth);
* ``pictures.compose_many`` -- 16 frames per GEMM (the video), per frame.

Target (issue 19): ours at least half the reference bandwidth. Measured on a shared 2-core
machine, so read the ratios, not the absolute GB/s.

Run:  python benchmarks/superposition.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lightloop.pictures.bases import BasisStack, compose_many, compose_planes

TARGET_RATIO = 0.5


def best_of(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a preview-size view (480 x 270)")
    ap.add_argument("--fixtures", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args(argv)
    W, H = (480, 270) if a.quick else (960, 540)
    N = a.fixtures
    rng = np.random.default_rng(0)
    planes = rng.random((3, N, H, W), dtype=np.float32)
    basis = BasisStack("view", "bench", planes, [], 683.0, "cd/m^2")
    u = rng.random(3 * N).astype(np.float32)
    nbytes = planes.nbytes
    print(f"superposition of {N} fixture bases at {W} x {H}: {nbytes / 1e6:.0f} MB float32 read per picture")

    t_ref = best_of(lambda: planes.sum(axis=1), a.repeat)
    t_ours = best_of(lambda: compose_planes(basis, u), a.repeat)
    inter = np.ascontiguousarray(np.moveaxis(planes, 0, -1))  # (N, H, W, 3), the old layout
    un = u.reshape(N, 3)
    t_old = best_of(lambda: np.einsum("nk,nhwk->hwk", un, inter, optimize=True), max(2, a.repeat // 2))
    inter = None  # free the copy before the next measurement
    F = 16
    U = rng.random((F, 3 * N)).astype(np.float32)
    t_many = best_of(lambda: list(compose_many(basis, U, chunk=F)), max(2, a.repeat // 2)) / F

    def row(label, t):
        gbs = nbytes / t / 1e9
        print(f"  {label:<52s} {1e3 * t:8.1f} ms  {gbs:6.2f} GB/s  {t_ref / t:5.2f} x numpy sum")

    row("reference: planes.sum(axis=1) (plain numpy sum)", t_ref)
    row("ours: compose_planes (planar, GEMV per channel)", t_ours)
    row("before: einsum over interleaved (N, H, W, 3)", t_old)
    row(f"compose_many, {F} frames per GEMM (per frame)", t_many)
    ratio = t_ref / t_ours
    print(f"ours: {ratio:.2f} of the numpy-sum bandwidth (target >= {TARGET_RATIO}); "
          f"{t_old / t_ours:.1f}x the interleaved einsum")
    return 0 if ratio >= TARGET_RATIO else 1


if __name__ == "__main__":
    raise SystemExit(main())
