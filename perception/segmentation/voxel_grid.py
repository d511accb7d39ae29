"""PCL-style voxel grid for VCCS: the adjacency octree's keys, leaf order and 27-neighbourhood (PCL 1.13's
``SupervoxelClustering``; the voxel normals: ``voxel_normals``).

- grid: the bounding box of the finite (optionally transformed) points, grown to a power-of-two cube
  centred on it; key = trunc((p - min) / resolution); leaves in depth-first (Morton, x major) order,
  found by a stable radix sort of the points by code (noisy depth: short runs of consecutive points in
  one voxel), or else by hashing each run's voxel and sorting the voxels; voxel xyz / rgb = mean of its
  points as PCL computes it (float32 sums in input order, divided by the float32 count: the same bits);
- adjacency: the 27 keys around a voxel, itself included (self first, then per forward offset the voxel
  behind and the one ahead), looked up in a dense table over each occupied (x, y) column's kz range, or
  in a hash table of the keys where that table would be large (a sparse grid).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from perception.kernels import morton, prefetch, radix_sort_pairs

__all__ = ["VoxelGrid", "voxelize"]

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
    single_camera_transform: bool = False  # keys from (x/z, y/z, log z) instead of xyz


def _octree_min(lo: np.ndarray, hi: np.ndarray, res: float) -> np.ndarray:
    """PCL ``defineBoundingBox`` + ``getKeyBitSize``: the grown bounding box's minimum corner."""
    extent = hi - lo
    max_keys = np.ceil((extent - _FLT_EPS) / res)
    max_voxels = max(float(max_keys.max()), 2.0)
    depth = min(21, int(np.ceil(np.log2(max_voxels) - _FLT_EPS)))
    side = float(1 << depth) * res
    over = (side - extent) / 2.0
    return np.where(over > _FLT_EPS, lo - over, lo)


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
    """Voxel id (first-seen order) of each point code, and each voxel's code, via an open-addressing table
    of ``size`` slots (a power of two); ok is False when the table would pass half full (the caller
    retries bigger).
    Kept apart from ``_point_codes``: the fused loop compiles to slower code."""
    n = pc.shape[0]
    table_keys = np.full(size, -1, np.int64)
    table_vals = np.empty(size, np.int32)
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


@nb.njit(cache=True, error_model="numpy")
def _grid_order(codes, ny, nz):
    """Depth-first (Morton) order of the voxels: rank of each voxel id and the keys in rank order."""
    nv = codes.shape[0]
    kid = np.empty((nv, 3), np.int32)
    mort = np.empty(nv, np.int64)
    kmax = 0
    for v in range(nv):
        c = codes[v]
        kx, ky, kz = c // (nz * ny) - 1, (c // nz) % ny - 1, c % nz - 1
        kid[v, 0], kid[v, 1], kid[v, 2] = kx, ky, kz
        mort[v] = morton(kx, ky, kz)
        kmax = max(kmax, kx, ky, kz)
    depth = 1
    while (1 << depth) <= kmax:
        depth += 1
    order = radix_sort_pairs(mort, np.arange(nv).astype(np.int32), 3 * depth)[1]
    rank = np.empty(nv, np.int64)
    keys = np.empty((nv, 3), np.int64)
    for r in range(nv):
        v = order[r]
        rank[v] = r
        keys[r, 0], keys[r, 1], keys[r, 2] = kid[v, 0], kid[v, 1], kid[v, 2]
    return rank, keys


@nb.njit(cache=True, error_model="numpy")
def _grid_means(first, rank_id, pts, cols):
    """Voxel means of the points (summed in point order, per first-seen voxel id for locality) and counts
    in rank order; ``first`` (voxel id per point) is overwritten with the voxel rank and returned."""
    nv = rank_id.shape[0]
    n = first.shape[0]
    sums = np.zeros((nv, 6), np.float32)  # PCL's float32 sums and division (see _sorted_voxels)
    cnt = np.zeros(nv, np.int64)
    for i in range(n):
        v = first[i]
        if v >= 0:
            cnt[v] += 1
            for d in range(3):
                sums[v, d] += pts[i, d]
                sums[v, 3 + d] += cols[i, d]
    xyz = np.empty((nv, 3))
    rgb = np.empty((nv, 3))
    counts = np.empty(nv, np.int64)
    for v in range(nv):
        r = rank_id[v]
        counts[r] = cnt[v]
        k = np.float32(cnt[v])
        for d in range(3):
            xyz[r, d] = sums[v, d] / k
            rgb[r, d] = sums[v, 3 + d] / k
    for i in range(n):
        if first[i] >= 0:
            first[i] = rank_id[first[i]]
    return first, xyz, rgb, counts


