"""Compiled per-pixel kernels of the camera pipeline (one pass each instead of a dozen numpy passes).

They reproduce the numpy formulations bit for bit: the same float32/float64 operations in the same order. The
motion blur's kernels are in :mod:`lt_env.sensors.blur_kernels`.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = [
    "box_field",
    "d435_noise",
    "linearize_depth_into",
    "lut_noise",
    "lut_noise_image",
    "lookup_ids",
    "positive_min",
    "rgb_lut",
    "rgb_noise",
    "stereo_noise",
    "upsample_field",
]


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
    """``out[..., c] = lut[rgb[..., c], c]`` for an H x W x 3 uint8 image and a 256 x 3 uint8 table.

    ``out`` is the RGB view of an RGBA buffer, the layout of a render's frames: the kernels that take the frame
    next (motion blur, colour noise) then meet one layout and compile once."""
    h, w, _ = rgb.shape
    out = np.empty((h, w, 4), dtype=np.uint8)
    for i in range(h):
        for j in range(w):
            for c in range(3):
                out[i, j, c] = lut[rgb[i, j, c], c]
    return out[:, :, :3]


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


@nb.njit(cache=True, nogil=True)
def box_field(bits, normal_table, m, e, h, w):
    """A unit-variance field (h, w) float32: white normals (the 16-bit halves of ``bits``) box-averaged.

    ``bits`` holds (h + 2 (m + 1)) x (w + 2 (m + 1)) / 2 uint32 (one normal per half, the padded grid in
    row order). Each axis' box has weight 1 at offsets |k| <= m and ``e`` at |k| = m + 1 (a box 2 m + 1 + 2 e
    px wide), so the field's autocorrelation along an axis falls linearly to 0 at that width.
    """
    pad = m + 1
    hh, ww = h + 2 * pad, w + 2 * pad
    low = np.uint32(0xFFFF)
    sixteen = np.uint32(16)
    norm = (2.0 * m + 1.0) + 2.0 * e * e  # sum of the squared weights of one axis
    rows = np.empty((hh, w), dtype=np.float64)
    acc = np.empty(ww + 1, dtype=np.float64)
    x = np.empty(ww, dtype=np.float64)
    for i in range(hh):
        for j in range(ww):
            k = i * ww + j
            r = bits[k >> 1]
            x[j] = normal_table[(r >> sixteen) if k & 1 else (r & low)]
        acc[0] = 0.0
        for j in range(ww):
            acc[j + 1] = acc[j] + x[j]
        for j in range(w):
            c = j + pad
            rows[i, j] = (acc[c + m + 1] - acc[c - m]) + e * (x[c - m - 1] + x[c + m + 1])
    out = np.empty((h, w), dtype=np.float32)
    core = np.zeros(w, dtype=np.float64)
    for i in range(2 * m + 1):
        for j in range(w):
            core[j] += rows[i + 1, j]
    for i in range(h):  # core = rows[i + 1 .. i + 2m + 1], the box centred on padded row i + pad
        if i > 0:
            for j in range(w):
                core[j] += rows[i + 2 * m + 1, j] - rows[i, j]
        for j in range(w):
            out[i, j] = np.float32((core[j] + e * (rows[i, j] + rows[i + 2 * m + 2, j])) / norm)
    return out


@nb.njit(cache=True, nogil=True)
def upsample_field(field, col0, colw, colnorm, row0, roww, rownorm, out):
    """Bilinear samples of a coarse unit-variance ``field`` into ``out`` (H, W), renormalised to unit variance.

    Output column j reads coarse columns ``col0[j]`` and ``col0[j] + 1`` with weight ``colw[j]`` on the second
    and is scaled by ``colnorm[j]`` (likewise for rows): interpolation between correlated cells shrinks the
    variance by a factor that depends on the weights only.
    """
    h, w = out.shape
    for i in range(h):
        r0 = row0[i]
        b = roww[i]
        a = 1.0 - b
        sr = rownorm[i]
        for j in range(w):
            c0 = col0[j]
            q = colw[j]
            top = field[r0, c0] + q * (field[r0, c0 + 1] - field[r0, c0])
            bot = field[r0 + 1, c0] + q * (field[r0 + 1, c0 + 1] - field[r0 + 1, c0])
            out[i, j] = np.float32((a * top + b * bot) * sr * colnorm[j])
    return out


@nb.njit(cache=True, nogil=True)
def stereo_noise(z, field, coins, sigma_d, fb, step, unit, incidence, q_table, intr, edge_threshold,
                 drop_edge, low, drop_low, zmin, zmax):
    """D435 depth from clean depth ``z``: disparity fb / z plus ``sigma_d`` x ``field`` x the incidence
    factor, quantised to ``step`` px, back to depth in ``unit`` steps, then dropout; 0 stays 0.

    Incidence factor: 1 + incidence / z x q(cos^2 theta), theta the angle between the pixel's ray and the
    surface normal (from the clean depth's gentler one-sided slopes, on a 2 px grid) and ``q_table`` q at len(q_table)
    equal cells of cos^2 in [0, 1]. ``coins`` (h, w) uint16 decide dropout: an edge
    pixel (a 4-neighbour's depth jumps by more than ``edge_threshold`` x the nearer one) goes when below
    ``drop_edge``, a pixel with ``low`` set (low IR return; ``low`` may be 1 x 1: none) when below
    ``drop_low``. ``intr`` = (fx, fy, cx, cy) of the render.
    """
    h, w = z.shape
    out = np.empty((h, w), dtype=np.float32)
    edge = np.zeros((h, w), dtype=np.uint8)
    thr = np.float32(edge_threshold)
    for i in range(h):  # discontinuities first, each pixel pair once, branch-free
        for j in range(w - 1):
            a = z[i, j]
            b = z[i, j + 1]
            near = min(a, b)
            d = np.uint8((near > 0) & (abs(a - b) > thr * near))
            edge[i, j] |= d
            edge[i, j + 1] |= d
        if i + 1 < h:
            for j in range(w):
                a = z[i, j]
                b = z[i + 1, j]
                near = min(a, b)
                d = np.uint8((near > 0) & (abs(a - b) > thr * near))
                edge[i, j] |= d
                edge[i + 1, j] |= d
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    use_low = low.shape[0] == h and low.shape[1] == w
    nq = q_table.shape[0] - 1
    big = np.float32(1e30)
    zero = np.float32(0.0)
    # The incidence factor on a 2 px grid (the matcher's window spans many pixels): each even row and column
    # takes the slopes there over +-2 px, the gentler side; the odd ones reuse their even neighbour's factor.
    wg = (w + 1) // 2
    g = np.ones(w, dtype=np.float32)
    xt = np.empty(wg, dtype=np.float32)
    for jg in range(wg):
        xt[jg] = np.float32((2 * jg - cx) / fx)  # pixel centres at integer K coordinates
    zr = np.zeros(w + 4, dtype=np.float32)  # the row with two zeros on either side
    zup = np.zeros(w, dtype=np.float32)
    zdn = np.zeros(w, dtype=np.float32)
    c2 = np.empty(wg, dtype=np.float32)
    z0s = np.empty(wg, dtype=np.float32)
    ffx, ffy = np.float32(0.5 * fx), np.float32(0.5 * fy)  # the slopes are per 2 px
    tiny = np.float32(1e-30)
    inc = np.float32(incidence)
    for i in range(h):
        if incidence > 0.0 and i % 2 == 0:
            yt = np.float32((i - cy) / fy)
            for j in range(w):
                zr[j + 2] = z[i, j]
                zup[j] = z[i - 2, j] if i >= 2 else zero
                zdn[j] = z[i + 2, j] if i + 2 < h else zero
            for jg in range(wg):
                j = 2 * jg
                z0 = zr[j + 2]
                zl = zr[j]
                zrr = zr[j + 4]
                d1 = z0 - zl if zl > zero else big
                d2 = zrr - z0 if zrr > zero else big
                su = d1 if abs(d1) < abs(d2) else d2
                su = su if abs(su) < big else zero
                zu = zup[j]
                zd = zdn[j]
                d1 = z0 - zu if zu > zero else big
                d2 = zd - z0 if zd > zero else big
                sv = d1 if abs(d1) < abs(d2) else d2
                sv = sv if abs(sv) < big else zero
                # normal n = (-fx z_u, -fy z_v, fx z_u x + fy z_v y + z) has n . ray = z (z_u, z_v per pixel)
                nx = ffx * su
                ny = ffy * sv
                nz = nx * xt[jg] + ny * yt + z0
                c2[jg] = z0 * z0 / ((nx * nx + ny * ny + nz * nz) * (xt[jg] * xt[jg] + yt * yt + np.float32(1.0))
                                    + tiny)
                z0s[jg] = max(z0, np.float32(1e-3))
            for jg in range(wg):
                k = min(np.int64(c2[jg] * nq), nq)
                # a grid pixel without a return gives its neighbour no incidence factor (not one from z = 1e-3)
                v = np.float32(1.0) + inc / z0s[jg] * q_table[k] if zr[2 * jg + 2] > zero else np.float32(1.0)
                g[2 * jg] = v
                if 2 * jg + 1 < w:
                    g[2 * jg + 1] = v
        for j in range(w):
            z0 = np.float64(z[i, j])
            d = fb / max(z0, 1e-6) + sigma_d * g[j] * field[i, j]
            if step > 0.0:
                d = np.rint(d / step) * step
            v = fb / max(d, 1e-9)
            if unit > 0.0:
                v = np.rint(v / unit) * unit
            c = coins[i, j]
            drop = ((edge[i, j] != 0) & (c < drop_edge)) | (use_low and low[i, j] and c < drop_low)
            keep = (z0 > 0.0) & (d > 0.0) & (v >= zmin) & (v <= zmax) & ~drop
            out[i, j] = np.float32(v) if keep else zero
    return out


@nb.njit(cache=True, nogil=True)
def lut_noise(values, bits, table, out):
    """``out[k] = table[values[k] << 8 | byte k of bits]`` over flat uint8 arrays: 4 values per uint32."""
    n = values.shape[0]
    for k in range(n):
        r = bits[k >> 2]
        b = (r >> np.uint32(8 * (k & 3))) & np.uint32(0xFF)
        out[k] = table[(np.int64(values[k]) << 8) | np.int64(b)]
    return out


@nb.njit(cache=True, nogil=True)
def lut_noise_image(values, bits, table):
    """:func:`lut_noise` of an (H, W, C) uint8 image in any layout (a render's RGB view of its RGBA buffer is
    read in place), the values taken in C order; a new C-contiguous image."""
    h, w, nc = values.shape
    out = np.empty((h, w, nc), dtype=np.uint8)
    k = 0
    for i in range(h):
        for j in range(w):
            for c in range(nc):
                r = bits[k >> 2]
                b = (r >> np.uint32(8 * (k & 3))) & np.uint32(0xFF)
                out[i, j, c] = table[(np.int64(values[i, j, c]) << 8) | np.int64(b)]
                k += 1
    return out


@nb.njit(cache=True, nogil=True)
def positive_min(depth, default):
    """The smallest value of ``depth`` above 0 as a Python float; ``default`` when there is none."""
    best = np.float32(np.inf)
    found = False
    for v in depth.ravel():
        best = min(best, v) if v > 0 else best
        found |= v > 0
    return np.float64(best) if found else np.float64(default)
