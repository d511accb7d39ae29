"""VCCS supervoxels (Papon et al. 2013) computed the way PCL 1.13's ``SupervoxelClustering`` computes them.

Followed from PCL's ``supervoxel_clustering.hpp`` and ``octree_pointcloud_adjacency.hpp``:

- voxel grid: the adjacency octree's bounding box (min/max of the finite points, grown to a power-of-two
  cube centred on the box), key = trunc((p - min) / resolution), leaves ordered depth first (Morton order,
  x most significant); voxel xyz / rgb = mean of its points;
- adjacency: the 27 keys around a voxel, the voxel itself included;
- voxel normal: PCA (PCL ``eigen33``) over the voxel, its neighbours and their neighbours (with repeats),
  flipped towards the origin; degenerate neighbourhoods give NaN normals, which PCL never assigns;
- seeds: occupied cells of a ``seed_resolution`` octree grown point by point from the first voxel, the
  voxel nearest each cell centre, kept if more than 0.05 * pi * (seed/2)^2 / voxel^2 voxels lie within
  seed/2 of it (duplicates kept, as PCL does);
- distance: normal_importance * (1 - |n1.n2|) + color_importance * |rgb1 - rgb2| / 255
  + spatial_importance * |xyz1 - xyz2| / seed_resolution, rgb in 0..255;
- expansion: int(1.8 * seed / voxel) - 1 rounds; each supervoxel in label order tests every neighbour
  of every voxel it owns against its centroid (zero before the first update) and steals the voxel when
  the distance is below the voxel's stored one; centroids are updated after each round, empty
  supervoxels deleted.

Two exact shortcuts keep the same result: a supervoxel whose voxel set did not change since the
start of the previous round is skipped (its test cannot succeed, stored distances only decrease), and
the loop stops after a round without any change.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "VCCSResult",
    "VoxelGrid",
    "compute_voxel_normals",
    "expand_supervoxels",
    "select_seeds",
    "supervoxel_clustering",
    "voxelize",
]

_FLT_EPS = float(np.finfo(np.float32).eps)


@dataclass
class VoxelGrid:
    """Voxels of one cloud: per-voxel data in PCL's leaf order plus the point -> voxel map."""

    xyz: np.ndarray  # (V, 3) float64, mean of the voxel's points (real space)
    rgb: np.ndarray  # (V, 3) float64, mean colour 0..255
    keys: np.ndarray  # (V, 3) int64 octree keys
    point_voxel: np.ndarray  # (N,) int64 voxel of each input point, -1 for non-finite points
    counts: np.ndarray  # (V,) int64 points per voxel
    nbr_ptr: np.ndarray  # (V + 1,) CSR pointers of the 27-neighbourhood (self included)
    nbr_idx: np.ndarray  # CSR neighbour indices


@dataclass
class VCCSResult:
    """Supervoxels of one cloud; labels are compact (0..K-1), -1 for unassigned voxels / points."""

    grid: VoxelGrid
    normals: np.ndarray  # (V, 3) voxel normals
    voxel_labels: np.ndarray  # (V,) int64
    point_labels: np.ndarray  # (N,) int64
    pcl_labels: np.ndarray  # (K,) PCL's label (seed index + 1) of each compact label
    centroid_xyz: np.ndarray  # (K, 3)
    centroid_rgb: np.ndarray  # (K, 3)
    centroid_normal: np.ndarray  # (K, 3) normalised sum of the voxel normals
    adjacency: np.ndarray  # (E, 2) compact label pairs a < b
    n_seeds: int = 0
    iterations: int = 0
    timings: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------------
# voxel grid


