"""Compiled per-pixel kernels of the camera pipeline (one pass each instead of a dozen numpy passes).

They reproduce the numpy formulations bit for bit: the same float32/float64 operations in the same order.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["d435_noise", "linearize_depth_into", "lookup_ids", "rgb_lut", "rgb_noise"]


@nb.njit(cache=True, nogil=True)
def linearize_depth_into(zbuf, a, b, far, zmin, zmax, out):
    """``out = a / (far - b * zbuf)`` (float64 math, float32 result), 0 outside ``[zmin, zmax]``.

    Per row: the divisions, then a branch-free range check (a view into open space beyond the range
    otherwise mispredicts at every pixel).
    """
    h, w = out.shape
    z = np.empty(w, dtype=np.float64)
    for i in range(h):
        row = i * w
        for j in range(w):
            z[j] = a / (far - b * np.float64(zbuf[row + j]))
        for j in range(w):
            v = z[j]
            out[i, j] = np.float32(v) if (v >= zmin) & (v <= zmax) else np.float32(0.0)
    return out


@nb.njit(cache=True, nogil=True)
def d435_noise(z, bits, normal_table, k, unit, edge_threshold, drop_below, zmin, zmax):
    """Axial noise ``z + k z^2 n``, quantisation to ``unit``, dropout at depth edges, range check; 0 stays 0.

    One uint32 per pixel drives both random parts: its low 16 bits pick ``n`` from ``normal_table``
    (standard normal quantiles), its high 16 bits drop an edge pixel when below ``drop_below``. An
    edge pixel has a valid 4-neighbour whose depth differs by more than ``edge_threshold`` times the
    nearer of the two.
    """
    h, w = z.shape
    out = np.empty((h, w), dtype=np.float32)
    # Edges first, each pixel pair tested once, branch-free so that the row loops vectorise.
    edge = np.zeros((h, w), dtype=np.uint8)
    thr = np.float32(edge_threshold)
    for i in range(h):
        for j in range(w - 1):
            a = z[i, j]
            b = z[i, j + 1]
            near = min(a, b)
            e = np.uint8((near > 0) & (abs(a - b) > thr * near))
            edge[i, j] |= e
            edge[i, j + 1] |= e
        if i + 1 < h:
            for j in range(w):
                a = z[i, j]
                b = z[i + 1, j]
                near = min(a, b)
                e = np.uint8((near > 0) & (abs(a - b) > thr * near))
                edge[i, j] |= e
                edge[i + 1, j] |= e
    kf = np.float32(k)
    uf = np.float32(unit if unit > 0 else 1.0)
    quantise = unit > 0
    low = np.uint32(0xFFFF)
    sixteen = np.uint32(16)
    n = np.empty(w, dtype=np.float32)
    # Per row: the table gather, then the arithmetic and then the masks in loops without gathers or
    # branches (the same float32 operations in the same order as a per-pixel formulation).
    for i in range(h):
        for j in range(w):
            n[j] = normal_table[bits[i, j] & low]
        for j in range(w):
            zi = z[i, j]
            v = zi * zi
            v *= kf
            v *= n[j]
            v += zi
            if quantise:
                v = np.rint(v / uf) * uf
            out[i, j] = v
        for j in range(w):
            v = out[i, j]
            drop = (edge[i, j] != 0) & ((bits[i, j] >> sixteen) < drop_below)  # the coin only at edges
            keep = (z[i, j] > 0) & (v > 0) & (v >= zmin) & (v <= zmax) & ~drop
            out[i, j] = v if keep else np.float32(0.0)
    return out


@nb.njit(cache=True, nogil=True)
def lookup_ids(seg, lut, rows, cols):
    """Object id per pixel of a raw PyBullet seg buffer (body | (link + 1) << 24) from a dense table.

    ``lut`` is (rows x cols) flattened; bodies past the last row and links past the last column read
    the last row / column (which hold -1), as does the background (-1). A pixel equal to the one
    before it reuses its id: masks come in long runs, so most table reads are saved.
    """
    h, w = seg.shape
    out = np.empty((h, w), dtype=lut.dtype)
    last = np.int64(1) << 40  # no int32 pixel equals it
    oid = lut[0]
    for i in range(h):
        for j in range(w):
            s = seg[i, j]
            if s != last:
                body = min(s & 0xFFFFFF, rows - 1)
                link1 = min(max(s >> 24, 0), cols - 1)
                oid = lut[body * cols + link1]
                last = s
            out[i, j] = oid
    return out


@nb.njit(cache=True, nogil=True)
def rgb_lut(rgb, lut):
    """``out[..., c] = lut[rgb[..., c], c]`` for an H x W x 3 uint8 image and a 256 x 3 uint8 table."""
    h, w, _ = rgb.shape
    out = np.empty((h, w, 3), dtype=np.uint8)
    for i in range(h):
        for j in range(w):
            for c in range(3):
                out[i, j, c] = lut[rgb[i, j, c], c]
    return out


@nb.njit(cache=True, nogil=True)
def rgb_noise(rgb, bits, normal_table, std):
    """uint8 H x W x C ``rgb`` plus ``std`` times a standard normal per value, rounded and clipped to 0..255.

    Each uint32 of ``bits`` drives two values: its low 16 bits pick the first one's sample from
    ``normal_table``, its high 16 bits the second's.
    """
    h, w, nc = rgb.shape
    out = np.empty((h, w, nc), dtype=np.uint8)
    s = np.float32(std)
    i = 0  # running index over the values in C order, whatever the input's strides
    for y in range(h):
        for x in range(w):
            for c in range(nc):
                r = np.int64(bits[i >> 1])
                q = (r >> 16) if i & 1 else (r & 0xFFFF)
                v = np.rint(np.float32(rgb[y, x, c]) + s * normal_table[q])
                out[y, x, c] = np.uint8(min(max(v, np.float32(0.0)), np.float32(255.0)))
                i += 1
    return out
