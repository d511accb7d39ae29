"""The main job: a seeded demo episode in the default warehouse, writing pictures and a summary.

``lt-demo --seed 0 --out out/demo`` drives the patrol policy on its own odometry, saves camera
pictures (RGB, depth, instance masks), a third-person view and a top-down map with the true and the
odometry path, and writes ``summary.json``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

__all__ = ["main", "run_demo"]


def _patrol_waypoints(scenario) -> np.ndarray:
    patrol = getattr(scenario, "patrol", None)
    if patrol:
        return np.asarray(patrol, dtype=np.float64)
    x, y, yaw = scenario.spawn
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[x + 6.0 * c, y + 6.0 * s], [x, y]])


def _odom_in_map(odom_xy: np.ndarray, start) -> np.ndarray:
    x0, y0, th = start
    c, s = math.cos(th), math.sin(th)
    return np.stack(
        [x0 + c * odom_xy[:, 0] - s * odom_xy[:, 1], y0 + s * odom_xy[:, 0] + c * odom_xy[:, 1]], axis=1
    )


def run_demo(
    seed: int = 0, out: str | Path = "out/demo", steps: int = 300, snapshots: int = 3, **env_kwargs
) -> dict:
    """Run the demo episode and return its summary (also written to ``out/summary.json``)."""
    import gymnasium as gym

    import lt_env  # noqa: F401  (registers the env)
    from lt_env.atomic import save_figure, save_png, write_json
    from lt_env.policies import WaypointPatrol
    from lt_env.visualize import depth_image, mask_image, top_down_map

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make("LTWarehouse-v0", render_mode="rgb_array", max_episode_steps=steps + 1, **env_kwargs)
    base = env.unwrapped
    try:
        obs, info = env.reset(seed=seed)
        start = tuple(base.scenario.spawn)
        policy = WaypointPatrol(_patrol_waypoints(base.scenario), start)
        max_depth = base.config.camera.max_depth
        snap_at = set(np.linspace(0, steps - 1, snapshots).astype(int).tolist())
        gt_path, odom_path, collisions, reward = [], [], 0, 0.0
        t0 = time.perf_counter()
        for k in tqdm(range(steps), desc="demo episode", unit="step"):
            if k in snap_at:
                for name in base.cameras:
                    save_png(out / f"step{k:04d}_{name}_rgb.png", obs[f"rgb_{name}"])
                    save_png(
                        out / f"step{k:04d}_{name}_depth.png", depth_image(obs[f"depth_{name}"], max_depth)
                    )
                    save_png(
                        out / f"step{k:04d}_{name}_mask.png", mask_image(info["ground_truth"]["masks"][name])
                    )
                save_png(out / f"step{k:04d}_view.png", env.render())
            gt = info["ground_truth"]["robot"]["pose"]
            gt_path.append(gt[:2])
            odom_path.append(obs["odom"][:2].copy())
            obs, r, terminated, truncated, info = env.step(policy.act(obs["odom"]))
            reward += r
            collisions += int(info["collision"])
            if terminated or truncated:
                break
        wall = time.perf_counter() - t0
        gt_path.append(info["ground_truth"]["robot"]["pose"][:2])
        odom_path.append(obs["odom"][:2].copy())
        gt_xy = np.asarray(gt_path)
        odom_xy = _odom_in_map(np.asarray(odom_path), start)
        fig = top_down_map(
            base.world.footprints(),
            base.scenario.bounds,
            {"ground truth": gt_xy, "odometry": odom_xy},
            title=f"{base.scenario.name}, seed {seed}: robot path ({len(gt_xy) - 1} steps)",
        )
        save_figure(out / "map.png", fig)
        dist = float(np.sum(np.linalg.norm(np.diff(gt_xy, axis=0), axis=1)))
        drift = float(np.linalg.norm(gt_xy[-1] - odom_xy[-1]))
        summary = {
            "scenario": base.scenario.name,
            "seed": seed,
            "steps": len(gt_xy) - 1,
            "sim_time_s": info["time"],
            "wall_time_s": round(wall, 3),
            "steps_per_s": round((len(gt_xy) - 1) / wall, 2),
            "renderer": base.renderer,
            "cameras": list(base.cameras),
            "distance_m": round(dist, 3),
            "odometry_drift_m": round(drift, 4),
            "odometry_drift_percent": round(100.0 * drift / dist, 3) if dist > 0 else 0.0,
            "collision_steps": collisions,
            "reward": reward,
            "objects": len(info["ground_truth"]["objects"]),
            "waypoint_laps": policy.laps,
            "outputs": sorted(p.name for p in out.iterdir() if p.suffix in (".png", ".json"))
            + ["summary.json"],
        }
        write_json(out / "summary.json", summary)
        return summary
    finally:
        env.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/demo", help="output folder (created)")
    parser.add_argument("--steps", type=int, default=300, help="control steps (30 Hz)")
    parser.add_argument("--renderer", default="auto", choices=["auto", "tiny", "egl"])
    parser.add_argument("--no-noise", action="store_true", help="turn the depth noise model off")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    summary = run_demo(args.seed, args.out, args.steps, renderer=args.renderer, depth_noise=not args.no_noise)
    print(
        f"\nDemo finished: {summary['steps']} steps ({summary['sim_time_s']:.1f} s simulated) "
        f"in {summary['wall_time_s']:.1f} s wall ({summary['steps_per_s']} steps/s, renderer {summary['renderer']})"
    )
    print(
        f"  distance driven {summary['distance_m']:.2f} m, odometry drift {summary['odometry_drift_m']:.3f} m "
        f"({summary['odometry_drift_percent']:.2f} %), collision steps {summary['collision_steps']}, "
        f"objects {summary['objects']}"
    )
    print(f"  pictures and summary.json in {Path(args.out).resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
