"""Benchmark the segmenters on 640x480 frames (a synthetic shelf frame, the noise-free env frame of
tests/data and the noisy reference frame of scripts/bench_perception.py): per-stage medians, Hz, overlap
with ground truth, and ratios to baselines measured in the same run.

Usage: NUMBA_NUM_THREADS=1 taskset -c 0 python scripts/bench_segmentation.py [--repeats 7] [--seed 0]
           [--baseline DIR] [--frames NAME ...] [--cache out/bench_reference_frame.npz]

The noisy frame is the reference experiment's stored frame (``lt_env.experiments.frames.reference_frame``: top
camera at its start pose, ``reset(seed=0)``, the env's default D435 depth noise on) cut at 4 m as in
bench_perception; it is rendered once and cached in ``--cache`` (needs the env to render).
``--frames`` picks frames by key: shelf, env, noisy (default all).

``--pcl-bin PATH``: PCL 1.13's ``SupervoxelClustering`` (``scripts/pcl/sv_time.cpp``, built against Debian's
libpcl-dev; PCL is not a dependency) is timed on each frame's cloud with the thesis's supervoxel parameters,
once before each of our timed runs of the configurations with those parameters (thesis defaults, seed 0.25),
and the speed-up over it is printed: PCL's time moves with the machine's load, so quote the ratio with the
times.

``--baseline DIR``: a copy of ``perception/segmentation`` (e.g. ``cp -r perception/segmentation
/tmp/seg_before``) whose ``SupervoxelSegmenter`` is timed in the same run, interleaved with the current
one, for a before/after comparison per stage (a copy that another script imported under another module
name carries numba caches that fail to load here: remove its ``__pycache__`` first). The copy's imports
within the folder are its own; those of the rest of ``perception`` (``perception.kernels``, ...) are the
current checkout's.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages, not an installed copy

from perception.evaluation import segmentation_metrics  # noqa: E402
from perception.pcd import write_pcd  # noqa: E402
from perception.pointcloud import PointCloud, from_rgbd  # noqa: E402
from perception.segmentation import (  # noqa: E402
    PlaneClusterSegmenter,
    RegionGrowingSegmenter,
    SupervoxelSegmenter,
    segmenter_preset,
)
from perception.segmentation.synthetic import shelf_scene  # noqa: E402

THESIS_HZ = 0.402  # PCL pipeline of the thesis, best parameters (section 4.2)
ENV_FRAME = Path(__file__).resolve().parents[1] / "tests" / "data" / "seg_env_frame.npz"
NOISY_MAX_DEPTH = 4.0  # m, the distance cutoff of bench_perception's pipeline config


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


def load_baseline(path: Path):
    """Import a copy of the segmentation package under another name (its imports within the folder are relative)."""
    init = path / "__init__.py"
    if not init.is_file():
        raise ValueError(f"--baseline {path}: no __init__.py (expected a copy of perception/segmentation)")
    spec = importlib.util.spec_from_file_location("seg_baseline", init, submodule_search_locations=[str(path)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["seg_baseline"] = module
    spec.loader.exec_module(module)
    return module


def frames(seed: int, which: list[str], cache: Path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(points, colours, ground truth) of the chosen frames, by display name."""
    out = {}
    if "shelf" in which:
        out["synthetic shelf"] = shelf_scene(np.random.default_rng(seed))
    if "env" in which and ENV_FRAME.is_file():
        f = np.load(ENV_FRAME)
        c = from_rgbd(f["rgb"], f["depth_mm"].astype(np.float64) / 1000.0, f["K"])
        out["env frame (LTWarehouse-v0, seed 0, no depth noise)"] = (
            c.points.astype(np.float32), c.colors, f["gt"][c.pixels[:, 1], c.pixels[:, 0]].astype(np.int64))
    if "noisy" in which:
        from lt_env.experiments.frames import reference_frame  # renders the frame once if the cache is missing

        f = reference_frame(cache)
        c = from_rgbd(f["rgb"], f["depth"], f["K"], max_depth=NOISY_MAX_DEPTH)
        out[f"noisy reference frame (D435 depth noise, <= {NOISY_MAX_DEPTH:g} m)"] = (
            c.points.astype(np.float32), c.colors,
            f["instances"][c.pixels[:, 1], c.pixels[:, 0]].astype(np.int64))
    return out