def _octree_min(lo: np.ndarray, hi: np.ndarray, res: float) -> np.ndarray:
    """PCL ``defineBoundingBox`` + ``getKeyBitSize``: the grown bounding box's minimum corner."""
    extent = hi - lo
    max_keys = np.ceil((extent - _FLT_EPS) / res)
    max_voxels = max(float(max_keys.max()), 2.0)
    depth = min(21, int(np.ceil(np.log2(max_voxels) - _FLT_EPS)))
    side = float(1 << depth) * res
    over = (side - extent) / 2.0
    return np.where(over > _FLT_EPS, lo - over, lo)


@nb.njit(cache=True)
def _morton(kx: np.int64, ky: np.int64, kz: np.int64) -> np.int64:
    m = np.int64(0)
    for b in range(21):
        m |= ((kx >> b) & 1) << (3 * b + 2)
        m |= ((ky >> b) & 1) << (3 * b + 1)
        m |= ((kz >> b) & 1) << (3 * b)
    return m


@nb.njit(cache=True)
def _grid_coords(pts: np.ndarray, transform: bool):
    """Grid-space coordinates (float32, as PCL's transform), validity and their bounding box."""
    n = pts.shape[0]
    g = np.empty((n, 3), np.float32)
    valid = np.zeros(n, np.bool_)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in range(n):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            continue
        if transform:
            x = x / z
            y = y / z
            z = np.log(z)
            if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
                continue
        g[i, 0], g[i, 1], g[i, 2] = x, y, z
        valid[i] = True
        for d, val in enumerate((x, y, z)):
            lo[d] = min(lo[d], val)
            hi[d] = max(hi[d], val)
    return g, valid, lo, hi


@nb.njit(cache=True)
def _hash_slot(table_keys: np.ndarray, code: np.int64) -> np.int64:
    mask = table_keys.shape[0] - 1
    h = (code * np.int64(-7046029254386353131)) & mask
    while table_keys[h] != -1 and table_keys[h] != code:
        h = (h + 1) & mask
    return h


