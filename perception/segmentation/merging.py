"""Region merging of supervoxels by colour and geometry (Verdoja, Thomas, Sugimoto 2017).

Facts followed from the authors' code (fverdoja/Fast-3D-Pointcloud-Segmentation):

- colour distance: CIEDE2000 of the regions' mean colours (mean over their voxels) / 137.3607, or the
  RGB euclidean distance / 441.672943 (``rgb_color_space``);
- geometric distance: with C the unit vector between the centroids, (|n1 x n2| + |n1.C| + |n2.C|) / 3,
  halved when n1.C >= n2.C (a convex pair) if ``convexity_criterion``; pairs are taken (smaller id,
  larger id). Beyond the authors' code, ``convexity_tolerance`` (degrees, default 0: their test) also counts
  a pair as convex when its normals are within that angle of each other, as PCL's LCCP does: under depth
  noise the sign of n1.C - n2.C on a plane is a coin toss;
- combination: lambda * d_c + (1 - lambda) * d_g with a manual lambda, or the adaptive
  lambda = mean(d_g) / (mean(d_c) + mean(d_g)) over the initial edges, or equalisation: each distance
  mapped through the 500-bin cumulative histogram of its initial values, halved, and summed;
- merge: the cheapest edge while its weight is below ``threshold``; the merged region (keeping the
  smaller id) gets the mean of all its voxels as centroid, the PCA normal of its voxels flipped towards
  the viewpoint, and the mean voxel colour; its edges are recomputed.

A supervoxel's own normal is the one VCCS gives (PCL's normalised sum of the voxel normals, which the
authors' code uses) or, with ``supervoxel_normals="pca"``, the normal a merged region gets: the PCA
normal of its voxels. The voxel normals are each flipped towards the viewpoint before they are summed,
so under depth noise their sum leans towards the viewing ray; "pca" has no such bias.

Edges live in a heap with lazy invalidation (a version per region), in a compiled loop whose neighbour
lists are lazy too (a merged region's id resolves to the region it joined). A NaN distance (degenerate
normal: VCCS gives one to a supervoxel with any NaN voxel normal, in practice a supervoxel of a few voxels)
counts as +inf, so such a pair is never merged, and adaptive lambda averages the finite distances; the
authors' code has no such guard (a NaN there enters the lambda mean and so every weight, and it merges
nothing). Where its lambda is finite, the regions are that code's on PCL's supervoxels up to round-off
(``scripts/pcl/verdoja_merge.cpp``, ``tests/test_segmentation_quality.py``).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numba as nb
import numpy as np

from .colour import LAB_RANGE, RGB_RANGE, ciede2000_scalar, lab_scalar
from .voxel_normals import plane_normal

__all__ = ["SUPERVOXEL_NORMALS", "MergeResult", "RegionMerger"]

BINS = 500
SUPERVOXEL_NORMALS = ("vccs", "pca")  # where a supervoxel's own normal comes from


@dataclass
class MergeResult:
    """Region of each supervoxel (compact 0..R-1) plus the merge log."""

    region_of: np.ndarray  # (K,) int64
    n_regions: int
    n_merges: int
    lambda_used: float | None
    merge_weights: np.ndarray  # weight of each merge, in order
    region_centroid: np.ndarray  # (R, 3)
    region_normal: np.ndarray  # (R, 3)
    region_rgb: np.ndarray  # (R, 3) mean voxel colour, 0..255


@nb.njit(cache=True)
def _pair_delta(a, b, rgb, lab, cen, nrm, rgb_space, convex, flat_cos):
    """Colour and geometric distance of regions a < b; a pair with n1.n2 >= ``flat_cos`` counts as convex."""
    if rgb_space:
        dc = np.sqrt(np.sum((rgb[a] - rgb[b]) ** 2)) / RGB_RANGE
    else:
        dc = ciede2000_scalar(lab[a, 0], lab[a, 1], lab[a, 2], lab[b, 0], lab[b, 1], lab[b, 2]) / LAB_RANGE
    c = cen[a] - cen[b]
    c = c / np.sqrt(np.sum(c * c))
    n1, n2 = nrm[a], nrm[b]
    cos1 = np.sum(n1 * c)
    cos2 = np.sum(n2 * c)
    cx = n1[1] * n2[2] - n1[2] * n2[1]
    cy = n1[2] * n2[0] - n1[0] * n2[2]
    cz = n1[0] * n2[1] - n1[1] * n2[0]
    d = (np.sqrt(cx * cx + cy * cy + cz * cz) + abs(cos1) + abs(cos2)) / 3.0
    if convex and (cos1 >= cos2 or np.sum(n1 * n2) >= flat_cos):
        d *= 0.5
    return dc, d


@nb.njit(cache=True)
def _pair_deltas(i, j, rgb, lab, cen, nrm, rgb_space, convex, flat_cos):
    """Colour and geometric distances of region pairs (i[k], j[k]), i[k] < j[k]."""
    n = i.shape[0]
    dc = np.empty(n)
    dg = np.empty(n)
    for k in range(n):
        dc[k], dg[k] = _pair_delta(i[k], j[k], rgb, lab, cen, nrm, rgb_space, convex, flat_cos)
    return dc, dg


@nb.njit(cache=True)
def _bin(d):
    """Histogram bin of a distance as numpy's floor(nan_to_num(d) * BINS) clipped to [0, BINS - 1]."""
    if np.isnan(d):
        d = 0.0
    elif np.isinf(d):
        d = 1.7976931348623157e308 if d > 0 else -1.7976931348623157e308
    return int(min(max(np.floor(d * BINS), 0.0), BINS - 1.0))


