"""Compiled per-pixel kernels of the camera pipeline (one pass each instead of a dozen numpy passes).

They reproduce the numpy formulations bit for bit: the same float32/float64 operations in the same order.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["linearize_depth_into", "d435_noise"]


@nb.njit(cache=True, nogil=True)
def linearize_depth_into(zbuf, a, b, far, zmin, zmax, out):
    """``out = a / (far - b * zbuf)`` (float64 math, float32 result), 0 outside ``[zmin, zmax]``."""
    h, w = out.shape
    for i in range(h):
        for j in range(w):
            z = a / (far - b * np.float64(zbuf[i * w + j]))
            out[i, j] = np.float32(z) if zmin <= z <= zmax else np.float32(0.0)
    return out


@nb.njit(cache=True, nogil=True)
def d435_noise(z, noise, drop_u, k, unit, edge_threshold, edge_dropout, zmin, zmax):
    """Axial noise ``z + k z^2 n``, quantisation to ``unit``, dropout at depth edges, range check; 0 stays 0.

    An edge pixel has a valid 4-neighbour whose depth differs by more than ``edge_threshold`` times the
    nearer of the two; it is dropped where ``drop_u < edge_dropout``.
    """
    h, w = z.shape
    out = np.empty((h, w), dtype=np.float32)
    kf = np.float32(k)
    uf = np.float32(unit)
    thr = np.float32(edge_threshold)
    pdrop = np.float32(edge_dropout)
    for i in range(h):
        for j in range(w):
            zi = z[i, j]
            if not zi > 0:
                out[i, j] = 0.0
                continue
            v = zi * zi
            v *= kf
            v *= noise[i, j]
            v += zi
            if unit > 0:
                v /= uf
                v = np.rint(v)
                v *= uf
            if edge_dropout > 0 and drop_u[i, j] < pdrop:
                edge = False
                for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                    ni, nj = i + di, j + dj
                    if 0 <= ni < h and 0 <= nj < w:
                        zn = z[ni, nj]
                        near = min(zi, zn)
                        if near > 0 and abs(zi - zn) > thr * near:
                            edge = True
                            break
                if edge:
                    v = np.float32(0.0)
            if not (v > 0 and zmin <= v <= zmax):
                v = np.float32(0.0)
            out[i, j] = v
    return out