def pcl_cloud_file(pts: np.ndarray, cols: np.ndarray, folder: Path) -> Path:
    """The frame's finite points as a PCD for PCL (which skips non-finite points itself)."""
    ok = np.isfinite(pts).all(axis=1)
    c = np.asarray(cols)[ok]
    if c.dtype != np.uint8:
        c = np.clip(np.rint(c * 255.0 if c.max(initial=0) <= 1 else c), 0, 255).astype(np.uint8)
    path = folder / f"frame_{len(list(folder.iterdir()))}.pcd"
    write_pcd(path, PointCloud(pts[ok].astype(np.float64), c, np.zeros((int(ok.sum()), 2), np.int32)))
    return path


def pcl_supervoxel_run(runs: list, pcl_bin: Path, pcd: Path, seed_resolution: float) -> None:
    """One timed PCL SupervoxelClustering run: (ms, supervoxels) appended to ``runs``."""
    cmd = [str(pcl_bin), str(pcd), repr(float(seed_resolution)), "1"]
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({run.returncode}): {run.stderr.strip()}")
    ms, n = run.stdout.split()[:2]
    runs.append((float(ms), int(n)))


def time_segmenters(segs: dict[str, object], pts, cols, repeats: int, before_each=None):
    """Interleaved timing: per segmenter the median wall / cpu time, stage medians and the labels;
    ``before_each()`` (if given) runs before each repeat, e.g. a baseline timed in the same run."""
    labels = {name: seg.segment(pts, cols) for name, seg in segs.items()}  # compile / warm up
    walls = {name: [] for name in segs}
    cpus = {name: [] for name in segs}
    stages = {name: [] for name in segs}
    for _ in range(repeats):
        if before_each is not None:
            before_each()
        for name, seg in segs.items():
            w0, c0 = time.perf_counter(), time.process_time()
            labels[name] = seg.segment(pts, cols)
            walls[name].append(time.perf_counter() - w0)
            cpus[name].append(time.process_time() - c0)
            if getattr(seg, "last_timings", None):
                stages[name].append(dict(seg.last_timings))
    return {name: (float(np.median(walls[name])), float(np.median(cpus[name])), stages[name], labels[name])
            for name in segs}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--baseline", type=Path, default=None, help="copy of perception/segmentation to compare")
    ap.add_argument("--frames", nargs="+", choices=["shelf", "env", "noisy"], default=["shelf", "env", "noisy"])
    ap.add_argument("--cache", type=Path, default=Path("out/bench_reference_frame.npz"),
                    help="noisy reference frame (written by bench_perception / rendered here if missing)")
    ap.add_argument("--pcl-bin", type=Path, default=None,
                    help="built scripts/pcl/sv_time.cpp: PCL's SupervoxelClustering timed in the same run")
    args = ap.parse_args()
    if args.pcl_bin is not None and not args.pcl_bin.is_file():
        raise SystemExit(f"--pcl-bin {args.pcl_bin}: no such file (build scripts/pcl/sv_time.cpp)")
    base_mod = load_baseline(args.baseline) if args.baseline else None
    tmp = tempfile.TemporaryDirectory(prefix="bench_pcl_")
    for fname, (pts, cols, gt) in frames(args.seed, args.frames, args.cache).items():
        print(f"\n=== {fname}: {int(np.isfinite(pts[:, 0]).sum())} points, {len(np.unique(gt[gt >= 0]))} objects")
        thesis = segmenter_preset("thesis")  # every config names all of Table 4.4 (a --baseline copy's defaults differ)
        configs = {name: {**thesis, **kw} for name, kw in {
            "supervoxel (thesis defaults)": {},
            "supervoxel (single-camera transform)": {"use_single_camera_transform": True},
            "supervoxel (seed 0.25)": {"seed_resolution": 0.25},
            "supervoxel (seed 0.25, rgb + equalization)": {
                "seed_resolution": 0.25, "rgb_color_space": True, "adapt_lambda": False, "equalization": True},
            "supervoxel (the noise sweep's choice)": {  # BENCHMARKS.md, "Under sensor noise"
                "seed_resolution": 0.25, "threshold": 0.1, "convexity_criterion": True, "convexity_tolerance": 10.0,
                "supervoxel_normals": "pca"},
        }.items()}
        medians = {}
        pcd = pcl_cloud_file(pts, cols, Path(tmp.name)) if args.pcl_bin is not None else None
        for name, kw in configs.items():
            segs = {"now": SupervoxelSegmenter(**kw)}
            if base_mod is not None:
                segs["baseline"] = base_mod.SupervoxelSegmenter(**kw)
            pcl_runs: list[tuple[float, int]] = []
            # PCL's side: the thesis's VCCS values
            with_pcl = pcd is not None and all(kw[k] == v for k, v in thesis.items() if k != "seed_resolution") \
                and "use_single_camera_transform" not in kw
            seed_res = kw["seed_resolution"]
            pcl_first = partial(pcl_supervoxel_run, pcl_runs, args.pcl_bin, pcd, seed_res) if with_pcl else None
            res = time_segmenters(segs, pts, cols, args.repeats, before_each=pcl_first)
            wall, cpu, stages, labels = res["now"]
            medians[name] = wall
            ov, sep, nbox = overlap(labels, gt)
            wov = segmentation_metrics(gt, labels).wov
            print(f"\n{name}: median wall {wall * 1e3:.1f} ms ({1 / wall:.2f} Hz), cpu {cpu * 1e3:.1f} ms "
                  f"({1 / cpu:.2f} Hz); overlap {ov:.3f}, WOv {wov:.4f}, boxes separated {sep}/{nbox}, "
                  f"segments {len(np.unique(labels[labels >= 0]))}")
            head = f"    {'stage':<11} {'now ms':>8}" + (f" {'baseline':>9} {'ratio':>6}" if base_mod else "")
            print(head)
            for k in stages[0]:
                v = float(np.median([s[k] for s in stages]))
                line = f"    {k:<11} {v * 1e3:8.1f}"
                if base_mod is not None:
                    b = float(np.median([s[k] for s in res["baseline"][2]]))
                    line += f" {b * 1e3:9.1f} {v / b if b > 0 else float('nan'):6.2f}"
                print(line)
            if base_mod is not None:
                same = float(np.mean(res["baseline"][3] == labels))
                print(f"    labels equal to the baseline's on {same:.4f} of the points")
            if pcl_runs:
                pcl_ms = np.array([r[0] for r in pcl_runs])
                pcl_med = float(np.median(pcl_ms))
                print(f"    PCL 1.13 SupervoxelClustering (same run, before each of ours): median {pcl_med:.0f} ms "
                      f"(range {pcl_ms.min():.0f}-{pcl_ms.max():.0f}), {pcl_runs[0][1]} supervoxels (ours "
                      f"{int(segs['now'].last_info.n_supervoxels)}); ours incl. merging {pcl_med / (wall * 1e3):.1f}x "
                      "faster")
        for name, seg in (("baseline plane+cluster", PlaneClusterSegmenter(rng=np.random.default_rng(args.seed))),
                          ("baseline region growing", RegionGrowingSegmenter())):
            wall, cpu, _, labels = time_segmenters({name: seg}, pts, cols, args.repeats)[name]
            medians[name] = wall
            ov, sep, nbox = overlap(labels, gt)
            print(f"\n{name}: median wall {wall * 1e3:.1f} ms ({1 / wall:.2f} Hz), cpu {cpu * 1e3:.1f} ms; "
                  f"overlap {ov:.3f}, WOv {segmentation_metrics(gt, labels).wov:.4f}, boxes separated "
                  f"{sep}/{nbox}, segments {len(np.unique(labels[labels >= 0]))}")
        base = medians["baseline plane+cluster"]
        print("\nratios (wall time / plane+cluster baseline, same run):")
        for name, t in medians.items():
            print(f"    {name:<45} {t / base:5.2f}x   {1 / t / THESIS_HZ:6.1f}x the thesis's {THESIS_HZ} Hz")


if __name__ == "__main__":
    main()
