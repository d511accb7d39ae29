"""PCL-style voxel grid for VCCS: the adjacency octree's keys, leaf order, 27-neighbourhood and the
voxel normals of ``SupervoxelClustering::computeVoxelData`` (PCL 1.13).

- grid: the bounding box of the finite (optionally transformed) points, grown to a power-of-two cube
  centred on it; key = trunc((p - min) / resolution); leaves in depth-first (Morton, x major) order,
  found by a stable radix sort of the points by code (noisy depth: short runs of consecutive points in
  one voxel), or else by hashing each run's voxel and sorting the voxels; voxel xyz / rgb = mean of its
  points as PCL computes it (float32 sums in input order, divided by the float32 count: the same bits);
- adjacency: the 27 keys around a voxel, itself included (self first, then per forward offset the voxel
  behind and the one ahead), looked up in a dense table over each occupied (x, y) column's kz range, or
  in a hash table of the keys where that table would be large (a sparse grid);
- normal: PCA (PCL ``eigen33``: closed-form smallest eigenvalue, eigenvector from row cross products)
  over the voxel, its neighbours and their neighbours with repeats, flipped towards the viewpoint;
  NaN where PCL's float32 ``eigen33`` gives NaN: fewer than 3 voxels, all three row cross products
  exactly zero, or an exact line (all the voxels share two coordinates: PCL's covariance then has two
  zero rows, while float64 sums about voxel 0 leave round-off there); a nearly degenerate neighbourhood
  keeps a finite normal, as in PCL, so that the supervoxels can grow through it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from .prefetch import prefetch
from .simd import row_sums10

__all__ = ["VoxelGrid", "compute_voxel_normals", "covariance", "eigen33", "plane_normal", "voxelize"]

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
        mort[v] = _morton(kx, ky, kz)
        kmax = max(kmax, kx, ky, kz)
    depth = 1
    while (1 << depth) <= kmax:
        depth += 1
    order = _radix_sort_pairs(mort, np.arange(nv).astype(np.int32), 3 * depth)[1]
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
def _radix_sort_pairs(keys: np.ndarray, vals: np.ndarray, nbits: int):
    """Keys below 2**nbits (non-negative int64) sorted by stable LSD radix passes, with their values
    (non-negative int32); keys of up to 31 bits travel packed with their value in one word (a 32nd bit
    would be the word's sign)."""
    n = keys.shape[0]
    npass = max(1, (nbits + 10) // 11)
    width = (nbits + npass - 1) // npass
    nb_ = 1 << width
    hist = np.zeros((npass, nb_ + 1), np.int64)
    for i in range(n):
        v = keys[i]
        for p in range(npass):
            hist[p, ((v >> (p * width)) & (nb_ - 1)) + 1] += 1
    for p in range(npass):
        for d in range(nb_):
            hist[p, d + 1] += hist[p, d]
    if nbits <= 31:
        a = np.empty(n, np.int64)
        b = np.empty(n, np.int64)
        h = hist[0]
        for i in range(n):  # first pass straight from the inputs
            w = (keys[i] << 32) | np.int64(vals[i])
            d = keys[i] & (nb_ - 1)
            o = h[d]
            h[d] = o + 1
            a[o] = w
        for p in range(1, npass):
            h = hist[p]
            shift = 32 + p * width
            for i in range(n):
                w = a[i]
                d = (w >> shift) & (nb_ - 1)
                o = h[d]
                h[d] = o + 1
                b[o] = w
            a, b = b, a
        key = np.empty(n, np.int64)
        val = np.empty(n, vals.dtype)
        for i in range(n):
            key[i] = a[i] >> 32
            val[i] = a[i] & 0xFFFFFFFF
        return key, val
    key = np.empty_like(keys)
    val = np.empty_like(vals)
    key2 = np.empty_like(keys)
    val2 = np.empty_like(vals)
    src_k, src_v = keys, vals
    for p in range(npass):
        h = hist[p]
        shift = p * width
        for i in range(n):
            d = (src_k[i] >> shift) & (nb_ - 1)
            o = h[d]
            h[d] = o + 1
            key[o] = src_k[i]
            val[o] = src_v[i]
        src_k, src_v = key, val
        key, key2 = key2, key
        val, val2 = val2, val
    return src_k, src_v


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
            codes[m] = _morton(kx, ky, kz)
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
                c = _morton(np.int64((g[i, 0] - o0) / res), np.int64((g[i, 1] - o1) / res),
                            np.int64((g[i, 2] - o2) / res))
                nr += c != last
                last = c
                m += 1
    return nr / max(m, 1)


_AHEAD_PTS = 8  # points ahead whose data are prefetched in the gathers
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
    # indices unsigned where they can be: numba then drops the negative-index wrap (8 -> 5.6 ms, noisy frame)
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
        codes, order = _radix_sort_pairs(codes, sel, 3 * max(int(kmax).bit_length(), 1))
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
    max_size = 16 * len(keys) + (1 << 16)  # else probe a hash table: slower, but memory stays O(n)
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


# --------------------------------------------------------------------------------------------------
# normals (PCL computePointNormal + eigen33 + flipNormalTowardsViewpoint)


@nb.njit(cache=True, inline="always")
def _eigen33_cubic(a00, a01, a02, a11, a12, a22):
    """eigen33, part 1: the scaled matrix and the terms of its characteristic cubic's roots."""
    scale = max(abs(a00), abs(a01), abs(a02), abs(a11), abs(a12), abs(a22))
    if scale <= 1.1754943508222875e-38:
        scale = 1.0
    s00, s01, s02 = a00 / scale, a01 / scale, a02 / scale
    s11, s12, s22 = a11 / scale, a12 / scale, a22 / scale
    c0 = (s00 * s11 * s22 + 2.0 * s01 * s02 * s12 - s00 * s12 * s12 - s11 * s02 * s02 - s22 * s01 * s01)
    c1 = s00 * s11 - s01 * s01 + s00 * s22 - s02 * s02 + s11 * s22 - s12 * s12
    c2 = s00 + s11 + s22
    c2_3 = c2 / 3.0
    a_3 = min((c1 - c2 * c2_3) / 3.0, 0.0)
    half_b = 0.5 * (c0 + c2_3 * (2.0 * c2_3 * c2_3 - c1))
    q = min(half_b * half_b + a_3 * a_3 * a_3, 0.0)
    quadratic = abs(c0) < 1.1920928955078125e-07
    return scale, s00, s01, s02, s11, s12, s22, c2_3, np.sqrt(-a_3), np.sqrt(-q), half_b, quadratic


_COS_PI_6 = float(np.sqrt(3.0) / 2.0)
_THIRD = 1.0 / 3.0


@nb.njit(cache=True, inline="always")
def _cube_root_step(zr, zi, wr, wi):
    """Newton's step z <- (2 z + w / z^2) / 3 towards a complex cube root of w."""
    ar, ai = zr * zr - zi * zi, 2.0 * zr * zi
    inv = 1.0 / (ar * ar + ai * ai)
    qr, qi = (wr * ar + wi * ai) * inv, (wi * ar - wr * ai) * inv
    return (2.0 * zr + qr) * _THIRD, (2.0 * zi + qi) * _THIRD


@nb.njit(cache=True, inline="always")
def _cos_sin_third(s, h):
    """(cos t, sin t) of t = atan2(s, h) / 3 for s >= 0 (to 1 ulp; NaN in, NaN out): the cube root of the unit
    complex number (h, s) in the sector [0, pi/3], by six Newton steps from exp(i pi/6) (error at most 0.52 at
    the start, squared by each step). No trigonometry or branches, so that loops over it vectorise (4.4x
    faster than atan2, cos and sin over a block of voxels)."""
    r = np.sqrt(h * h + s * s)
    pos = r > 0
    wr = h / r if pos else 1.0 + r  # r = 0 (all roots equal): t = 0 as atan2(0, 0) gives
    wi = s / r if pos else r
    zr, zi = _cube_root_step(_COS_PI_6, 0.5, wr, wi)
    zr, zi = _cube_root_step(zr, zi, wr, wi)
    zr, zi = _cube_root_step(zr, zi, wr, wi)
    zr, zi = _cube_root_step(zr, zi, wr, wi)
    zr, zi = _cube_root_step(zr, zi, wr, wi)
    return _cube_root_step(zr, zi, wr, wi)


@nb.njit(cache=True, inline="always")
def _eigen33_root(c2_3, rho, sqrt_q, half_b, quadratic):
    """eigen33, part 2: the smallest root of the scaled matrix (PCL computeRoots / computeRoots2); selects
    instead of branches."""
    ct, st = _cos_sin_third(sqrt_q, half_b)
    ra = c2_3 + 2.0 * rho * ct
    rb = c2_3 - rho * (ct + np.sqrt(3.0) * st)
    rc = c2_3 - rho * (ct - np.sqrt(3.0) * st)
    r0 = min(ra, rb, rc)
    r0 = 0.0 if r0 <= 0 else r0
    return 0.0 if quadratic else r0  # computeRoots2: one root is zero and it is the smallest


@nb.njit(cache=True, inline="always")
def _eigen33_vector(r0, s00, s01, s02, s11, s12, s22):
    """eigen33, part 3: the unit eigenvector of root r0, the longest row cross product (NaN if all zero);
    selects instead of branches, so that loops over it vectorise."""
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
    pa = (la >= lb) & (la >= lc)
    pb = lb >= lc
    best = la if pa else (lb if pb else lc)
    nx = ax if pa else (bx if pb else cx)
    ny = ay if pa else (by if pb else cy)
    nz = az if pa else (bz if pb else cz)
    ok = best > 0.0
    return nx / best if ok else np.nan, ny / best if ok else np.nan, nz / best if ok else np.nan


@nb.njit(cache=True, inline="always")
def eigen33(a00, a01, a02, a11, a12, a22):
    """PCL eigen33 on a symmetric 3x3: (smallest eigenvalue, eigenvector via row cross products)."""
    scale, s00, s01, s02, s11, s12, s22, c2_3, rho, sqrt_q, half_b, quadratic = _eigen33_cubic(
        a00, a01, a02, a11, a12, a22)
    r0 = _eigen33_root(c2_3, rho, sqrt_q, half_b, quadratic)
    nx, ny, nz = _eigen33_vector(r0, s00, s01, s02, s11, s12, s22)
    return r0 * scale, nx, ny, nz


@nb.njit(cache=True)
def _smallest_eigvec(m: np.ndarray, out: np.ndarray) -> float:
    """Array form of ``eigen33``: writes the eigenvector to out, returns the eigenvalue."""
    lam, out[0], out[1], out[2] = eigen33(m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2])
    return lam


@nb.njit(cache=True, inline="always")
def covariance(n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz):
    """Covariance (a00, a01, a02, a11, a12, a22) of points with count n, sums s and outer-product sums."""
    mx, my, mz = sx / n, sy / n, sz / n
    return (sxx / n - mx * mx, sxy / n - mx * my, sxz / n - mx * mz, syy / n - my * my, syz / n - my * mz,
            szz / n - mz * mz)


@nb.njit(cache=True, inline="always")
def _flip_towards(nx, ny, nz, cx, cy, cz, vx, vy, vz):
    """Normal n flipped to face v as seen from c, renormalised (PCL flipNormalTowardsViewpoint); selects
    instead of branches."""
    neg = (vx - cx) * nx + (vy - cy) * ny + (vz - cz) * nz < 0
    nx, ny, nz = -nx if neg else nx, -ny if neg else ny, -nz if neg else nz
    ln = np.sqrt(nx * nx + ny * ny + nz * nz)
    pos = ln > 0
    return nx / ln if pos else nx, ny / ln if pos else ny, nz / ln if pos else nz


@nb.njit(cache=True, inline="always")
def _normal_from_moments(n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz, cx, cy, cz, vx, vy, vz):
    """Normal (flipped towards v) and curvature of points with count n, sums s and outer-product sums ss;
    c is the point the flip is judged at."""
    if n < 3:
        return np.nan, np.nan, np.nan, np.nan
    a00, a01, a02, a11, a12, a22 = covariance(n, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz)
    lam, nx, ny, nz = eigen33(a00, a01, a02, a11, a12, a22)
    tr = a00 + a11 + a22
    curv = abs(lam / tr) if tr != 0 else 0.0
    nx, ny, nz = _flip_towards(nx, ny, nz, cx, cy, cz, vx, vy, vz)
    return nx, ny, nz, curv


@nb.njit(cache=True)
def plane_normal(n: float, s1: np.ndarray, s2: np.ndarray, centroid: np.ndarray, viewpoint: np.ndarray,
                 out: np.ndarray) -> float:
    """Normal of points with count n, sum s1 and outer-product sum s2; returns the curvature."""
    out[0], out[1], out[2], curv = _normal_from_moments(
        n, s1[0], s1[1], s1[2], s2[0, 0], s2[0, 1], s2[0, 2], s2[1, 1], s2[1, 2], s2[2, 2],
        centroid[0], centroid[1], centroid[2], viewpoint[0], viewpoint[1], viewpoint[2])
    return curv


@nb.njit(cache=True, error_model="numpy")
def _neighbour_moments(xyz: np.ndarray, ptr: np.ndarray, idx: np.ndarray, rows: np.ndarray,
                       nsum: np.ndarray) -> None:
    """nsum[:, :9] = sums of the moments (x, y, z, xx, xy, xz, yy, yz, zz) about voxel 0 over each neighbour
    list, in list order; nsum[:, 9] = the list's length. Each voxel's moments are stored first in ``rows``
    ((V, 10) scratch, with a count of 1), so that the sums gather whole rows as vectors (``row_sums10``):
    the same bits as adding them up one neighbour at a time, 12 % faster on the noisy frame."""
    nv = xyz.shape[0]
    rx, ry, rz = xyz[0, 0], xyz[0, 1], xyz[0, 2]
    for v in range(nv):
        x, y, z = xyz[v, 0] - rx, xyz[v, 1] - ry, xyz[v, 2] - rz
        rows[v, 0], rows[v, 1], rows[v, 2], rows[v, 3], rows[v, 4] = x, y, z, x * x, x * y
        rows[v, 5], rows[v, 6], rows[v, 7], rows[v, 8], rows[v, 9] = x * z, y * y, y * z, z * z, 1.0
    for v in range(nv):
        s = row_sums10(rows, idx, ptr[v], ptr[v + 1], (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        for c in range(10):
            nsum[v, c] = s[c]


@nb.njit(cache=True, inline="always")
def _line_bits(xyz: np.ndarray, ptr: np.ndarray, idx: np.ndarray, v) -> int:
    """Bit a set when every neighbour of v has v's two coordinates other than a, to the bit (bit 0: y and
    z equal, 1: x and z, 2: x and y)."""
    vx, vy, vz = xyz[v, 0], xyz[v, 1], xyz[v, 2]
    f = 7
    for j in range(ptr[v], ptr[v + 1]):
        n = idx[j]
        ex, ey, ez = xyz[n, 0] == vx, xyz[n, 1] == vy, xyz[n, 2] == vz
        f &= (1 if ey and ez else 0) | (2 if ex and ez else 0) | (4 if ex and ey else 0)
    return f


@nb.njit(cache=True, error_model="numpy")
def _exact_lines_nan(xyz: np.ndarray, ptr: np.ndarray, idx: np.ndarray, max_nbrs: np.uint64,
                     normals: np.ndarray) -> None:
    """NaN normals on exact lines: the voxel, its neighbours and theirs share two coordinates to the bit.
    PCL's float32 covariance, shifted by the voxel itself, then has two zero rows and eigen33 gives NaN;
    float64 sums about voxel 0 leave round-off there, and a finite normal would make the voxel reachable.
    A voxel with more than ``max_nbrs`` neighbours (self included) is on no such line: on the plain grid
    equal coordinates mean equal keys, so a line's voxels have at most 3."""
    for v in range(xyz.shape[0]):
        if ptr[v + 1] - ptr[v] > max_nbrs:
            continue
        f = _line_bits(xyz, ptr, idx, v)
        for j in range(ptr[v], ptr[v + 1]):
            if not f:
                break
            n = idx[j]
            f = f & _line_bits(xyz, ptr, idx, n) if ptr[n + 1] - ptr[n] <= max_nbrs else 0
        if f:
            normals[v, 0] = normals[v, 1] = normals[v, 2] = np.nan


_BLOCK = 64  # voxels per stage of the normals loop


@nb.njit(cache=True, error_model="numpy")
def _normals_kernel(xyz: np.ndarray, ptr: np.ndarray, idx: np.ndarray, viewpoint: np.ndarray,
                    rows: np.ndarray, nsum: np.ndarray, normals: np.ndarray) -> None:
    """Voxel normals (into ``normals``) from two passes of neighbour sums (rows, nsum: (V, 10) scratch, their rows
    gathered as vectors, ``row_sums10``), with eigen33 split into stages that each run over a block of voxels,
    so that the core overlaps voxels' long dependency chains."""
    nv = xyz.shape[0]
    if nv == 0:
        return
    _neighbour_moments(xyz, ptr, idx, rows, nsum)
    rx, ry, rz = xyz[0, 0], xyz[0, 1], xyz[0, 2]
    vx, vy, vz = viewpoint[0] - rx, viewpoint[1] - ry, viewpoint[2] - rz
    # per block, structure-of-arrays stages (sm: sums and count, wk: eigen33's terms, p: the voxels) so
    # that the arithmetic ones vectorise; the gathers stay scalar
    sm = np.empty((10, _BLOCK))
    wk = np.empty((10, _BLOCK))
    quad = np.empty(_BLOCK, np.bool_)
    root = np.empty(_BLOCK)
    p = np.empty((3, _BLOCK))
    for b in range(0, nv, _BLOCK):
        m = min(_BLOCK, nv - b)
        for i in range(m):
            # indices = [v] + for each neighbour n: [n] + neighbours(n); the neighbours' own terms sum to
            # nsum[v] (v is its own neighbour); the count (>= 3, so always a normal or NaN from eigen33)
            # is exact as an integer
            v = b + i
            x, y, z = xyz[v, 0] - rx, xyz[v, 1] - ry, xyz[v, 2] - rz
            p[0, i], p[1, i], p[2, i] = x, y, z
            s = row_sums10(nsum, idx, ptr[v], ptr[v + 1], (
                x + nsum[v, 0], y + nsum[v, 1], z + nsum[v, 2], x * x + nsum[v, 3], x * y + nsum[v, 4],
                x * z + nsum[v, 5], y * y + nsum[v, 6], y * z + nsum[v, 7], z * z + nsum[v, 8], 1.0 + nsum[v, 9]))
            for c in range(10):
                sm[c, i] = s[c]
        for i in range(m):
            a00, a01, a02, a11, a12, a22 = covariance(sm[9, i], sm[0, i], sm[1, i], sm[2, i], sm[3, i], sm[4, i],
                                                      sm[5, i], sm[6, i], sm[7, i], sm[8, i])
            (_, wk[0, i], wk[1, i], wk[2, i], wk[3, i], wk[4, i], wk[5, i], wk[6, i], wk[7, i], wk[8, i], wk[9, i],
             quad[i]) = _eigen33_cubic(a00, a01, a02, a11, a12, a22)
        for i in range(m):
            root[i] = _eigen33_root(wk[6, i], wk[7, i], wk[8, i], wk[9, i], quad[i])
        for i in range(m):
            nx, ny, nz = _eigen33_vector(root[i], wk[0, i], wk[1, i], wk[2, i], wk[3, i], wk[4, i], wk[5, i])
            wk[0, i], wk[1, i], wk[2, i] = _flip_towards(nx, ny, nz, p[0, i], p[1, i], p[2, i], vx, vy, vz)
        for i in range(m):
            normals[b + i, 0], normals[b + i, 1], normals[b + i, 2] = wk[0, i], wk[1, i], wk[2, i]


def compute_voxel_normals(grid: VoxelGrid, viewpoint: np.ndarray | None = None, workspace=None) -> np.ndarray:
    """Voxel normals as PCL's ``computeVoxelData`` (neighbours and neighbours' neighbours); ``workspace`` (a
    ``Workspace``, its lock held by the caller) lends the scratch arrays."""
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, np.float64)
    # numpy (unlike numba) asks for transparent huge pages on large arrays: far fewer page faults
    shape = (len(grid.xyz), 10)
    nsum = np.empty(shape) if workspace is None else workspace.array("normals", shape, np.float64)
    rows = np.empty(shape) if workspace is None else workspace.array("normal_rows", shape, np.float64)
    normals = np.empty((len(grid.xyz), 3))
    # the CSR viewed unsigned: no negative-index wrap in the neighbour loops
    c = np.ascontiguousarray
    xyz, ptr, idx = c(grid.xyz, np.float64), c(grid.nbr_ptr, np.int64).view(np.uint64), c(grid.nbr_idx, np.int32).view(
        np.uint32)
    _normals_kernel(xyz, ptr, idx, vp, rows, nsum, normals)
    # with the transform, equal real coordinates need not share keys: every voxel is checked for a line
    _exact_lines_nan(xyz, ptr, idx, np.uint64(27 if grid.single_camera_transform else 3), normals)
    return normals