@nb.njit(cache=True, error_model="numpy")
def _point_morton(g, valid, origin, res):
    """Depth-first (Morton) code of each valid point's voxel key, the valid points' indices and the
    largest key component."""
    n = g.shape[0]
    o0, o1, o2 = origin[0], origin[1], origin[2]
    codes = np.empty(n, np.int64)
    sel = np.empty(n, np.int32)
    m = 0
    kmax = 0
    for i in range(n):
        if valid[i]:
            kx = np.int64((g[i, 0] - o0) / res)
            ky = np.int64((g[i, 1] - o1) / res)
            kz = np.int64((g[i, 2] - o2) / res)
            codes[m] = morton(kx, ky, kz)
            sel[m] = i
            m += 1
            kmax = max(kmax, kx, ky, kz)
    return codes[:m], sel[:m], kmax


@nb.njit(cache=True, error_model="numpy")
def _runs_per_point(g, valid, origin, res, chunks, chunk):
    """Runs of consecutive valid points in one voxel, per valid point, in ``chunks`` stretches of ``chunk``
    points spread over the cloud: a cheap estimate."""
    n = g.shape[0]
    o0, o1, o2 = origin[0], origin[1], origin[2]
    m = 0
    nr = 0
    for s in range(chunks):
        last = np.int64(-1)
        a = (n - chunk) * s // max(chunks - 1, 1) if n > chunk else 0
        for i in range(a, min(a + chunk, n)):
            if valid[i]:
                c = morton(np.int64((g[i, 0] - o0) / res), np.int64((g[i, 1] - o1) / res),
                            np.int64((g[i, 2] - o2) / res))
                nr += c != last
                last = c
                m += 1
    return nr / max(m, 1)


_AHEAD_PTS = 8  # points ahead whose data are prefetched in the gathers
_DENSE_TABLE_CELLS = 1 << 18  # column-table cells allowed beyond 16 a voxel (1 MB of int32)
_RUNS_PER_POINT = 0.8  # above this many runs per point voxelize sorts the points, else it hashes the runs


@nb.njit(cache=True, error_model="numpy")
def _sorted_voxels(codes, order, g, origin, res, pts, cols, n):
    """Voxels from the points sorted by code (stably, so each voxel's points in input order; ``order``: the
    points' indices): keys, means, counts and each point's voxel rank (-1 for invalid points). The means
    are PCL's to the bit: float32 sums in point order divided by the float32 count (its adjacency
    container's ``addPoint`` / ``computeData``), which decides, e.g., whether a row of voxels is an exact
    line (a NaN normal)."""
    m = codes.shape[0]
    nv = 0
    last = np.int64(-1)
    for t in range(m):
        c = codes[t]
        nv += c != last
        last = c
    keys = np.empty((nv, 3), np.int64)
    xyz = np.empty((nv, 3))
    rgb = np.empty((nv, 3))
    counts = np.empty(nv, np.int64)
    point_voxel = np.full(n, -1, np.int64)
    o0, o1, o2 = origin[0], origin[1], origin[2]
    r = -1
    t = 0
    while t < m:
        c = codes[t]
        r += 1
        i = np.uint32(order[t])  # unsigned: no negative-index wrap in the loads
        keys[r, 0] = np.int64((g[i, 0] - o0) / res)
        keys[r, 1] = np.int64((g[i, 1] - o1) / res)
        keys[r, 2] = np.int64((g[i, 2] - o2) / res)
        s0 = s1 = s2 = s3 = s4 = s5 = np.float32(0.0)
        k = 0
        while t < m and codes[t] == c:
            i = np.uint32(order[t])
            ia = np.uint32(order[min(t + _AHEAD_PTS, m - 1)])
            prefetch(pts, ia)
            prefetch(cols, ia)
            prefetch(point_voxel, ia)
            s0 += pts[i, 0]
            s1 += pts[i, 1]
            s2 += pts[i, 2]
            s3 += cols[i, 0]
            s4 += cols[i, 1]
            s5 += cols[i, 2]
            point_voxel[i] = r
            k += 1
            t += 1
        counts[r] = k
        k32 = np.float32(k)
        xyz[r, 0], xyz[r, 1], xyz[r, 2] = s0 / k32, s1 / k32, s2 / k32
        rgb[r, 0], rgb[r, 1], rgb[r, 2] = s3 / k32, s4 / k32, s5 / k32
    return keys, xyz, rgb, counts, point_voxel