@nb.njit(cache=True)
def _weight(dc, dg, lam, equalization, cdf_c, cdf_g):
    """Edge weight of one pair: lam * dc + (1 - lam) * dg, or the halves of both CDFs; NaN gives +inf."""
    if equalization:
        if np.isnan(dc) or np.isnan(dg):
            return np.inf
        w = cdf_c[_bin(dc)] / 2.0 + cdf_g[_bin(dg)] / 2.0
    else:
        w = lam * dc + (1.0 - lam) * dg
    return np.inf if np.isnan(w) else w


@nb.njit(cache=True)
def _weights(dc, dg, lam, equalization, cdf_c, cdf_g):
    w = np.empty(dc.shape[0])
    for e in range(dc.shape[0]):
        w[e] = _weight(dc[e], dg[e], lam, equalization, cdf_c, cdf_g)
    return w


@nb.njit(cache=True)
def _lab_rows(rgb):
    lab = np.empty((rgb.shape[0], 3))
    for r in range(rgb.shape[0]):
        lab[r, 0], lab[r, 1], lab[r, 2] = lab_scalar(rgb[r, 0], rgb[r, 1], rgb[r, 2])
    return lab


@nb.njit(cache=True)
def _root(parent, r):
    while parent[r] != r:
        parent[r] = parent[parent[r]]
        r = parent[r]
    return r


