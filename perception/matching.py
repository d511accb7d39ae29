"""Exact k-nearest-neighbour search of VFH descriptors under the chi-square distance; thresholded matching.

Distance (as FLANN's ``ChiSquareDistance``):
``chi2(a, b) = sum over bins with a + b > 0 of (a - b)^2 / (a + b)``, summed in float64 in bin order.
Descriptors must be finite and non-negative (histograms).

The search is exact (not FLANN's approximate kd-tree). It prunes with two lower bounds, both valid for
non-negative vectors:

* block sums: with A_B, B_B the sums of ``block_size`` consecutive bins,
  ``chi2(a, b) >= sum_B (A_B - B_B)^2 / (A_B + B_B)`` (Sedrakyan / Cauchy-Schwarz), and over a group's box
  of block sums the bound is taken at the clamped (nearest) value;
* triangle inequality: ``sqrt(chi2)`` is a metric (the square root of the triangular discrimination,
  Le Cam), so on block sums ``chi2 >= (d(q, c) - d(c, x))^2`` for a group centroid c (per point, O(1)), and
  ``>= (d(q, c) - radius)^2`` for the whole group.

Stored descriptors are grouped by the leaves of a 2-means tree over block sums. Per query, the group of
nearest centroid is scanned first, then the others in storage order, each skipped when its ball or box
bound exceeds the current k-th best distance; in a group, points are skipped by their O(1) centroid bound
or their block-sum bound, and the rest get the full distance, stopped once the running sum exceeds the
k-th best. Worst case (no structure, e.g. uniform random data) it degrades to a brute force that is still
exact and about 4-14x faster than plain numpy. Results equal a brute-force sort by (distance, stored
row): ties are broken by the lower stored row (the order of ``descriptors`` given to :class:`VFHIndex`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["VFHIndex", "chi_square", "brute_force_query", "DEFAULT_THRESHOLD"]

DEFAULT_THRESHOLD = 100.0  # chi-square distance above which a match is rejected (thesis, 4.2)
_REL_SLACK = 1e-6  # pruning slack against the rounding of the (fastmath) lower bounds
_ABS_SLACK = 1e-12


def _check_descriptors(descriptors: object, name: str, dim: int | None = None) -> np.ndarray:
    arr = np.asarray(descriptors)
    if arr.ndim != 2 or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} must be a real (N, D) array, got {arr.dtype} with shape {arr.shape}")
    if dim is not None and arr.shape[1] != dim:
        raise ValueError(f"{name} must have {dim} columns (the index's dimension), got shape {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    if arr.size:
        bad = ~np.isfinite(arr) | (arr < 0)
        if bad.any():
            row = int(np.argmax(bad.any(axis=1)))
            raise ValueError(f"{name} must be finite and non-negative (histograms); row {row} is not")
    return arr


def chi_square(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Chi-square distances between rows of ``a`` (M, D) and rows of ``b`` (N, D) -> (M, N) float64."""
    A = _check_descriptors(a, "a").astype(np.float64)
    B = _check_descriptors(b, "b", A.shape[1]).astype(np.float64)
    out = np.empty((A.shape[0], B.shape[0]))
    for i in range(A.shape[0]):
        s = A[i] + B
        t = np.divide((A[i] - B) ** 2, s, out=np.zeros_like(B), where=s > 0)
        out[i] = np.cumsum(t, axis=1)[:, -1] if B.shape[1] else 0.0  # sequential sum, as the index sums
    return out