@nb.njit(cache=True, error_model="numpy")
def _rank_hash(keys, ny, nz):
    """Open-addressing table (power-of-two size, at most half full) of linear key code -> voxel rank."""
    nv = keys.shape[0]
    size = 1024
    while size < 2 * nv:
        size *= 2
    table_keys = np.full(size, -1, np.int64)
    table_vals = np.empty(size, np.int32)
    for r in range(nv):
        c = ((keys[r, 0] + 1) * ny + keys[r, 1] + 1) * nz + keys[r, 2] + 1
        h = _hash_slot(table_keys, c)
        table_keys[h] = c
        table_vals[h] = r
    return table_keys, table_vals


@nb.njit(cache=True, error_model="numpy")
def _column_table(keys, nx, ny, max_size):
    """Dense rank lookup by (x, y) column: ``colmap`` (nx * ny cells of the padded x-y extent) -> column,
    per column (offset into ``tab``, lowest kz, highest start of a 3-cell query) and ``tab``: the ranks
    over the column's kz range padded by 3 empty cells at each end (-1 where empty), so that a query
    clamped into it needs no bounds checks; column 0 is an empty one for empty cells.  ``tab`` is empty
    where it would exceed ``max_size`` cells (far-apart voxels in a column)."""
    nv = keys.shape[0]
    colmap = np.zeros(nx * ny, np.int32)
    lo = np.empty(nv + 1, np.int64)
    hi = np.empty(nv + 1, np.int64)
    ncols = 1
    for r in range(nv):
        cell = (keys[r, 0] + 1) * ny + keys[r, 1] + 1
        c = colmap[cell]
        kz = keys[r, 2]
        if c == 0:
            colmap[cell] = ncols
            lo[ncols] = hi[ncols] = kz
            ncols += 1
        else:
            lo[c] = min(lo[c], kz)
            hi[c] = max(hi[c], kz)
    cols = np.empty((ncols, 3), np.int64)
    cols[0, 0], cols[0, 1], cols[0, 2] = 0, 0, 0
    size = 3
    for c in range(1, ncols):
        cols[c, 0], cols[c, 1], cols[c, 2] = size, lo[c], hi[c] - lo[c] + 4
        size += hi[c] - lo[c] + 7
    if size > max_size:
        return colmap, cols, np.zeros(0, np.int32)
    tab = np.full(size, -1, np.int32)
    for r in range(nv):
        c = colmap[(keys[r, 0] + 1) * ny + keys[r, 1] + 1]
        tab[cols[c, 0] + keys[r, 2] - cols[c, 1] + 3] = r
    return colmap, cols, tab


_CSR_BLOCK = 64  # voxels whose column lookups are done together

# Neighbour list order (PCL's): self, then for each of the 13 forward offsets (0, 0, 1), (0, 1, -1..1),
# (1, -1, -1..1), (1, 0, -1..1), (1, 1, -1..1) the voxel behind and the one ahead; as 9 (dx + 1) + 3 (dy + 1)
# + dz + 1.
_FWD = [(0, 0, 1)] + [(dx, dy, dz) for dx, dy in ((0, 1), (1, -1), (1, 0), (1, 1)) for dz in (-1, 0, 1)]
_NBR_ORDER = np.array([9 * (s * dx + 1) + 3 * (s * dy + 1) + s * dz + 1 for dx, dy, dz in _FWD for s in (-1, 1)],
                      np.uint64)


