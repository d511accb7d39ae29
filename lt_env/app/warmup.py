"""Compile the package's numba kernels into their on-disk caches before their first use.

numba compiles a kernel the first time it runs and keeps the machine code beside the sources; over the env, its
sensors and the perception pipeline that first compile adds up to about 100 s. ``scripts/setup_env.sh`` runs
this once after installing, so that the first ``gym.make``, the demo and the tests load the kernels instead. Each
workload runs in its own spawned process, as many at once as there are cores (numba compiles on one thread).

    lt-warmup [--jobs N]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

__all__ = ["WORKLOADS", "main", "run"]

_SIZE = {"width": 64, "height": 48}  # kernels compile per dtype and layout, not per image size


def _steps(env, n: int, action=(0.3, 0.1, 0.9)) -> None:
    """Reset with seed 0 and drive ``n`` steps turning (the motion blur runs only while the camera moves)."""
    env.reset(seed=0)
    for _ in range(n):
        env.step(np.asarray(action, dtype=np.float32))


def _env_sensors() -> None:
    """The env with each sensor model and renderer: rendering, depth and colour noise, blur, masks, culling."""
    import gymnasium as gym

    import lt_env  # noqa: F401  (registers the ids)

    for kwargs in ({}, {"sensor_model": "axial"}, {"renderer": "tiny"}, {"cameras": ["top"]}):
        env = gym.make("LTWarehouse-v0", **_SIZE, **kwargs)
        _steps(env, 3)
        env.close()


def _env_tasks() -> None:
    """The registered tasks with each observation profile, then the RL and perception wrappers."""
    import gymnasium as gym

    import lt_env
    from lt_env.wrappers.perception import PerceptionObservation
    from lt_env.wrappers.rl import RLObservation

    for tid in lt_env.TASK_IDS:
        for obs in ("scan", "state", "depth"):
            env = gym.make(tid, **_SIZE, obs=obs)
            _steps(env, 2)
            env.close()
    env = RLObservation(gym.make("LTWarehouse-v0", **_SIZE))
    _steps(env, 2)
    env.close()
    env = PerceptionObservation(gym.make("LTWarehouse-v0", width=128, height=96), features=True)
    _steps(env, 2)
    env.close()


def _shelf_frame(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ray-cast 640x480 shelf frame as rgb (uint8), depth (float32 m, 0 = none) and K."""
    from perception.segmentation.synthetic import D435_K, shelf_scene

    pts, cols, _ = shelf_scene(np.random.default_rng(seed))
    depth = np.nan_to_num(pts[:, 2], nan=0.0).astype(np.float32).reshape(480, 640)
    return cols.reshape(480, 640, 3), depth, D435_K


def _segmentation() -> None:
    """Every segmenter preset and baseline, each description, on float32 and float64 depth."""
    from perception.pipeline import PipelineConfig, process_frame
    from perception.segmentation import SupervoxelSegmenter
    from perception.segmentation.baselines import PlaneClusterSegmenter, RegionGrowingSegmenter
    from perception.segmentation.presets import PRESET_NAMES, baseline_preset, segmenter_preset

    rgb, depth, K = _shelf_frame()
    for name in PRESET_NAMES:
        process_frame(rgb, depth, K, SupervoxelSegmenter(**segmenter_preset(name)))
    seg = SupervoxelSegmenter()
    process_frame(rgb, depth.astype(np.float64), K, seg)
    process_frame(rgb, depth, K, seg, PipelineConfig(descriptor_points="cells"))
    process_frame(rgb, depth, K, RegionGrowingSegmenter(**baseline_preset("region_growing_equal_tuning")),
                  PipelineConfig(descriptor_points="cells"))
    process_frame(rgb, depth, K, PlaneClusterSegmenter(**baseline_preset("plane_cluster_equal_tuning")),
                  PipelineConfig(descriptor_points="cells"))


def _matching_memory() -> None:
    """The descriptor store and matching, the object memory and the localiser on two frames."""
    from perception.descriptor_store import DescriptorStore
    from perception.localization import Localizer
    from perception.memory import ObjectMemory
    from perception.pipeline import match_segments, process_frame
    from perception.segmentation import SupervoxelSegmenter

    seg = SupervoxelSegmenter()
    frames = []
    for seed in (0, 1):
        rgb, depth, K = _shelf_frame(seed)
        frames.append((process_frame(rgb, depth, K, seg, pose=np.eye(4)), depth, K))
    store = DescriptorStore()
    for i, (fr, _, _) in enumerate(frames):
        if len(fr):
            if len(store):
                store.query(fr.descriptors, k=2)
            store.add(fr.descriptors, fr.segment_ids + 100 * i)
    match_segments(frames[1][0], frames[0][0])
    memory = ObjectMemory()
    for session, (fr, depth, K) in enumerate(frames):
        memory.update(fr, np.eye(4), session, 0.0, depth=depth, K=K)
        memory.end_session()
    T_base_optical = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.1],
                               [0.0, 0.0, 0.0, 1.0]])
    loc = Localizer({"top": (frames[0][2], T_base_optical)})
    loc.start((0.0, 0.0, 0.0), np.zeros(3))
    for step, (_, depth, _) in enumerate(frames):
        loc.update(np.array([0.01 * step, 0.0, 0.0]), {"top": depth})


WORKLOADS = {"env sensors": _env_sensors, "env tasks and wrappers": _env_tasks, "segmentation": _segmentation,
             "matching, memory, localisation": _matching_memory}


def _quiet_worker(cache_home: str) -> None:
    """A worker's set-up: one numba thread, its output (PyBullet's and the EGL plugin's prints) discarded (a
    workload's exception still reaches the caller through its future), and ``cache_home`` as XDG_CACHE_HOME: the
    renderer choice that "auto" measures on cores busy compiling is not kept for later processes."""
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    os.environ["XDG_CACHE_HOME"] = cache_home
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)


def _timed(name: str) -> tuple[str, float]:
    """Run one workload; (its name, seconds)."""
    t = time.perf_counter()
    WORKLOADS[name]()
    return name, time.perf_counter() - t


def run(jobs: int | None = None) -> dict[str, float]:
    """Run every workload, ``jobs`` processes at once (default: the cores); seconds per workload."""
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(WORKLOADS)))
    ctx = multiprocessing.get_context("spawn")  # a fresh interpreter each: no state shared with the caller
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="lt_env_warmup_") as cache_home, ProcessPoolExecutor(
            max_workers=jobs, mp_context=ctx, initializer=_quiet_worker, initargs=(cache_home,)) as pool:
        for fut in as_completed([pool.submit(_timed, name) for name in WORKLOADS]):
            name, seconds = fut.result()
            out[name] = seconds
            print(f"[warmup] {name}: {seconds:.1f} s", flush=True)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=None, help="processes at once (default: the number of cores)")
    args = ap.parse_args(argv)
    if args.jobs is not None and args.jobs < 1:
        ap.error(f"--jobs must be >= 1, got {args.jobs}")
    t = time.perf_counter()
    times = run(args.jobs)
    print(f"[warmup] {len(times)} workloads in {time.perf_counter() - t:.1f} s", flush=True)


if __name__ == "__main__":
    main()