@nb.njit(cache=True)
def _voxelize_kernel(g, valid, origin, res, dims, pts, cols):
    n = g.shape[0]
    ny, nz = dims[1] + 2, dims[2] + 2
    size = 1024
    while size < n // 2:
        size *= 2
    table_keys = np.full(size, -1, np.int64)
    table_vals = np.empty(size, np.int64)
    first = np.full(n, -1, np.int64)
    codes = np.empty(n, np.int64)
    sx = np.empty((n, 3))
    sc = np.empty((n, 3))
    cnt = np.empty(n, np.int64)
    nv = 0
    last_code = np.int64(-1)
    last_id = -1
    for i in range(n):
        if not valid[i]:
            continue
        kx = np.int64((g[i, 0] - origin[0]) / res)
        ky = np.int64((g[i, 1] - origin[1]) / res)
        kz = np.int64((g[i, 2] - origin[2]) / res)
        c = ((kx + 1) * ny + (ky + 1)) * nz + (kz + 1)
        if c == last_code:
            vid = last_id
        else:
            h = _hash_slot(table_keys, c)
            if table_keys[h] == -1:
                table_keys[h] = c
                table_vals[h] = nv
                codes[nv] = c
                sx[nv] = 0.0
                sc[nv] = 0.0
                cnt[nv] = 0
                vid = nv
                nv += 1
                if 2 * nv > size:  # keep the load factor below 1/2
                    size *= 2
                    table_keys = np.full(size, -1, np.int64)
                    table_vals = np.empty(size, np.int64)
                    for u in range(nv):
                        hu = _hash_slot(table_keys, codes[u])
                        table_keys[hu] = codes[u]
                        table_vals[hu] = u
            else:
                vid = table_vals[h]
            last_code = c
            last_id = vid
        first[i] = vid
        cnt[vid] += 1
        for d in range(3):
            sx[vid, d] += pts[i, d]
            sc[vid, d] += cols[i, d]
    codes = codes[:nv]
    # neighbours: merge-join of the sorted linear codes with themselves shifted by each offset
    lin = np.argsort(codes)
    sc_codes = codes[lin]
    deg = np.ones(nv, np.int64)  # self
    pairs_a = np.empty(13 * nv, np.int64)
    pairs_b = np.empty(13 * nv, np.int64)
    m = 0
    for dx in range(0, 2):
        for dy in range(-1, 2):
            for dz in range(-1, 2):
                if dx == 0 and (dy < 0 or (dy == 0 and dz <= 0)):
                    continue
                off = (dx * ny + dy) * nz + dz
                j = 0
                for i in range(nv):
                    target = sc_codes[i] + off
                    while j < nv and sc_codes[j] < target:
                        j += 1
                    if j == nv:
                        break
                    if sc_codes[j] == target:
                        pairs_a[m] = lin[i]
                        pairs_b[m] = lin[j]
                        deg[lin[i]] += 1
                        deg[lin[j]] += 1
                        m += 1
    # depth-first (Morton) leaf order
    keys = np.empty((nv, 3), np.int64)
    mort = np.empty(nv, np.int64)
    for v in range(nv):
        c = codes[v]
        kz = c % nz - 1
        ky = (c // nz) % ny - 1
        kx = c // (nz * ny) - 1
        keys[v, 0], keys[v, 1], keys[v, 2] = kx, ky, kz
        mort[v] = _morton(kx, ky, kz)
    order = np.argsort(mort)
    rank = np.empty(nv, np.int64)
    for r in range(nv):
        rank[order[r]] = r
    ptr = np.zeros(nv + 1, np.int64)
    for v in range(nv):
        ptr[rank[v] + 1] = deg[v]
    for v in range(nv):
        ptr[v + 1] += ptr[v]
    fill = ptr[:-1].copy()
    idx = np.empty(ptr[nv], np.int64)
    for v in range(nv):
        r = rank[v]
        idx[fill[r]] = r
        fill[r] += 1
    for e in range(m):
        a = rank[pairs_a[e]]
        b = rank[pairs_b[e]]
        idx[fill[a]] = b
        fill[a] += 1
        idx[fill[b]] = a
        fill[b] += 1
    xyz = np.empty((nv, 3))
    rgb = np.empty((nv, 3))
    counts = np.empty(nv, np.int64)
    okeys = np.empty((nv, 3), np.int64)
    for v in range(nv):
        r = rank[v]
        counts[r] = cnt[v]
        for d in range(3):
            xyz[r, d] = sx[v, d] / cnt[v]
            rgb[r, d] = sc[v, d] / cnt[v]
            okeys[r, d] = keys[v, d]
    point_voxel = np.full(n, -1, np.int64)
    for i in range(n):
        if first[i] >= 0:
            point_voxel[i] = rank[first[i]]
    return point_voxel, xyz, rgb, counts, okeys, ptr, idx


def voxelize(
    points: np.ndarray, colors255: np.ndarray, resolution: float, single_camera_transform: bool = False
) -> VoxelGrid:
    """Voxelise like PCL's adjacency octree; with the transform the grid lives in (x/z, y/z, log z)."""
    p32 = np.ascontiguousarray(points, dtype=np.float32)
    res = float(np.float32(resolution))
    n = p32.shape[0]
    g, valid, lo, hi = _grid_coords(p32, bool(single_camera_transform))
    if not valid.any():
        e3 = np.zeros((0, 3))
        return VoxelGrid(e3, e3.copy(), np.zeros((0, 3), np.int64), np.full(n, -1, np.int64),
                         np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int64))
    origin = _octree_min(lo, hi, res)
    dims = np.floor((hi - origin) / res).astype(np.int64) + 1
    if dims.max() >= (1 << 21) or np.prod(dims.astype(float) + 2) >= 2.0**62:
        raise ValueError(f"voxel_resolution={resolution} gives too many voxels along an axis: {dims}")
    point_voxel, xyz, rgb, cnt, keys, ptr, idx = _voxelize_kernel(
        g, valid, origin, res, dims, p32, np.ascontiguousarray(colors255, dtype=np.float32))
    return VoxelGrid(xyz, rgb, keys, point_voxel, cnt, ptr, idx)


