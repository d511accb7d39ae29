#!/usr/bin/env python
"""Benchmark of the scan profile's options: one bare ``LTWarehouse-PointNav-v0`` env with the plain ``scan``
profile against the same env with ``scan_memory`` and ``map_pose`` (ppo.yml's PointNav recipe), same run.

Interleaved rounds time each in this process (random actions, resets included, ``lt-train``'s bare-env yardstick);
ratio = options' steps/s / plain steps/s, medians of the rounds.

    python scripts/bench_scan_memory.py [--rounds 4] [--steps 300] [--memory 30]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tqdm import tqdm  # noqa: E402

from lt_env.app.train import bare_env_rate  # noqa: E402

TID = "LTWarehouse-PointNav-v0"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--steps", type=int, default=300, help="steps per env and round")
    ap.add_argument("--memory", type=int, default=30, help="scan_memory of the options' env")
    a = ap.parse_args(argv)
    base = {"obs": "scan", "info_ground_truth": False}
    variants = {"scan": base,
                "scan + memory + map_pose": {**base, "observation": {"scan_memory": a.memory, "map_pose": True}}}
    rates: dict[str, list[float]] = {k: [] for k in variants}
    for r in tqdm(range(a.rounds), desc="rounds"):
        for name, kw in variants.items():
            rates[name].append(bare_env_rate(TID, kw, steps=a.steps, seed=r))
    med = {k: statistics.median(v) for k, v in rates.items()}
    for name, v in rates.items():
        print(f"{name:26s} steps/s {' '.join(f'{x:.0f}' for x in v)}  median {med[name]:.0f}")
    print(f"ratio (options / plain): {med['scan + memory + map_pose'] / med['scan']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
