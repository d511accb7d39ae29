"""Long-term object memory: landmarks built from segments over frames and sessions, and what changed.

A landmark is what the segments of one place fuse into: surface samples on a grid (map frame), their centroid
and extent, a mean VFH descriptor, first / last seen as (session, time), times seen and a state (static,
semi-static: it appeared or vanished between sessions, dynamic: it vanished while in view). Every frame also
runs an expected-visibility test on the landmarks in front of the camera: a surface sample inside the frustum
is *seen* where the frame's depth lies on it, *seen through* where the depth lies behind it (the surface is not
there) and *not looked at* where the depth lies in front (occluded) or is invalid. At a session's end the
evidence becomes changes, as ChangeSim labels them: ``missing`` (a landmark of earlier visits seen through),
``new`` (a landmark first seen now where the previous visit saw through), ``moved`` (a missing and a new one
alike in descriptor and size), ``replaced`` (a missing and a new one at the same place). Ground truth is never
used here.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from perception.atomic import atomic_write
from perception.checks import check_number, check_positive_int
from perception.label_stats import cell_means
from perception.matching import chi_square
from perception.pipeline import FrameSegments

__all__ = ["STATES", "MemoryConfig", "ObjectMemory", "MemoryFileError"]

STATES = ("static", "semi-static", "dynamic")
_FORMAT = "lt-object-memory/1"


class MemoryFileError(ValueError):
    """A memory file that cannot be read (missing, truncated, corrupt or of another format); names the file."""


@dataclass(frozen=True)
class MemoryConfig:
    """Parameters of :class:`ObjectMemory` (lengths in metres)."""

    leaf: float = 0.05  # grid of a landmark's surface samples
    max_samples: int = 96  # surface samples kept per landmark
    associate_radius: float = 0.08  # a segment sample within this of a landmark sample overlaps it
    min_overlap: float = 0.3  # share of a segment's samples on a landmark to fuse into it
    depth_tolerance: float = 0.1  # measured depth within this of a sample's: seen; beyond it: seen through
    max_depth: float = 4.0  # samples farther along the optical axis are not tested
    min_extent: float = 0.15  # landmarks whose largest side is outside [min_extent, max_extent] are
    max_extent: float = 1.2  # not objects (noise, structure): they never give a change
    split_cell: float = 0.6  # segments larger than max_extent are cut into cubes of this side, one landmark each
    min_seen: int = 2  # frames a landmark must be seen in before it can be new
    min_evidence: int = 12  # sample tests (seen + seen through) a verdict needs
    missing_ratio: float = 0.6  # share seen through of the tested samples to call a landmark gone
    keep_ratio: float = 0.3  # share seen of the tested samples above which a landmark is still there
    match_threshold: float = 150.0  # chi-square distance under which a missing and a new landmark are one moved
    size_ratio: float = 1.5  # ... and their extents differ by less than this factor
    replace_radius: float = 0.35  # a missing and a new landmark this near are one replaced
    merge_radius: float = 0.3  # reports of one kind nearer than this are one change
    floor_height: float = 0.1  # map-frame z below which points are floor, not part of a landmark
    keyframe_every: int = 3  # every n-th frame of a session is kept to test later landmarks against
    max_keyframes: int = 400

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "int":
                check_positive_int(f.name, v)
            else:
                check_number(f.name, v)
        for name in ("min_overlap", "missing_ratio", "keep_ratio"):
            if getattr(self, name) > 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)!r}")
        if self.min_extent >= self.max_extent:
            raise ValueError(f"min_extent ({self.min_extent}) must be < max_extent ({self.max_extent})")


@nb.njit(cache=True)
def _cell_code(p: np.ndarray, leaf: float) -> np.int64:
    """A sample's grid cell as one integer (21 bits an axis, wrapping like numpy's int64 arithmetic)."""
    return (np.int64(np.floor(p[0] / leaf)) * np.int64(1 << 42) + np.int64(np.floor(p[1] / leaf)) * np.int64(1 << 21)
            + np.int64(np.floor(p[2] / leaf)))


@nb.njit(cache=True)
def _fuse_parts(best, part_seg, starts, counts, sp, descriptors, samples, n_samples, centroid, lo, hi, desc, seen,
                seen_now, present, state, last_session, last_time, session, t, ids, leaf, max_samples):
    """Each part (in order) into its landmark ``best[i]``: samples in cells the landmark has none in yet join it
    (evenly thinned to the room left), its centroid and box follow; the descriptor's running mean, the counts and
    the times change once a frame per landmark; a segment's landmark is that of its largest part."""
    touched = np.zeros(seen.shape[0], np.bool_)
    size = np.zeros(ids.shape[0])
    for i in range(best.shape[0]):
        j = best[i]
        if j < 0:
            continue
        k = n_samples[j]
        a, n = starts[i], counts[i]
        keep = np.ones(n, np.bool_)
        if k:
            have = np.empty(k, np.int64)
            for r in range(k):
                have[r] = _cell_code(samples[j, r], leaf)
            for r in range(n):
                c = _cell_code(sp[a + r], leaf)
                for q in range(k):
                    if have[q] == c:
                        keep[r] = False
                        break
        sel = np.flatnonzero(keep)
        room = max_samples - k
        if sel.shape[0] > room:  # numpy's linspace(0, len - 1, room), truncated
            if room > 1:
                step = (sel.shape[0] - 1) / (room - 1)
                pick = np.empty(room, np.int64)
                for r in range(room - 1):
                    pick[r] = np.int64(r * step)
                pick[room - 1] = sel.shape[0] - 1
                sel = sel[pick]
            else:
                sel = sel[:room]
        if sel.shape[0]:
            for r in range(sel.shape[0]):
                for c in range(3):  # element by element: a row copy compiles numba's shape-mismatch error path
                    samples[j, k + r, c] = sp[a + sel[r], c]
            k += sel.shape[0]
            n_samples[j] = k
            for c in range(3):
                tot, mn, mx = 0.0, samples[j, 0, c], samples[j, 0, c]
                for r in range(k):
                    x = samples[j, r, c]
                    tot += x
                    mn = min(mn, x)
                    mx = max(mx, x)
                centroid[j, c], lo[j, c], hi[j, c] = tot / k, mn, mx
        g = part_seg[i]
        if not touched[j]:
            w = seen[j]
            for c in range(desc.shape[1]):
                desc[j, c] = np.float32((np.float64(desc[j, c]) * w + np.float64(descriptors[g, c])) / (w + 1))
            seen[j] += 1
            seen_now[j] += 1
            touched[j] = True
        if not present[j]:  # seen again after it was reported gone
            present[j] = True
            state[j] = 1
        last_session[j], last_time[j] = session, t
        if counts[i] > size[g]:
            ids[g], size[g] = j, counts[i]