@nb.njit(cache=True, error_model="numpy")
def _grid_csr(keys, ny, nz, colmap, cols, tab, hash_keys, hash_vals):
    """Neighbour CSR in rank order (see ``_NBR_ORDER``) from the column table, or where that is empty
    from probes of the key code -> rank hash table (``_rank_hash``)."""
    nv = keys.shape[0]
    dense = tab.shape[0] > 0
    ptr = np.empty(nv + 1, np.int64)
    # each list's stores may run one slot past it; pages past the last are never touched, so a slice
    # (no copy) trims the slack
    idx = np.empty(27 * nv + 1, np.int32)
    nb27 = np.empty(27, np.int64)
    qb = np.empty((_CSR_BLOCK, 9), np.int64)
    # indices unsigned where they can be: numba then drops the negative-index wrap
    p = np.uint64(0)
    for r in range(nv):
        kx, ky, kz = keys[r, 0], keys[r, 1], keys[r, 2]
        if dense:
            i = r % _CSR_BLOCK
            if i == 0:  # the block's column lookups first: loads without branches overlap
                for s in range(min(_CSR_BLOCK, nv - r)):
                    cell = (keys[r + s, 0] + 1) * ny + keys[r + s, 1] + 1
                    z = keys[r + s, 2]
                    for j in range(9):
                        c = np.uint32(colmap[np.uint64(cell + (j // 3 - 1) * ny + j % 3 - 1)])
                        qb[s, j] = cols[c, 0] + min(max(z - cols[c, 1] + 2, 0), cols[c, 2])
            for j in range(9):
                q = np.uint64(qb[i, j])
                nb27[3 * j], nb27[3 * j + 1], nb27[3 * j + 2] = tab[q], tab[q + np.uint64(1)], tab[q + np.uint64(2)]
        else:
            code = ((kx + 1) * ny + ky + 1) * nz + kz + 1
            for e in range(27):
                t = code + ((e // 9 - 1) * ny + (e // 3) % 3 - 1) * nz + e % 3 - 1
                h = _hash_slot(hash_keys, t)
                nb27[e] = hash_vals[h] if hash_keys[h] == t else -1
        ptr[r] = p
        idx[p] = r
        p += np.uint64(1)
        for e in range(26):
            v = nb27[_NBR_ORDER[e]]
            idx[p] = v
            p += np.uint64(v >= 0)
    ptr[nv] = p
    return ptr, idx[:p]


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
                         np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int32), single_camera_transform)
    origin = _octree_min(lo, hi, res)
    dims = np.floor((hi - origin) / res).astype(np.int64) + 1
    if dims.max() >= (1 << 21) or np.prod(dims.astype(float) + 2) >= 2.0**62:
        raise ValueError(f"voxel_resolution={resolution} gives too many voxels along an axis: {dims}")
    c32 = np.ascontiguousarray(colors255, dtype=np.float32)
    nx, ny, nz = int(dims[0]) + 2, int(dims[1]) + 2, int(dims[2]) + 2
    if _runs_per_point(g, valid, origin, res, 16, 512) > _RUNS_PER_POINT:
        # short runs of points in one voxel (noisy depth, many voxels): sort the points, gather the sums
        codes, sel, kmax = _point_morton(g, valid, origin, res)
        codes, order = radix_sort_pairs(codes, sel, 3 * max(int(kmax).bit_length(), 1))
        keys, xyz, rgb, cnt, point_voxel = _sorted_voxels(codes, order, g, origin, res, p32, c32, n)
    else:  # long runs: hash each run's voxel, order the voxels, scatter the sums (the same sums)
        size = 1024
        while size < n:  # at most half full for up to n / 2 voxels
            size *= 2
        pc = _point_codes(g, valid, origin, res, dims)
        first, codes, ok = _hash_voxels(pc, size)
        while not ok:
            size *= 4
            first, codes, ok = _hash_voxels(pc, size)
        rank, keys = _grid_order(codes, ny, nz)
        point_voxel, xyz, rgb, cnt = _grid_means(first, rank, p32, c32)
    max_size = 16 * len(keys) + _DENSE_TABLE_CELLS  # else probe a hash table: slower, but memory stays O(n)
    if nx * ny <= max_size:
        colmap, cols, tab = _column_table(keys, nx, ny, max_size)
    else:
        colmap, cols, tab = np.zeros(0, np.int32), np.zeros((0, 3), np.int64), np.zeros(0, np.int32)
    if tab.shape[0] > 0:
        hash_keys, hash_vals = np.zeros(0, np.int64), np.zeros(0, np.int32)
    else:
        hash_keys, hash_vals = _rank_hash(keys, ny, nz)
    ptr, idx = _grid_csr(keys, ny, nz, colmap, cols, tab, hash_keys, hash_vals)
    return VoxelGrid(xyz, rgb, keys, point_voxel, cnt, ptr, idx, single_camera_transform)
