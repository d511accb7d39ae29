"""PCL-style voxel grid for VCCS: the adjacency octree's keys, leaf order, 27-neighbourhood and the
voxel normals of ``SupervoxelClustering::computeVoxelData`` (PCL 1.13).

- grid: the bounding box of the finite (optionally transformed) points, grown to a power-of-two cube
  centred on it; key = trunc((p - min) / resolution); leaves in depth-first (Morton, x major) order;
  voxel xyz / rgb = mean of its points;
- adjacency: the 27 keys around a voxel, itself included;
- normal: PCA (PCL ``eigen33``: closed-form smallest eigenvalue, eigenvector from row cross products)
  over the voxel, its neighbours and their neighbours with repeats, flipped towards the viewpoint;
  NaN only where PCL's float32 ``eigen33`` gives NaN: fewer than 3 voxels or all three row cross
  products exactly zero (an exact line); a nearly degenerate neighbourhood keeps a finite normal, as in
  PCL, so that the supervoxels can grow through it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

__all__ = ["VoxelGrid", "compute_voxel_normals", "eigen33", "plane_normal", "voxelize"]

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
    nbr_idx: np.ndarray  # CSR neighbour indices (int32)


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


@nb.njit(cache=True, inline="always")
def _spread3(k: np.int64) -> np.int64:
    """Bits 0..20 of k moved to bits 0, 3, 6, ..., 60."""
    x = k & 0x1FFFFF
    x = (x | (x << 32)) & 0x1F00000000FFFF
    x = (x | (x << 16)) & 0x1F0000FF0000FF
    x = (x | (x << 8)) & 0x100F00F00F00F00F
    x = (x | (x << 4)) & 0x10C30C30C30C30C3
    x = (x | (x << 2)) & 0x1249249249249249
    return x


@nb.njit(cache=True, inline="always")
def _morton(kx: np.int64, ky: np.int64, kz: np.int64) -> np.int64:
    """Depth-first octree order of a key (x the most significant bit of each level)."""
    return (_spread3(kx) << 2) | (_spread3(ky) << 1) | _spread3(kz)


@nb.njit(cache=True, error_model="numpy")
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


@nb.njit(cache=True, error_model="numpy")
def _bbox(pts: np.ndarray):
    """Validity (all coordinates finite) and bounding box of float32 points (no transform)."""
    n = pts.shape[0]
    valid = np.zeros(n, np.bool_)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    l0, l1, l2, h0, h1, h2 = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
    for i in range(n):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            continue
        valid[i] = True
        l0, l1, l2 = min(l0, x), min(l1, y), min(l2, z)
        h0, h1, h2 = max(h0, x), max(h1, y), max(h2, z)
    lo[0], lo[1], lo[2], hi[0], hi[1], hi[2] = l0, l1, l2, h0, h1, h2
    return valid, lo, hi


@nb.njit(cache=True)
def _hash_slot(table_keys: np.ndarray, code: np.int64) -> np.int64:
    mask = table_keys.shape[0] - 1
    h = (code * np.int64(-7046029254386353131)) & mask
    while table_keys[h] != -1 and table_keys[h] != code:
        h = (h + 1) & mask
    return h


@nb.njit(cache=True, error_model="numpy")
def _point_codes(g, valid, origin, res, dims):
    """Linear code of each point's voxel key (-1 for invalid points)."""
    n = g.shape[0]
    ny, nz = dims[1] + 2, dims[2] + 2
    o0, o1, o2 = origin[0], origin[1], origin[2]
    out = np.empty(n, np.int64)
    for i in range(n):
        if valid[i]:
            kx = np.int64((g[i, 0] - o0) / res)
            ky = np.int64((g[i, 1] - o1) / res)
            kz = np.int64((g[i, 2] - o2) / res)
            out[i] = ((kx + 1) * ny + (ky + 1)) * nz + (kz + 1)
        else:
            out[i] = -1
    return out


