"""Exact k-nearest-neighbour search of VFH descriptors under the chi-square distance, and thresholded matching.

Distance (as FLANN's ``ChiSquareDistance``): ``chi2(a, b) = sum over bins with a + b > 0 of (a - b)^2 / (a + b)``,
summed in float64 in bin order. Descriptors must be finite and non-negative (histograms).

Search is exact, not approximate: a kd-tree over *block sums* (sums of ``block_size`` consecutive bins) is
searched branch-and-bound. For non-negative vectors, by the Cauchy-Schwarz (Sedrakyan) inequality,
``chi2(a, b) >= sum over blocks B of (A_B - B_B)^2 / (A_B + B_B)`` with A_B, B_B the block sums, and over
a node's box of block sums the bound is taken at the clamped value; a node is skipped only when its bound
exceeds the current k-th best distance. Leaf candidates get the full distance with early termination
once the running sum exceeds the k-th best. Results equal a brute-force sort by (distance, stored row):
ties are broken by the lower stored row (the order of ``descriptors`` given to :class:`VFHIndex`).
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


# The bounds below only prune, so they may be computed with fastmath (reordered, vectorised sums): the
# pruning test allows _REL_SLACK for the rounding. The distance itself is summed strictly in bin order.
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


@njit(cache=True, nogil=True)
def _search(Q, Xp, Sp, perm, bounds, lo, hi, cen, radius, pdist, start, end, k, out_rows, out_dist):  # pragma: no cover
    nb = bounds.size - 1
    d = Q.shape[1]
    ng = start.size
    qd = np.empty(d)
    sq = np.empty(nb)
    best_d = np.empty(k)
    best_r = np.empty(k, np.int64)
    gkey = np.empty(ng)
    glb = np.empty(ng)
    gdc = np.empty(ng)
    big = perm.size + 1
    evaluated = 0
    for qi in range(Q.shape[0]):
        for j in range(d):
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
            dc = np.sqrt(_row_chi2(sq, cen, g))
            gdc[g] = dc
            ball = dc - radius[g]
            glb[g] = max(_box_bound(sq, lo, hi, g), ball * ball if ball > 0.0 else 0.0)
            gkey[g] = dc
        for g in np.argsort(gkey):
            if glb[g] > best_d[k - 1] * (1.0 + _REL_SLACK) + _ABS_SLACK:
                continue
            dc = gdc[g]
            for p in range(start[g], end[g]):
                thr = best_d[k - 1]
                lim = thr * (1.0 + _REL_SLACK) + _ABS_SLACK
                piv = dc - pdist[p]  # triangle inequality of sqrt(chi2) around the group centroid
                if piv * piv > lim:
                    continue
                if _row_chi2(sq, Sp, p) > lim:  # the point's own block-sum bound: nb terms instead of D
                    continue
                pruned = False
                evaluated += 1
                acc = 0.0
                for b in range(nb):
                    for j in range(bounds[b], bounds[b + 1]):
                        a = qd[j]
                        x = np.float64(Xp[p, j])
                        t = a + x
                        if t > 0.0:
                            acc += (a - x) * (a - x) / t
                    if acc > thr:
                        pruned = True
                        break
                if pruned:
                    continue
                r = perm[p]
                if acc < thr or r < best_r[k - 1]:
                    pos = k - 1
                    while pos > 0 and (best_d[pos - 1] > acc or (best_d[pos - 1] == acc and best_r[pos - 1] > r)):
                        best_d[pos] = best_d[pos - 1]
                        best_r[pos] = best_r[pos - 1]
                        pos -= 1
                    best_d[pos] = acc
                    best_r[pos] = r
        for t in range(k):
            if best_r[t] == big:
                out_rows[qi, t] = -1
                out_dist[qi, t] = np.inf
            else:
                out_rows[qi, t] = best_r[t]
                out_dist[qi, t] = best_d[t]
    return evaluated


class VFHIndex:
    """Exact chi-square k-NN index over stored descriptors (e.g. 308-bin VFH), each with an integer id.

    Args:
        descriptors: (N, D) finite non-negative values (stored as float32, as PCL's VFHSignature308).
        ids: (N,) non-negative integer ids returned for the stored rows (need not be unique).
        block_size: bins per block of the pruning bound; leaf_size: points per kd-tree leaf.
    """

    def __init__(self, descriptors: np.ndarray, ids: np.ndarray, *, block_size: int = 4, leaf_size: int = 32):
        X = _check_descriptors(descriptors, "descriptors")
        id_arr = np.asarray(ids)
        if id_arr.shape != (X.shape[0],) or not (np.issubdtype(id_arr.dtype, np.integer) or id_arr.size == 0):
            raise ValueError(f"ids must be an integer array of shape ({X.shape[0]},), got {id_arr.dtype} {id_arr.shape}")
        if id_arr.size and id_arr.min() < 0:
            raise ValueError(f"ids must be non-negative (-1 means 'no match'), got min {id_arr.min()}")
        if not isinstance(block_size, int | np.integer) or block_size < 1:
            raise ValueError(f"block_size must be a positive integer, got {block_size}")
        if not isinstance(leaf_size, int | np.integer) or leaf_size < 1:
            raise ValueError(f"leaf_size must be a positive integer, got {leaf_size}")
        self.dim = int(X.shape[1])
        self.ids = id_arr.astype(np.int64)
        self._bounds = np.unique(np.r_[np.arange(0, self.dim, block_size), self.dim]).astype(np.int64)
        if self.dim == 0:
            self._bounds = np.zeros(1, np.int64)
        S = _block_sums(X, self._bounds)
        self._build_tree(S, int(leaf_size))
        self._X = np.ascontiguousarray(X[self._perm])
        self._S = np.ascontiguousarray(S[self._perm])
        self._pdist = np.zeros(len(self))
        self._radius = np.zeros(self._start.size)
        for g in range(self._start.size):
            b, e = self._start[g], self._end[g]
            c = self._cen[g]
            t = self._S[b:e] + c
            term = np.divide((self._S[b:e] - c) ** 2, t, out=np.zeros_like(t), where=t > 0)
            self._pdist[b:e] = np.sqrt(term.sum(axis=1))
            self._radius[g] = self._pdist[b:e].max()

    def __len__(self) -> int:
        return int(self.ids.size)

    def _build_tree(self, S: np.ndarray, leaf_size: int) -> None:
        n, nb = S.shape
        order = np.arange(n)
        left: list[int] = []
        right: list[int] = []
        start: list[int] = []
        end: list[int] = []
        los: list[np.ndarray] = []
        his: list[np.ndarray] = []
        cens: list[np.ndarray] = []
        stack = [(0, n, -1, 0)] if n else []  # (begin, end, parent, is_right)
        while stack:
            b, e, parent, is_right = stack.pop()
            node = len(left)
            if parent >= 0:
                (right if is_right else left)[parent] = node
            sub = S[order[b:e]]
            lo, hi = sub.min(axis=0), sub.max(axis=0)
            left.append(-1)
            right.append(-1)
            start.append(b)
            end.append(e)
            los.append(lo)
            cens.append(sub.mean(axis=0))
            his.append(hi)
            spread = hi - lo
            if e - b <= leaf_size or nb == 0 or spread.max() <= 0:
                continue
            mid, part = self._split(sub, spread)
            order[b:e] = order[b:e][part]
            stack.append((b + mid, e, node, 1))
            stack.append((b, b + mid, node, 0))
        leaf = np.flatnonzero(np.asarray(left) < 0)  # the leaves are the groups searched
        self._perm = order.astype(np.int64)
        self._start = np.asarray(start, np.int64)[leaf]
        self._end = np.asarray(end, np.int64)[leaf]
        self._lo = np.asarray(los, np.float64).reshape(len(left), nb)[leaf]
        self._hi = np.asarray(his, np.float64).reshape(len(left), nb)[leaf]
        self._cen = np.asarray(cens, np.float64).reshape(len(left), nb)[leaf]
        self.last_evaluated = 0  # candidates whose full distance was started in the last query (diagnostic)

    @staticmethod
    def _split_key(sub: np.ndarray, spread: np.ndarray) -> np.ndarray:
        # Projection on the principal direction (a few power iterations from the widest axis): halves
        # split this way are compact in every block, so their boxes give tight bounds.
        c = sub - sub.mean(axis=0)
        v = np.zeros(sub.shape[1])
        v[int(np.argmax(spread))] = 1.0
        for _ in range(4):
            w = c.T @ (c @ v)
            norm = np.linalg.norm(w)
            if norm == 0:
                break
            v = w / norm
        return c @ v

    @classmethod
    def _split(cls, sub: np.ndarray, spread: np.ndarray) -> tuple[int, np.ndarray]:
        # 2-means (Lloyd, Euclidean on block sums) started from the principal-direction median split:
        # children follow the clusters of the data, so their boxes stay small.
        n = sub.shape[0]
        key = cls._split_key(sub, spread)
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
        if mid == 0 or mid == n:  # degenerate: fall back to a balanced split
            mid = n // 2
            return mid, np.argpartition(key, mid, kind="introselect")
        return mid, np.argsort(side, kind="stable")

    def query_rows(self, descriptors: np.ndarray, k: int = 6) -> tuple[np.ndarray, np.ndarray]:
        """Return the k nearest stored *rows* (Q, k) int64 and distances (Q, k); -1 / inf pad beyond N."""
        if not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k}")
        Q = _check_descriptors(descriptors, "descriptors", self.dim)
        rows = np.full((Q.shape[0], int(k)), -1, np.int64)
        dist = np.full((Q.shape[0], int(k)), np.inf)
        if Q.shape[0] and len(self):
            self.last_evaluated = int(
                _search(Q, self._X, self._S, self._perm, self._bounds, self._lo, self._hi, self._cen,
                        self._radius, self._pdist, self._start, self._end, int(k), rows, dist)
            )
        return rows, dist

    def query(self, descriptors: np.ndarray, k: int = 6) -> tuple[np.ndarray, np.ndarray]:
        """Return the ids (Q, k) int64 and chi-square distances (Q, k) of the k nearest stored descriptors."""
        rows, dist = self.query_rows(descriptors, k)
        ids = np.where(rows >= 0, self.ids[np.maximum(rows, 0)] if len(self) else -1, -1)
        return ids.astype(np.int64), dist

    def match(
        self, descriptors: np.ndarray, threshold: float = DEFAULT_THRESHOLD, *, return_distance: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Best id per query, or -1 where the nearest distance exceeds ``threshold`` (or the index is empty)."""
        if not (isinstance(threshold, int | float | np.floating | np.integer) and threshold >= 0):
            raise ValueError(f"threshold must be a number >= 0, got {threshold!r}")
        ids, dist = self.query(descriptors, k=1)
        ids, dist = ids[:, 0], dist[:, 0]
        ids = np.where(dist <= threshold, ids, -1)
        return (ids, dist) if return_distance else ids