@nb.njit(cache=True)
def _merge_loop(k, adj, w, threshold, lam, equalization, cdf_c, cdf_g, rgb_space, convex, flat_cos, viewpoint,
                cnt, s1, s2, srgb, rgb, lab, cen, nrm):
    """Merge the cheapest edge while its weight is below the threshold (heap with lazy invalidation by
    region versions); the merged region keeps the smaller id and gets its edges recomputed. Neighbour
    lists are lazy too: they may name merged regions, resolved to their roots. Returns (the region each
    supervoxel ended in, the merge weights in order)."""
    ne = adj.shape[0]
    heap = [(w[e], adj[e, 0], adj[e, 1], 0, 0) for e in range(ne)]
    heapq.heapify(heap)
    # neighbour lists in a pool: region r's are pool[start[r]:start[r] + length[r]]
    length = np.zeros(k, np.int64)
    for e in range(ne):
        length[adj[e, 0]] += 1
        length[adj[e, 1]] += 1
    start = np.zeros(k, np.int64)
    for r in range(1, k):
        start[r] = start[r - 1] + length[r - 1]
    pool = np.empty(max(16, 4 * ne), np.int64)
    fill = start.copy()
    for e in range(ne):
        a, b = adj[e, 0], adj[e, 1]
        pool[fill[a]] = b
        fill[a] += 1
        pool[fill[b]] = a
        fill[b] += 1
    used = 2 * ne
    parent = np.arange(k)
    version = np.zeros(k, np.int64)
    alive = np.ones(k, np.bool_)
    mark = np.full(k, -1, np.int64)
    weights = np.empty(k)
    n_merges = 0
    out = np.zeros(3)
    tmp = np.empty(k, np.int64)
    while len(heap) > 0:
        wt, a, b, va, vb = heap[0]
        valid = alive[a] and alive[b] and version[a] == va and version[b] == vb
        if not (wt < threshold) and valid:
            break
        heapq.heappop(heap)
        if not valid:
            continue
        weights[n_merges] = wt  # merge b into a (a < b keeps its id)
        n_merges += 1
        alive[b] = False
        parent[b] = a
        version[a] += 1
        cnt[a] += cnt[b]
        for c in range(3):  # element by element: a row assignment compiles numba's shape-mismatch error path
            s1[a, c] += s1[b, c]
            srgb[a, c] += srgb[b, c]
            rgb[a, c] = srgb[a, c] / cnt[a]
            for d in range(3):
                s2[a, c, d] += s2[b, c, d]
        lab[a, 0], lab[a, 1], lab[a, 2] = lab_scalar(rgb[a, 0], rgb[a, 1], rgb[a, 2])
        for c in range(3):
            cen[a, c] = s1[a, c] / cnt[a]
        plane_normal(cnt[a], s1[a], s2[a], cen[a], viewpoint, out)
        for c in range(3):
            nrm[a, c] = out[c]
        m = 0  # the union of both lists as roots, without a and b
        for src in (a, b):
            for j in range(start[src], start[src] + length[src]):
                x = _root(parent, pool[j])
                if x != a and mark[x] != n_merges:
                    mark[x] = n_merges
                    tmp[m] = x
                    m += 1
        if used + m > pool.shape[0]:
            bigger = np.empty(2 * (used + m), np.int64)
            for r in range(used):  # element by element: a slice copy compiles numba's shape-mismatch error path
                bigger[r] = pool[r]
            pool = bigger
        start[a] = used
        length[a] = m
        length[b] = 0
        for q in range(m):
            x = tmp[q]
            pool[used] = x
            used += 1
            lo, hi = (a, x) if a < x else (x, a)
            dc, dg = _pair_delta(lo, hi, rgb, lab, cen, nrm, rgb_space, convex, flat_cos)
            heapq.heappush(heap, (_weight(dc, dg, lam, equalization, cdf_c, cdf_g), lo, hi, version[lo],
                                  version[hi]))
    for r in range(k):
        parent[r] = _root(parent, r)
    return parent, weights[:n_merges]


@nb.njit(cache=True)
def _pca_normals(cnt, s1, s2, viewpoint, fallback):
    """PCA normal of each region's voxels (flipped towards the viewpoint); ``fallback`` where undefined."""
    out = fallback.copy()
    nrm = np.zeros(3)
    for r in range(cnt.shape[0]):
        if cnt[r] < 3:
            continue
        plane_normal(cnt[r], s1[r], s2[r], s1[r] / cnt[r], viewpoint, nrm)
        if np.isfinite(nrm[0]) and np.isfinite(nrm[1]) and np.isfinite(nrm[2]):
            out[r, 0], out[r, 1], out[r, 2] = nrm[0], nrm[1], nrm[2]
    return out


