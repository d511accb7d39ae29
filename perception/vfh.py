"""Viewpoint Feature Histogram (Rusu et al. 2010), bin for bin as PCL 1.13's ``pcl::VFHEstimation``.

The descriptor has 308 bins: f1, f2, f3 (45 each), the distance f4 (45) and the viewpoint component
(128). The arithmetic follows the compiled PCL 1.13 code path step by step in float32 (with its
float64 steps where PCL promotes), so that values landing on a bin boundary fall into the same bin
(``tests/test_vfh.py`` checks it bit for bit against PCL's output). PCL behaviours reproduced on purpose:

* The pair source is the centroid with the *unnormalised* mean normal; each point is a target, and
  ``computePairFeatures`` swaps source and target when the point's normal is closer to the line.
* f2 = v.n_t and f3 = u.d/|d| are binned like the angle f1, as if in [-pi, pi]: with unit normals
  they lie in [-1, 1] and only bins 15..29 of those components are used.
* Angular bins are scaled by 100 / (N - 1) although all N points are binned; the viewpoint bins by
  100 / N. Pairs whose distance or ``|d x u|`` is zero are skipped.
* f4 is only filled when ``size_component`` is on (default off); then it is either
  ``round(100 * d)`` (centimetres, capped at bin 44) or, with ``normalize_distances``, divided by
  ``sqrt(d_max^2 + 1)`` because the centroid's homogeneous 1 enters that norm.
* The viewpoint direction is normalised as a 4-vector whose last entry is -1, so it is shorter than
  a unit vector. Bin indices follow PCL's x86 integer conversions: angular and f4 indices are
  clamped to [0, 44] except NaN or beyond int32 (bin 0); viewpoint indices that are negative or NaN
  go to bin 127, those from 2^64 on (+inf) to bin 0.
* Non-finite input follows PCL with ``is_dense = false``: such points and normals are left out of
  the centroid, mean normal and maximum distance, but are still binned (NaN features land in bin 0,
  NaN viewpoint terms in bin 127), so no NaN ever reaches the output.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np

from perception.checks import check_flag

__all__ = [
    "N_BINS",
    "N_BINS_ANGLE",
    "N_BINS_DISTANCE",
    "N_BINS_VIEWPOINT",
    "VFH_COMPONENTS",
    "compute_vfh",
    "compute_vfh_batch",
]

N_BINS_ANGLE = 45  # bins of each of f1, f2, f3
N_BINS_DISTANCE = 45  # bins of f4
N_BINS_VIEWPOINT = 128  # bins of the viewpoint component
N_BINS = 3 * N_BINS_ANGLE + N_BINS_DISTANCE + N_BINS_VIEWPOINT  # 308, PCL's VFHSignature308

# (name, first bin, end bin) of the five components, in PCL's output order.
VFH_COMPONENTS: tuple[tuple[str, int, int], ...] = (
    ("f1 (angle of n_t in u-w)", 0, 45),
    ("f2 (v . n_t)", 45, 90),
    ("f3 (u . d / |d|)", 90, 135),
    ("f4 (distance)", 135, 180),
    ("viewpoint", 180, 308),
)

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F100 = np.float32(100.0)
_FHALF = np.float32(0.5)
_F45 = np.float32(45.0)
_D_PI = np.float32(1.0) / (np.float32(2.0) * np.float32(math.pi))  # PCL's d_pi_, a float
_INT_MIN = -2147483648


@numba.njit(inline="always")
def _dot4(a0, a1, a2, a3, b0, b1, b2, b3):
    # Eigen's SSE Vector4f dot: (a0 b0 + a2 b2) + (a1 b1 + a3 b3); the order matters for rounding.
    return (a0 * b0 + a2 * b2) + (a1 * b1 + a3 * b3)


@numba.njit(inline="always")
def _to_int32(x):
    # C++ static_cast<int>(double) on x86 (cvttsd2si): out of range or NaN gives INT_MIN.
    if not (x >= -2147483648.0 and x < 2147483648.0):
        return _INT_MIN
    return int(x)


@numba.njit(inline="always")
def _angle_bin(f, nbins):
    raw = _to_int32(np.floor(float(nbins) * ((float(f) + math.pi) * float(_D_PI))))
    return max(min(raw, nbins - 1), 0)


@numba.njit(inline="always")
def _finite_sums(a, idx, dense):
    # Float32 sums, in index order, of the rows a[idx] whose three values are finite (every row if ``dense``),
    # and how many there are.
    s0 = _F0
    s1 = _F0
    s2 = _F0
    cnt = 0
    for j in range(idx.shape[0]):
        i = idx[j]
        x = a[i, 0]
        y = a[i, 1]
        w = a[i, 2]
        if not dense and not (np.isfinite(x) and np.isfinite(y) and np.isfinite(w)):
            continue
        s0 += x
        s1 += y
        s2 += w
        cnt += 1
    return s0, s1, s2, cnt


@numba.njit(error_model="numpy", cache=True, nogil=True)
def _pair_features(p0, p1, p2, n0, n1, n2, q0, q1, q2, m0, m1, m2, out):
    """PCL's ``computePairFeatures`` with source (p, n) and target (q, m); returns False if skipped."""
    z = _F0
    d0 = q0 - p0
    d1 = q1 - p1
    d2 = q2 - p2
    d3 = z
    f4 = math.sqrt(_dot4(d0, d1, d2, d3, d0, d1, d2, d3))
    if f4 == z:
        return False
    angle1 = _dot4(n0, n1, n2, z, d0, d1, d2, d3) / f4
    angle2 = _dot4(m0, m1, m2, z, d0, d1, d2, d3) / f4
    if math.acos(abs(angle1)) > math.acos(abs(angle2)):
        u0, u1, u2 = m0, m1, m2
        t0, t1, t2 = n0, n1, n2
        d0 = -d0
        d1 = -d1
        d2 = -d2
        d3 = -d3
        f3 = -angle2
    else:
        u0, u1, u2 = n0, n1, n2
        t0, t1, t2 = m0, m1, m2
        f3 = angle1
    v0 = d1 * u2 - d2 * u1
    v1 = d2 * u0 - d0 * u2
    v2 = d0 * u1 - d1 * u0
    v_norm = math.sqrt(_dot4(v0, v1, v2, z, v0, v1, v2, z))
    if v_norm == z:
        return False
    v0 = v0 / v_norm
    v1 = v1 / v_norm
    v2 = v2 / v_norm
    w0 = u1 * v2 - u2 * v1
    w1 = u2 * v0 - u0 * v2
    w2 = u0 * v1 - u1 * v0
    out[1] = _dot4(v0, v1, v2, z, t0, t1, t2, z)
    out[0] = math.atan2(_dot4(w0, w1, w2, z, t0, t1, t2, z), _dot4(u0, u1, u2, z, t0, t1, t2, z))
    out[2] = f3
    out[3] = f4
    return True