# --------------------------------------------------------------------------------------------------
# normals (PCL computePointNormal + eigen33 + flipNormalTowardsViewpoint)


@nb.njit(cache=True)
def _eig_small(a00, a01, a02, a11, a12, a22):
    """PCL eigen33 on a symmetric 3x3: (smallest eigenvalue, eigenvector via row cross products)."""
    scale = max(abs(a00), abs(a01), abs(a02), abs(a11), abs(a12), abs(a22))
    if scale <= 1.1754943508222875e-38:
        scale = 1.0
    s00, s01, s02, s11, s12, s22 = a00 / scale, a01 / scale, a02 / scale, a11 / scale, a12 / scale, a22 / scale
    c0 = (s00 * s11 * s22 + 2.0 * s01 * s02 * s12 - s00 * s12 * s12 - s11 * s02 * s02 - s22 * s01 * s01)
    c1 = s00 * s11 - s01 * s01 + s00 * s22 - s02 * s02 + s11 * s22 - s12 * s12
    c2 = s00 + s11 + s22
    r0 = 0.0
    use_quadratic = abs(c0) < 1.1920928955078125e-07
    if not use_quadratic:
        c2_3 = c2 / 3.0
        a_3 = min((c1 - c2 * c2_3) / 3.0, 0.0)
        half_b = 0.5 * (c0 + c2_3 * (2.0 * c2_3 * c2_3 - c1))
        q = min(half_b * half_b + a_3 * a_3 * a_3, 0.0)
        rho = np.sqrt(-a_3)
        theta = np.arctan2(np.sqrt(-q), half_b) / 3.0
        ct = np.cos(theta)
        st = np.sin(theta)
        ra = c2_3 + 2.0 * rho * ct
        rb = c2_3 - rho * (ct + np.sqrt(3.0) * st)
        rc = c2_3 - rho * (ct - np.sqrt(3.0) * st)
        r0 = min(ra, rb, rc)
        if r0 <= 0:
            use_quadratic = True
    if use_quadratic:
        r0 = 0.0  # computeRoots2: one root is zero and it is the smallest
    s00 -= r0
    s11 -= r0
    s22 -= r0
    # rows r0 = (s00, s01, s02), r1 = (s01, s11, s12), r2 = (s02, s12, s22)
    ax, ay, az = s01 * s12 - s02 * s11, s02 * s01 - s00 * s12, s00 * s11 - s01 * s01
    bx, by, bz = s01 * s22 - s02 * s12, s02 * s02 - s00 * s22, s00 * s12 - s01 * s02
    cx, cy, cz = s11 * s22 - s12 * s12, s12 * s02 - s01 * s22, s01 * s12 - s11 * s02
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    if la >= lb and la >= lc:
        best, nx, ny, nz = la, ax, ay, az
    elif lb >= lc:
        best, nx, ny, nz = lb, bx, by, bz
    else:
        best, nx, ny, nz = lc, cx, cy, cz
    if best > 1e-12:
        return r0 * scale, nx / best, ny / best, nz / best
    return r0 * scale, np.nan, np.nan, np.nan


@nb.njit(cache=True)
def _smallest_eigvec(m: np.ndarray, out: np.ndarray) -> float:
    """Array form of ``_eig_small``: writes the eigenvector to out, returns the eigenvalue."""
    lam, out[0], out[1], out[2] = _eig_small(m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2])
    return lam


