"""Perception in the loop: per-camera segments and VFH re-identification added to the observation.

:class:`PerceptionObservation` runs :mod:`perception.pipeline` on each enabled camera's RGB-D frame and
matches the frame's segments against every segment seen before in the episode (a store that grows by
each processed frame; cleared on reset). Ground truth is not used.

Cost: the pipeline runs on the CPU in the env's process, several times slower than the env's 30 Hz control
rate on 640x480 D435 frames (figures in BENCHMARKS.md, ``scripts/bench_wrapper.py``): use ``every`` to run it on
every n-th step only (between runs the last result is repeated), a smaller camera resolution, or a nearer
``max_depth``. The store adds 308 float32 (1.2 kB) per segment; ``max_stored`` caps it (oldest dropped first). It
is a :class:`~perception.descriptor_store.DescriptorStore`, indexed as it grows, so matching a frame costs about
the logarithm of the store's size, with now and then a frame that re-indexes a large run. With the overlap gate
the store also keeps each segment's surface samples and their box; the gate sees only the samples of the
segments whose box comes near the frame's (``scripts/bench_store.py``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from perception.descriptor_store import DescriptorStore
from perception.pipeline import (
    FrameSegments,
    PipelineConfig,
    StoredSegments,
    SurfaceSamples,
    label_image,
    match_segments,
    near_surface,
    process_frame,
    segment_surface,
    surface_boxes,
)
from perception.segmentation import SupervoxelSegmenter, segmenter_preset

__all__ = ["FEATURE_NAMES", "PerceptionObservation", "TUNED_SEGMENTER_PARAMS"]

# Segmentation parameters chosen for this world (see lt_env.experiments.reference).
TUNED_SEGMENTER_PARAMS = segmenter_preset("tuned")
_DEFAULT_CONFIG = PipelineConfig(min_segment_points=2000, max_depth=4.0, mutual=True, size_component=True,
                                 descriptor_points="voxels")
_ID_MAX = np.iinfo(np.int64).max
FEATURE_NAMES = ("present", "size", "u", "v", "depth", "matched", "match_distance", "match_age")


def _check_frames(env: gym.Env) -> None:
    """The wrapped env must give the raw frames; name what it gives instead (e.g. RLObservation's uint8 depth)."""
    space = env.observation_space
    if not isinstance(space, spaces.Dict):
        raise ValueError(f"PerceptionObservation needs the env's dict of raw frames, got a {type(space).__name__} "
                         "observation space (use the 'rgbd' profile)")
    for key, sub in space.spaces.items():
        if key.startswith("depth_") and (len(sub.shape) != 2 or sub.dtype != np.float32):
            raise ValueError(
                f"PerceptionObservation needs raw depth frames ('{key}' float32 HxW metres), got {sub.dtype} "
                f"{sub.shape}: wrap PerceptionObservation directly around the env and RLObservation around it")


def _planar(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:2, 3] = x, y
    return T


class PerceptionObservation(gym.Wrapper):
    """Adds ``segments_<cam>``, ``matches_<cam>``, ``match_distance_<cam>`` and ``segment_ids_<cam>``.

    Per camera: ``segments_<cam>`` int32 (H, W), the frame's segment index per pixel (0..M-1, -1 none);
    ``segment_ids_<cam>`` int64 (max_segments,), the store id given to segment i (-1 padding);
    ``matches_<cam>`` int64 (max_segments,), the store id of segment i's accepted match among earlier
    segments (-1: none); ``match_distance_<cam>`` float32 (max_segments,), its best chi-square distance
    (inf: no candidate). Beyond ``max_segments`` segments only the largest are kept (the others -1).
    ``info["perception"][cam]`` holds the k nearest store ids and distances, and each segment's store id,
    size and centroid in the odometry frame (NaN without an ``odom`` observation). With ``config.gate_radius`` > 0
    candidates are gated by position using the odometry pose (``odom`` observation) and the camera mount;
    with ``config.overlap_radius`` > 0 by shared surface (the store keeps each segment's surface samples on
    the ``overlap_leaf`` grid in the odometry frame), as the reference experiment's ``tuned_overlap``.
    The store empties on every reset unless ``across_sessions``: then only a new run (``reset(seed=...)``)
    empties it, and segments of earlier sessions are matched too (long-term re-identification).

    ``features=True`` (for learning) replaces those four keys with ``segment_features_<cam>``: float32
    (max_segments * 8,) in [0, 1], row-major (max_segments, 8): one row per kept segment (largest first,
    zero rows after), ``FEATURE_NAMES`` = present, size (share of the image's pixels), centroid u and v
    (share of the width and height), centroid depth / ``config.max_depth``, matched, match distance
    d / (d + config.threshold) (1 without a candidate), match age (frames since the matched segment was
    seen / ``max_age``, capped at 1). Ids are relative to the frame (the row); the label image is added
    only with ``label_image=True``. Without a ``config`` the default's ``min_segment_points`` (2000 at
    640x480) scales with the frames' pixels here. The wrapped env must give the raw frames (``rgb_<cam>``
    uint8 HxWx3, ``depth_<cam>`` float32 HxW metres): wrap ``RLObservation`` around this wrapper, not
    inside it.
    """

    def __init__(self, env: gym.Env, segmenter: Any | None = None, config: PipelineConfig | None = None,
                 cameras: tuple[str, ...] | None = None, every: int = 1, max_segments: int = 128,
                 max_stored: int = 100_000, across_sessions: bool = False, features: bool = False,
                 label_image: bool | None = None, max_age: int = 300):
        super().__init__(env)
        _check_frames(env)
        base = env.unwrapped
        enabled = tuple(getattr(base, "cameras", {}))
        self.cameras = tuple(enabled if cameras is None else cameras)
        for cam in self.cameras:
            if cam not in enabled:
                raise ValueError(f"cameras: {cam!r} is not an enabled camera of the env (enabled: {list(enabled)})")
        if not self.cameras:
            raise ValueError("cameras: the env has no enabled camera to run perception on")
        for name, v, lo in (("every", every, 1), ("max_segments", max_segments, 1), ("max_stored", max_stored, 1)):
            if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        if segmenter is not None and not hasattr(segmenter, "segment"):
            raise ValueError(f"segmenter must have a segment(points, colors) method, got {segmenter!r}")
        self.segmenter = segmenter if segmenter is not None else SupervoxelSegmenter(**TUNED_SEGMENTER_PARAMS)
        self.config = config if config is not None else _DEFAULT_CONFIG
        if config is None and features is True:  # the defaults' segment size scaled to the frames' pixels
            h, w = env.observation_space[f"depth_{self.cameras[0]}"].shape
            least = max(30, round(_DEFAULT_CONFIG.min_segment_points * h * w / (640 * 480)))
            self.config = dataclasses.replace(_DEFAULT_CONFIG, min_segment_points=least)
        if not isinstance(self.config, PipelineConfig):
            raise ValueError(f"config must be a PipelineConfig, got {type(self.config).__name__}")
        if not isinstance(across_sessions, bool):
            raise ValueError(f"across_sessions must be a bool, got {across_sessions!r}")
        self.every, self.max_segments, self.max_stored = int(every), int(max_segments), int(max_stored)
        self.across_sessions = across_sessions
        for name, v in (("features", features), ("label_image", label_image)):
            if v is not None and not isinstance(v, bool):
                raise ValueError(f"{name} must be a bool, got {v!r}")
        if not isinstance(max_age, int) or isinstance(max_age, bool) or max_age < 1:
            raise ValueError(f"max_age must be an integer >= 1, got {max_age!r}")
        self.features, self.max_age = features, max_age
        self.label_image = (not features) if label_image is None else label_image
        new = dict(env.observation_space.spaces)
        for cam in self.cameras:
            h, w = env.observation_space[f"depth_{cam}"].shape
            n = self.max_segments
            if self.label_image:
                new[f"segments_{cam}"] = spaces.Box(-1, np.iinfo(np.int32).max, (h, w), np.int32)
            if features:
                new[f"segment_features_{cam}"] = spaces.Box(0.0, 1.0, (n * len(FEATURE_NAMES),), np.float32)
            else:
                new[f"segment_ids_{cam}"] = spaces.Box(-1, _ID_MAX, (n,), np.int64)
                new[f"matches_{cam}"] = spaces.Box(-1, _ID_MAX, (n,), np.int64)
                new[f"match_distance_{cam}"] = spaces.Box(0.0, np.inf, (n,), np.float32)
        self.observation_space = spaces.Dict(new)
        self._infos: dict[str, dict] = {}  # camera_info per camera: K and the nominal mount never change
        self._clear()

    def _clear(self) -> None:
        self._store = DescriptorStore(308, self.max_stored)  # descriptors and ids, indexed as they come
        self._xyz = np.zeros((0, 3))
        self._surf_pts = np.zeros((0, 3))  # surface samples of the stored segments (overlap gate only)
        self._surf_rows = np.zeros(0, np.int64)  # their store row, ascending
        self._surf_box = np.zeros((0, 6))  # per stored row: its samples' lower and upper corner (empty: inf, -inf)
        self._surf_count = np.zeros(0, np.int64)  # per stored row: its number of samples
        self._next_id = 0
        self._frame_of = np.zeros(0, np.int64)  # per store id: the processed frame it came from (match ages)
        self._frames = 0
        self._steps = 0
        self._last: dict[str, np.ndarray] = {}
        self._last_info: dict[str, dict] = {}

    @property
    def stored(self) -> int:
        """Segments in the store."""
        return len(self._store)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None or not self.across_sessions:
            self._clear()  # a new run (or, by default, every session) starts with an empty store
        else:
            self._steps = 0
        return self._augment(obs, info, force=True)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        obs, info = self._augment(obs, info, force=False)
        return obs, reward, terminated, truncated, info

    def _info(self, cam: str) -> dict:
        info = self._infos.get(cam)
        if info is None:
            info = self._infos[cam] = self.env.unwrapped.camera_info(cam)
        return info

    def _camera_pose(self, cam: str, odom: np.ndarray | None) -> np.ndarray | None:
        if odom is None:
            return None
        T_base = self._info(cam)["T_base_optical"]
        return _planar(float(odom[0]), float(odom[1]), float(odom[2])) @ T_base

    def _augment(self, obs: dict, info: dict, force: bool) -> tuple[dict, dict]:
        if force or self._steps % self.every == 0:
            self._run(obs)
        out = dict(obs)
        out.update(self._last)
        info = dict(info)
        info["perception"] = self._last_info
        return out, info

    def _run(self, obs: dict) -> None:
        frames: list[tuple[str, FrameSegments]] = []
        odom = obs.get("odom")
        for cam in self.cameras:
            K = self._info(cam)["K"]
            frames.append((cam, process_frame(obs[f"rgb_{cam}"], obs[f"depth_{cam}"], K, self.segmenter,
                                              self.config, self._camera_pose(cam, odom))))
        cfg = self.config
        gated = cfg.gate_radius > 0 or cfg.overlap_radius > 0
        index = None if gated else self._store
        desc, ids = self._store.descriptors, self._store.ids
        if cfg.overlap_radius > 0:  # per frame its near samples, below
            stored = StoredSegments(desc, ids, self._xyz, SurfaceSamples(self._surf_pts, self._surf_rows))
        elif cfg.gate_radius > 0:
            stored = StoredSegments(desc, ids, self._xyz)
        else:
            stored = StoredSegments(desc, ids)
        new_desc, new_ids, new_xyz, new_surf, new_box = [], [], [], [], []
        n_stored = row0 = len(self._store)
        for cam, fr in frames:
            m = len(fr)
            gids = np.arange(self._next_id, self._next_id + m, dtype=np.int64)
            self._next_id += m
            surf = None  # the frame's surface samples (overlap gate, frames with a pose)
            if cfg.overlap_radius > 0 and fr.pose is not None:
                surf = segment_surface(fr, cfg.overlap_leaf)
            if n_stored and m:
                if surf is not None:
                    stored = StoredSegments(desc, ids, self._xyz, self._near_surface(surf.points, cfg.overlap_radius))
                res = match_segments(fr, stored, cfg, index)
                best, near, dist = res.best, res.neighbours, res.distances
            else:
                best = np.full(m, -1, np.int64)
                near = np.full((m, self.config.k), -1, np.int64)
                dist = np.full((m, self.config.k), np.inf)
            keep = np.argsort(-fr.sizes, kind="stable")[: self.max_segments]
            n = self.max_segments
            ids_vec, match_vec = np.full(n, -1, np.int64), np.full(n, -1, np.int64)
            dist_vec = np.full(n, np.inf, np.float32)
            keep.sort()
            ids_vec[: keep.size] = gids[keep]
            match_vec[: keep.size] = best[keep]
            dist_vec[: keep.size] = dist[keep, 0] if m else []
            h, w = obs[f"depth_{cam}"].shape
            if self.label_image:
                img = label_image(fr, (h, w))
                if keep.size < m:  # renumber the kept segments 0..n-1, the others -> -1
                    lut = np.full(m + 1, -1, np.int32)
                    lut[keep] = np.arange(keep.size, dtype=np.int32)
                    img = lut[img]  # index -1 -> the last entry, -1
                self._last[f"segments_{cam}"] = img
            if self.features:
                self._last[f"segment_features_{cam}"] = self._feature_rows(cam, fr, keep, best, dist, (h, w))
            else:
                self._last[f"segment_ids_{cam}"] = ids_vec
                self._last[f"matches_{cam}"] = match_vec
                self._last[f"match_distance_{cam}"] = dist_vec
            xyz = fr.centroids_world() if fr.pose is not None else np.full((m, 3), np.nan)
            self._last_info[cam] = {"segment_ids": gids, "neighbours": near, "distances": dist, "best": best,
                                    "sizes": fr.sizes, "centroids": xyz}
            new_desc.append(fr.descriptors)
            new_ids.append(gids)
            new_xyz.append(xyz)
            if cfg.overlap_radius > 0:
                sp, sl = (surf.points, surf.rows) if surf is not None else (np.zeros((0, 3)), np.zeros(0, np.int64))
                new_surf.append((sp, sl + row0))
                new_box.append(surface_boxes(sp, sl, m))
            row0 += m
        self._frame_of = np.concatenate([self._frame_of, np.full(self._next_id - self._frame_of.size, self._frames)])
        self._frames += 1
        cut = max(0, row0 - self.max_stored)  # the oldest rows fall out of the store
        self._store.add(np.concatenate(new_desc), np.concatenate(new_ids))  # evicts the same oldest rows
        self._xyz = np.concatenate([self._xyz, *new_xyz])[cut:]
        if cfg.overlap_radius > 0:
            pts = np.concatenate([self._surf_pts, *(sp for sp, _ in new_surf)])
            rows = np.concatenate([self._surf_rows, *(sl for _, sl in new_surf)])
            first = int(np.searchsorted(rows, cut))  # rows ascending: the evicted ones' samples come first
            self._surf_pts, self._surf_rows = pts[first:], rows[first:] - cut
            self._surf_box = np.concatenate([self._surf_box, *(b for b, _ in new_box)])[cut:]
            self._surf_count = np.concatenate([self._surf_count, *(c for _, c in new_box)])[cut:]

    def _feature_rows(self, cam: str, fr: FrameSegments, keep: np.ndarray, best: np.ndarray, dist: np.ndarray,
                      shape: tuple[int, int]) -> np.ndarray:
        """The ``segment_features_<cam>`` rows of the kept segments, largest first (see the class docstring)."""
        out = np.zeros((self.max_segments, len(FEATURE_NAMES)), np.float32)
        if keep.size == 0:
            return out
        order = keep[np.argsort(-fr.sizes[keep], kind="stable")]
        h, w = shape
        K = np.asarray(self._info(cam)["K"], dtype=np.float64)
        c = fr.centroids[order]
        z = np.maximum(c[:, 2], 1e-6)
        d = dist[order, 0] if dist.size else np.full(order.size, np.inf)
        b = best[order]
        age = np.zeros(order.size)
        age[b >= 0] = (self._frames - self._frame_of[b[b >= 0]]) / self.max_age
        thr = float(self.config.threshold)
        finite = np.isfinite(d)
        dd = np.where(finite, d, 0.0)
        rows = np.column_stack([np.ones(order.size), fr.sizes[order] / float(h * w),
                                (K[0, 0] * c[:, 0] / z + K[0, 2]) / w, (K[1, 1] * c[:, 1] / z + K[1, 2]) / h,
                                c[:, 2] / self.config.max_depth, b >= 0,
                                np.where(finite, dd / (dd + thr), 1.0), age])
        out[: order.size] = np.clip(np.nan_to_num(rows, nan=0.0), 0.0, 1.0)
        return out.ravel()

    def _near_surface(self, query_pts: np.ndarray, radius: float) -> SurfaceSamples:
        """The stored samples that can vote in the overlap gate, with the counts (a box test per stored segment)."""
        return near_surface(SurfaceSamples(self._surf_pts, self._surf_rows), self._surf_box, self._surf_count,
                            query_pts, radius)