@numba.njit(error_model="numpy", cache=True, nogil=True)
def _vfh_segment(points, normals, idx, vp, normalize_bins, normalize_distances, size_component,
                 points_dense, normals_dense, hist):
    """Fill ``hist`` (308 float32, zeroed) for the points ``idx``, as ``VFHEstimation::compute``."""
    k = idx.shape[0]
    z = _F0
    # Step 1a: XYZ centroid (compute3DCentroid, float accumulation in index order).
    c0, c1, c2, cnt = _finite_sums(points, idx, points_dense)
    c3 = z
    if cnt > 0:
        fc = np.float32(cnt)
        c0 = c0 / fc
        c1 = c1 / fc
        c2 = c2 / fc
        c3 = _F1
    # Step 1b: mean normal, not renormalised.
    m0, m1, m2, cnt = _finite_sums(normals, idx, normals_dense)
    fc = np.float32(cnt)
    m0 = m0 / fc
    m1 = m1 / fc
    m2 = m2 / fc

    # Distance normalisation factor (getMaxDistance, then a 4-vector norm including c3).
    dnf = 1.0
    if normalize_distances:
        best = np.float32(-3.4028234663852886e38)
        best_i = -1
        for j in range(k):
            i = idx[j]
            x = points[i, 0]
            y = points[i, 1]
            w = points[i, 2]
            if not points_dense and not (np.isfinite(x) and np.isfinite(y) and np.isfinite(w)):
                continue
            e0 = c0 - x
            e1 = c1 - y
            e2 = c2 - w
            dist = math.sqrt(e0 * e0 + (e1 * e1 + e2 * e2))  # Eigen's unrolled Vector3f order
            if dist > best:
                best = dist
                best_i = i
        if best_i >= 0:
            e0 = c0 - points[best_i, 0]
            e1 = c1 - points[best_i, 1]
            e2 = c2 - points[best_i, 2]
            dnf = float(math.sqrt(_dot4(e0, e1, e2, c3, e0, e1, e2, c3)))
        else:
            dnf = math.nan

    hist_incr = _F1
    if normalize_bins:
        hist_incr = _F100 / np.float32(k - 1)
    feats = np.empty(4, dtype=np.float32)
    for j in range(k):
        i = idx[j]
        ok = _pair_features(c0, c1, c2, m0, m1, m2, points[i, 0], points[i, 1], points[i, 2],
                            normals[i, 0], normals[i, 1], normals[i, 2], feats)
        if not ok:
            continue
        for f in range(3):
            hist[f * 45 + _angle_bin(feats[f], 45)] += hist_incr
        if size_component:
            if normalize_distances:
                h = _to_int32(np.floor(45.0 * (float(feats[3]) / dnf)))
            else:
                r = feats[3] * _F100
                if r < z:
                    r = np.float32(np.ceil(r - _FHALF))
                else:
                    r = np.float32(np.floor(r + _FHALF))
                h = _to_int32(float(r))
            h = max(min(h, 44), 0)
            hist[135 + h] += hist_incr

    # Step 2: viewpoint component, direction normalised as a 4-vector (last entry -c3).
    e0 = vp[0] - c0
    e1 = vp[1] - c1
    e2 = vp[2] - c2
    e3 = z - c3
    sq = _dot4(e0, e1, e2, e3, e0, e1, e2, e3)
    if sq > z:
        s = math.sqrt(sq)
        e0 = e0 / s
        e1 = e1 / s
        e2 = e2 / s
        e3 = e3 / s
    vp_incr = _F1
    if normalize_bins:
        vp_incr = np.float32(100.0 / float(k))
    for j in range(k):
        i = idx[j]
        dot = _dot4(normals[i, 0], normals[i, 1], normals[i, 2], z, e0, e1, e2, e3)
        alpha = (float(dot) + 1.0) * 0.5
        fi = np.floor(alpha * 128.0)
        # x86 double -> size_t cast, then clamped: negative and NaN wrap to huge (last bin); values
        # from 2^64 on (+inf) come out as 0 (first bin).
        b = 127
        if fi >= 0.0 and fi < 127.0:
            b = int(fi)
        elif fi >= 18446744073709551616.0:
            b = 0
        hist[180 + b] += vp_incr