@nb.njit(cache=True, error_model="numpy")
def _hash_voxels(pc, size):
    """Voxel id (first-seen order) of each point code via an open-addressing table of ``size`` slots
    (a power of two); ok is False when the table would pass half full (the caller retries bigger).
    Kept apart from ``_point_codes``: the fused loop compiles to slower code."""
    n = pc.shape[0]
    table_keys = np.full(size, -1, np.int64)
    table_vals = np.empty(size, np.int64)
    first = np.full(n, -1, np.int64)
    nv = 0
    last_code = np.int64(-1)
    last_id = -1
    for i in range(n):
        c = pc[i]
        if c < 0:
            continue
        if c != last_code:
            h = _hash_slot(table_keys, c)
            if table_keys[h] == -1:
                if 2 * (nv + 1) > size:
                    return first, np.zeros(0, np.int64), False
                table_keys[h] = c
                table_vals[h] = nv
                last_id = nv
                nv += 1
            else:
                last_id = table_vals[h]
            last_code = c
        first[i] = last_id
    codes = np.empty(nv, np.int64)
    for u in range(size):
        if table_keys[u] != -1:
            codes[table_vals[u]] = table_keys[u]
    return first, codes, True


# The 13 "forward" neighbour offsets (dx, dy, dz) in the order their pairs enter the CSR lists; each
# (dx, dy) row holds consecutive dz, so one merge pass per row finds up to three of them.
_ROWS = ((0, 0, 1, 0), (0, 1, -1, 1), (1, -1, -1, 4), (1, 0, -1, 7), (1, 1, -1, 10))  # dx, dy, first dz, first k


