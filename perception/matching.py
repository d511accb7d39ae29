"""Exact k-nearest-neighbour search of VFH descriptors under the chi-square distance; thresholded matching.

Distance (as FLANN's ``ChiSquareDistance``):
``chi2(a, b) = sum over bins with a + b > 0 of (a - b)^2 / (a + b)``, summed in float64 in bin order.
Descriptors must be finite and non-negative (histograms).

The search is exact (not FLANN's approximate kd-tree). It prunes with lower bounds, all valid for
non-negative vectors:

* block sums: with A_B, B_B the sums of ``block_size`` consecutive bins,
  ``chi2(a, b) >= sum_B (A_B - B_B)^2 / (A_B + B_B)`` (Sedrakyan / Cauchy-Schwarz), and over a group's box
  of block sums the bound is taken at the clamped (nearest) value;
* triangle inequality: ``sqrt(chi2)`` is a metric (the square root of the triangular discrimination,
  Le Cam), so on block sums ``chi2 >= (d(q, c) - d(c, x))^2`` for a group centroid c (per point, O(1)), and
  ``>= (d(q, c) - radius)^2`` for the whole group;
* partial sums: every term is >= 0, so a sum over some bins bounds the distance. They are summed in float32
  (vectorised, any order) over the bins in the order of the group's mean, heaviest first, and checked every
  32 bins; the float32 sum is within a relative ``_EPS32`` (and ``_ABS32``) of the exact one, which the
  pruning test allows for.

Stored descriptors are grouped by the leaves of a 2-means tree over block sums, and runs of consecutive
leaves form super-groups that share a bin order and prune all their groups at once. Queries are answered
in the order of their super-group of nearest centroid, so that consecutive queries scan rows still in cache.
Per query, the group of nearest centroid (in the super-group of nearest centroid) is scanned first, its k
rows of least float32 first-chunk sum before the rest; then the groups whose bounds pass its k-th best, in
increasing order of bound. The float32 chunk loops read through array views (indices known to be >= 0, so
numba emits no wraparound test per bin and LLVM vectorises the loads: 2x on the first-chunk kernel alone).
Points that no bound prunes get the exact distance, as :func:`chi_square` sums it (float64, bins in order),
stopped once above the k-th best. Worst case (no structure, e.g. uniform random data) it degrades
to a brute force that is still exact and faster than plain numpy. Results equal a brute-force sort by
(distance, stored row): ties are broken by the lower stored row (the order of ``descriptors`` given to
:class:`VFHIndex`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["VFHIndex", "chi_square", "brute_force_query", "DEFAULT_THRESHOLD"]

DEFAULT_THRESHOLD = 100.0  # chi-square distance above which a match is rejected (thesis, 4.2)
_REL_SLACK = 1e-6  # pruning slack against the rounding of the (fastmath) lower bounds
_ABS_SLACK = 1e-12
_SUPER = 4  # groups per super-group (at most, in rows: _SUPER * leaf_size)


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


def _check_ids(ids: object, n: int) -> np.ndarray:
    """(n,) non-negative integer ids as a new int64 array (-1 is reserved for 'no match')."""
    id_arr = np.asarray(ids)
    if id_arr.shape != (n,) or not (np.issubdtype(id_arr.dtype, np.integer) or id_arr.size == 0):
        raise ValueError(f"ids must be an integer array of shape ({n},), got {id_arr.dtype} {id_arr.shape}")
    if id_arr.size and id_arr.min() < 0:
        raise ValueError(f"ids must be non-negative (-1 means 'no match'), got min {id_arr.min()}")
    return id_arr.astype(np.int64)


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
_DMAX32 = np.float32(2.0**63)  # |a - x| clamped here: even as d * d / s (how LLVM may reorder it) no overflow
_F32 = {"reassoc", "nsz", "contract"}  # reordered (vectorised) sums; LLVM may also fold d * (d / s)


# The float32 sums below are lower bounds (to _EPS32, _ABS32) of chi2 over the bins in the group's order. A
# term is min(|a - x|, 2^63)^2 / max(a + x, tiny) <= the exact term, and finite: a + x overflowing to inf
# gives 0, still a bound; a partial sum overflowing to inf exceeds every finite _thr32.
@njit(cache=True, nogil=True, fastmath=_F32)
def _lb32_first(qg, Xc, begin, end, out, t32, pdist, dc, lim):  # pragma: no cover - compiled
    # The first chunk of all the group's rows (contiguous in memory) in one loop, then the second chunk of
    # those still at most t32.
    if qg.size == 0:
        out[: end - begin] = 0.0
        return
    base = begin * qg.size
    for i in range(end - begin):
        piv = dc - pdist[begin + i]
        if piv * piv > lim:  # the triangle inequality around the centroid, before any bin
            out[i] = np.float32(np.inf)
            continue
        o = base + i * _W
        xr = Xc[o : o + _W]  # a view: indices known >= 0 (no wraparound test per bin), so the loads vectorise
        s = np.float32(0.0)
        for j in range(_W):
            a = qg[j]
            x = xr[j]
            d = min(abs(a - x), _DMAX32)
            s += d * (d / max(a + x, _TINY32))
        out[i] = s
    if qg.size > _W:
        for i in range(end - begin):
            if out[i] > t32:
                continue
            o = begin * qg.size + (end - begin + i) * _W
            xr = Xc[o : o + _W]
            s = np.float32(0.0)
            for j in range(_W):
                a = qg[_W + j]
                x = xr[j]
                d = min(abs(a - x), _DMAX32)
                s += d * (d / max(a + x, _TINY32))
            out[i] += s


@njit(cache=True, nogil=True, fastmath=_F32)
def _lb32_row(qg, Xc, off, stride, acc, t32):  # pragma: no cover - compiled
    # Chunk c of the point is Xc[off + c * stride : ... + _W] (a group stores chunk by chunk, point by point);
    # acc holds the sum of chunks 0 and 1.
    for c in range(2, qg.size // _W):
        o = off + c * stride
        xr = Xc[o : o + _W]
        qr = qg[c * _W : c * _W + _W]
        s = np.float32(0.0)
        for j in range(_W):
            a = qr[j]
            x = xr[j]
            d = min(abs(a - x), _DMAX32)
            s += d * (d / max(a + x, _TINY32))
        acc += s
        if acc > t32:  # partial sums only grow
            break
    return acc


@njit(cache=True, nogil=True)
def _thr32(thr):  # pragma: no cover - compiled
    # A float32 partial sum above this proves the exact float64 distance > thr (no overflow: inf > finite).
    lim = (thr + _ABS32) * (1.0 + 2.0 * _EPS32)
    return np.float32(np.inf) if lim >= 3e38 else np.float32(lim)


@njit(cache=True, nogil=True)
def _exact(qd, Xc, off, stride, inv, u, thr):  # pragma: no cover - compiled
    # The distance as chi_square sums it (float64, bins in their original order); stops once above thr.
    acc = 0.0
    for j in range(qd.size):
        a = qd[j]
        pos = inv[u, j]
        x = np.float64(Xc[off + (pos // _W) * stride + pos % _W])
        t = a + x
        if t > 0.0:
            acc += (a - x) * (a - x) / t
            if acc > thr:
                break
    return acc


@njit(cache=True, nogil=True)
def _insert(best_d, best_r, dist, r):  # pragma: no cover - compiled
    # Row r at distance dist <= the k-th best into the k best, kept sorted by (distance, row).
    k = best_d.size
    if dist < best_d[k - 1] or r < best_r[k - 1]:
        pos = k - 1
        while pos > 0 and (best_d[pos - 1] > dist or (best_d[pos - 1] == dist and best_r[pos - 1] > r)):
            best_d[pos] = best_d[pos - 1]
            best_r[pos] = best_r[pos - 1]
            pos -= 1
        best_d[pos] = dist
        best_r[pos] = r


@njit(cache=True, nogil=True)
def _try_row(qd, qg, Xc, perm, inv, u, pdist, dc, begin, stride, p, acc, best_d, best_r, min_row):  # pragma: no cover
    # Row p (its chunks 0 and 1 summed in acc) against the k best so far; returns 1 if its exact distance ran.
    if perm[p] < min_row:  # left out (an evicted row of a store)
        return 0
    k = best_d.size
    thr = best_d[k - 1]
    t32 = _thr32(thr)
    if acc > t32:  # float32 partial sums, heaviest bins first
        return 0
    piv = dc - pdist[p]
    if piv * piv > thr * (1.0 + _REL_SLACK) + _ABS_SLACK:  # triangle inequality around the centroid
        return 0
    off = begin * qg.size + (p - begin) * _W
    if _lb32_row(qg, Xc, off, stride, acc, t32) > t32:
        return 0
    dist = _exact(qd, Xc, off, stride, inv, u, thr)
    if dist <= thr:
        _insert(best_d, best_r, dist, perm[p])
    return 1


# fastmath only for the inline float32 partial sums; _exact (a call) sums strictly, the rest compares.
@njit(cache=True, nogil=True, fastmath=_F32)
def _scan(qd, qg, Xc, perm, inv, u, pdist, dc, begin, end, best_d, best_r, buf0, min_row):  # pragma: no cover
    k = best_d.size
    thr0 = best_d[k - 1]
    _lb32_first(qg, Xc, begin, end, buf0, _thr32(thr0), pdist, dc, thr0 * (1.0 + _REL_SLACK) + _ABS_SLACK)
    stride = (end - begin) * _W
    full = 0
    if best_d[k - 1] == np.inf:
        # No k-th best yet (the first group): its k rows of least first-chunk sum first, so that the bound
        # is tight before the rest of the group. Each is then marked done (nan, skipped below).
        for _ in range(min(k, end - begin)):
            i0 = -1
            for i in range(end - begin):
                if not np.isnan(buf0[i]) and (i0 < 0 or buf0[i] < buf0[i0]):
                    i0 = i
            acc = buf0[i0]
            buf0[i0] = np.nan
            full += _try_row(qd, qg, Xc, perm, inv, u, pdist, dc, begin, stride, begin + i0, acc, best_d, best_r,
                             min_row)
    thr = np.inf
    t32 = np.float32(np.inf)
    for p in range(begin, end):
        if best_d[k - 1] != thr:
            thr = best_d[k - 1]
            t32 = _thr32(thr)
        acc = buf0[p - begin]
        if not acc <= t32:  # float32 partial sums, heaviest bins first (nan: done above)
            continue
        if perm[p] < min_row:
            continue
        piv = dc - pdist[p]
        if piv * piv > thr * (1.0 + _REL_SLACK) + _ABS_SLACK:  # triangle inequality around the centroid
            continue
        off = begin * qg.size + (p - begin) * _W
        for c in range(2, qg.size // _W):  # _lb32_row, inline (a call per row costs more than a chunk)
            o = off + c * stride
            xr = Xc[o : o + _W]
            qr = qg[c * _W : c * _W + _W]
            s = np.float32(0.0)
            for j in range(_W):
                a = qr[j]
                x = xr[j]
                d = min(abs(a - x), _DMAX32)
                s += d * (d / max(a + x, _TINY32))
            acc += s
            if acc > t32:
                break
        if acc > t32:
            continue
        full += 1
        dist = _exact(qd, Xc, off, stride, inv, u, thr)
        if dist <= thr:
            _insert(best_d, best_r, dist, perm[p])
    return full


@njit(cache=True, nogil=True)
def _visit(g, u, qd, qg, Xc, perm, inv, pdist, dc, gstart, gend, best_d, best_r, buf0, min_row):  # pragma: no cover
    # (A per-bin box bound per group pruned under 10% of the groups visited here and cost more than it saved.)
    return _scan(qd, qg, Xc, perm, inv, u, pdist, dc, gstart[g], gend[g], best_d, best_r, buf0, min_row)


@njit(cache=True, nogil=True)
def _in_order(qcache, stamp, u, qi, q32, order):  # pragma: no cover - compiled
    # The query in super-group u's bin order, computed once per query.
    if stamp[u] != qi:
        stamp[u] = qi
        for j in range(q32.size):
            qcache[u, j] = q32[order[u, j]]
    return qcache[u]


@njit(cache=True, nogil=True)
def _search(Q, Xc, perm, order, inv, bounds, pdist, glo, ghi, gcen, grad, gstart, gend, gsup,
            slo, shi, scen, srad, sfirst, k, min_row, out_rows, out_dist):  # pragma: no cover - compiled
    nb = bounds.size - 1
    d = Q.shape[1]
    ng = gstart.size
    ns = sfirst.size - 1
    qd = np.empty(d)
    q32 = np.empty(d, np.float32)
    qcache = np.zeros((ns, -(-d // _W) * _W), np.float32)  # the query in each super-group's bin order
    stamp = np.full(ns, -1, np.int64)
    sq = np.empty(nb)
    best_d = np.empty(k)
    best_r = np.empty(k, np.int64)
    gdc = np.empty(ng)
    sdc = np.empty(ns)
    cand = np.empty(ng, np.int64)
    cand_lb = np.empty(ng)
    buf0 = np.empty(np.max(gend - gstart), np.float32)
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
        for u in range(ns):
            sdc[u] = np.sqrt(_row_chi2(sq, scen, u))
        # Best first: the group of nearest centroid in the super-group of nearest centroid sets a tight k-th
        # best; then the groups whose bounds pass it, in increasing order of bound, stopping at the first
        # bound above the k-th best. A super-group (consecutive groups of the tree) prunes all its groups.
        u0 = np.argmin(sdc)
        g0 = sfirst[u0]
        for g in range(sfirst[u0], sfirst[u0 + 1]):
            gdc[g] = np.sqrt(_row_chi2(sq, gcen, g))
            if gdc[g] < gdc[g0]:
                g0 = g
        qg = _in_order(qcache, stamp, u0, qi, q32, order)
        full += _visit(g0, u0, qd, qg, Xc, perm, inv, pdist, gdc[g0], gstart, gend, best_d, best_r, buf0, min_row)
        lim = best_d[k - 1] * (1.0 + _REL_SLACK) + _ABS_SLACK
        m = 0
        for u in range(ns):
            ball = sdc[u] - srad[u]
            if (ball > 0.0 and ball * ball > lim) or _box_bound(sq, slo, shi, u) > lim:
                continue
            for g in range(sfirst[u], sfirst[u + 1]):
                if g == g0:
                    continue
                gdc[g] = np.sqrt(_row_chi2(sq, gcen, g))
                ball = gdc[g] - grad[g]
                lb = ball * ball if ball > 0.0 else 0.0  # the group's ball, then its box of block sums
                if lb > lim:
                    continue
                lb = max(lb, _box_bound(sq, glo, ghi, g))
                if lb > lim:
                    continue
                cand[m] = g
                cand_lb[m] = lb
                m += 1
        by_bound = np.argsort(cand_lb[:m])
        for i in range(m):
            if cand_lb[by_bound[i]] > best_d[k - 1] * (1.0 + _REL_SLACK) + _ABS_SLACK:
                break
            g = cand[by_bound[i]]
            qg = _in_order(qcache, stamp, gsup[g], qi, q32, order)
            full += _visit(g, gsup[g], qd, qg, Xc, perm, inv, pdist, gdc[g], gstart, gend, best_d, best_r,
                           buf0, min_row)
        for t in range(k):
            if best_r[t] == big:
                out_rows[qi, t] = -1
                out_dist[qi, t] = np.inf
            else:
                out_rows[qi, t] = best_r[t]
                out_dist[qi, t] = best_d[t]
    return full


@njit(cache=True, nogil=True)
def _nearest_super(Q, bounds, scen):  # pragma: no cover - compiled
    # Each query's super-group of nearest centroid (block sums): queries are answered grouped by it, so that
    # the rows they scan are still in cache.
    S = _block_sums(Q, bounds)
    out = np.zeros(Q.shape[0], np.int64)
    for qi in range(Q.shape[0]):
        best = np.inf
        for u in range(scen.shape[0]):
            dist = _row_chi2(S[qi], scen, u)
            if dist < best:
                best = dist
                out[qi] = u
    return out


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
        leaf_size: int = 256,
    ):
        X = _check_descriptors(descriptors, "descriptors")
        id_arr = _check_ids(ids, X.shape[0])
        for name, v in (("block_size", block_size), ("leaf_size", leaf_size)):
            if not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        self.dim = int(X.shape[1])
        self.ids = id_arr
        self._bounds = np.unique(np.r_[np.arange(0, self.dim, block_size), self.dim]).astype(np.int64)
        S = _block_sums(X, self._bounds)
        self._build(S, int(leaf_size))
        self._S = S[self._perm]
        self._layout(X, _SUPER * int(leaf_size))
        del self._S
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

    def _layout(self, X: np.ndarray, super_size: int) -> None:
        # Consecutive groups (tree neighbours) of at most super_size rows form a super-group, with its own
        # bounds and bin order: the order of its mean, heaviest first. Its rows are stored with the bins in
        # that order, zero-padded to whole chunks, each group chunk by chunk (all its rows' first chunk, then
        # their second, ...): the float32 partial sums pass the k-th best early and a scan reads in sequence.
        n, d = X.shape
        ng = self._gstart.size
        dp = -(-d // _W) * _W
        first = [0]
        for g in range(1, ng):
            if self._gend[g] - self._gstart[first[-1]] > super_size:
                first.append(g)
        self._sfirst = np.array([*first, ng] if ng else [0], np.int64)
        ns = self._sfirst.size - 1
        self._gsup = np.repeat(np.arange(ns), np.diff(self._sfirst)).astype(np.int64)
        self._order = np.zeros((ns, d), np.int64)
        self._inv = np.zeros((ns, d), np.int64)
        for u in range(ns):
            rows = X[self._perm[self._gstart[self._sfirst[u]] : self._gend[self._sfirst[u + 1] - 1]]]
            order = np.argsort(-rows.mean(axis=0, dtype=np.float64), kind="stable")
            self._order[u] = order
            self._inv[u, order] = np.arange(d)
        self._Xc = np.zeros(n * dp, np.float32)
        for g in range(ng):
            b, e = self._gstart[g], self._gend[g]
            grp = np.zeros((e - b, dp), np.float32)
            grp[:, :d] = X[self._perm[b:e]][:, self._order[self._gsup[g]]]
            self._Xc[b * dp : e * dp] = grp.reshape(e - b, dp // _W, _W).transpose(1, 0, 2).ravel()
        ranges = [(self._gstart[self._sfirst[u]], self._gend[self._sfirst[u + 1] - 1]) for u in range(ns)]
        S = self._S
        self._slo, self._shi, self._scen, self._srad = self._boxes(S, ranges, S.shape[1], np.zeros(n))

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

    def query_rows(self, descriptors: np.ndarray, k: int = 6, *, min_row: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Return the k nearest stored *rows* (Q, k) int64 and distances (Q, k); -1 / inf pad beyond N.

        Rows below ``min_row`` are left out (the evicted oldest rows of a :class:`DescriptorStore`); the bounds
        stay valid for the others, so the result is that of an index over rows ``min_row:`` alone.
        """
        if not isinstance(k, int | np.integer) or isinstance(k, bool) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
        if not isinstance(min_row, int | np.integer) or isinstance(min_row, bool) or min_row < 0:
            raise ValueError(f"min_row must be an integer >= 0, got {min_row!r}")
        Q = _check_descriptors(descriptors, "descriptors", self.dim)
        rows = np.full((Q.shape[0], int(k)), -1, np.int64)
        dist = np.full((Q.shape[0], int(k)), np.inf)
        if Q.shape[0] and len(self):
            by_super = np.argsort(_nearest_super(Q, self._bounds, self._scen), kind="stable")
            Q = Q[by_super]
            self.last_full = int(
                _search(Q, self._Xc, self._perm, self._order, self._inv, self._bounds,
                        self._pdist, self._glo, self._ghi, self._gcen, self._grad, self._gstart, self._gend,
                        self._gsup, self._slo, self._shi, self._scen, self._srad, self._sfirst, int(k), int(min_row),
                        rows, dist)
            )
            rows[by_super], dist[by_super] = rows.copy(), dist.copy()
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
