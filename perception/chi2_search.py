"""The compiled exact chi-square k-NN search behind :class:`perception.matching.VFHIndex`.

It prunes with lower bounds, all valid for non-negative vectors:

* block sums: with A_B, B_B the sums of ``block_size`` consecutive bins,
  ``chi2(a, b) >= sum_B (A_B - B_B)^2 / (A_B + B_B)`` (Sedrakyan / Cauchy-Schwarz), and over a group's box
  of block sums the bound is taken at the clamped (nearest) value;
* triangle inequality: ``sqrt(chi2)`` is a metric (the square root of the triangular discrimination,
  Le Cam), so on block sums ``chi2 >= (d(q, c) - d(c, x))^2`` for a group centroid c (per point, O(1)), and
  ``>= (d(q, c) - radius)^2`` for the whole group;
* partial sums: every term is >= 0, so a sum over some bins bounds the distance. They are summed in float32
  (vectorised, any order) over the bins in the order of the group's mean, heaviest first, and checked every
  ``CHUNK`` bins; the float32 sum is within a relative ``_EPS32`` (and ``_ABS32``) of the exact one, which the
  pruning test allows for.

Per query, the group of nearest centroid (in the super-group of nearest centroid) is scanned first, its k
rows of least float32 first-chunk sum before the rest; then the groups whose bounds pass its k-th best, in
increasing order of bound. The float32 chunk loops read through array views (indices known to be >= 0, so
numba emits no wraparound test per bin and LLVM vectorises the loads). Points that no bound prunes get the
exact distance, as ``chi_square`` sums it (float64, bins in order), stopped once above the k-th best.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from perception.kernels import insert_best

__all__ = ["CHUNK", "SearchIndex", "block_sums", "chi_square_into", "nearest_super", "search"]

_REL_SLACK = 1e-6  # pruning slack against the rounding of the (fastmath) lower bounds
_ABS_SLACK = 1e-12


class SearchIndex(NamedTuple):
    """A ``VFHIndex``'s arrays as ``search`` reads them: G groups (leaves of the 2-means tree, rows
    ``gstart[g]:gend[g]`` of the tree order) in U super-groups (groups ``sfirst[u]:sfirst[u + 1]``)."""

    Xc: np.ndarray  # float32 rows in tree order, bins in their super-group's order, each group chunk by chunk
    perm: np.ndarray  # (N,) stored row of each tree-order row
    order: np.ndarray  # (U, D) bin order of each super-group (its mean's, heaviest first)
    inv: np.ndarray  # (U, D) position of each bin in that order
    bounds: np.ndarray  # (B + 1,) bin blocks of the block sums
    pdist: np.ndarray  # (N,) sqrt-chi2 of each row's block sums to its group's centroid
    glo: np.ndarray  # (G, B) per group: lowest block sums
    ghi: np.ndarray  # (G, B) highest block sums
    gcen: np.ndarray  # (G, B) mean block sums
    grad: np.ndarray  # (G,) radius (largest pdist)
    gstart: np.ndarray  # (G,) first row
    gend: np.ndarray  # (G,) end row
    gsup: np.ndarray  # (G,) super-group
    slo: np.ndarray  # (U, B) per super-group: lowest block sums
    shi: np.ndarray  # (U, B) highest
    scen: np.ndarray  # (U, B) mean
    srad: np.ndarray  # (U,) radius
    sfirst: np.ndarray  # (U + 1,) first group


@njit(cache=True, nogil=True)
def block_sums(X, bounds):  # pragma: no cover - compiled
    """Sums of each row's bins over the blocks [bounds[b], bounds[b + 1])."""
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


CHUNK = 32  # bins per chunk of the float32 scans (the early-termination test runs once per chunk; vectorises)
_EPS32 = 1e-4  # relative error bound of a float32 partial sum (terms >= 0: about 5u + n u <= 2e-5 needed)
_ABS32 = 1e-30  # absolute error bound of the float32 sum (underflowing terms)
_TINY32 = np.float32(1.1754944e-38)  # smallest normal float32: a zero denominator gives a zero term
_DMAX32 = np.float32(2.0**63)  # |a - x| clamped here: even as d * d / s (how LLVM may reorder it) no overflow
_F32 = {"reassoc", "nsz", "contract"}  # reordered (vectorised) sums; LLVM may also fold d * (d / s)