@nb.njit(cache=True, error_model="numpy")
def _neighbour_pairs(codes, lin, dims):
    """Voxel pairs at each of the 13 forward offsets (per offset k in sorted-code order: ``pairs[k, :cnt[k]]``,
    as positions in the sorted codes), from a merge-join of the sorted linear codes with each shifted
    (dx, dy) row of the 3x3x3 block; degrees per voxel id."""
    ny, nz = dims[1] + 2, dims[2] + 2
    nv = codes.shape[0]
    sc_codes = codes[lin]
    deg_s = np.ones(nv, np.int64)  # self
    pairs_a = np.empty((13, nv), np.int32)
    pairs_b = np.empty((13, nv), np.int32)
    cnt = np.zeros(13, np.int64)
    for row in range(5):
        dx, dy, dz0, k0 = _ROWS[row]
        span = 1 - dz0 + 1  # dz from dz0 to 1
        lo_off = (dx * ny + dy) * nz + dz0
        j = 0
        for i in range(nv):
            lo = sc_codes[i] + lo_off
            while j < nv and sc_codes[j] < lo:
                j += 1
            if j == nv:
                break
            m = j
            while m < nv and sc_codes[m] - lo < span:
                k = k0 + (sc_codes[m] - lo)
                c = cnt[k]
                pairs_a[k, c] = i
                pairs_b[k, c] = m
                cnt[k] = c + 1
                deg_s[i] += 1
                deg_s[m] += 1
                m += 1
    deg = np.empty(nv, np.int64)
    for i in range(nv):
        deg[lin[i]] = deg_s[i]
    keys = np.empty((nv, 3), np.int64)
    mort = np.empty(nv, np.int64)
    for v in range(nv):
        c = codes[v]
        kz = c % nz - 1
        ky = (c // nz) % ny - 1
        kx = c // (nz * ny) - 1
        keys[v, 0], keys[v, 1], keys[v, 2] = kx, ky, kz
        mort[v] = _morton(kx, ky, kz)
    return pairs_a, pairs_b, cnt, deg, keys, mort


@nb.njit(cache=True, error_model="numpy")
def _grid_csr(order, lin, pairs_a, pairs_b, cnt, deg):
    """Rank of each voxel in depth-first (Morton) order and the neighbour CSR in that order: self first,
    then per offset k the voxel behind (-k) and the one ahead (+k).

    Kept apart from ``_grid_means``: fused into one kernel both loops compile to slower code.
    """
    nv = order.shape[0]
    rank = np.empty(nv, np.int64)
    for r in range(nv):
        rank[order[r]] = r
    ptr = np.zeros(nv + 1, np.int64)
    for v in range(nv):
        ptr[rank[v] + 1] = deg[v]
    for v in range(nv):
        ptr[v + 1] += ptr[v]
    fill = ptr[:-1].copy()
    idx = np.empty(ptr[nv], np.int32)  # half the memory traffic of int64 in the expansion's hot loops
    for r in range(nv):
        idx[fill[r]] = r
        fill[r] += 1
    rank_s = np.empty(nv, np.int64)  # rank of each sorted position
    for i in range(nv):
        rank_s[i] = rank[lin[i]]
    for k in range(13):
        for e in range(cnt[k]):
            a = rank_s[pairs_a[k, e]]
            b = rank_s[pairs_b[k, e]]
            idx[fill[a]] = b
            fill[a] += 1
            idx[fill[b]] = a
            fill[b] += 1
    return rank, ptr, idx


@nb.njit(cache=True, error_model="numpy")
def _grid_means(rank, first, pts, cols, keys):
    """Voxel means of the points (summed in point order), counts, keys in rank order; ``first`` (voxel
    id per point) is overwritten with the voxel rank (point -> voxel) and returned."""
    nv = rank.shape[0]
    n = first.shape[0]
    xyz = np.zeros((nv, 3))
    rgb = np.zeros((nv, 3))
    counts = np.zeros(nv, np.int64)
    point_voxel = first
    for i in range(n):
        if first[i] >= 0:
            r = rank[first[i]]
            point_voxel[i] = r
            counts[r] += 1
            for d in range(3):
                xyz[r, d] += pts[i, d]
                rgb[r, d] += cols[i, d]
    okeys = np.empty((nv, 3), np.int64)
    for v in range(nv):
        r = rank[v]
        for d in range(3):
            xyz[r, d] /= counts[r]
            rgb[r, d] /= counts[r]
            okeys[r, d] = keys[v, d]
    return point_voxel, xyz, rgb, counts, okeys


def voxelize(
    points: np.ndarray, colors255: np.ndarray, resolution: float, single_camera_transform: bool = False
) -> VoxelGrid:
    """Voxelise like PCL's adjacency octree; with the transform the grid lives in (x/z, y/z, log z)."""
    p32 = np.ascontiguousarray(points, dtype=np.float32)
    res = float(np.float32(resolution))
    n = p32.shape[0]
    if single_camera_transform:
        g, valid, lo, hi = _grid_coords(p32, True)
    else:
        g = p32
        valid, lo, hi = _bbox(p32)
    if not valid.any():
        e3 = np.zeros((0, 3))
        return VoxelGrid(e3, e3.copy(), np.zeros((0, 3), np.int64), np.full(n, -1, np.int64),
                         np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int32))
    origin = _octree_min(lo, hi, res)
    dims = np.floor((hi - origin) / res).astype(np.int64) + 1
    if dims.max() >= (1 << 21) or np.prod(dims.astype(float) + 2) >= 2.0**62:
        raise ValueError(f"voxel_resolution={resolution} gives too many voxels along an axis: {dims}")
    size = 1024
    while size < n:  # at most half full for up to n / 2 voxels (noisy depth fills ~n / 2)
        size *= 2
    pc = _point_codes(g, valid, origin, res, dims)
    first, codes, ok = _hash_voxels(pc, size)
    while not ok:
        size *= 4
        first, codes, ok = _hash_voxels(pc, size)
    lin = np.argsort(codes)  # numpy's sort is several times faster than numba's
    pa, pb, cnt, deg, keys, mort = _neighbour_pairs(codes, lin, dims)
    rank, ptr, idx = _grid_csr(np.argsort(mort), lin, pa, pb, cnt, deg)
    point_voxel, xyz, rgb, cnt, keys = _grid_means(rank, first, p32,
                                                   np.ascontiguousarray(colors255, dtype=np.float32), keys)
    return VoxelGrid(xyz, rgb, keys, point_voxel, cnt, ptr, idx)


# --------------------------------------------------------------------------------------------------
# normals (PCL computePointNormal + eigen33 + flipNormalTowardsViewpoint)


