"""The quality protocol under sensor noise: our merging, PCL's LCCP and the baselines against depth-noise scale.

Frames (each cut at 4 m, scored by weighted overlap (WOv) with the ground-truth instances), split into a tuning
and a held-out set by scene before any choice (``SCENES``):

* env frames: ``LTWarehouse-v0``'s top camera (640x480, D435 intrinsics, ``sensor_model="d435"``: stereo-correlated
  depth noise and the colour sensor's shot noise) at aisle poses facing a rack; per pose two frames: session 0
  (day, no ageing) at the pose, and session 5 (night, five sessions of sensor ageing: depth noise x1.25, RGB
  noise 1.5 levels, extrinsic drift) 0.8 m nearer the rack; tuning poses are three of the reference experiment's,
  held-out poses four that no choice of this project was made on;
* analytic ray-cast frames: :func:`perception.segmentation.synthetic.shelf_scene`'s rack (boxes of distinct
  colours) ray-cast without noise, then the axial D435 model applied here: depth along each ray + N(0, (s x
  0.00475 z^2)^2) m and colour noise sigma 4 (the frames of the figures this protocol answers), seeds and camera
  distances split between the sets;
* depth-noise scales ``NOISE_SCALES`` (0 = noise off; env: ``DepthNoiseConfig.scale``).

Each method chooses its parameters once, by the mean WOv over all tuning frames at every noise level, and that
choice is reported per noise level on the held-out frames: ours over ``OUR_GRID`` (the quality protocol's merging
grid) x ``supervoxel_normals`` ("vccs" / "pca") x ``TOLERANCES`` (the convexity tolerance, where the grid point
tests convexity), LCCP over ``PCL_GRID`` (``scripts/pcl/lccp_grid.cpp``), both on
the same VCCS (seed ``SEED``, the thesis's other values); the baselines at their presets (chosen by the quality
protocol on other frames); our named presets as they stand. Per-frame scores are cached in ``--out``/cache, one
file a side (a rerun resumes; ``--sides`` splits the work between processes); ``noise_summary.json`` and
``wov_vs_noise.png`` are written atomically.

    python scripts/quality_protocol.py --noise-sweep --pcl-bin lccp_grid [--sides ours,pcl,baselines]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from lt_env.experiments.quality import (
    OUR_GRID,
    code_fingerprint,
    our_key,
    pcl_scores,
    segmenter_params,
)
from lt_env.experiments.reference import write_json
from lt_env.io.atomic import save_figure
from perception.evaluation import segmentation_metrics
from perception.pointcloud import from_rgbd
from perception.segmentation import (
    PlaneClusterSegmenter,
    RegionGrowingSegmenter,
    SupervoxelSegmenter,
    baseline_preset,
    segmenter_preset,
)
from perception.segmentation.synthetic import D435_K, shelf_scene

__all__ = ["NOISE_SCALES", "SCENES", "SEED", "analytic_frame", "choose", "main", "scene_frames"]

NOISE_SCALES = (0.0, 0.5, 1.0, 2.0, 3.0)
SEED = 0.25  # m, the VCCS seed resolution of both supervoxel pipelines
MAX_DEPTH = 4.0
AXIAL_SIGMA = 0.00475  # m at 1 m: sigma_z = scale * 0.00475 z^2 (the D435 axial model: 0.1 px / (337 px x 5 cm))
COLOUR_SIGMA = 4.0  # uint8 levels, analytic frames with noise
NORMALS = ("vccs", "pca")
TOLERANCES = (0.0, 10.0, 20.0, 30.0)  # deg, the convexity tolerance of grid points with the convexity criterion
# (kind, set, parameters): env (x, y, yaw deg) poses; analytic (rng seed, camera distance to the rack, m)
SCENES = (
    ("env", "tuning", (-8.0, -3.2, 90.0)), ("env", "tuning", (-10.0, -0.8, -90.0)),
    ("env", "tuning", (-6.0, -7.2, 90.0)),
    ("env", "heldout", (-11.0, -3.2, 90.0)), ("env", "heldout", (-3.0, -0.8, -90.0)),
    ("env", "heldout", (-8.5, -7.2, 90.0)), ("env", "heldout", (-9.0, 4.2, -90.0)),
    ("analytic", "tuning", (0, 1.8)), ("analytic", "tuning", (1, 2.6)),
    ("analytic", "heldout", (2, 2.2)), ("analytic", "heldout", (3, 3.0)), ("analytic", "heldout", (4, 1.6)),
)
ENV_SESSIONS = ((0, 0.0), (5, 0.8))  # (session, m nearer the rack): day without ageing; night, aged
BASELINES = {
    "region growing (preset)": (RegionGrowingSegmenter, baseline_preset("region_growing_equal_tuning")),
    "plane + cluster (preset)": (PlaneClusterSegmenter, baseline_preset("plane_cluster_equal_tuning")),
}
OURS_CODE = code_fingerprint(Path(__file__).resolve().parents[2] / "perception")


def _cloud(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, instances: np.ndarray) -> dict[str, np.ndarray]:
    c = from_rgbd(rgb, depth, K, max_depth=MAX_DEPTH)
    return {"points": c.points.astype(np.float32), "colors": c.colors, "pixels": c.pixels,
            "gt": instances[c.pixels[:, 1], c.pixels[:, 0]].astype(np.int64)}


def analytic_frame(seed: int, distance: float, scale: float) -> dict[str, np.ndarray]:
    """The analytic shelf frame (rgb, depth, K, instances): ray-cast, then axial depth noise x ``scale`` and colour
    noise (none at scale 0), from a generator seeded by (seed, scale)."""
    pts, cols, lab = shelf_scene(np.random.default_rng(seed), distance=distance, noise=0.0, colour_noise=0.0)
    z = np.nan_to_num(pts[:, 2], nan=0.0).reshape(480, 640)
    rgb = cols.reshape(480, 640, 3)
    if scale > 0:
        rng = np.random.default_rng([seed, int(round(scale * 100))])
        z = np.where(z > 0, z + rng.normal(0.0, 1.0, z.shape) * scale * AXIAL_SIGMA * z * z, 0.0)
        rgb = np.clip(rgb + rng.normal(0.0, COLOUR_SIGMA, rgb.shape), 0, 255).astype(np.uint8)
    return {"rgb": rgb, "depth": z.astype(np.float32), "K": D435_K, "instances": lab.reshape(480, 640)}


def _env_frames(pose: tuple[float, float, float], scale: float) -> list[dict[str, np.ndarray]]:
    """The env frames of one pose at one depth-noise scale (``ENV_SESSIONS``)."""
    import gymnasium as gym

    import lt_env  # noqa: F401

    noise = {"enabled": scale > 0, "scale": max(scale, 1e-6)}
    env = gym.make("LTWarehouse-v0", cameras=["top"], camera={"noise": noise})
    try:
        out = []
        x, y, yaw = pose
        for session, nearer in ENV_SESSIONS:
            dx, dy = nearer * np.cos(np.deg2rad(yaw)), nearer * np.sin(np.deg2rad(yaw))
            obs, _ = env.reset(seed=0, options={"session": session, "robot_pose": (x + dx, y + dy, np.deg2rad(yaw))})
            obs, *_ = env.step(np.zeros(3))
            gt = env.unwrapped.ground_truth()
            out.append({"rgb": obs["rgb_top"], "depth": obs["depth_top"],
                        "K": np.asarray(env.unwrapped.camera_info("top")["K"]),
                        "instances": np.asarray(gt["masks"]["top"], np.int32)})
        return out
    finally:
        env.close()


def _interleaved() -> list[tuple]:
    """``SCENES`` round-robin over (kind, set): scored in this order, a part of the frames covers both kinds and
    both sets at every noise level."""
    groups: dict[tuple[str, str], list[tuple]] = {}
    for sc in SCENES:
        groups.setdefault(sc[:2], []).append(sc)
    return [sc for row in itertools.zip_longest(*groups.values()) for sc in row if sc is not None]


def scene_frames(cache: Path) -> dict[str, dict]:
    """Every frame: name -> {"set", "scale", "kind", cloud arrays}; rendered once and cached in ``cache``."""
    from tqdm import tqdm

    cache.mkdir(parents=True, exist_ok=True)
    frames: dict[str, dict] = {}
    for (kind, split, params), scale in tqdm(list(itertools.product(_interleaved(), NOISE_SCALES)), desc="frames"):
        tag = "_".join(str(p) for p in params).replace("-", "m")
        names = [f"{kind}_{tag}_s{si}_n{scale}" for si in range(len(ENV_SESSIONS) if kind == "env" else 1)]
        files = [cache / f"{n}.npz" for n in names]
        if not all(f.exists() for f in files):
            raw = _env_frames(params, scale) if kind == "env" else [analytic_frame(*params, scale)]
            for f, fr in zip(files, raw, strict=True):
                tmp = f.with_name(f.stem + ".tmp.npz")
                np.savez_compressed(tmp, **fr)
                tmp.replace(f)
        for n, f in zip(names, files, strict=True):
            with np.load(f) as z:
                frames[n] = {"set": split, "scale": scale, "kind": kind,
                             **_cloud(z["rgb"], z["depth"], z["K"], z["instances"])}
    return frames


def ours_key(p: dict, normals: str, tolerance: float = 0.0) -> str:
    return f"{our_key(p)}{f' tol={tolerance:g}' if tolerance else ''} normals={normals}"


def supervoxel_contingency(gt: np.ndarray, sv_labels: np.ndarray) -> tuple:
    """Ground-truth x supervoxel point counts (points with gt >= 0): the WOv of any merge of the supervoxels
    follows from it (:func:`merged_wov`) without a pass over the points."""
    keep = gt >= 0
    _, g_idx, g_size = np.unique(gt[keep], return_inverse=True, return_counts=True)
    sv = sv_labels[keep]
    on = sv >= 0
    k = int(sv.max()) + 1 if on.any() else 1
    pair, cnt = np.unique(g_idx[on].astype(np.int64) * k + sv[on], return_counts=True)
    return g_size, pair // k, pair % k, cnt, int(keep.sum())


def merged_wov(table: tuple, region_of: np.ndarray) -> float:
    """``segmentation_metrics(gt, region_of[sv_labels]).wov`` from :func:`supervoxel_contingency`'s table (the same
    counts, IoUs and sum, so the same float)."""
    g_size, pg, psv, cnt, n = table
    if n == 0 or cnt.size == 0:
        return 0.0
    r = np.asarray(region_of, np.int64)[psv]
    m = int(r.max()) + 1
    pair, inv = np.unique(pg * m + r, return_inverse=True)
    c = np.bincount(inv.reshape(-1), cnt).astype(np.int64)
    s_size = np.bincount(r, cnt, minlength=m).astype(np.int64)
    a, b = pair // m, pair % m
    iou = c / (g_size[a] + s_size[b] - c)
    best = np.zeros(g_size.size)
    np.maximum.at(best, a, iou)
    return float(np.sum(g_size * best) / n)


def our_scores(frame: dict) -> dict[str, float]:
    """WOv of every merging grid point x supervoxel normals (x ``TOLERANCES`` where the point tests convexity) on
    one VCCS run at ``SEED``."""
    base = {**segmenter_preset("thesis"), "seed_resolution": SEED}
    sv = SupervoxelSegmenter(**base).supervoxels(frame["points"], frame["colors"])
    table = supervoxel_contingency(frame["gt"], sv.point_labels)
    out = {}
    for p, nrm in itertools.product(OUR_GRID, NORMALS):
        for tol in TOLERANCES if p["convexity_criterion"] else (0.0,):
            seg = SupervoxelSegmenter(**{**base, **segmenter_params(SEED, p)}, supervoxel_normals=nrm,
                                      convexity_tolerance=tol)
            _, merge = seg.merge_supervoxels(sv)
            out[ours_key(p, nrm, tol)] = merged_wov(table, merge.region_of)
    return out


def default_scores(frame: dict) -> dict[str, float]:
    """WOv of the default segmenter as it stands (``SupervoxelSegmenter()``: the tuned preset, seed 0.2 m)."""
    out = {}
    for name in ("tuned",):
        labels = SupervoxelSegmenter(**segmenter_preset(name)).segment(frame["points"], frame["colors"])
        out[f"ours, {name} preset"] = segmentation_metrics(frame["gt"], labels).wov
    return out


def baseline_scores(frame: dict) -> dict[str, float]:
    out = {}
    for name, (cls, kw) in BASELINES.items():
        rng = {"rng": np.random.default_rng(0)} if cls is PlaneClusterSegmenter else {}
        out[name] = segmentation_metrics(frame["gt"], cls(**kw, **rng).segment(frame["points"], frame["colors"])).wov
    return out


def choose(table: dict[str, dict[str, float]], frames: dict[str, dict]) -> str:
    """The grid point of highest mean WOv over the tuning frames (all noise levels)."""
    tuning = [f for f in table if frames[f]["set"] == "tuning"]
    keys = table[tuning[0]].keys()
    return max(keys, key=lambda k: float(np.mean([table[f][k] for f in tuning])))


def per_level(table: dict[str, dict[str, float]], frames: dict[str, dict], key: str, split: str) -> dict[float, float]:
    """Mean WOv of ``key`` per noise scale over the frames of one set (the scales it has frames at)."""
    out = {}
    for s in NOISE_SCALES:
        got = [table[f][key] for f in table if frames[f]["set"] == split and frames[f]["scale"] == s]
        if got:
            out[s] = float(np.mean(got))
    return out


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text()) if path.exists() else {}
    except (json.JSONDecodeError, UnicodeDecodeError):
        return {}


def _plot(path: Path, rows: dict[str, dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(8, 4.5), dpi=120)
    ax = fig.add_subplot(1, 1, 1)
    for name, r in rows.items():
        s = sorted(r["heldout"])
        ax.plot(s, [r["heldout"][x] for x in s], "-o" if "chosen" in name else "--.", label=name)
    ax.set_xlabel("depth-noise scale (x the D435 model; 0 = off)")
    ax.set_ylabel("held-out mean weighted overlap")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(path, fig)


def main(argv: list[str] | None = None) -> dict:
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/quality_noise"))
    ap.add_argument("--pcl-bin", type=Path, default=None, help="built scripts/pcl/lccp_grid.cpp")
    ap.add_argument("--sides", default="ours,pcl,baselines", help="comma-separated: ours, pcl, baselines")
    ap.add_argument("--reverse", action="store_true", help="score the frames last to first (a second process)")
    args = ap.parse_args(argv)
    sides = set(args.sides.split(","))
    t0 = time.perf_counter()
    frames = scene_frames(args.out / "frames")
    (args.out / "cache").mkdir(parents=True, exist_ok=True)
    (args.out / "pcl").mkdir(parents=True, exist_ok=True)
    tables: dict[str, dict[str, dict[str, float]]] = {"ours": {}, "presets": {}, "pcl": {}, "baselines": {}}
    jobs = [("ours", our_scores), ("presets", default_scores)] if "ours" in sides else []
    if "baselines" in sides:
        jobs.append(("baselines", baseline_scores))
    for name in tqdm(list(frames)[::-1] if args.reverse else list(frames), desc="frames scored"):
        old = _read(args.out / "cache" / f"{name}.json")  # one file for every side (earlier runs)
        for side in tables:  # one file a side: processes working on different sides never write the same file
            path = args.out / "cache" / f"{name}.{side}.json"
            entry = _read(path) or ({"scores": old[side], "code": old.get(f"{side}_code")} if side in old else {})
            fn = dict(jobs).get(side)
            rows_of = {"baselines": set(BASELINES), "presets": {"ours, tuned preset"}}.get(side)
            if rows_of is not None and entry:  # those rows only (a cache may hold more)
                entry["scores"] = {k: v for k, v in entry["scores"].items() if k in rows_of}
                if len(entry["scores"]) < len(rows_of):
                    entry = {}
            if fn is not None and (not entry or entry.get("code") != OURS_CODE):
                entry = {"scores": fn(frames[name]), "code": OURS_CODE}
                write_json(path, entry)
            elif side == "pcl" and "pcl" in sides and not entry:
                got = pcl_scores(frames[name], name, SEED, args.out / "pcl", args.pcl_bin)
                if got is not None:
                    entry = {"scores": got}
                    write_json(path, entry)
            if entry:
                tables[side][name] = entry["scores"]
    done = [f for f in frames if all(f in t for t in tables.values() if t)]  # by every side that scored any
    if len(done) < len(frames):
        print(f"{len(done)} of {len(frames)} frames scored by every side: the figures below are of those")
    frames = {f: frames[f] for f in done}
    complete = {s: {f: t[f] for f in done} for s, t in tables.items() if t} if done else {}
    rows: dict[str, dict] = {}
    if "ours" in complete:
        k = choose(complete["ours"], frames)
        rows[f"ours chosen: {k}"] = {"table": "ours", "key": k}
        for nrm in NORMALS:  # the best of each normals kind alone, to show what the choice of normals gives
            sub = {f: {kk: v for kk, v in t.items() if kk.endswith(f"normals={nrm}")}
                   for f, t in complete["ours"].items()}
            kn = choose(sub, frames)
            if kn != k:
                rows[f"ours, best with {nrm} normals: {kn}"] = {"table": "ours", "key": kn}
        strict = {f: {kk: v for kk, v in t.items() if " tol=" not in kk} for f, t in complete["ours"].items()}
        ks = choose(strict, frames)  # what the convexity tolerance gives
        if ks != k:
            rows[f"ours, best with the strict convexity test: {ks}"] = {"table": "ours", "key": ks}
    if "pcl" in complete:
        k = choose(complete["pcl"], frames)
        rows[f"LCCP chosen: {k}"] = {"table": "pcl", "key": k}
    for side in ("presets", "baselines"):
        for k in next(iter(complete[side].values())) if side in complete else ():
            rows[k] = {"table": side, "key": k}
    for r in rows.values():
        for split in ("tuning", "heldout"):
            r[split] = per_level(complete[r["table"]], frames, r["key"], split)
    n_set = {s: [sum(f["set"] == s and f["scale"] == x for f in frames.values()) for x in NOISE_SCALES]
             for s in ("tuning", "heldout")}
    print(f"\nheld-out mean WOv per depth-noise scale (frames a level: held-out {n_set['heldout']}, tuning "
          f"{n_set['tuning']}):")
    print(f"  {'':<72}" + "".join(f"{s:>7}" for s in NOISE_SCALES))
    for name, r in rows.items():
        print(f"  {name[:72]:<72}" + "".join(f"{r['heldout'].get(s, np.nan):7.3f}" for s in NOISE_SCALES))
    ours_row = next((r for n, r in rows.items() if n.startswith("ours chosen")), None)
    lccp_row = next((r for n, r in rows.items() if n.startswith("LCCP chosen")), None)
    goal = None
    if ours_row and lccp_row:
        goal = {s: ours_row["heldout"][s] >= lccp_row["heldout"][s] for s in NOISE_SCALES if s in lccp_row["heldout"]}
        print(f"goal (ours >= LCCP on the held-out set at every level): {'met' if all(goal.values()) else 'not met'} "
              f"{goal}")
    summary = {"command": " ".join(sys.argv), "noise_scales": list(NOISE_SCALES), "seed_resolution": SEED,
               "frames_per_level": n_set,
               "frames": {n: {"set": f["set"], "scale": f["scale"], "kind": f["kind"]} for n, f in frames.items()},
               "rows": {n: {**r, "tuning": {str(s): v for s, v in r["tuning"].items()},
                            "heldout": {str(s): v for s, v in r["heldout"].items()}} for n, r in rows.items()},
               "goal_per_level": None if goal is None else {str(s): v for s, v in goal.items()},
               "seconds": time.perf_counter() - t0}
    write_json(args.out / "noise_summary.json", summary)
    if rows:
        _plot(args.out / "wov_vs_noise.png", rows)
        print(f"wrote {args.out / 'noise_summary.json'} and {args.out / 'wov_vs_noise.png'}")
    return summary