@numba.njit(error_model="numpy", cache=True, nogil=True)
def _vfh_segments(points, normals, order, starts, counts, vp, normalize_bins, normalize_distances,
                  size_component, out):
    for s in range(starts.shape[0]):
        k = counts[s]
        if k < 2:
            continue  # PCL's initCompute refuses fewer than 2 points: the row stays zero
        idx = order[starts[s]:starts[s] + k]
        dense_p = np.bool_(True)  # not the literal True, which numba would compile _vfh_segment for as well
        dense_n = np.bool_(True)
        for j in range(k):
            i = idx[j]
            for c in range(3):
                if not np.isfinite(points[i, c]):
                    dense_p = False
                if not np.isfinite(normals[i, c]):
                    dense_n = False
        _vfh_segment(points, normals, idx, vp, normalize_bins, normalize_distances, size_component,
                     dense_p, dense_n, out[s])


@numba.njit(cache=True, nogil=True)
def _group_by_label(lab, n_labels):
    """Counting sort of point indices by label (negative labels dropped), keeping the original order."""
    counts = np.zeros(n_labels, np.int64)
    for i in range(lab.shape[0]):
        if lab[i] >= 0:
            counts[lab[i]] += 1
    starts = np.zeros(n_labels, np.int64)
    total = 0
    for j in range(n_labels):
        starts[j] = total
        total += counts[j]
    order = np.empty(total, np.int64)
    pos = starts.copy()
    for i in range(lab.shape[0]):
        if lab[i] >= 0:
            order[pos[lab[i]]] = i
            pos[lab[i]] += 1
    return order, starts, counts


def _as_cloud(arr: object, name: str) -> np.ndarray:
    """Validate an (N, 3) floating array and return it as C-contiguous float32 (PCL stores floats)."""
    a = np.asarray(arr)
    if a.dtype.kind != "f":
        raise ValueError(f"{name} must have a floating-point dtype, got {a.dtype}")
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float32)