@nb.njit(cache=True, inline="always")
def eigen33(a00, a01, a02, a11, a12, a22):
    """PCL eigen33 on a symmetric 3x3: (smallest eigenvalue, eigenvector via row cross products)."""
    scale = max(abs(a00), abs(a01), abs(a02), abs(a11), abs(a12), abs(a22))
    if scale <= 1.1754943508222875e-38:
        scale = 1.0
    s00, s01, s02 = a00 / scale, a01 / scale, a02 / scale
    s11, s12, s22 = a11 / scale, a12 / scale, a22 / scale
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
    if best > 0.0:
        return r0 * scale, nx / best, ny / best, nz / best
    return r0 * scale, np.nan, np.nan, np.nan


@nb.njit(cache=True)
def _smallest_eigvec(m: np.ndarray, out: np.ndarray) -> float:
    """Array form of ``eigen33``: writes the eigenvector to out, returns the eigenvalue."""
    lam, out[0], out[1], out[2] = eigen33(m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2])
    return lam


@nb.njit(cache=True, inline="always")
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
    lam, nx, ny, nz = eigen33(a00, a01, a02, a11, a12, a22)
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


@nb.njit(cache=True, error_model="numpy")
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
    # sums in scalars (registers), in the same order as element-wise accumulation in memory
    nsum = np.empty((nv, 10))
    for v in range(nv):
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = a8 = a9 = 0.0
        for j in range(ptr[v], ptr[v + 1]):
            n = idx[j]
            a0 += own[n, 0]
            a1 += own[n, 1]
            a2 += own[n, 2]
            a3 += own[n, 3]
            a4 += own[n, 4]
            a5 += own[n, 5]
            a6 += own[n, 6]
            a7 += own[n, 7]
            a8 += own[n, 8]
            a9 += own[n, 9]
        nsum[v, 0], nsum[v, 1], nsum[v, 2], nsum[v, 3], nsum[v, 4] = a0, a1, a2, a3, a4
        nsum[v, 5], nsum[v, 6], nsum[v, 7], nsum[v, 8], nsum[v, 9] = a5, a6, a7, a8, a9
    normals = np.empty((nv, 3))
    curv = np.empty(nv)
    tot = np.empty(10)
    vx, vy, vz = viewpoint[0] - rx, viewpoint[1] - ry, viewpoint[2] - rz
    for v in range(nv):
        # indices = [v] + for each neighbour n: [n] + neighbours(n); the neighbours' own terms sum to
        # nsum[v] (v is its own neighbour)
        a0, a1, a2, a3, a4 = own[v, 0] + nsum[v, 0], own[v, 1] + nsum[v, 1], own[v, 2] + nsum[v, 2], \
            own[v, 3] + nsum[v, 3], own[v, 4] + nsum[v, 4]
        a5, a6, a7, a8, a9 = own[v, 5] + nsum[v, 5], own[v, 6] + nsum[v, 6], own[v, 7] + nsum[v, 7], \
            own[v, 8] + nsum[v, 8], own[v, 9] + nsum[v, 9]
        for j in range(ptr[v], ptr[v + 1]):
            n = idx[j]
            a0 += nsum[n, 0]
            a1 += nsum[n, 1]
            a2 += nsum[n, 2]
            a3 += nsum[n, 3]
            a4 += nsum[n, 4]
            a5 += nsum[n, 5]
            a6 += nsum[n, 6]
            a7 += nsum[n, 7]
            a8 += nsum[n, 8]
            a9 += nsum[n, 9]
        tot[0], tot[1], tot[2], tot[3], tot[4] = a0, a1, a2, a3, a4
        tot[5], tot[6], tot[7], tot[8], tot[9] = a5, a6, a7, a8, a9
        nx, ny, nz, c = _normal_from_moments(tot[0], tot[1:], own[v, 1], own[v, 2], own[v, 3], vx, vy, vz)
        normals[v, 0], normals[v, 1], normals[v, 2] = nx, ny, nz
        curv[v] = c
    return normals, curv


def compute_voxel_normals(grid: VoxelGrid, viewpoint: np.ndarray | None = None) -> np.ndarray:
    """Voxel normals as PCL's ``computeVoxelData`` (neighbours and neighbours' neighbours)."""
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, np.float64)
    normals, _ = _normals_kernel(grid.xyz, grid.nbr_ptr, grid.nbr_idx, vp)
    return normals