@nb.njit(cache=True)
def _normal_from_moments(n, m, cx, cy, cz, vx, vy, vz):
    """Normal (flipped towards v) and curvature of points with count n and moments
    m = (sx, sy, sz, sxx, sxy, sxz, syy, syz, szz); c is the point the flip is judged at."""
    if n < 3:
        return np.nan, np.nan, np.nan, np.nan
    mx, my, mz = m[0] / n, m[1] / n, m[2] / n
    a00 = m[3] / n - mx * mx
    a01 = m[4] / n - mx * my
    a02 = m[5] / n - mx * mz
    a11 = m[6] / n - my * my
    a12 = m[7] / n - my * mz
    a22 = m[8] / n - mz * mz
    lam, nx, ny, nz = _eig_small(a00, a01, a02, a11, a12, a22)
    tr = a00 + a11 + a22
    curv = abs(lam / tr) if tr != 0 else 0.0
    if (vx - cx) * nx + (vy - cy) * ny + (vz - cz) * nz < 0:
        nx, ny, nz = -nx, -ny, -nz
    ln = np.sqrt(nx * nx + ny * ny + nz * nz)
    if ln > 0:
        nx, ny, nz = nx / ln, ny / ln, nz / ln
    return nx, ny, nz, curv


@nb.njit(cache=True)
def plane_normal(n: float, s1: np.ndarray, s2: np.ndarray, centroid: np.ndarray, viewpoint: np.ndarray,
                 out: np.ndarray) -> float:
    """Normal of points with count n, sum s1 and outer-product sum s2; returns the curvature."""
    m = np.array([s1[0], s1[1], s1[2], s2[0, 0], s2[0, 1], s2[0, 2], s2[1, 1], s2[1, 2], s2[2, 2]])
    out[0], out[1], out[2], curv = _normal_from_moments(n, m, centroid[0], centroid[1], centroid[2],
                                                        viewpoint[0], viewpoint[1], viewpoint[2])
    return curv


@nb.njit(cache=True)
def _normals_kernel(xyz: np.ndarray, ptr: np.ndarray, idx: np.ndarray, viewpoint: np.ndarray):
    nv = xyz.shape[0]
    rx, ry, rz = (xyz[0, 0], xyz[0, 1], xyz[0, 2]) if nv > 0 else (0.0, 0.0, 0.0)
    # moments of each voxel itself, then summed over its neighbour list
    own = np.empty((nv, 10))
    for v in range(nv):
        x, y, z = xyz[v, 0] - rx, xyz[v, 1] - ry, xyz[v, 2] - rz
        own[v, 0], own[v, 1], own[v, 2], own[v, 3] = 1.0, x, y, z
        own[v, 4], own[v, 5], own[v, 6] = x * x, x * y, x * z
        own[v, 7], own[v, 8], own[v, 9] = y * y, y * z, z * z
    nsum = np.zeros((nv, 10))
    for v in range(nv):
        for j in range(ptr[v], ptr[v + 1]):
            for k in range(10):
                nsum[v, k] += own[idx[j], k]
    normals = np.empty((nv, 3))
    curv = np.empty(nv)
    tot = np.empty(10)
    vx, vy, vz = viewpoint[0] - rx, viewpoint[1] - ry, viewpoint[2] - rz
    for v in range(nv):
        # indices = [v] + for each neighbour n: [n] + neighbours(n)
        for k in range(10):
            tot[k] = own[v, k]
        for j in range(ptr[v], ptr[v + 1]):
            n = idx[j]
            for k in range(10):
                tot[k] += own[n, k] + nsum[n, k]
        nx, ny, nz, c = _normal_from_moments(tot[0], tot[1:], own[v, 1], own[v, 2], own[v, 3], vx, vy, vz)
        normals[v, 0], normals[v, 1], normals[v, 2] = nx, ny, nz
        curv[v] = c
    return normals, curv


def compute_voxel_normals(grid: VoxelGrid, viewpoint: np.ndarray | None = None) -> np.ndarray:
    """Voxel normals as PCL's ``computeVoxelData`` (neighbours and neighbours' neighbours)."""
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, np.float64)
    normals, _ = _normals_kernel(grid.xyz, grid.nbr_ptr, grid.nbr_idx, vp)
    return normals