def _check_pose(T: object) -> np.ndarray:
    M = np.asarray(T, dtype=np.float64) if isinstance(T, list | tuple | np.ndarray) else None
    if M is None or M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise ValueError(f"T_map_camera must be a finite 4x4 matrix, got {getattr(M, 'shape', type(T).__name__)}")
    if not np.allclose(M[3], [0, 0, 0, 1]) or not np.allclose(M[:3, :3] @ M[:3, :3].T, np.eye(3), atol=1e-6):
        raise ValueError("T_map_camera must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return M


class ObjectMemory:
    """Landmarks over sessions and the changes between visits (see the module docstring)."""

    _ARRAYS = ("desc", "centroid", "lo", "hi", "samples", "n_samples", "first_session", "first_time",
               "last_session", "last_time", "seen", "state", "present", "hit", "through", "seen_now")

    def __init__(self, config: MemoryConfig | None = None):
        self.config = config if config is not None else MemoryConfig()
        if not isinstance(self.config, MemoryConfig):
            raise ValueError(f"config must be a MemoryConfig, got {type(self.config).__name__}")
        self._clear()

    # ------------------------------------------------------------------ state
    def _clear(self) -> None:
        S = self.config.max_samples
        self.n = 0
        self.desc = np.zeros((0, 308), np.float32)
        self.centroid = np.zeros((0, 3))
        self.lo = np.zeros((0, 3))
        self.hi = np.zeros((0, 3))
        self.samples = np.zeros((0, S, 3))
        self.n_samples = np.zeros(0, np.int64)
        self.first_session = np.zeros(0, np.int64)
        self.first_time = np.zeros(0)
        self.last_session = np.zeros(0, np.int64)
        self.last_time = np.zeros(0)
        self.seen = np.zeros(0, np.int64)
        self.state = np.zeros(0, np.int64)
        self.present = np.zeros(0, bool)
        self.hit = np.zeros(0, np.int64)  # this session's sample tests: seen, seen through
        self.through = np.zeros(0, np.int64)
        self.seen_now = np.zeros(0, np.int64)  # frames of this session that fused a segment into it
        self.session = 0
        self.frames = 0
        self.reports: list[dict] = []
        self._keyframes: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # this session's (depth, K, T)
        self._previous: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # the previous session's

    def __len__(self) -> int:
        return self.n

    def _grow(self, extra: int) -> None:
        need = self.n + extra
        if need <= len(self.seen):
            return
        cap = max(need, 2 * len(self.seen), 256)
        for name in self._ARRAYS:
            a = getattr(self, name)
            b = np.zeros((cap,) + a.shape[1:], a.dtype)
            b[: self.n] = a[: self.n]
            setattr(self, name, b)

    def _view(self, name: str) -> np.ndarray:
        return getattr(self, name)[: self.n]

    # ------------------------------------------------------------------ frames
    def update(self, frame: FrameSegments, T_map_camera: np.ndarray, session: int, time: float, *,
               depth: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Fuse a processed frame (camera-frame segments) seen at ``T_map_camera`` and test visibility with its
        ``depth`` (metres, the frame's image) and intrinsics ``K``. Returns each segment's landmark id.

        Raises ``ValueError`` (memory unchanged) on an empty frame, a non-finite or non-rigid pose, shapes that
        do not agree, or a session earlier than the memory's.
        """
        if not isinstance(frame, FrameSegments):
            raise ValueError(f"frame must be a FrameSegments, got {type(frame).__name__}")
        if len(frame.cloud) == 0:
            raise ValueError("frame is empty: its cloud has no points")
        T = _check_pose(T_map_camera)
        z = np.asarray(depth)
        if z.ndim != 2 or z.dtype.kind != "f":
            raise ValueError(f"depth must be a 2-D float image in metres, got {z.dtype} {z.shape}")
        Km = np.asarray(K, np.float64)
        if Km.shape != (3, 3) or not np.all(np.isfinite(Km)) or Km[0, 0] <= 0 or Km[1, 1] <= 0:
            raise ValueError(f"K must be a finite 3x3 intrinsic matrix, got shape {Km.shape}")
        px = frame.cloud.pixels
        if px.size and (px[:, 0].max() >= z.shape[1] or px[:, 1].max() >= z.shape[0] or px.min() < 0):
            raise ValueError(f"the frame's pixels lie outside the depth image of shape {z.shape}")
        if px.size and not np.allclose(z[px[:, 1], px[:, 0]], frame.cloud.points[:, 2], rtol=1e-4, atol=1e-4):
            raise ValueError(f"depth (shape {z.shape}) is not the frame's own depth image: it differs at the "
                             "frame's pixels")
        m = len(frame)
        if frame.descriptors.shape != (m, 308) or frame.centroids.shape != (m, 3) or frame.labels.shape != (
                len(frame.cloud),):
            raise ValueError(f"frame arrays disagree: {m} segments, descriptors {frame.descriptors.shape}, "
                             f"centroids {frame.centroids.shape}, labels {frame.labels.shape}")
        if isinstance(session, bool) or not isinstance(session, int | np.integer) or session < self.session:
            raise ValueError(f"session must be an integer >= the memory's session {self.session}, got {session!r}")
        t = check_number("time", time, allow_zero=True)
        if session > self.session:
            self.end_session()
            self.session = int(session)
        zf = np.where(np.isfinite(z), z, 0.0)
        ids = self._fuse(frame, T, int(session), t)
        self._test_visibility(zf, Km, T, exclude=ids)
        if self.frames % self.config.keyframe_every == 0 and len(self._keyframes) < self.config.max_keyframes:
            self._keyframes.append((zf.astype(np.float32), Km, T))
        self.frames += 1
        return ids

    def _segment_samples(self, frame: FrameSegments, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts = frame.cloud.points @ T[:3, :3].T + T[:3, 3]
        lab = np.asarray(frame.labels, np.int64)
        ok = (lab >= 0) & np.all(np.isfinite(pts), axis=1) & (pts[:, 2] > self.config.floor_height)
        return cell_means(pts[ok], lab[ok], self.config.leaf)

    def _parts(self, sp: np.ndarray, sl: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
        """Segments larger than an object (shelves with their boxes, often) cut into ``split_cell`` cubes: each
        sample's part and each part's segment."""
        cfg = self.config
        order = np.argsort(sl, kind="stable")
        s_sorted = sl[order]
        first = np.flatnonzero(np.r_[True, s_sorted[1:] != s_sorted[:-1]])
        ext = np.zeros(m)
        pts = sp[order]
        span = np.maximum.reduceat(pts, first, axis=0) - np.minimum.reduceat(pts, first, axis=0)
        ext[s_sorted[first]] = span.max(axis=1)
        big = ext[sl] > cfg.max_extent
        cell = np.floor(sp / cfg.split_cell).astype(np.int64) + (1 << 15)
        packed = np.where(big, (cell[:, 0] << 32) | (cell[:, 1] << 16) | cell[:, 2], 0)
        keys = sl.astype(np.int64) * (1 << 48) + packed
        uniq, part = np.unique(keys, return_inverse=True)
        return part.reshape(-1), uniq // (1 << 48)

    def _fuse(self, frame: FrameSegments, T: np.ndarray, session: int, t: float) -> np.ndarray:
        cfg = self.config
        m = len(frame)
        ids = np.full(m, -1, np.int64)
        if m == 0:
            return ids
        sp, sl = self._segment_samples(frame, T)
        if sp.shape[0] == 0:
            return ids
        part, part_seg = self._parts(sp, sl, m)
        order = np.argsort(part, kind="stable")
        sp, part = sp[order], part[order]
        q = part_seg.size
        counts = np.bincount(part, minlength=q)
        best = np.full(q, -1, np.int64)
        if self.n:
            lo, hi = sp.min(axis=0) - cfg.associate_radius, sp.max(axis=0) + cfg.associate_radius
            near = np.flatnonzero(np.all((self._view("hi") >= lo) & (self._view("lo") <= hi), axis=1))
            if near.size:
                ns = self.n_samples[near]
                rows = np.repeat(near, ns)
                pts = np.concatenate([self.samples[i, :k] for i, k in zip(near, ns, strict=True)])
                tree = cKDTree(pts, balanced_tree=False)  # sliding midpoint: builds ~3x faster than the median split
                d, j = tree.query(sp, distance_upper_bound=cfg.associate_radius)
                hit = np.isfinite(d)
                votes = np.zeros((q, near.size))
                np.add.at(votes, (part[hit], np.searchsorted(near, rows[j[hit]])), 1.0)
                share = votes / np.maximum(counts, 1)[:, None]
                k = share.argmax(axis=1)
                ok = share[np.arange(q), k] >= cfg.min_overlap
                best[ok] = near[k[ok]]
        starts = np.r_[0, np.cumsum(counts)[:-1]]
        fresh = np.flatnonzero((best < 0) & (counts > 0))
        self._grow(fresh.size)
        for i in fresh:
            j = self.n
            self.n += 1
            self.first_session[j], self.first_time[j] = session, t
            self.state[j], self.present[j] = 0, True
            self.hit[j] = self.through[j] = self.seen[j] = self.seen_now[j] = 0
            self.n_samples[j] = 0
            self.desc[j] = 0.0
            best[i] = j
        _fuse_parts(best, part_seg, starts, counts, sp, frame.descriptors, self.samples, self.n_samples,
                    self.centroid, self.lo, self.hi, self.desc, self.seen, self.seen_now, self.present, self.state,
                    self.last_session, self.last_time, session, t, ids, cfg.leaf, cfg.max_samples)
        return ids

    def _sample_tests(self, rows: np.ndarray, depth: np.ndarray, K: np.ndarray, T: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Per landmark of ``rows``: samples seen and seen through in one view (depth, K, T_map_camera)."""
        cfg = self.config
        ns = self.n_samples[rows]
        pts = np.concatenate([self.samples[i, :k] for i, k in zip(rows, ns, strict=True)]) if rows.size else (
            np.zeros((0, 3)))
        owner = np.repeat(np.arange(rows.size), ns)
        Ti = np.linalg.inv(T)
        c = pts @ Ti[:3, :3].T + Ti[:3, 3]
        zc = c[:, 2]
        front = (zc > 0.1) & (zc < cfg.max_depth)
        h, w = depth.shape
        u = np.full(zc.shape, -1, np.int64)
        v = np.full(zc.shape, -1, np.int64)
        u[front] = np.floor(K[0, 0] * c[front, 0] / zc[front] + K[0, 2]).astype(np.int64)
        v[front] = np.floor(K[1, 1] * c[front, 1] / zc[front] + K[1, 2]).astype(np.int64)
        inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        d = np.zeros(zc.shape)
        d[inside] = depth[v[inside], u[inside]]
        valid = inside & (d > 0)
        seen = valid & (np.abs(d - zc) <= cfg.depth_tolerance)
        thru = valid & (d > zc + cfg.depth_tolerance)
        return (np.bincount(owner[seen], minlength=rows.size), np.bincount(owner[thru], minlength=rows.size))

    def _candidates(self, K: np.ndarray, T: np.ndarray, shape: tuple[int, int], rows: np.ndarray | None = None
                    ) -> np.ndarray:
        """Landmarks whose centroid lies in front of the camera within range (a cheap frustum pre-test)."""
        cfg = self.config
        rows = np.arange(self.n) if rows is None else rows
        if rows.size == 0:
            return rows
        Ti = np.linalg.inv(T)
        c = self.centroid[rows] @ Ti[:3, :3].T + Ti[:3, 3]
        z = c[:, 2]
        h, w = shape
        margin = cfg.max_extent
        ok = (z > 0.1) & (z < cfg.max_depth + margin)
        zs = np.maximum(z, 0.1)
        ok &= np.abs(c[:, 0]) < (max(K[0, 2], w - K[0, 2]) / K[0, 0]) * zs + margin
        ok &= np.abs(c[:, 1]) < (max(K[1, 2], h - K[1, 2]) / K[1, 1]) * zs + margin
        return rows[ok]

    def _test_visibility(self, depth: np.ndarray, K: np.ndarray, T: np.ndarray, exclude: np.ndarray) -> None:
        rows = self._candidates(K, T, depth.shape)
        if rows.size == 0:
            return
        seen, thru = self._sample_tests(rows, depth, K, T)
        self.hit[rows] += seen
        self.through[rows] += thru
        fused = np.zeros(self.n, bool)
        fused[exclude[exclude >= 0]] = True
        # Seen earlier this session and now seen through without being seen: it moved while in view.
        gone = (~fused[rows]) & (self.seen_now[rows] > 0) & (thru >= self.config.min_evidence) & (seen == 0)
        self.state[rows[gone]] = 2

    # ------------------------------------------------------------------ changes
    def _is_object(self) -> np.ndarray:
        cfg = self.config
        ext = (self._view("hi") - self._view("lo")).max(axis=1) if self.n else np.zeros(0)
        return (ext >= cfg.min_extent) & (ext <= cfg.max_extent) & (self._view("n_samples") >= 6)

    def detect(self) -> list[dict]:
        """The changes the current session's evidence shows so far (nothing is committed)."""
        return self._detect(commit=False)

    def end_session(self) -> list[dict]:
        """Close the current session: report its changes (against visits 0..k-1), reset its evidence."""
        out = self._detect(commit=True)
        self.reports.extend(out)
        self.hit[:] = 0
        self.through[:] = 0
        self.seen_now[:] = 0
        self._previous, self._keyframes = self._keyframes, []
        self.session += 1
        self.frames = 0
        return out

    def _detect(self, commit: bool) -> list[dict]:
        cfg = self.config
        k = self.session
        if k == 0 or self.n == 0:
            return []
        obj = self._is_object()
        hit, thru = self._view("hit"), self._view("through")
        tested = hit + thru
        old = self._view("first_session") < k
        missing = np.flatnonzero(old & obj & self._view("present") & (tested >= cfg.min_evidence)
                                 & (thru >= cfg.missing_ratio * tested) & (hit < cfg.keep_ratio * tested))
        cand = np.flatnonzero(~old & obj & (self._view("seen") >= cfg.min_seen))
        new, new_conf = [], []
        if cand.size and self._previous:
            s_tot = np.zeros(cand.size, np.int64)
            t_tot = np.zeros(cand.size, np.int64)
            for depth, K, T in self._previous:
                rows = self._candidates(K, T, depth.shape, cand)
                if rows.size == 0:
                    continue
                s, t = self._sample_tests(rows, depth, K, T)
                pos = np.searchsorted(cand, rows)
                s_tot[pos] += s
                t_tot[pos] += t
            tot = s_tot + t_tot
            ok = (tot >= cfg.min_evidence) & (t_tot >= cfg.missing_ratio * tot)
            new = cand[ok].tolist()
            new_conf = (t_tot[ok] / tot[ok]).tolist()
        miss_conf = {int(i): float(thru[i] / tested[i]) for i in missing}
        new_c = dict(zip(new, new_conf, strict=True))
        reports = []
        used_m, used_n = set(), set()
        # moved: alike in descriptor and size, apart; replaced: at the same place
        if missing.size and new:
            nn = np.asarray(new)
            dist = chi_square(self.desc[missing], self.desc[nn])
            ext = lambda i: np.maximum(self.hi[i] - self.lo[i], 1e-3)  # noqa: E731
            apart = np.linalg.norm(self.centroid[missing][:, None] - self.centroid[nn][None], axis=2)
            pairs = sorted((float(dist[a, b]), a, b) for a in range(missing.size) for b in range(nn.size))
            for dval, a, b in pairs:
                i, j = int(missing[a]), int(nn[b])
                if i in used_m or j in used_n:
                    continue
                ratio = float(np.max(np.maximum(ext(i) / ext(j), ext(j) / ext(i))))
                if apart[a, b] <= cfg.replace_radius:
                    kind = "replaced"
                elif dval <= cfg.match_threshold and ratio <= cfg.size_ratio:
                    kind = "moved"
                else:
                    continue
                used_m.add(i)
                used_n.add(j)
                conf = min(miss_conf[i], new_c[j])
                reports.append(self._report(kind, j, conf, previous=i))
        for i in missing:
            if int(i) not in used_m:
                reports.append(self._report("missing", int(i), miss_conf[int(i)]))
        for j in new:
            if j not in used_n:
                reports.append(self._report("new", j, new_c[j]))
        if commit:
            for r in reports:
                if r["kind"] in ("missing", "moved", "replaced"):
                    prev = r["previous_landmark"] if r["kind"] != "missing" else r["landmark"]
                    self.present[prev] = False
                    self.state[prev] = 1
                if r["kind"] != "missing":
                    self.state[r["landmark"]] = 1
        return self._merge(reports)

    def _report(self, kind: str, j: int, conf: float, previous: int | None = None) -> dict:
        prev = None if previous is None else self.centroid[previous].tolist()
        if kind == "missing":
            prev = self.centroid[j].tolist()
        return {"session": int(self.session), "kind": kind, "position": self.centroid[j].tolist(),
                "previous_position": prev, "landmark": int(j),
                "previous_landmark": None if previous is None else int(previous), "confidence": round(conf, 4)}

    def _merge(self, reports: list[dict]) -> list[dict]:
        """Reports of one kind nearer than ``merge_radius`` (both ends for moved) are one: the most confident."""
        out: list[dict] = []
        for r in sorted(reports, key=lambda r: -r["confidence"]):
            p = np.asarray(r["position"])
            q = np.asarray(r["previous_position"] if r["previous_position"] is not None else r["position"])
            dup = False
            for o in out:
                if o["kind"] != r["kind"]:
                    continue
                op = np.asarray(o["position"])
                oq = np.asarray(o["previous_position"] if o["previous_position"] is not None else o["position"])
                r0 = self.config.merge_radius
                if np.linalg.norm(op - p) < r0 and np.linalg.norm(oq - q) < r0:
                    dup = True
                    break
            if not dup:
                out.append(r)
        return out

    # ------------------------------------------------------------------ queries
    def states(self, ids: np.ndarray) -> np.ndarray:
        """State index (0 static, 1 semi-static, 2 dynamic; -1 for id -1) of landmark ids."""
        ids = np.asarray(ids, np.int64)
        out = np.full(ids.shape, -1, np.int64)
        ok = (ids >= 0) & (ids < self.n)
        out[ok] = self.state[ids[ok]]
        return out

    def landmark(self, j: int) -> dict:
        """One landmark's record (JSON-friendly)."""
        if not 0 <= int(j) < self.n:
            raise ValueError(f"landmark {j!r} out of range 0..{self.n - 1}")
        j = int(j)
        return {"id": j, "position": self.centroid[j].tolist(), "extent": (self.hi[j] - self.lo[j]).tolist(),
                "first_seen": [int(self.first_session[j]), float(self.first_time[j])],
                "last_seen": [int(self.last_session[j]), float(self.last_time[j])], "times_seen": int(self.seen[j]),
                "state": STATES[int(self.state[j])], "present": bool(self.present[j]),
                "samples": self.samples[j, : self.n_samples[j]].tolist()}

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Write the memory to ``path`` (an .npz of plain arrays with a JSON header; no pickle), atomically."""
        meta = {"format": _FORMAT, "config": asdict(self.config), "n": self.n, "session": self.session,
                "frames": self.frames, "reports": self.reports}
        arrays = {name: self._view(name) for name in self._ARRAYS}
        for key, frames in (("keyframes", self._keyframes), ("previous", self._previous)):
            meta[f"{key}_count"] = len(frames)
            for i, (d, K, T) in enumerate(frames):
                arrays[f"{key}_{i}_depth"], arrays[f"{key}_{i}_K"], arrays[f"{key}_{i}_T"] = d, K, T
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)

        def write(tmp: str) -> None:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
        return atomic_write(path, write)

    def load(self, path: str | Path) -> None:
        """Replace the memory's contents with ``path``'s; on any fault a :class:`MemoryFileError` naming the file,
        and the memory stays as it was."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
            meta = json.loads(bytes(data.pop("meta")).decode())
            if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
                fmt = meta.get("format") if isinstance(meta, dict) else None
                raise ValueError(f"not an object memory (format {fmt!r})")
            config = MemoryConfig(**meta["config"])
            n = int(meta["n"])
            state = {}
            probe = ObjectMemory(config)
            for name in self._ARRAYS:
                a = data[name]
                ref = getattr(probe, name)
                if a.shape[0] != n or a.shape[1:] != ref.shape[1:] or a.dtype != ref.dtype:
                    raise ValueError(f"array {name!r} has {a.dtype} {a.shape}, expected {n} rows of "
                                     f"{ref.dtype} {ref.shape[1:]}")
                if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                    raise ValueError(f"array {name!r} holds non-finite values")
                state[name] = a
            if n and (state["n_samples"].min() < 0 or state["n_samples"].max() > config.max_samples
                      or state["state"].min() < 0 or state["state"].max() >= len(STATES)):
                raise ValueError("sample counts or states out of range")
            frames = {}
            for key in ("keyframes", "previous"):
                frames[key] = [(data[f"{key}_{i}_depth"], data[f"{key}_{i}_K"], data[f"{key}_{i}_T"])
                               for i in range(int(meta[f"{key}_count"]))]
            reports = list(meta["reports"])
            session, nframes = int(meta["session"]), int(meta["frames"])
        except MemoryFileError:
            raise
        except (OSError, EOFError, KeyError, TypeError, ValueError, zipfile.BadZipFile, json.JSONDecodeError,
                UnicodeDecodeError) as e:
            raise MemoryFileError(f"{path}: cannot load the object memory: {e}") from e
        self.config = config
        for name, a in state.items():
            setattr(self, name, a.copy())
        self.n, self.session, self.frames, self.reports = n, session, nframes, reports
        self._keyframes, self._previous = frames["keyframes"], frames["previous"]
