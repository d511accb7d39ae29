"""Benchmark the omni base: env steps/s (8 substeps + odometry) in an empty and a boxed world.

Each world is timed with the robot loop and with bare ``stepSimulation`` (the baseline in the same
run); prints medians over repeats and the robot loop's share of the step time.

    python scripts/bench_robot.py [--steps 1500] [--repeats 5] [--boxes 300]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import pybullet as p

from lt_env.config import OdometryConfig, RobotConfig
from lt_env.robot.base import OmniBase
from lt_env.robot.odometry import WheelOdometry

DT = 1.0 / 240.0
SUBSTEPS = 8


def _world(kind: str, n_boxes: int) -> tuple[int, OmniBase]:
    c = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=c)
    p.setTimeStep(DT, physicsClientId=c)
    p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-30, 30, size=(4 * n_boxes, 2))
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) > 3.0][:n_boxes]
    pos = [[x, y, 0.2 + 0.45 * (i % 4)] for i, (x, y) in enumerate(xy)]
    if kind != "empty":
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.2, 0.2, 0.2], physicsClientId=c)
        if kind == "links":  # one static multibody with a fixed link per box
            n = len(pos)
            p.createMultiBody(
                0, -1, linkMasses=[0.0] * n, linkCollisionShapeIndices=[col] * n,
                linkVisualShapeIndices=[-1] * n, linkPositions=pos, linkOrientations=[[0, 0, 0, 1]] * n,
                linkInertialFramePositions=[[0, 0, 0]] * n, linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
                linkParentIndices=[0] * n, linkJointTypes=[p.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n,
                physicsClientId=c,
            )  # fmt: skip
        else:
            for q in pos:
                p.createMultiBody(0, col, basePosition=q, useMaximalCoordinates=(kind == "maximal"),
                                  physicsClientId=c)  # fmt: skip
    return c, OmniBase(c, RobotConfig())


def _time_robot(c: int, robot: OmniBase, steps: int) -> float:
    odom = WheelOdometry(OdometryConfig(), RobotConfig())
    odom.reset(np.random.default_rng(0))
    robot.reset(0.0, 0.0, 0.0)
    t0 = time.perf_counter()
    for k in range(steps):
        robot.set_command(np.array([math.sin(k / 50.0), 0.3, math.cos(k / 70.0)]))
        for _ in range(SUBSTEPS):
            robot.substep(DT)
            p.stepSimulation(physicsClientId=c)
        odom.update(robot.wheel_speeds(), SUBSTEPS * DT)
    return steps / (time.perf_counter() - t0)


def _time_bare(c: int, robot: OmniBase, steps: int) -> float:
    robot.reset(0.0, 0.0, 0.0)
    t0 = time.perf_counter()
    for _ in range(steps * SUBSTEPS):
        p.stepSimulation(physicsClientId=c)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--boxes", type=int, default=300)
    args = ap.parse_args()
    print(f"{'world':<34} {'robot steps/s':>14} {'bare steps/s':>13} {'robot/bare':>10}")
    for kind in ("empty", "maximal", "multibody", "links"):
        c, robot = _world(kind, args.boxes)
        robot_r, bare_r = [], []
        for _ in range(args.repeats):
            robot_r.append(_time_robot(c, robot, args.steps))
            bare_r.append(_time_bare(c, robot, args.steps))
        r, b = statistics.median(robot_r), statistics.median(bare_r)
        label = kind if kind == "empty" else f"{args.boxes} static boxes, {kind}"
        print(f"{label:<34} {r:>14.0f} {b:>13.0f} {r / b:>10.2f}")
        p.disconnect(physicsClientId=c)


if __name__ == "__main__":
    main()