def brute_force_query(stored: np.ndarray, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Reference k-NN: rows of ``stored`` sorted by (chi-square distance, row); pads with -1 / inf."""
    dist = chi_square(queries, stored)
    q, n = dist.shape
    order = np.lexsort((np.broadcast_to(np.arange(n), dist.shape), dist), axis=1)[:, :k]
    rows = np.full((q, k), -1, np.int64)
    dists = np.full((q, k), np.inf)
    rows[:, : order.shape[1]] = order
    dists[:, : order.shape[1]] = np.take_along_axis(dist, order, axis=1)
    return rows, dists


@njit(cache=True, nogil=True)
def _block_sums(X, bounds):  # pragma: no cover - compiled
    n = X.shape[0]
    nb = bounds.size - 1
    S = np.zeros((n, nb))
    for i in range(n):
        for b in range(nb):
            s = 0.0
            for j in range(bounds[b], bounds[b + 1]):
                s += X[i, j]
            S[i, b] = s
    return S


# The bounds only prune, so they may use fastmath (reordered, vectorised sums): the pruning test allows
# _REL_SLACK for their rounding. The distance itself is summed strictly in bin order, in float64.
@njit(cache=True, nogil=True, fastmath=True)
def _box_bound(sq, lo, hi, node):  # pragma: no cover - compiled
    lb = 0.0
    for b in range(sq.size):
        a = sq[b]
        s = min(max(a, lo[node, b]), hi[node, b])  # the box point nearest in each block
        lb += (a - s) * (a - s) / max(a + s, 1e-300)
    return lb


@njit(cache=True, nogil=True, fastmath=True)
def _row_chi2(sq, M, row):  # pragma: no cover - compiled
    acc = 0.0
    for b in range(sq.size):
        t = sq[b] - M[row, b]
        acc += t * t / max(sq[b] + M[row, b], 1e-300)
    return acc


_W = 32  # bins per chunk of the float32 scans (the early-termination test runs once per chunk; vectorises)
_EPS32 = 1e-4  # relative error bound of a float32 partial sum (terms >= 0: about 5u + n u <= 2e-5 needed)
_ABS32 = 1e-30  # absolute error bound of the float32 sum (underflowing terms)
_TINY32 = np.float32(1.1754944e-38)  # smallest normal float32: a zero denominator gives a zero term
_F32 = {"reassoc", "nsz", "contract"}  # reordered (vectorised) sums only: divisions stay IEEE


# The float32 sums below are lower bounds (to _EPS32, _ABS32) of chi2 over the bins in the group's order. A
# term is d * (d / s) with d / s <= 1, so it cannot overflow; a + b overflowing to inf gives 0, still a bound.
@njit(cache=True, nogil=True, fastmath=_F32)
def _lb32_row(qg, Xc, off, stride, t32):  # pragma: no cover - compiled
    # Chunk c of the point is Xc[off + c * stride : ... + _W] (a group stores chunk by chunk, point by point).
    acc = np.float32(0.0)
    for c in range(qg.size // _W):
        o = off + c * stride
        s = np.float32(0.0)
        for j in range(_W):
            a = qg[c * _W + j]
            x = Xc[o + j]
            d = a - x
            s += d * (d / max(a + x, _TINY32))
        acc += s
        if acc > t32:  # partial sums only grow
            break
    return acc


@njit(cache=True, nogil=True, fastmath=_F32)
def _lb32_box(qg, lo, hi, g, t32):  # pragma: no cover - compiled
    # chi2 to the nearest point of the group's per-bin box (the term grows with |a - x|).
    acc = np.float32(0.0)
    lr = lo[g]
    hr = hi[g]
    for c in range(0, lr.size, _W):
        s = np.float32(0.0)
        for j in range(c, c + _W):
            a = qg[j]
            x = min(max(a, lr[j]), hr[j])
            d = a - x
            s += d * (d / max(a + x, _TINY32))
        acc += s
        if acc > t32:
            break
    return acc


@njit(cache=True, nogil=True)
def _thr32(thr):  # pragma: no cover - compiled
    # A float32 partial sum above this proves the exact float64 distance > thr (no overflow: inf > finite).
    lim = (thr + _ABS32) * (1.0 + 2.0 * _EPS32)
    return np.float32(np.inf) if lim >= 3e38 else np.float32(lim)


@njit(cache=True, nogil=True)
def _exact(qd, Xc, off, stride, inv, g, thr):  # pragma: no cover - compiled
    # The distance as chi_square sums it (float64, bins in their original order); stops once above thr.
    acc = 0.0
    for j in range(qd.size):
        a = qd[j]
        pos = inv[g, j]
        x = np.float64(Xc[off + (pos // _W) * stride + pos % _W])
        t = a + x
        if t > 0.0:
            acc += (a - x) * (a - x) / t
            if acc > thr:
                break
    return acc


@njit(cache=True, nogil=True)
def _scan(qd, qg, Xc, perm, inv, g, pdist, dc, begin, end, best_d, best_r):  # pragma: no cover
    k = best_d.size
    stride = (end - begin) * _W
    full = 0
    thr = np.inf
    t32 = np.float32(np.inf)
    for p in range(begin, end):
        if best_d[k - 1] != thr:
            thr = best_d[k - 1]
            t32 = _thr32(thr)
        piv = dc - pdist[p]
        if piv * piv > thr * (1.0 + _REL_SLACK) + _ABS_SLACK:  # triangle inequality around the centroid
            continue
        off = begin * qg.size + (p - begin) * _W
        if _lb32_row(qg, Xc, off, stride, t32) > t32:  # float32 partial sums, heaviest bins of the group first
            continue
        full += 1
        dist = _exact(qd, Xc, off, stride, inv, g, thr)
        if dist > thr:
            continue
        r = perm[p]
        if dist < thr or r < best_r[k - 1]:
            pos = k - 1
            while pos > 0 and (best_d[pos - 1] > dist or (best_d[pos - 1] == dist and best_r[pos - 1] > r)):
                best_d[pos] = best_d[pos - 1]
                best_r[pos] = best_r[pos - 1]
                pos -= 1
            best_d[pos] = dist
            best_r[pos] = r
    return full


@njit(cache=True, nogil=True)
def _search(Q, Xc, perm, order, inv, blo, bhi, bounds, pdist, glo, ghi, gcen, grad, gstart, gend, k,
            out_rows, out_dist):  # pragma: no cover - compiled
    nb = bounds.size - 1
    d = Q.shape[1]
    ng = gstart.size
    qd = np.empty(d)
    q32 = np.empty(d, np.float32)
    qg = np.zeros(blo.shape[1], np.float32)
    sq = np.empty(nb)
    best_d = np.empty(k)
    best_r = np.empty(k, np.int64)
    gdc = np.empty(ng)
    big = perm.size + 1
    full = 0
    for qi in range(Q.shape[0]):
        for j in range(d):
            q32[j] = Q[qi, j]
            qd[j] = Q[qi, j]
        for b in range(nb):
            s = 0.0
            for j in range(bounds[b], bounds[b + 1]):
                s += Q[qi, j]
            sq[b] = s
        for t in range(k):
            best_d[t] = np.inf
            best_r[t] = big
        for g in range(ng):
            gdc[g] = np.sqrt(_row_chi2(sq, gcen, g))
        first = np.argmin(gdc)  # the group of nearest centroid first sets a tight k-th best; then in order
        for step in range(ng + 1):
            g = first if step == 0 else step - 1
            if step > 0 and g == first:
                continue
            lim = best_d[k - 1] * (1.0 + _REL_SLACK) + _ABS_SLACK
            ball = gdc[g] - grad[g]
            if ball > 0.0 and ball * ball > lim:  # the group's ball, then its box of block sums
                continue
            if _box_bound(sq, glo, ghi, g) > lim:
                continue
            for j in range(d):
                qg[j] = q32[order[g, j]]
            if _lb32_box(qg, blo, bhi, g, _thr32(best_d[k - 1])) > _thr32(best_d[k - 1]):  # the per-bin box
                continue
            full += _scan(qd, qg, Xc, perm, inv, g, pdist, gdc[g], gstart[g], gend[g], best_d, best_r)
        for t in range(k):
            if best_r[t] == big:
                out_rows[qi, t] = -1
                out_dist[qi, t] = np.inf
            else:
                out_rows[qi, t] = best_r[t]
                out_dist[qi, t] = best_d[t]
    return full


def _chi2_to(S: np.ndarray, c: np.ndarray) -> np.ndarray:
    t = S + c
    return np.divide((S - c) ** 2, t, out=np.zeros_like(t), where=t > 0).sum(axis=1)


class VFHIndex:
    """Exact chi-square k-NN index over stored descriptors (e.g. 308-bin VFH), each with an integer id.

    Args:
        descriptors: (N, D) finite non-negative values (stored as float32, as PCL's VFHSignature308).
        ids: (N,) non-negative integer ids returned for the stored rows (need not be unique).
        block_size: bins per block of the pruning bounds.
        leaf_size: most descriptors per group (a leaf of the 2-means tree).
    """

    def __init__(
        self,
        descriptors: np.ndarray,
        ids: np.ndarray,
        *,
        block_size: int = 8,
        leaf_size: int = 64,
    ):
        X = _check_descriptors(descriptors, "descriptors")
        id_arr = np.asarray(ids)
        if id_arr.shape != (X.shape[0],) or not (np.issubdtype(id_arr.dtype, np.integer) or id_arr.size == 0):
            raise ValueError(
                f"ids must be an integer array of shape ({X.shape[0]},), got {id_arr.dtype} {id_arr.shape}"
            )
        if id_arr.size and id_arr.min() < 0:
            raise ValueError(f"ids must be non-negative (-1 means 'no match'), got min {id_arr.min()}")
        for name, v in (("block_size", block_size), ("leaf_size", leaf_size)):
            if not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        self.dim = int(X.shape[1])
        self.ids = id_arr.astype(np.int64)
        self._bounds = np.unique(np.r_[np.arange(0, self.dim, block_size), self.dim]).astype(np.int64)
        S = _block_sums(X, self._bounds)
        self._build(S, int(leaf_size))
        self._layout(X)
        self.last_full = 0  # full distances started in the last query call (diagnostic)

    def __len__(self) -> int:
        return int(self.ids.size)

    def _build(self, S: np.ndarray, leaf_size: int) -> None:
        n, nb = S.shape
        order = np.arange(n)
        leaves: list[tuple[int, int]] = []
        stack = [(0, n)] if n else []
        while stack:
            b, e = stack.pop()
            sub = S[order[b:e]]
            spread = sub.max(axis=0) - sub.min(axis=0) if nb else np.zeros(1)
            if e - b <= leaf_size or spread.max() <= 0:
                leaves.append((b, e))
                continue
            mid, part = self._split(sub, spread)
            order[b:e] = order[b:e][part]
            stack.append((b + mid, e))
            stack.append((b, b + mid))
        self._perm = order.astype(np.int64)
        leaves.sort()
        self._gstart = np.array([b for b, _ in leaves], np.int64)
        self._gend = np.array([e for _, e in leaves], np.int64)
        self._pdist = np.zeros(n)
        self._glo, self._ghi, self._gcen, self._grad = self._boxes(S[self._perm], leaves, nb, self._pdist)

    def _layout(self, X: np.ndarray) -> None:
        # Each group stores its rows with the bins in the order of its mean, heaviest first, zero-padded to
        # whole chunks, chunk by chunk (all its rows' first chunk, then their second, ...): the float32 partial
        # sums pass the k-th best distance early, and a scan of a group reads memory in sequence.
        n, d = X.shape
        ng = self._gstart.size
        dp = -(-d // _W) * _W
        self._order = np.zeros((ng, d), np.int64)
        self._inv = np.zeros((ng, d), np.int64)
        self._blo = np.zeros((ng, dp), np.float32)  # per-bin box of each group, in its bin order
        self._bhi = np.zeros((ng, dp), np.float32)
        self._Xc = np.zeros(n * dp, np.float32)
        for g in range(ng):
            b, e = self._gstart[g], self._gend[g]
            rows = X[self._perm[b:e]]
            order = np.argsort(-rows.mean(axis=0, dtype=np.float64), kind="stable")
            self._order[g] = order
            self._inv[g, order] = np.arange(d)
            grp = np.zeros((e - b, dp), np.float32)
            grp[:, :d] = rows[:, order]
            self._blo[g], self._bhi[g] = grp.min(axis=0), grp.max(axis=0)
            self._Xc[b * dp : e * dp] = grp.reshape(e - b, dp // _W, _W).transpose(1, 0, 2).ravel()

    @staticmethod
    def _boxes(Sp: np.ndarray, ranges: list[tuple[int, int]], nb: int, pdist: np.ndarray):
        m = len(ranges)
        lo, hi, cen, rad = np.zeros((m, nb)), np.zeros((m, nb)), np.zeros((m, nb)), np.zeros(m)
        for i, (b, e) in enumerate(ranges):
            sub = Sp[b:e]
            lo[i], hi[i], cen[i] = sub.min(axis=0), sub.max(axis=0), sub.mean(axis=0)
            dist = np.sqrt(_chi2_to(sub, cen[i]))
            rad[i] = dist.max()
            pdist[b:e] = dist
        return lo, hi, cen, rad

    @staticmethod
    def _split(sub: np.ndarray, spread: np.ndarray) -> tuple[int, np.ndarray]:
        # 2-means (Lloyd, Euclidean on block sums) from a principal-direction median split: the halves follow
        # the clusters of the data, so their boxes and balls stay small.
        n = sub.shape[0]
        c = sub - sub.mean(axis=0)
        v = np.zeros(sub.shape[1])
        v[int(np.argmax(spread))] = 1.0
        for _ in range(4):  # power iteration from the widest axis
            w = c.T @ (c @ v)
            norm = np.linalg.norm(w)
            if norm == 0:
                break
            v = w / norm
        key = c @ v
        side = key > np.median(key)
        for _ in range(6):
            if side.all() or not side.any():
                break
            c0, c1 = sub[~side].mean(axis=0), sub[side].mean(axis=0)
            new = (sub @ (c1 - c0)) > 0.5 * (c1 @ c1 - c0 @ c0)
            if np.array_equal(new, side):
                break
            side = new
        mid = int(np.count_nonzero(~side))
        if mid == 0 or mid == n:  # degenerate: a balanced split instead
            return n // 2, np.argpartition(key, n // 2)
        return mid, np.argsort(side, kind="stable")

    def query_rows(self, descriptors: np.ndarray, k: int = 6) -> tuple[np.ndarray, np.ndarray]:
        """Return the k nearest stored *rows* (Q, k) int64 and distances (Q, k); -1 / inf pad beyond N."""
        if not isinstance(k, int | np.integer) or isinstance(k, bool) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
        Q = _check_descriptors(descriptors, "descriptors", self.dim)
        rows = np.full((Q.shape[0], int(k)), -1, np.int64)
        dist = np.full((Q.shape[0], int(k)), np.inf)
        if Q.shape[0] and len(self):
            self.last_full = int(
                _search(Q, self._Xc, self._perm, self._order, self._inv, self._blo, self._bhi, self._bounds,
                        self._pdist, self._glo, self._ghi, self._gcen, self._grad, self._gstart, self._gend, int(k),
                        rows, dist)
            )
        return rows, dist

    def query(self, descriptors: np.ndarray, k: int = 6) -> tuple[np.ndarray, np.ndarray]:
        """Return the ids (Q, k) int64 and chi-square distances (Q, k) of the k nearest stored descriptors."""
        rows, dist = self.query_rows(descriptors, k)
        ids = np.full(rows.shape, -1, np.int64)
        ok = rows >= 0
        ids[ok] = self.ids[rows[ok]]
        return ids, dist

    def match(
        self, descriptors: np.ndarray, threshold: float = DEFAULT_THRESHOLD, *, return_distance: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Best id per query, or -1 where the nearest distance exceeds ``threshold`` or the index is empty."""
        number = isinstance(threshold, int | float | np.number) and not isinstance(threshold, bool)
        if not number or not threshold >= 0:
            raise ValueError(f"threshold must be a number >= 0, got {threshold!r}")
        ids, dist = self.query(descriptors, k=1)
        ids, dist = ids[:, 0], dist[:, 0]
        ids = np.where(dist <= threshold, ids, -1)
        return (ids, dist) if return_distance else ids