# --------------------------------------------------------------------------------------------------
# seeds


@nb.njit(cache=True)
def _seed_octree_min(pts: np.ndarray, res: float):
    """Replay PCL's incremental ``adoptBoundingBoxToPoint`` of the seed octree; returns its min corner."""
    eps = 1.1920928955078125e-07
    mn = pts[0] - res
    mx = pts[0] + res
    depth = 1
    for i in range(1, pts.shape[0]):
        p = pts[i]
        while True:
            up = np.zeros(3, np.bool_)
            viol = False
            for d in range(3):
                up[d] = p[d] >= mx[d]
                if p[d] < mn[d] or up[d]:
                    viol = True
            if not viol:
                break
            side = float(1 << depth) * res
            for d in range(3):
                if not up[d]:
                    mn[d] -= side
            depth += 1
            side = float(1 << depth) * res - eps
            for d in range(3):
                mx[d] = mn[d] + side
    return mn


def select_seeds(xyz: np.ndarray, voxel_resolution: float, seed_resolution: float,
                 tree: cKDTree | None = None) -> np.ndarray:
    """PCL ``selectInitialSupervoxelSeeds``: voxel indices of the seeds in seed-octree order."""
    if xyz.shape[0] == 0:
        return np.zeros(0, np.int64)
    sres = float(np.float32(seed_resolution))
    vres = float(np.float32(voxel_resolution))
    pts = xyz.astype(np.float32).astype(np.float64)
    mn = _seed_octree_min(pts, sres)
    keys = np.floor((pts - mn) / sres).astype(np.int64)
    codes = np.unique(_morton_vec(keys))
    cells = _demorton_vec(codes)
    centers = ((cells + 0.5) * sres + mn).astype(np.float32).astype(np.float64)
    if tree is None:
        tree = cKDTree(pts)
    _, nearest = tree.query(centers, k=1)
    radius = np.float32(0.5) * np.float32(sres)
    min_points = np.float32(0.05) * radius * radius * np.float32(3.1415926536) / np.float32(vres * vres)
    counts = tree.query_ball_point(pts[nearest], r=float(radius), return_length=True)
    return np.asarray(nearest[counts > min_points], np.int64)


def _morton_vec(keys: np.ndarray) -> np.ndarray:
    m = np.zeros(keys.shape[0], np.int64)
    for b in range(21):
        for a, shift in ((0, 2), (1, 1), (2, 0)):
            m |= ((keys[:, a] >> b) & 1) << (3 * b + shift)
    return m


def _demorton_vec(codes: np.ndarray) -> np.ndarray:
    k = np.zeros((codes.shape[0], 3), np.int64)
    for b in range(21):
        for a, shift in ((0, 2), (1, 1), (2, 0)):
            k[:, a] |= ((codes >> (3 * b + shift)) & 1) << b
    return k


# --------------------------------------------------------------------------------------------------
# expansion


@nb.njit(cache=True)
def _dist(cx, cr, cn, x, r, n, wc, ws, wn, inv_seed):
    dx = cx[0] - x[0]
    dy = cx[1] - x[1]
    dz = cx[2] - x[2]
    dr = cr[0] - r[0]
    dg = cr[1] - r[1]
    db = cr[2] - r[2]
    spatial = np.sqrt(dx * dx + dy * dy + dz * dz) * inv_seed
    colour = np.sqrt(dr * dr + dg * dg + db * db) / 255.0
    normal = 1.0 - abs(cn[0] * n[0] + cn[1] * n[1] + cn[2] * n[2])
    return normal * wn + colour * wc + spatial * ws


