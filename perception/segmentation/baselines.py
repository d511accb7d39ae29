"""Baseline segmenters with the ``segment(points, colors) -> labels`` interface.

- ``PlaneClusterSegmenter``: RANSAC removes the dominant planes (each plane split into connected
  pieces), the rest is split by Euclidean clustering;
- ``RegionGrowingSegmenter``: normal / curvature region growing (PCL ``RegionGrowing`` rules), the
  thesis's outlook.

Both work on the centroids of a voxel grid (``voxel_size``) and copy labels back to the points.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from perception.checks import check_number
from perception.kernels import smallest_eigenpair

from .supervoxel_segmenter import prepare_inputs
from .voxel_grid import voxelize

__all__ = ["PlaneClusterSegmenter", "RegionGrowingSegmenter"]


def _to_points(grid_point_voxel: np.ndarray, voxel_labels: np.ndarray) -> np.ndarray:
    out = np.full(grid_point_voxel.shape[0], -1, np.int64)
    ok = grid_point_voxel >= 0
    out[ok] = voxel_labels[grid_point_voxel[ok]]
    return out


def _compact(labels: np.ndarray, min_size: int) -> np.ndarray:
    """Relabel to 0..M-1 in order of first appearance; clusters smaller than min_size -> -1."""
    out = np.full(labels.shape[0], -1, np.int64)
    ok = labels >= 0
    if not ok.any():
        return out
    uniq, first, inv, cnt = np.unique(labels[ok], return_index=True, return_inverse=True,
                                      return_counts=True)
    keep = cnt >= min_size
    order = np.argsort(first[keep])
    new = np.full(uniq.shape[0], -1, np.int64)
    new[np.flatnonzero(keep)[order]] = np.arange(order.shape[0])
    out[ok] = new[inv]
    return out


def _components(xyz: np.ndarray, radius: float) -> np.ndarray:
    if xyz.shape[0] == 0:
        return np.zeros(0, np.int64)
    pairs = cKDTree(xyz).query_pairs(radius, output_type="ndarray")
    n = xyz.shape[0]
    g = coo_matrix((np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1].astype(np.int64)


class PlaneClusterSegmenter:
    """Dominant planes by RANSAC (``max_planes``), then Euclidean clusters of what is left."""

    def __init__(self, voxel_size: float = 0.02, distance_threshold: float = 0.02, max_planes: int = 4,
                 min_plane_fraction: float = 0.05, cluster_tolerance: float = 0.04,
                 min_cluster_size: int = 10, iterations: int = 200,
                 rng: np.random.Generator | None = None) -> None:
        self.voxel_size = check_number("voxel_size", voxel_size)
        self.distance_threshold = check_number("distance_threshold", distance_threshold)
        self.cluster_tolerance = check_number("cluster_tolerance", cluster_tolerance)
        if not isinstance(max_planes, (int, np.integer)) or max_planes < 0:
            raise ValueError(f"max_planes must be an int >= 0, got {max_planes!r}")
        if not 0 < min_plane_fraction <= 1:
            raise ValueError(f"min_plane_fraction must lie in (0, 1], got {min_plane_fraction!r}")
        if not isinstance(min_cluster_size, (int, np.integer)) or min_cluster_size < 1:
            raise ValueError(f"min_cluster_size must be an int >= 1, got {min_cluster_size!r}")
        if not isinstance(iterations, (int, np.integer)) or iterations < 1:
            raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
        self.max_planes = int(max_planes)
        self.min_plane_fraction = float(min_plane_fraction)
        self.min_cluster_size = int(min_cluster_size)
        self.iterations = int(iterations)
        self.rng = rng if rng is not None else np.random.default_rng(0)

    def _ransac(self, xyz: np.ndarray) -> np.ndarray:
        """Inlier mask of the best plane (most inliers within distance_threshold), refit by PCA."""
        n = xyz.shape[0]
        idx = self.rng.integers(0, n, size=(self.iterations, 3))
        p0, p1, p2 = xyz[idx[:, 0]], xyz[idx[:, 1]], xyz[idx[:, 2]]
        nrm = np.cross(p1 - p0, p2 - p0)
        ln = np.linalg.norm(nrm, axis=1)
        good = ln > 1e-12
        nrm, p0 = nrm[good] / ln[good, None], p0[good]
        if nrm.shape[0] == 0:
            return np.zeros(n, bool)
        best, best_cnt = None, -1
        offsets = np.sum(nrm * p0, axis=1)
        for s in range(0, nrm.shape[0], 32):  # plane distances of all points, 32 hypotheses at a time
            d = np.abs(nrm[s:s + 32] @ xyz.T - offsets[s:s + 32, None])
            cnt = (d < self.distance_threshold).sum(axis=1)
            j = int(np.argmax(cnt))
            if cnt[j] > best_cnt:
                best_cnt, best = int(cnt[j]), d[j] < self.distance_threshold
        inl = best
        c = xyz[inl].mean(axis=0)
        cov = np.cov((xyz[inl] - c).T) if inl.sum() > 3 else np.eye(3)
        out = np.zeros(3)
        smallest_eigenpair(cov, out)
        if np.isfinite(out).all():
            inl = np.abs((xyz - c) @ out) < self.distance_threshold
        return inl

    def segment(self, points: object, colors: object) -> np.ndarray:
        """Label each point: plane pieces and clusters (0..M-1), -1 for noise / invalid points."""
        p, c = prepare_inputs(points, colors)
        grid = voxelize(p, c, self.voxel_size)
        xyz = grid.xyz
        nv = xyz.shape[0]
        vlab = np.full(nv, -1, np.int64)
        if nv == 0:
            return np.full(p.shape[0], -1, np.int64)
        rest = np.arange(nv)
        nxt = 0
        for _ in range(self.max_planes):
            if rest.shape[0] < max(3, self.min_plane_fraction * nv):
                break
            inl = self._ransac(xyz[rest])
            if inl.sum() < self.min_plane_fraction * nv:
                break
            members = rest[inl]
            comp = _components(xyz[members], self.cluster_tolerance)
            vlab[members] = nxt + comp
            nxt += int(comp.max()) + 1
            rest = rest[~inl]
        comp = _components(xyz[rest], self.cluster_tolerance)
        vlab[rest] = nxt + comp
        sizes = np.bincount(vlab[vlab >= 0])
        vlab = np.where(sizes[np.maximum(vlab, 0)] >= self.min_cluster_size, vlab, -1)
        return _compact(_to_points(grid.point_voxel, vlab), 1)


@nb.njit(cache=True)
def _grow(order, nbr_ptr, nbr_idx, normals, curvature, cos_thr, curv_thr):
    n = order.shape[0]
    lab = np.full(n, -1, np.int64)
    queue = np.empty(n, np.int64)
    cur = 0
    for s in order:
        if lab[s] >= 0 or not np.isfinite(normals[s, 0]):
            continue
        lab[s] = cur
        head, tail = 0, 1
        queue[0] = s
        while head < tail:
            q = queue[head]
            head += 1
            for j in range(nbr_ptr[q], nbr_ptr[q + 1]):
                m = nbr_idx[j]
                if lab[m] >= 0 or not np.isfinite(normals[m, 0]):
                    continue
                d = abs(normals[q, 0] * normals[m, 0] + normals[q, 1] * normals[m, 1]
                        + normals[q, 2] * normals[m, 2])
                if d < cos_thr:
                    continue
                lab[m] = cur
                if curvature[m] < curv_thr:
                    queue[tail] = m
                    tail += 1
        cur += 1
    return lab


@nb.njit(cache=True)
def _knn_normals(xyz, nbr):
    n = xyz.shape[0]
    normals = np.empty((n, 3))
    curv = np.empty(n)
    out = np.zeros(3)
    for i in range(n):
        k = nbr.shape[1]
        mean = np.zeros(3)
        for j in range(k):
            mean += xyz[nbr[i, j]]
        mean /= k
        cov = np.zeros((3, 3))
        for j in range(k):
            d = xyz[nbr[i, j]] - mean
            cov += np.outer(d, d)
        cov /= k
        lam = smallest_eigenpair(cov, out)
        tr = cov[0, 0] + cov[1, 1] + cov[2, 2]
        curv[i] = abs(lam / tr) if tr > 0 else 0.0
        # element by element: a row assignment compiles numba's shape-mismatch error path
        normals[i, 0], normals[i, 1], normals[i, 2] = out[0], out[1], out[2]
    return normals, curv


class RegionGrowingSegmenter:
    """PCL-style region growing: grow from low-curvature seeds over k nearest neighbours while the
    normals differ by less than ``smoothness_threshold_deg``; only low-curvature points keep growing."""

    def __init__(self, voxel_size: float = 0.02, k_neighbours: int = 15,
                 smoothness_threshold_deg: float = 6.0, curvature_threshold: float = 0.05,
                 min_cluster_size: int = 20) -> None:
        self.voxel_size = check_number("voxel_size", voxel_size)
        if not isinstance(k_neighbours, (int, np.integer)) or k_neighbours < 3:
            raise ValueError(f"k_neighbours must be an int >= 3, got {k_neighbours!r}")
        self.smoothness_threshold_deg = check_number("smoothness_threshold_deg",
                                                        smoothness_threshold_deg)
        if self.smoothness_threshold_deg >= 90:
            raise ValueError(f"smoothness_threshold_deg must be < 90, got {smoothness_threshold_deg!r}")
        self.curvature_threshold = check_number("curvature_threshold", curvature_threshold)
        if not isinstance(min_cluster_size, (int, np.integer)) or min_cluster_size < 1:
            raise ValueError(f"min_cluster_size must be an int >= 1, got {min_cluster_size!r}")
        self.k_neighbours = int(k_neighbours)
        self.min_cluster_size = int(min_cluster_size)

    def segment(self, points: object, colors: object) -> np.ndarray:
        """Label each point with its smooth region (0..M-1), -1 for small regions / invalid points."""
        p, c = prepare_inputs(points, colors)
        grid = voxelize(p, c, self.voxel_size)
        nv = grid.xyz.shape[0]
        if nv < 3:
            return np.full(p.shape[0], -1, np.int64)
        k = min(self.k_neighbours, nv)
        tree = cKDTree(grid.xyz)
        dist, nbr = tree.query(grid.xyz, k=k)
        normals, curv = _knn_normals(grid.xyz, nbr.astype(np.int64))
        # neighbours beyond 3 voxels are not connected (keeps separate objects apart)
        close = dist <= 3.0 * self.voxel_size
        ptr = np.concatenate([[0], np.cumsum(close.sum(axis=1))]).astype(np.int64)
        idx = nbr[close].astype(np.int64)
        order = np.argsort(curv, kind="stable").astype(np.int64)
        vlab = _grow(order, ptr, idx, normals, curv,
                     float(np.cos(np.deg2rad(self.smoothness_threshold_deg))), self.curvature_threshold)
        sizes = np.bincount(vlab[vlab >= 0]) if (vlab >= 0).any() else np.zeros(1, np.int64)
        vlab = np.where((vlab >= 0) & (sizes[np.maximum(vlab, 0)] >= self.min_cluster_size), vlab, -1)
        return _compact(_to_points(grid.point_voxel, vlab), 1)