# The float32 sums below are lower bounds (to _EPS32, _ABS32) of chi2 over the bins in the group's order. A
# term is min(|a - x|, 2^63)^2 / max(a + x, tiny) <= the exact term, and finite: a + x overflowing to inf
# gives 0, still a bound; a partial sum overflowing to inf exceeds every finite _thr32.
@njit(inline="always", fastmath=_F32)
def _chunk32(qr, xr):  # pragma: no cover - compiled
    # The bound over one chunk: query chunk qr against a stored row's chunk xr (views: no wraparound test per
    # bin, so the loads vectorise).
    s = np.float32(0.0)
    for j in range(CHUNK):
        a = qr[j]
        x = xr[j]
        d = min(abs(a - x), _DMAX32)
        s += d * (d / max(a + x, _TINY32))
    return s


@njit(cache=True, nogil=True, fastmath=_F32)
def _lb32_first(qg, Xc, begin, end, out, t32, pdist, dc, lim):  # pragma: no cover - compiled
    # The first chunk of all the group's rows (contiguous in memory) in one loop, then the second chunk of
    # those still at most t32.
    if qg.size == 0:
        out[: end - begin] = 0.0
        return
    base = begin * qg.size
    q0 = qg[:CHUNK]
    for i in range(end - begin):
        piv = dc - pdist[begin + i]
        if piv * piv > lim:  # the triangle inequality around the centroid, before any bin
            out[i] = np.float32(np.inf)
            continue
        o = base + i * CHUNK
        out[i] = _chunk32(q0, Xc[o : o + CHUNK])
    if qg.size > CHUNK:
        q1 = qg[CHUNK : 2 * CHUNK]
        for i in range(end - begin):
            if out[i] > t32:
                continue
            o = begin * qg.size + (end - begin + i) * CHUNK
            out[i] += _chunk32(q1, Xc[o : o + CHUNK])


