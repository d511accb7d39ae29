"""Exact k-nearest-neighbour search of VFH descriptors under the chi-square distance; thresholded matching.

Distance (as FLANN's ``ChiSquareDistance``):
``chi2(a, b) = sum over bins with a + b > 0 of (a - b)^2 / (a + b)``, summed in float64 in bin order.
Descriptors must be finite and non-negative (histograms).

The search is exact (not FLANN's approximate kd-tree): stored descriptors are grouped by the leaves of a
2-means tree over block sums, and runs of consecutive leaves form super-groups that share a bin order and
prune all their groups at once; the compiled search (:mod:`perception.chi2_search`) prunes with lower bounds
on block sums, the triangle inequality and float32 partial sums. Queries are answered in the order of their
super-group of nearest centroid, so that consecutive queries scan rows still in cache. Worst case (no
structure, e.g. uniform random data) it degrades to a brute force that is still exact and faster than plain
numpy. Results equal a brute-force sort by (distance, stored row): ties are broken by the lower stored row
(the order of ``descriptors`` given to :class:`VFHIndex`).
"""

from __future__ import annotations

import numpy as np

from perception.checks import check_positive_int
from perception.chi2_search import CHUNK, SearchIndex, block_sums, chi_square_into, nearest_super, search

__all__ = ["DEFAULT_THRESHOLD", "VFHIndex", "brute_force_query", "check_descriptors", "check_ids", "chi_square"]

DEFAULT_THRESHOLD = 100.0  # chi-square distance above which a match is rejected (thesis, 4.2)
_SUPER = 4  # groups per super-group (at most, in rows: _SUPER * leaf_size)


def check_descriptors(descriptors: object, name: str, dim: int | None = None) -> np.ndarray:
    """Descriptors as a C-contiguous float32 (N, D) array (D = ``dim`` if given); a clear error names ``name``
    where they are not a real 2-D array of finite, non-negative values."""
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


def check_ids(ids: object, n: int) -> np.ndarray:
    """(n,) non-negative integer ids as a new int64 array (-1 is reserved for 'no match')."""
    id_arr = np.asarray(ids)
    if id_arr.shape != (n,) or not (np.issubdtype(id_arr.dtype, np.integer) or id_arr.size == 0):
        raise ValueError(f"ids must be an integer array of shape ({n},), got {id_arr.dtype} {id_arr.shape}")
    if id_arr.size and id_arr.min() < 0:
        raise ValueError(f"ids must be non-negative (-1 means 'no match'), got min {id_arr.min()}")
    return id_arr.astype(np.int64)


def chi_square(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Chi-square distances between rows of ``a`` (M, D) and rows of ``b`` (N, D) -> (M, N) float64."""
    A = check_descriptors(a, "a")
    B = check_descriptors(b, "b", A.shape[1])
    out = np.empty((A.shape[0], B.shape[0]))
    chi_square_into(A, B, out)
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
        X = check_descriptors(descriptors, "descriptors")
        id_arr = check_ids(ids, X.shape[0])
        block_size, leaf_size = check_positive_int("block_size", block_size), check_positive_int("leaf_size", leaf_size)
        self.dim = int(X.shape[1])
        self.ids = id_arr
        self._bounds = np.unique(np.r_[np.arange(0, self.dim, block_size), self.dim]).astype(np.int64)
        S = block_sums(X, self._bounds)
        self._build(S, int(leaf_size))
        self._S = S[self._perm]
        self._layout(X, _SUPER * int(leaf_size))
        del self._S
        self._ix = SearchIndex(self._Xc, self._perm, self._order, self._inv, self._bounds, self._pdist, self._glo,
                               self._ghi, self._gcen, self._grad, self._gstart, self._gend, self._gsup, self._slo,
                               self._shi, self._scen, self._srad, self._sfirst)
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
        dp = -(-d // CHUNK) * CHUNK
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
            self._Xc[b * dp : e * dp] = grp.reshape(e - b, dp // CHUNK, CHUNK).transpose(1, 0, 2).ravel()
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
        k = check_positive_int("k", k)
        if not isinstance(min_row, int | np.integer) or isinstance(min_row, bool) or min_row < 0:
            raise ValueError(f"min_row must be an integer >= 0, got {min_row!r}")
        Q = check_descriptors(descriptors, "descriptors", self.dim)
        rows = np.full((Q.shape[0], int(k)), -1, np.int64)
        dist = np.full((Q.shape[0], int(k)), np.inf)
        if Q.shape[0] and len(self):
            by_super = np.argsort(nearest_super(Q, self._bounds, self._scen), kind="stable")
            Q = Q[by_super]
            self.last_full = int(search(Q, self._ix, int(k), int(min_row), rows, dist))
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