@nb.njit(cache=True)
def _update_centroids(owner, zombie, alive, xyz, rgb, nrm, cx, cr, cn):
    nh = cx.shape[0]
    size = np.zeros(nh, np.int64)
    cx[:] = 0.0
    cr[:] = 0.0
    cn[:] = 0.0
    for v in range(owner.shape[0]):
        h = owner[v]
        if h >= 0:
            size[h] += 1
            for a in range(3):
                cx[h, a] += xyz[v, a]
                cr[h, a] += rgb[v, a]
                cn[h, a] += nrm[v, a]
    for h in range(nh):
        z = zombie[h]
        if z >= 0:
            size[h] += 1
            for a in range(3):
                cx[h, a] += xyz[z, a]
                cr[h, a] += rgb[z, a]
                cn[h, a] += nrm[z, a]
        if not alive[h]:
            continue
        if size[h] == 0:
            alive[h] = False
            continue
        for a in range(3):
            cx[h, a] /= size[h]
            cr[h, a] /= size[h]
        ln = np.sqrt(cn[h, 0] ** 2 + cn[h, 1] ** 2 + cn[h, 2] ** 2)
        if ln > 0:  # Eigen's normalize() leaves a zero vector alone; NaN stays NaN
            for a in range(3):
                cn[h, a] /= ln


@nb.njit(cache=True)
def expand_supervoxels(seeds, xyz, rgb, nrm, ptr, idx, wc, ws, wn, seed_res, depth):
    """PCL ``createSupervoxelHelpers`` + ``expandSupervoxels``; returns (owner per voxel, alive, rounds)."""
    nv = xyz.shape[0]
    nh = seeds.shape[0]
    owner = np.full(nv, -1, np.int64)
    dist = np.full(nv, np.inf)
    zombie = np.full(nh, -1, np.int64)  # a duplicated seed stays in the earlier helper's leaf set
    alive = np.ones(nh, np.bool_)
    for h in range(nh):
        s = seeds[h]
        if owner[s] >= 0:
            zombie[owner[s]] = s
        owner[s] = h
    cx = np.zeros((nh, 3))
    cr = np.zeros((nh, 3))
    cn = np.zeros((nh, 3))
    inv_seed = 1.0 / seed_res
    last_change = np.zeros(nh, np.int64)  # round of the last gain or loss (round 0 = seeding)
    bucket_ptr = np.zeros(nh + 1, np.int64)
    bucket = np.empty(nv, np.int64)
    members = np.empty(nv + 1, np.int64)
    rounds = 0
    for it in range(1, depth):
        # members by owner at the start of the round (counting sort)
        bucket_ptr[:] = 0
        for v in range(nv):
            if owner[v] >= 0:
                bucket_ptr[owner[v] + 1] += 1
        for h in range(nh):
            bucket_ptr[h + 1] += bucket_ptr[h]
        fill = bucket_ptr[:-1].copy()
        for v in range(nv):
            h = owner[v]
            if h >= 0:
                bucket[fill[h]] = v
                fill[h] += 1
        changed = False
        for h in range(nh):
            if not alive[h]:
                continue
            if it >= 3 and last_change[h] < it - 1:
                continue  # same leaves and centroid as in the previous round: no steal possible
            m = 0
            for j in range(bucket_ptr[h], bucket_ptr[h + 1]):
                v = bucket[j]
                if owner[v] == h:
                    members[m] = v
                    m += 1
            if zombie[h] >= 0:
                members[m] = zombie[h]
                m += 1
            for j in range(m):
                v = members[j]
                for k in range(ptr[v], ptr[v + 1]):
                    n = idx[k]
                    if owner[n] == h:
                        continue
                    d = _dist(cx[h], cr[h], cn[h], xyz[n], rgb[n], nrm[n], wc, ws, wn, inv_seed)
                    if d < dist[n]:
                        dist[n] = d
                        if owner[n] >= 0:
                            last_change[owner[n]] = it
                        owner[n] = h
                        if zombie[h] == n:
                            zombie[h] = -1
                        last_change[h] = it
                        changed = True
        _update_centroids(owner, zombie, alive, xyz, rgb, nrm, cx, cr, cn)
        rounds = it
        if not changed and it >= 2:
            break
    return owner, alive, zombie, cx, cr, cn, rounds


