"""Benchmark the segmenters on a synthetic 640x480 shelf frame: per-stage medians, Hz, overlap with
ground truth, and ratios to the baselines measured in the same run.

Usage: python scripts/bench_segmentation.py [--repeats 7] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from perception.segmentation import PlaneClusterSegmenter, RegionGrowingSegmenter, SupervoxelSegmenter
from perception.segmentation.synthetic import shelf_scene

THESIS_HZ = 0.402  # PCL pipeline of the thesis, best parameters (section 4.2)


def overlap(labels: np.ndarray, gt: np.ndarray) -> tuple[float, int, int]:
    """Share of ground-truth points in one-to-one matched (segment, object) pairs; boxes kept apart."""
    ok = gt >= 0
    m = ok & (labels >= 0)
    ua, ia = np.unique(labels[m], return_inverse=True)
    ub, ib = np.unique(gt[m], return_inverse=True)
    table = np.zeros((len(ua), len(ub)))
    np.add.at(table, (ia, ib), 1)
    r, c = linear_sum_assignment(-table)
    boxes = np.flatnonzero(ub >= 3)
    separated = 0
    for j in boxes:  # the box's main segment holds >= 50 % of the box and is >= 80 % box
        i = table[:, j].argmax()
        separated += table[i, j] >= 0.5 * table[:, j].sum() and table[i, j] >= 0.8 * table[i].sum()
    return float(table[r, c].sum() / ok.sum()), int(separated), len(boxes)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    pts, cols, gt = shelf_scene(np.random.default_rng(args.seed))
    print(f"frame: {int(np.isfinite(pts[:, 0]).sum())} points, {len(np.unique(gt[gt >= 0]))} objects")
    configs = {
        "supervoxel (thesis defaults)": SupervoxelSegmenter(),
        "supervoxel (single-camera transform)": SupervoxelSegmenter(use_single_camera_transform=True),
        "supervoxel (seed 0.25)": SupervoxelSegmenter(seed_resolution=0.25),
        "supervoxel (seed 0.25, rgb + equalization)": SupervoxelSegmenter(
            seed_resolution=0.25, rgb_color_space=True, adapt_lambda=False, equalization=True),
        "baseline plane+cluster": PlaneClusterSegmenter(rng=np.random.default_rng(args.seed)),
        "baseline region growing": RegionGrowingSegmenter(),
    }
    medians = {}
    for name, seg in configs.items():
        seg.segment(pts, cols)  # compile / warm up
        walls, cpus, stages = [], [], []
        for _ in range(args.repeats):
            w0, c0 = time.perf_counter(), time.process_time()
            labels = seg.segment(pts, cols)
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
            if isinstance(seg, SupervoxelSegmenter):
                stages.append(seg.last_timings)
        wall, cpu = float(np.median(walls)), float(np.median(cpus))
        medians[name] = wall
        ov, sep, nbox = overlap(labels, gt)
        print(f"\n{name}: median wall {wall * 1e3:.1f} ms ({1 / wall:.2f} Hz), cpu {cpu * 1e3:.1f} ms "
              f"({1 / cpu:.2f} Hz); overlap {ov:.3f}, boxes separated {sep}/{nbox}, "
              f"segments {len(np.unique(labels[labels >= 0]))}")
        if stages:
            for k in stages[0]:
                v = float(np.median([s[k] for s in stages]))
                print(f"    {k:<11} {v * 1e3:7.1f} ms  ({1 / v if v > 0 else float('inf'):8.1f} Hz)")
    base = medians["baseline plane+cluster"]
    print("\nratios (wall time / plane+cluster baseline, same run):")
    for name, t in medians.items():
        print(f"    {name:<45} {t / base:5.2f}x   {1 / t / THESIS_HZ:6.1f}x the thesis's {THESIS_HZ} Hz")


if __name__ == "__main__":
    main()