@njit(cache=True, nogil=True, fastmath=_F32)
def _lb32_row(qg, Xc, off, stride, acc, t32):  # pragma: no cover - compiled
    # Chunk c of the point is Xc[off + c * stride : ... + CHUNK] (a group stores chunk by chunk, point by point);
    # acc holds the sum of chunks 0 and 1.
    for c in range(2, qg.size // CHUNK):
        o = off + c * stride
        acc += _chunk32(qg[c * CHUNK : c * CHUNK + CHUNK], Xc[o : o + CHUNK])
        if acc > t32:  # partial sums only grow
            break
    return acc


@njit(cache=True, nogil=True)
def _thr32(thr):  # pragma: no cover - compiled
    # A float32 partial sum above this proves the exact float64 distance > thr (no overflow: inf > finite).
    lim = (thr + _ABS32) * (1.0 + 2.0 * _EPS32)
    return np.float32(np.inf) if lim >= 3e38 else np.float32(lim)


@njit(cache=True, nogil=True)
def chi_square_into(A, B, out):  # pragma: no cover - compiled
    # Every distance between rows of A and B (float32 in, summed in float64 in bin order), into out.
    for i in range(A.shape[0]):
        for j in range(B.shape[0]):
            acc = 0.0
            for b in range(A.shape[1]):
                a = np.float64(A[i, b])
                x = np.float64(B[j, b])
                t = a + x
                if t > 0.0:
                    acc += (a - x) * (a - x) / t
            out[i, j] = acc


@njit(cache=True, nogil=True)
def _exact(qd, Xc, off, stride, inv, u, thr):  # pragma: no cover - compiled
    # The distance as chi_square sums it (float64, bins in their original order); stops once above thr.
    acc = 0.0
    for j in range(qd.size):
        a = qd[j]
        pos = inv[u, j]
        x = np.float64(Xc[off + (pos // CHUNK) * stride + pos % CHUNK])
        t = a + x
        if t > 0.0:
            acc += (a - x) * (a - x) / t
            if acc > thr:
                break
    return acc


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
    off = begin * qg.size + (p - begin) * CHUNK
    if _lb32_row(qg, Xc, off, stride, acc, t32) > t32:
        return 0
    dist = _exact(qd, Xc, off, stride, inv, u, thr)
    if dist <= thr:
        insert_best(best_d, best_r, k, k, dist, perm[p])
    return 1


# fastmath only for the inline float32 partial sums; _exact (a call) sums strictly, the rest compares.
@njit(cache=True, nogil=True, fastmath=_F32)
def _scan(qd, qg, Xc, perm, inv, u, pdist, dc, begin, end, best_d, best_r, buf0, min_row):  # pragma: no cover
    k = best_d.size
    thr0 = best_d[k - 1]
    _lb32_first(qg, Xc, begin, end, buf0, _thr32(thr0), pdist, dc, thr0 * (1.0 + _REL_SLACK) + _ABS_SLACK)
    stride = (end - begin) * CHUNK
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
        off = begin * qg.size + (p - begin) * CHUNK
        for c in range(2, qg.size // CHUNK):  # _lb32_row, inline (a call per row costs more than a chunk)
            o = off + c * stride
            acc += _chunk32(qg[c * CHUNK : c * CHUNK + CHUNK], Xc[o : o + CHUNK])
            if acc > t32:
                break
        if acc > t32:
            continue
        full += 1
        dist = _exact(qd, Xc, off, stride, inv, u, thr)
        if dist <= thr:
            insert_best(best_d, best_r, k, k, dist, perm[p])
    return full


@njit(cache=True, nogil=True)
def _in_order(qcache, stamp, u, qi, q32, order):  # pragma: no cover - compiled
    # The query in super-group u's bin order, computed once per query.
    if stamp[u] != qi:
        stamp[u] = qi
        for j in range(q32.size):
            qcache[u, j] = q32[order[u, j]]
    return qcache[u]


@njit(cache=True, nogil=True)
def search(Q, ix, k, min_row, out_rows, out_dist):  # pragma: no cover - compiled
    """The k nearest stored rows of each query (rows of Q, float32) into out_rows / out_dist (-1 / inf padding),
    rows below ``min_row`` left out; returns how many exact distances were started."""
    Xc, perm, order, inv, bounds, pdist = ix.Xc, ix.perm, ix.order, ix.inv, ix.bounds, ix.pdist
    glo, ghi, gcen, grad, gstart, gend, gsup = ix.glo, ix.ghi, ix.gcen, ix.grad, ix.gstart, ix.gend, ix.gsup
    slo, shi, scen, srad, sfirst = ix.slo, ix.shi, ix.scen, ix.srad, ix.sfirst
    nb = bounds.size - 1
    d = Q.shape[1]
    ng = gstart.size
    ns = sfirst.size - 1
    qd = np.empty(d)
    q32 = np.empty(d, np.float32)
    qcache = np.zeros((ns, -(-d // CHUNK) * CHUNK), np.float32)  # the query in each super-group's bin order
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
        full += _scan(qd, qg, Xc, perm, inv, u0, pdist, gdc[g0], gstart[g0], gend[g0], best_d, best_r, buf0,
                      min_row)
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
            full += _scan(qd, qg, Xc, perm, inv, gsup[g], pdist, gdc[g], gstart[g], gend[g], best_d, best_r,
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
def nearest_super(Q, bounds, scen):  # pragma: no cover - compiled
    """Each query's super-group of nearest centroid (block sums): queries are answered grouped by it, so that
    the rows they scan are still in cache."""
    S = block_sums(Q, bounds)
    out = np.zeros(Q.shape[0], np.int64)
    for qi in range(Q.shape[0]):
        best = np.inf
        for u in range(scen.shape[0]):
            dist = _row_chi2(S[qi], scen, u)
            if dist < best:
                best = dist
                out[qi] = u
    return out