@nb.njit(cache=True)
def _region_moments(labels, xyz, rgb, k):
    """Per region: voxel count, sum and outer-product sum of the voxel centres, sum of the voxel colours
    floored to integers (PCL stores voxel colours as uint8); voxels summed in index order."""
    cnt = np.zeros(k)
    s1 = np.zeros((k, 3))
    s2 = np.zeros((k, 3, 3))
    srgb = np.zeros((k, 3))
    for v in range(labels.shape[0]):
        r = labels[v]
        if r < 0:
            continue
        cnt[r] += 1.0
        for a in range(3):
            s1[r, a] += xyz[v, a]
            srgb[r, a] += np.floor(rgb[v, a])
            for b in range(a, 3):
                s2[r, a, b] += xyz[v, a] * xyz[v, b]
    for r in range(k):
        for a in range(3):
            for b in range(a):
                s2[r, a, b] = s2[r, b, a]
    return cnt, s1, s2, srgb


class RegionMerger:
    """Greedy merging of adjacent supervoxels; parameters as in Table 4.3 of the thesis.

    ``supervoxel_normals``: "vccs" (the given supervoxel normals, as the authors' code) or "pca" (each
    supervoxel's PCA normal of its voxels, the given normal where that is undefined). ``convexity_tolerance``
    (degrees in [0, 90)): with ``convexity_criterion``, pairs whose normals are this close also count as convex.
    """

    def __init__(self, threshold: float = 0.2, rgb_color_space: bool = False,
                 convexity_criterion: bool = False, adapt_lambda: bool = True,
                 equalization: bool = False, lambda_: float = 0.5,
                 viewpoint: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 supervoxel_normals: str = "vccs", convexity_tolerance: float = 0.0) -> None:
        if not isinstance(supervoxel_normals, str) or supervoxel_normals not in SUPERVOXEL_NORMALS:
            raise ValueError(f"supervoxel_normals must be one of {SUPERVOXEL_NORMALS}, got "
                             f"{supervoxel_normals!r}")
        if not np.isfinite(threshold) or threshold < 0:
            raise ValueError(f"threshold must be finite and >= 0, got {threshold!r}")
        if adapt_lambda and equalization:
            raise ValueError("adapt_lambda and equalization are exclusive; got both True")
        if not 0.0 <= lambda_ <= 1.0:
            raise ValueError(f"lambda_ must lie in [0, 1], got {lambda_!r}")
        if isinstance(convexity_tolerance, bool) or not 0.0 <= convexity_tolerance < 90.0:
            raise ValueError(f"convexity_tolerance must be degrees in [0, 90), got {convexity_tolerance!r}")
        self.convexity_tolerance = float(convexity_tolerance)
        # n1.n2 at or above it: normals within the tolerance (2.0: never, the authors' strict test)
        self._flat_cos = float(np.cos(np.radians(self.convexity_tolerance))) if self.convexity_tolerance else 2.0
        self.threshold = float(threshold)
        self.rgb_color_space = bool(rgb_color_space)
        self.convexity_criterion = bool(convexity_criterion)
        self.adapt_lambda = bool(adapt_lambda)
        self.equalization = bool(equalization)
        self.lambda_ = float(lambda_)
        self.viewpoint = np.asarray(viewpoint, np.float64)
        self.supervoxel_normals = supervoxel_normals

    # ----------------------------------------------------------------------------------------------
    def _deltas(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _pair_deltas(np.minimum(a, b), np.maximum(a, b), self._rgb, self._lab, self._cen, self._nrm,
                            self.rgb_color_space, self.convexity_criterion, self._flat_cos)

    @staticmethod
    def _cdf(d: np.ndarray) -> np.ndarray:
        d = d[np.isfinite(d)]
        if d.size == 0:
            return np.zeros(BINS)
        bins = np.clip(np.floor(d * BINS), 0, BINS - 1).astype(np.int64)
        return np.cumsum(np.bincount(bins, minlength=BINS)) / d.size

    # ----------------------------------------------------------------------------------------------
    def merge(self, voxel_labels: np.ndarray, voxel_xyz: np.ndarray, voxel_rgb: np.ndarray,
              centroid_xyz: np.ndarray, centroid_normal: np.ndarray, adjacency: np.ndarray) -> MergeResult:
        """Merge K supervoxels given per-voxel labels (-1 = none), voxel data and (E, 2) adjacency."""
        k = centroid_xyz.shape[0]
        labels = np.ascontiguousarray(voxel_labels, np.int64)
        shape = (labels.size, 3)
        if not (labels.ndim == 1 and np.shape(voxel_xyz) == shape and np.shape(voxel_rgb) == shape):
            raise ValueError(f"voxel_labels (V,), voxel_xyz and voxel_rgb (V, 3) must agree, got "
                             f"{labels.shape}, {np.shape(voxel_xyz)}, {np.shape(voxel_rgb)}")
        if labels.size and labels.max() >= k:
            raise ValueError(f"voxel_labels must be < the number of supervoxels ({k}), got {labels.max()}")
        cnt, s1, s2, srgb = _region_moments(labels, np.ascontiguousarray(voxel_xyz, np.float64),
                                            np.ascontiguousarray(voxel_rgb, np.float64), k)
        self._cnt, self._s1, self._s2, self._srgb = cnt, s1, s2, srgb
        with np.errstate(invalid="ignore", divide="ignore"):
            self._rgb = srgb / cnt[:, None]
        self._lab = _lab_rows(self._rgb)
        self._cen = np.asarray(centroid_xyz, np.float64).copy()
        self._nrm = np.asarray(centroid_normal, np.float64).copy()
        if self._nrm.shape != (k, 3):
            raise ValueError(f"centroid_normal must have shape ({k}, 3), got {self._nrm.shape}")
        if self.supervoxel_normals == "pca":
            self._nrm = _pca_normals(cnt, s1, s2, self.viewpoint, self._nrm)

        adjacency = np.asarray(adjacency, np.int64).reshape(-1, 2)
        adjacency = adjacency[adjacency[:, 0] != adjacency[:, 1]]
        if adjacency.shape[0]:
            adjacency = np.unique(np.sort(adjacency, axis=1), axis=0)
        dc, dg = self._deltas(adjacency[:, 0], adjacency[:, 1])
        self._lambda = self.lambda_
        lambda_used: float | None = None
        if self.equalization:
            self._cdf_c, self._cdf_g = self._cdf(dc), self._cdf(dg)
        else:
            if self.adapt_lambda and adjacency.shape[0]:
                mc, mg = np.nanmean(dc) if np.isfinite(dc).any() else 0.0, \
                    np.nanmean(dg) if np.isfinite(dg).any() else 0.0
                self._lambda = float(mg / (mc + mg)) if mc + mg > 0 else 0.5
            lambda_used = self._lambda
        if not self.equalization:
            self._cdf_c = self._cdf_g = np.zeros(BINS)  # unused, but the compiled loop takes them
        w = _weights(dc, dg, self._lambda, self.equalization, self._cdf_c, self._cdf_g)
        parent, weights = _merge_loop(
            k, adjacency, w, self.threshold, self._lambda, self.equalization, self._cdf_c, self._cdf_g,
            self.rgb_color_space, self.convexity_criterion, self._flat_cos, self.viewpoint, cnt, s1, s2, srgb,
            self._rgb, self._lab, self._cen, self._nrm)
        roots, region_of = np.unique(parent, return_inverse=True)
        return MergeResult(region_of=region_of.astype(np.int64), n_regions=int(roots.shape[0]),
                           n_merges=len(weights), lambda_used=lambda_used, merge_weights=weights,
                           region_centroid=self._cen[roots].copy(), region_normal=self._nrm[roots].copy(),
                           region_rgb=self._rgb[roots].copy())
