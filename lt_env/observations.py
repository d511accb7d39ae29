"""Observation profiles for learning, one object each (HighwayEnv's observation types): ``space()``, ``observe()``.

``gym.make(..., obs=PROFILE)`` picks one; the env's sensors stay as they are and the profile turns their
frame and the task's features into what the agent gets:

- ``rgbd``: the sensors' dict (``rgb_<cam>`` uint8, ``depth_<cam>`` float32 metres, ``odom``) plus the task's keys
  (PointNav's ``goal``); ``LTWarehouse-v0``'s observation.
- ``depth``: ``depth_<cam>`` uint8 (h, w, 1) images (0 invalid, 255 at ``max_range``) and ``state``.
- ``scan``: a laser-like range vector from rows of one camera's depth image (with ``scan_memory``, the nearest
  obstacles remembered all around), then the ``state`` vector (flat Box).
- ``state``: the task's features (from odometry) and the odometry (flat Box); with ``map_pose`` also the map pose
  the robot knows (start pose and odometry) and the goal's map position.

Each profile brings the sensor settings it is made for (``SENSOR_DEFAULTS``; for ChangeFind, whose measure looks
through the cameras, ``scan`` and ``state`` keep both light cameras); keyword arguments given to ``gym.make`` win
over them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from gymnasium import spaces

from lt_env.config import ObservationConfig
from lt_env.sensors.range_scan import RangeScanner
from lt_env.sensors.scan_memory import ScanMemory

if TYPE_CHECKING:
    from lt_env.env import LTWarehouseEnv

__all__ = ["PROFILES", "SENSOR_DEFAULTS", "ObservationType", "make_observation", "map_features",
           "odometry_features", "sensor_defaults"]

_POSE_SCALE = 30.0  # m, odometry x, y are divided by this (and clipped to [-1, 1])

# The light profiles render what they read and no more (no instance masks: ground_truth_masks=True adds them).
SENSOR_DEFAULTS: dict[str, dict[str, Any]] = {
    "rgbd": {},
    "depth": {"cameras": ["top"], "width": 64, "height": 48, "ground_truth_masks": False},
    "scan": {"cameras": ["top"], "width": 64, "height": 48, "ground_truth_masks": False},
    "state": {"cameras": [], "ground_truth_masks": False},
}
_NESTED = {"width": "camera", "height": "camera"}  # a default is skipped when its section is given as a dict
# Tasks whose measures look through the cameras: the light profiles keep both light cameras there (the scan reads
# the first), as the shelves' upper levels show only in the low camera tilted up and the floor only in the high one.
_SEEING_TASKS = ("changefind",)


def sensor_defaults(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` with the sensor settings of their ``obs`` profile filled in where they do not set them."""
    profile = kwargs.get("obs", "rgbd")
    if profile not in SENSOR_DEFAULTS:
        return kwargs  # make_config names the bad profile
    defaults = SENSOR_DEFAULTS[profile]
    if profile in ("scan", "state") and kwargs.get("task") in _SEEING_TASKS:
        defaults = {**SENSOR_DEFAULTS["scan"], "cameras": ["top", "bottom"]}
    out = dict(kwargs)
    for key, value in defaults.items():
        if key not in kwargs and _NESTED.get(key) not in kwargs:
            out[key] = value
    return out


def odometry_features(odom: np.ndarray, max_linear: float, max_angular: float) -> np.ndarray:
    """Odometry (x, y, yaw, vx, vy, wz) as 7 numbers in [-1, 1]: x/30 m, y/30 m, cos, sin yaw, scaled speeds."""
    x, y, yaw, vx, vy, wz = (float(v) for v in odom[:6])
    f = np.array([x / _POSE_SCALE, y / _POSE_SCALE, math.cos(yaw), math.sin(yaw),
                  vx / max_linear, vy / max_linear, wz / max_angular], dtype=np.float32)
    return np.clip(f, -1.0, 1.0)


def map_features(env: LTWarehouseEnv, odom: np.ndarray) -> np.ndarray:
    """The pose in the map frame as the robot knows it, the episode's start pose composed with the odometry
    ``odom``: x, y over the building's half size, cos, sin yaw; then the goal's map x, y (tasks with a goal in the
    odom frame, ``goal_odom``), clipped to [-1, 1]."""
    x0, y0, yaw0 = env.start_pose
    xmin, ymin, xmax, ymax = env.scenario.bounds
    cx, cy, hx, hy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0, (xmax - xmin) / 2.0, (ymax - ymin) / 2.0
    c, s = math.cos(yaw0), math.sin(yaw0)

    def in_map(px: float, py: float) -> list[float]:
        return [(x0 + c * px - s * py - cx) / hx, (y0 + s * px + c * py - cy) / hy]

    ox, oy, oyaw = (float(v) for v in odom[:3])
    f = [*in_map(ox, oy), math.cos(yaw0 + oyaw), math.sin(yaw0 + oyaw)]
    goal = getattr(env.task, "goal_odom", None)
    if goal is not None:
        f += in_map(float(goal[0]), float(goal[1]))
    return np.clip(np.array(f, dtype=np.float32), -1.0, 1.0)


