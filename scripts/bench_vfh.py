"""Benchmark perception.vfh: batched VFH per 1000-point segment, against a plain numpy baseline.

Usage: ``python scripts/bench_vfh.py [--segments 20] [--points 1000] [--repeats 15]``. Prints medians
and the ratio to the baseline (a vectorised float64 numpy VFH without PCL's exact rounding) measured
in the same run.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from perception.vfh import compute_vfh, compute_vfh_batch


def _numpy_vfh(pts: np.ndarray, nrm: np.ndarray, vp: np.ndarray) -> np.ndarray:
    """Baseline: the same VFH formulas vectorised in float64 numpy (no bit-exact PCL rounding)."""
    p = pts.astype(np.float64)
    n = nrm.astype(np.float64)
    c = p.mean(0)
    cn = n.mean(0)
    d = p - c
    f4 = np.linalg.norm(d, axis=1)
    ok = f4 > 0
    d, f4, p, n = d[ok], f4[ok], p[ok], n[ok]
    a1 = d @ cn / f4
    a2 = np.einsum("ij,ij->i", n, d) / f4
    swap = np.arccos(np.abs(a1)) > np.arccos(np.abs(a2))
    u = np.where(swap[:, None], n, cn)
    t = np.where(swap[:, None], cn, n)
    d = np.where(swap[:, None], -d, d)
    f3 = np.where(swap, -a2, a1)
    v = np.cross(d, u)
    vn = np.linalg.norm(v, axis=1)
    keep = vn > 0
    v = v[keep] / vn[keep, None]
    u, t, f3 = u[keep], t[keep], f3[keep]
    w = np.cross(u, v)
    f1 = np.arctan2(np.einsum("ij,ij->i", w, t), np.einsum("ij,ij->i", u, t))
    f2 = np.einsum("ij,ij->i", v, t)
    out = np.zeros(308)
    incr = 100.0 / (len(pts) - 1)
    for k, f in enumerate((f1, f2, f3)):
        idx = np.clip(np.floor(45 * (f + np.pi) / (2 * np.pi)).astype(int), 0, 44)
        out[45 * k:45 * (k + 1)] = np.bincount(idx, minlength=45) * incr
    e = np.append(vp - c, -1.0)
    e /= np.linalg.norm(e)
    alpha = (nrm.astype(np.float64) @ e[:3] + 1) * 0.5
    vidx = np.clip(np.floor(alpha * 128).astype(int), 0, 127)
    out[180:] = np.bincount(vidx, minlength=128) * 100.0 / len(pts)
    return out.astype(np.float32)


def _median_s(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up (JIT compile / cache load)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    """Time batch and single VFH on random segments and print medians and ratios."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--segments", type=int, default=20)
    ap.add_argument("--points", type=int, default=1000, help="points per segment")
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    m, k = args.segments, args.points
    centres = rng.uniform(-3, 3, (m, 3))
    pts = (np.repeat(centres, k, axis=0) + rng.normal(0, 0.2, (m * k, 3))).astype(np.float32)
    nrm = rng.normal(size=(m * k, 3))
    nrm = (nrm / np.linalg.norm(nrm, axis=1, keepdims=True)).astype(np.float32)
    labels = np.repeat(np.arange(m), k)
    labels = labels[rng.permutation(m * k)]  # segments interleaved, as in a real labelled cloud
    vp = np.zeros(3, np.float32)
    segs = [(pts[labels == s], nrm[labels == s]) for s in range(m)]

    t_base = _median_s(lambda: [_numpy_vfh(p, n, vp) for p, n in segs], args.repeats) / m
    t_single = _median_s(lambda: [compute_vfh(p, n, vp) for p, n in segs], args.repeats) / m
    t_batch = _median_s(lambda: compute_vfh_batch(pts, nrm, labels, vp), args.repeats) / m
    print(f"VFH, {m} segments x {k} points, median of {args.repeats} runs, per segment:")
    print(f"  baseline numpy (inexact) : {t_base * 1e3:8.3f} ms  (ratio 1.00)")
    print(f"  compute_vfh per segment  : {t_single * 1e3:8.3f} ms  (ratio {t_base / t_single:5.2f}x)")
    print(f"  compute_vfh_batch        : {t_batch * 1e3:8.3f} ms  (ratio {t_base / t_batch:5.2f}x)")
    print(f"  goal <= 1 ms per 1000-point segment: {'met' if t_batch * 1000 / k <= 1e-3 else 'NOT met'}")


if __name__ == "__main__":
    main()
