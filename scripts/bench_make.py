#!/usr/bin/env python
"""Benchmark of building an env: ``gym.make`` + ``reset`` + ``close``, as a ratio to what PyBullet alone pays.

Every env of a process after the first reuses the scenario's parsed and checked description and its mesh files
(:func:`lt_env.longterm.validate.load_checked`, the world's mesh cache), so the first env of a process and the
later ones are timed apart. The baseline, measured in the same run, is a bare PyBullet client with the EGL
renderer plugin loaded and two 8x8 renders (the least an EGL env pays before its first body); ratio = baseline
time / env time (1.0 = no cost beyond it). Medians over ``--repeats``.

    python scripts/bench_make.py [--repeats 7] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import pybullet as p

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gymnasium as gym  # noqa: E402

import lt_env  # noqa: E402,F401
from lt_env.longterm.validate import forget_checked  # noqa: E402
from lt_env.sensors.renderer import egl_plugin_path  # noqa: E402
from lt_env.world.builder import forget_mesh_files  # noqa: E402

CASES = {
    "default": ("LTWarehouse-v0", {}),  # the default warehouse, two 640x480 cameras
    "small-cameras": ("LTWarehouse-v0", {"width": 64, "height": 48}),
    "pointnav-scan": ("LTWarehouse-PointNav-v0", {"width": 64, "height": 48, "obs": "scan"}),
}


def bare_egl() -> float:
    """Seconds for a PyBullet client with the EGL plugin, two tiny renders, and its disconnect."""
    t = time.perf_counter()
    c = p.connect(p.DIRECT)
    p.loadPlugin(egl_plugin_path(), "_eglRendererPlugin", physicsClientId=c)
    for _ in range(2):
        p.getCameraImage(8, 8, renderer=p.ER_BULLET_HARDWARE_OPENGL, physicsClientId=c)
    p.disconnect(physicsClientId=c)
    return time.perf_counter() - t


def make_once(env_id: str, kwargs: dict) -> float:
    """Seconds for ``gym.make`` + ``reset(seed=0)`` + ``close``."""
    t = time.perf_counter()
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.close()
    return time.perf_counter() - t


def _forget() -> None:
    """Drop what a process keeps between envs, so the next env pays as the first one did."""
    forget_checked()
    forget_mesh_files()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", type=Path, help="also write the figures to this file")
    args = ap.parse_args()
    if egl_plugin_path() is None:
        sys.exit("bench_make: the EGL plugin is missing from this pybullet installation (the baseline needs it)")
    for env_id, kw in CASES.values():  # warm: imports, numba caches, mesh files on disk
        make_once(env_id, kw)
    rows = {}
    for case, (env_id, kw) in CASES.items():
        base, later, cold = [], [], []
        for _ in range(args.repeats):
            base.append(bare_egl())
            later.append(make_once(env_id, kw))
            _forget()
            cold.append(make_once(env_id, kw))
        rows[case] = {"baseline_ms": 1e3 * statistics.median(base), "later_ms": 1e3 * statistics.median(later),
                      "nothing_kept_ms": 1e3 * statistics.median(cold)}
    print(f"{'case':14} {'bare EGL client':>16} {'env, kept':>10} {'ratio':>6} {'env, nothing kept':>18} {'ratio':>6}")
    for case, r in rows.items():
        print(f"{case:14} {r['baseline_ms']:13.1f} ms {r['later_ms']:7.1f} ms {r['baseline_ms'] / r['later_ms']:6.2f} "
              f"{r['nothing_kept_ms']:15.1f} ms {r['baseline_ms'] / r['nothing_kept_ms']:6.2f}")
    print("kept: the scenario's checked description and mesh files from an earlier env of the process; nothing kept: "
          "the same process with both dropped (as the first env of a process pays, imports and kernels aside)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