class ObservationType:
    """A profile: the space of its observations and how a sensor frame becomes one."""

    name: ClassVar[str] = ""

    def __init__(self, env: LTWarehouseEnv, config: ObservationConfig) -> None:
        self.env, self.config = env, config

    def space(self) -> spaces.Space:
        raise NotImplementedError

    def observe(self, sensors: dict[str, np.ndarray]) -> Any:
        raise NotImplementedError

    def reset(self) -> None:
        """A new episode starts (before its first ``observe``): profiles with a memory forget."""

    # the state vector the light profiles share: the task's features, the odometry, with map_pose the map pose
    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.env.task.features_bounds()
        n = 7 + ((6 if hasattr(self.env.task, "goal_odom") else 4) if self.config.map_pose else 0)
        return np.concatenate([lo, -np.ones(n, np.float32)]), np.concatenate([hi, np.ones(n, np.float32)])

    def state(self, sensors: dict[str, np.ndarray]) -> np.ndarray:
        robot = self.env.config.robot
        odo = odometry_features(sensors["odom"], robot.max_linear_speed, robot.max_angular_speed)
        parts = [self.env.task.features(), odo]
        if self.config.map_pose:
            parts.append(map_features(self.env, sensors["odom"]))
        return np.concatenate(parts).astype(np.float32)


class RGBDObservation(ObservationType):
    """The sensors' dict as the env makes it, with the task's keys added."""

    name = "rgbd"

    def space(self) -> spaces.Dict:
        return spaces.Dict({**self.env.sensor_space.spaces, **self.env.task.observation_space()})

    def observe(self, sensors: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        extra = self.env.task.observation()
        return {**sensors, **extra} if extra else sensors


class StateObservation(ObservationType):
    """The task's features and the odometry, float32 in their bounds."""

    name = "state"

    def space(self) -> spaces.Box:
        lo, hi = self.state_bounds()
        return spaces.Box(lo, hi, dtype=np.float32)

    def observe(self, sensors: dict[str, np.ndarray]) -> np.ndarray:
        return self.state(sensors)


class ScanObservation(ObservationType):
    """``scan_beams`` ranges / ``max_range`` in [0, 1] from ``scan_rows`` rows of one camera, with ``scan_memory``
    the ``scan_sectors`` nearest remembered ranges all around / ``max_range``, then the state."""

    name = "scan"

    def __init__(self, env: LTWarehouseEnv, config: ObservationConfig) -> None:
        super().__init__(env, config)
        self.camera = config.scan_camera or env.config.cameras[0]
        self.scanner = RangeScanner.for_camera(env, self.camera, config.scan_beams, config.scan_rows,
                                               config.scan_heights, config.max_range)
        self.memory = ScanMemory(config.scan_memory, config.scan_sectors, config.scan_memory_range,
                                 config.max_range) if config.scan_memory else None

    def space(self) -> spaces.Box:
        lo, hi = self.state_bounds()
        n = self.config.scan_beams + (self.config.scan_sectors if self.memory is not None else 0)
        return spaces.Box(np.concatenate([np.zeros(n, np.float32), lo]), np.concatenate([np.ones(n, np.float32), hi]),
                          dtype=np.float32)

    def reset(self) -> None:
        if self.memory is not None:
            self.memory.reset()

    def observe(self, sensors: dict[str, np.ndarray]) -> np.ndarray:
        depth = sensors[f"depth_{self.camera}"]
        if self.memory is None:
            parts = [(self.scanner.scan(depth) / self.config.max_range).astype(np.float32)]
        else:
            ranges, points = self.scanner.scan_and_points(depth)
            ring = self.memory.update(points, sensors["odom"])
            parts = [(ranges / self.config.max_range).astype(np.float32),
                     (ring / self.config.max_range).astype(np.float32)]
        return np.concatenate([*parts, self.state(sensors)])


class DepthObservation(ObservationType):
    """``depth_<cam>`` uint8 (h, w, 1) per enabled camera (every ``depth_downscale``-th pixel) and ``state``."""

    name = "depth"

    def space(self) -> spaces.Dict:
        s = self.config.depth_downscale
        cam = self.env.config.camera
        h, w = -(-cam.height // s), -(-cam.width // s)
        lo, hi = self.state_bounds()
        out: dict[str, spaces.Space] = {f"depth_{name}": spaces.Box(0, 255, (h, w, 1), np.uint8)
                                        for name in self.env.config.cameras}
        out["state"] = spaces.Box(lo, hi, dtype=np.float32)
        return spaces.Dict(out)

    def observe(self, sensors: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        s, m = self.config.depth_downscale, self.config.max_range
        out = {}
        for name in self.env.config.cameras:
            d = sensors[f"depth_{name}"][::s, ::s]
            out[f"depth_{name}"] = np.rint(np.clip(d * (255.0 / m), 0.0, 255.0)).astype(np.uint8)[:, :, None]
        out["state"] = self.state(sensors)
        return out


PROFILES: dict[str, type[ObservationType]] = {
    cls.name: cls for cls in (RGBDObservation, DepthObservation, ScanObservation, StateObservation)
}


def make_observation(env: LTWarehouseEnv) -> ObservationType:
    """The profile ``env.config.observation.profile`` names."""
    cfg = env.config.observation
    return PROFILES[cfg.profile](env, cfg)