@nb.njit(cache=True)
def _label_pairs(owner, ptr, idx):
    nv = owner.shape[0]
    out = np.empty((idx.shape[0], 2), np.int64)
    m = 0
    for v in range(nv):
        a = owner[v]
        if a < 0:
            continue
        for k in range(ptr[v], ptr[v + 1]):
            b = owner[idx[k]]
            if b >= 0 and b != a:
                out[m, 0] = min(a, b)
                out[m, 1] = max(a, b)
                m += 1
    return out[:m]


def supervoxel_clustering(
    points: np.ndarray,
    colors255: np.ndarray,
    voxel_resolution: float,
    seed_resolution: float,
    color_importance: float,
    spatial_importance: float,
    normal_importance: float,
    use_single_camera_transform: bool = False,
    viewpoint: np.ndarray | None = None,
) -> VCCSResult:
    """Run VCCS on (N, 3) points with (N, 3) colours in 0..255; see the module docstring."""
    t0 = time.perf_counter()
    grid = voxelize(points, colors255, voxel_resolution, use_single_camera_transform)
    t1 = time.perf_counter()
    normals = compute_voxel_normals(grid, viewpoint)
    t2 = time.perf_counter()
    nv = grid.xyz.shape[0]
    tree = cKDTree(grid.xyz.astype(np.float32).astype(np.float64)) if nv else None
    seeds = select_seeds(grid.xyz, voxel_resolution, seed_resolution, tree)
    t3 = time.perf_counter()
    depth = int(np.float32(1.8) * np.float32(seed_resolution) / np.float32(voxel_resolution))
    owner, alive, zombie, cx, cr, cn, rounds = expand_supervoxels(
        seeds, grid.xyz, grid.rgb, normals, grid.nbr_ptr, grid.nbr_idx,
        float(color_importance), float(spatial_importance), float(normal_importance),
        float(np.float32(seed_resolution)), depth,
    )
    # compact labels in PCL label order
    alive_idx = np.flatnonzero(alive)
    remap = np.full(seeds.shape[0] + 1, -1, np.int64)
    remap[alive_idx] = np.arange(alive_idx.shape[0])
    voxel_labels = remap[owner]  # owner -1 -> remap[-1] = -1 (last slot)
    point_labels = np.full(grid.point_voxel.shape[0], -1, np.int64)
    ok = grid.point_voxel >= 0
    point_labels[ok] = voxel_labels[grid.point_voxel[ok]]
    pairs = _label_pairs(voxel_labels, grid.nbr_ptr, grid.nbr_idx)
    for h in np.flatnonzero((zombie >= 0) & alive):  # PCL also scans a duplicated seed's neighbours
        z = zombie[h]
        nb_lab = voxel_labels[grid.nbr_idx[grid.nbr_ptr[z]:grid.nbr_ptr[z + 1]]]
        nb_lab = nb_lab[(nb_lab >= 0) & (nb_lab != remap[h])]
        extra = np.stack([np.minimum(nb_lab, remap[h]), np.maximum(nb_lab, remap[h])], axis=1)
        pairs = np.concatenate([pairs, extra])
    adjacency = np.unique(pairs, axis=0) if pairs.shape[0] else np.zeros((0, 2), np.int64)
    t4 = time.perf_counter()
    return VCCSResult(
        grid=grid, normals=normals, voxel_labels=voxel_labels, point_labels=point_labels,
        pcl_labels=alive_idx + 1, centroid_xyz=cx[alive_idx], centroid_rgb=cr[alive_idx],
        centroid_normal=cn[alive_idx], adjacency=adjacency, n_seeds=int(seeds.shape[0]),
        iterations=int(rounds),
        timings={"voxel_grid": t1 - t0, "normals": t2 - t1, "seeds": t3 - t2, "expansion": t4 - t3},
    )
