"""A laser-like range scan from rows of a depth image (as ROS's depthimage_to_laserscan, with a height band).

Each read pixel becomes a point in the base frame (nominal intrinsics and mount, what the robot knows); points
between two heights above the floor are obstacles; per beam (a group of image columns) the scan holds the
horizontal distance from the base centre to the nearest one, ``max_range`` where there is none.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["RangeScanner"]


class RangeScanner:
    """Scans of ``beams`` ranges from ``rows`` evenly spaced rows of (H, W) depth images of one camera."""

    def __init__(self, K: np.ndarray, T_base_optical: np.ndarray, size: tuple[int, int], beams: int, rows: int,
                 heights: Sequence[float] = (0.05, 2.0), max_range: float = 5.0) -> None:
        w, h = (int(v) for v in size)
        if not 1 <= beams <= w:
            raise ValueError(f"beams must be in 1..{w} (the image width), got {beams!r}")
        if rows < 1:
            raise ValueError(f"rows must be >= 1, got {rows!r}")
        if not heights[0] < heights[1]:
            raise ValueError(f"heights must be (low, high) with low < high, got {list(heights)}")
        if not max_range > 0:
            raise ValueError(f"max_range must be > 0, got {max_range!r}")
        K = np.asarray(K, dtype=np.float64)
        T = np.asarray(T_base_optical, dtype=np.float64)
        self.size, self.heights, self.max_range = (w, h), (float(heights[0]), float(heights[1])), float(max_range)
        self.rows = np.unique(np.round(np.linspace(0, h - 1, min(rows, h))).astype(np.int64))
        u, v = np.meshgrid(np.arange(w) + 0.5, self.rows + 0.5)
        ray = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)])
        self._rays = np.einsum("ij,jrc->irc", T[:3, :3], ray)  # base-frame ray per metre of depth
        self._origin = T[:3, 3].copy()
        self._starts = (np.arange(beams) * w) // beams
        mid = np.stack([(np.arange(w) + 0.5 - K[0, 2]) / K[0, 0], np.zeros(w), np.ones(w)])
        r = T[:3, :3] @ mid
        angles = np.arctan2(r[1], r[0])
        ends = np.append(self._starts[1:], w)
        self.bearings = np.array([angles[a:b].mean() for a, b in zip(self._starts, ends, strict=True)])  # rad, +left

    @property
    def beams(self) -> int:
        return int(self._starts.size)

    def scan(self, depth: np.ndarray) -> np.ndarray:
        """Ranges (m, float64, ``beams``) of a depth image (metres, 0 = invalid)."""
        r = self._column_ranges(np.asarray(depth))[0].min(axis=0)
        return np.minimum(np.minimum.reduceat(r, self._starts), self.max_range)

    def points(self, depth: np.ndarray) -> np.ndarray:
        """Base-frame (x, y) of each beam's nearest obstacle point, (``beams``, 2) float64, NaN where the beam
        has none nearer than ``max_range``: where the ranges of :meth:`scan` were measured."""
        return self.scan_and_points(depth)[1]

    def scan_and_points(self, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`scan` and :meth:`points` of one depth image, its pixels read once."""
        r, p = self._column_ranges(np.asarray(depth))
        cols = np.arange(r.shape[1])
        row = r.argmin(axis=0)
        rc = r[row, cols]
        ranges = np.minimum(np.minimum.reduceat(rc, self._starts), self.max_range)
        out = np.full((self.beams, 2), np.nan)
        ends = np.append(self._starts[1:], r.shape[1])
        for k, (a, b) in enumerate(zip(self._starts, ends, strict=True)):
            c = a + int(rc[a:b].argmin())
            if rc[c] < self.max_range:
                out[k] = p[0, row[c], c], p[1, row[c], c]
        return ranges, out

    def _column_ranges(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal range (inf: no obstacle) of every read pixel, (rows, W), and its base-frame point."""
        if d.shape != (self.size[1], self.size[0]):
            raise ValueError(f"depth image must have shape {(self.size[1], self.size[0])}, got {d.shape}")
        d = d[self.rows].astype(np.float64)
        p = self._rays * d + self._origin[:, None, None]
        ok = (d > 0) & (p[2] >= self.heights[0]) & (p[2] <= self.heights[1])
        return np.where(ok, np.hypot(p[0], p[1]), np.inf), p

    @classmethod
    def for_camera(cls, env, camera: str, beams: int, rows: int, heights: Sequence[float] = (0.05, 2.0),
                   max_range: float = 5.0) -> RangeScanner:
        """The scanner of one of ``env``'s cameras (its ``camera_info``)."""
        info = env.camera_info(camera)
        return cls(info["K"], info["T_base_optical"], (info["width"], info["height"]), beams, rows, heights, max_range)
