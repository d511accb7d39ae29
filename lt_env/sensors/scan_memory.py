"""A short memory of range scans kept in the odom frame: the nearest remembered obstacle in sectors all around.

A camera sees ahead only (the light profile's ~55 deg), and not the last half metre before the base (the depth's
minimum range, the top camera's downward tilt): what the robot drives beside or onto was seen earlier. Each
scan's obstacle points (base frame) are moved into the odom frame by the odometry estimate and kept for
``length`` scans; the memory reads them back in the present base frame as the nearest point per sector of
``2 pi / sectors`` around the base centre (like a rolling local costmap). Only points nearer than
``keep_range`` when seen are kept: farther, the floor's stereo noise reads as obstacles, which carried along as
the robot drives on would crowd in on it.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

__all__ = ["ScanMemory"]


class ScanMemory:
    """The last ``length`` scans' obstacle points (odom frame), read as ``sectors`` nearest ranges (m)."""

    def __init__(self, length: int, sectors: int, keep_range: float, max_range: float) -> None:
        if length < 1:
            raise ValueError(f"length must be >= 1, got {length!r}")
        if sectors < 1:
            raise ValueError(f"sectors must be >= 1, got {sectors!r}")
        if not 0 < keep_range:
            raise ValueError(f"keep_range must be > 0, got {keep_range!r}")
        if not 0 < max_range:
            raise ValueError(f"max_range must be > 0, got {max_range!r}")
        self.length, self.sectors = int(length), int(sectors)
        self.keep_range, self.max_range = float(keep_range), float(max_range)
        self._scans: deque[np.ndarray] = deque(maxlen=self.length)

    def reset(self) -> None:
        """Forget every scan (a new episode: a new odom frame)."""
        self._scans.clear()

    def update(self, points: np.ndarray, odom: np.ndarray) -> np.ndarray:
        """Remember this scan's base-frame ``points`` ((N, 2), NaN rows: none) seen at odometry pose ``odom``
        (x, y, yaw, ...); the nearest remembered range per sector now, (``sectors``,) float64 in
        [0, ``max_range``]; sector k spans bearings [-pi + k w, -pi + (k + 1) w), w = 2 pi / sectors."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        p = p[np.isfinite(p).all(axis=1)]
        p = p[np.hypot(p[:, 0], p[:, 1]) < self.keep_range]
        x, y, yaw = (float(v) for v in np.asarray(odom, dtype=np.float64)[:3])
        c, s = math.cos(yaw), math.sin(yaw)
        self._scans.append(np.column_stack([x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]]))
        q = np.concatenate(list(self._scans)) - (x, y)
        bx, by = c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1]
        k = np.floor((np.arctan2(by, bx) + math.pi) * (self.sectors / (2.0 * math.pi))).astype(np.int64)
        out = np.full(self.sectors, self.max_range)
        np.minimum.at(out, np.clip(k, 0, self.sectors - 1), np.hypot(bx, by))
        return out
