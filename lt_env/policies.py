"""Scripted policies: a waypoint patrol that drives on its own odometry, for demos, recordings and tests."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["WaypointPatrol"]


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class WaypointPatrol:
    """Drive through map-frame waypoints ``(x, y)`` in order, looping, using only odometry.

    The odom frame starts at ``start`` (the spawn pose, x, y, yaw in the map frame), so the waypoints
    are mapped into it once; odometry drift therefore shows up as a drift of the driven path, as on a
    real robot. Pass ``ground_truth_pose`` to :meth:`act` to correct with ground truth instead.
    """

    def __init__(
        self,
        waypoints: Sequence[Sequence[float]],
        start: Sequence[float],
        *,
        tolerance: float = 0.3,
        gain: float = 1.5,
        heading_gain: float = 2.0,
        loop: bool = True,
    ) -> None:
        wp = np.asarray(waypoints, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) == 0:
            raise ValueError(f"waypoints must be a non-empty (N, 2) sequence, got shape {wp.shape}")
        if not np.all(np.isfinite(wp)):
            raise ValueError("waypoints must be finite")
        self.waypoints = wp
        self.start = np.asarray(start, dtype=np.float64)
        self.tolerance, self.gain, self.heading_gain, self.loop = tolerance, gain, heading_gain, loop
        x0, y0, th0 = self.start
        c, s = math.cos(th0), math.sin(th0)
        d = wp - (x0, y0)
        self._wp_odom = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
        self.index = 0
        self.laps = 0

    def reset(self) -> None:
        self.index = 0
        self.laps = 0

    def act(self, odom: np.ndarray, ground_truth_pose: Sequence[float] | None = None) -> np.ndarray:
        """Normalised twist ``(vx, vy, wz)`` towards the current waypoint."""
        if ground_truth_pose is not None:
            x, y, yaw = ground_truth_pose
            targets = self.waypoints
        else:
            x, y, yaw = float(odom[0]), float(odom[1]), float(odom[2])
            targets = self._wp_odom
        tx, ty = targets[self.index]
        if math.hypot(tx - x, ty - y) < self.tolerance:
            self.index += 1
            if self.index == len(targets):
                self.laps += 1
                self.index = 0 if self.loop else len(targets) - 1
            tx, ty = targets[self.index]
        dx, dy = tx - x, ty - y
        c, s = math.cos(yaw), math.sin(yaw)
        bx, by = c * dx + s * dy, -s * dx + c * dy
        heading_err = _wrap(math.atan2(dy, dx) - yaw) if math.hypot(dx, dy) > 1e-6 else 0.0
        v = np.array([bx, by]) * self.gain
        # Slow down while the heading is far off, so the robot turns before it drives.
        v *= max(0.0, math.cos(heading_err))
        norm = float(np.max(np.abs(v))) if v.size else 0.0
        if norm > 1.0:
            v /= norm
        wz = float(np.clip(self.heading_gain * heading_err, -1.0, 1.0))
        return np.array([v[0], v[1], wz], dtype=np.float32)

    @property
    def done(self) -> bool:
        """True after the last waypoint when not looping."""
        return not self.loop and self.laps > 0