def _as_viewpoint(viewpoint: object) -> np.ndarray:
    a = np.asarray(viewpoint)
    if a.dtype.kind not in "fiu" or a.shape != (3,):
        raise ValueError(f"viewpoint must be 3 real numbers, got shape {a.shape} dtype {a.dtype}")
    return a.astype(np.float32)


def _prepare(points: object, normals: object, viewpoint: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pts = _as_cloud(points, "points")
    nrm = _as_cloud(normals, "normals")
    if nrm.shape[0] != pts.shape[0]:
        raise ValueError(f"normals must have as many rows as points ({pts.shape[0]}), got {nrm.shape[0]}")
    return pts, nrm, _as_viewpoint(viewpoint)


def _flags(normalize_bins: object, normalize_distances: object, size_component: object) -> tuple[bool, bool, bool]:
    return (check_flag("normalize_bins", normalize_bins), check_flag("normalize_distances", normalize_distances),
            check_flag("size_component", size_component))


def compute_vfh(
    points: np.ndarray,
    normals: np.ndarray,
    viewpoint: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    *,
    normalize_distances: bool = False,
    size_component: bool = False,
    normalize_bins: bool = True,
) -> np.ndarray:
    """Return the (308,) float32 VFH of one cloud, equal to PCL 1.13 ``VFHEstimation`` (defaults alike).

    ``points`` and ``normals`` are (N, 3) float arrays (rounded to float32 as PCL stores them; normals
    are used as given, unnormalised). The flags mirror ``setNormalizeDistance``,
    ``setFillSizeComponent`` and ``setNormalizeBins``. Fewer than 2 points give all zeros (PCL
    produces no descriptor then).
    """
    pts, nrm, vp = _prepare(points, normals, viewpoint)
    flags = _flags(normalize_bins, normalize_distances, size_component)
    n = pts.shape[0]
    out = np.zeros((1, N_BINS), dtype=np.float32)
    order = np.arange(n, dtype=np.int64)
    _vfh_segments(pts, nrm, order, np.zeros(1, np.int64), np.array([n], np.int64), vp, *flags, out)
    return out[0]


def compute_vfh_batch(
    points: np.ndarray,
    normals: np.ndarray,
    labels: np.ndarray,
    viewpoint: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    *,
    normalize_distances: bool = False,
    size_component: bool = False,
    normalize_bins: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(descriptors (M, 308) float32, segment_ids (M,) int64)`` for every label >= 0.

    Row m equals ``compute_vfh`` on the points with label ``segment_ids[m]`` (in their original
    order); segment ids are sorted ascending and negative labels (-1: unlabelled) are ignored.
    """
    pts, nrm, vp = _prepare(points, normals, viewpoint)
    lab = np.asarray(labels)
    if lab.dtype.kind not in "iu":
        raise ValueError(f"labels must have an integer dtype, got {lab.dtype}")
    if lab.shape != (pts.shape[0],):
        raise ValueError(f"labels must have shape ({pts.shape[0]},), got {lab.shape}")
    flags = _flags(normalize_bins, normalize_distances, size_component)
    lab = lab.astype(np.int64, copy=False)
    top = int(lab.max()) + 1 if lab.size else 0
    if top <= 4 * lab.size + 1024:  # compact ids (the usual case): O(N) counting sort
        order, starts, counts = _group_by_label(lab, max(top, 0))
        seg_ids = np.flatnonzero(counts)
        starts, counts = starts[seg_ids], counts[seg_ids]
    else:  # sparse ids: sort
        keep = np.flatnonzero(lab >= 0)
        order = keep[np.argsort(lab[keep], kind="stable")].astype(np.int64)
        seg_ids, starts, counts = np.unique(lab[order], return_index=True, return_counts=True)
    # Gather each segment's points contiguously (same order, so the same float sums as compute_vfh).
    pts, nrm = pts[order], nrm[order]
    out = np.zeros((seg_ids.shape[0], N_BINS), dtype=np.float32)
    if seg_ids.shape[0]:
        _vfh_segments(pts, nrm, np.arange(order.shape[0], dtype=np.int64), starts.astype(np.int64),
                      counts.astype(np.int64), vp, *flags, out)
    return out, seg_ids.astype(np.int64)
