"""Compiled kernels of the motion blur: the flow of each pixel's scene point, tiles that share one, and the
means along the segments from padded row prefix sums.

Its reference is the blur's sample-by-sample definition, which it equals for the flow it reports (a tile's shared
flow lies within ``BLUR_FLOW_TOLERANCE`` px of each pixel's own).
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["BLUR_FLOW_TOLERANCE", "BLUR_SPLITS", "BLUR_TILE", "blur_pad", "division_magic", "motion_blur"]

_LANE = (1 << 21) - 1  # one channel's bits in the packed sums (65 x 255 fits)
_DIV_SHIFT = 32  # (x + n // 2) // n as (x + n // 2) * ceil(2^32 / n) >> 32: exact while x n < 2^32
BLUR_TILE = (4, 16)  # rows, columns of the tiles that share one flow when it varies little across them
BLUR_FLOW_TOLERANCE = 0.25  # px: a tile shares its centre's flow only if every pixel's flow is this close
BLUR_SPLITS = 1  # a tile that does not share is tested again in halves, so many times (16 -> 8 columns)


def blur_pad(max_len: float) -> int:
    """Columns of zero sums before and of row totals after each prefix row: a segment's ends index in place."""
    return int(np.ceil(max_len)) + 1


@nb.njit(cache=True, nogil=True)
def division_magic(n_max):
    """``ceil(2^32 / n)`` for n = 0..n_max (0 for n = 0): the multipliers of the blur's rounded means."""
    out = np.zeros(n_max + 1, dtype=np.uint64)
    one = np.uint64(1) << np.uint64(_DIV_SHIFT)
    for n in range(1, n_max + 1):
        out[n] = (one + np.uint64(n - 1)) // np.uint64(n)
    return out


@nb.njit(cache=True, nogil=True, inline="always")
def _packed(rgb, i, j):
    """Pixel (i, j)'s channels in 21-bit lanes of one integer."""
    v = np.uint64(0)
    for c in range(rgb.shape[2]):
        v |= np.uint64(rgb[i, j, c]) << np.uint64(21 * c)
    return v


@nb.njit(cache=True, nogil=True)
def _row_prefix(rgb, prefix, pad):
    """prefix[i, pad + j]: the packed sum of row i's pixels left of column j, for j = -pad .. w + pad."""
    h, w, nc = rgb.shape
    for i in range(h):
        row = prefix[i]
        row[: pad + 1] = 0
        acc = np.uint64(0)
        if nc == 3:  # the common layout spelt out: the generic loop over channels does not vectorise
            for j in range(w):
                acc += (np.uint64(rgb[i, j, 0]) | (np.uint64(rgb[i, j, 1]) << np.uint64(21))
                        | (np.uint64(rgb[i, j, 2]) << np.uint64(42)))
                row[pad + j + 1] = acc
        else:
            for j in range(w):
                acc += _packed(rgb, i, j)
                row[pad + j + 1] = acc
        row[pad + w + 1:] = acc


@nb.njit(cache=True, nogil=True)
def _column_prefix(rgb, pad):
    """cols[j, pad + i]: the packed sum of column j's pixels above row i, for i = -pad .. h + pad."""
    h, w, nc = rgb.shape
    cols = np.zeros((w, h + 1 + 2 * pad), dtype=np.uint64)
    acc = np.zeros(w, dtype=np.uint64)
    for i in range(h):
        for j in range(w):
            acc[j] += _packed(rgb, i, j)
            cols[j, pad + i + 1] = acc[j]
    for j in range(w):
        cols[j, pad + h + 1:] = acc[j]
    return cols


@nb.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _flow(i, j, z, cam, far, max_len):
    """Image motion (du, dv) px of pixel (i, j) at depth z (0: ``far``), capped at ``max_len``; ok False when
    the point is behind the camera at the exposure's start (no motion then). ``cam``: fx, fy, cx, cy, R's nine
    entries row by row, t (a tuple: values no store can alias, which lets the loops over points vectorise)."""
    fx, fy, cx, cy = cam[0], cam[1], cam[2], cam[3]
    xt = (j - cx) / fx
    yt = (i - cy) / fy
    zz = np.float64(z)
    zz = zz if zz > 0.0 else far
    s0 = (cam[4] * xt + cam[5] * yt + cam[6]) * zz + cam[13]
    s1 = (cam[7] * xt + cam[8] * yt + cam[9]) * zz + cam[14]
    s2 = (cam[10] * xt + cam[11] * yt + cam[12]) * zz + cam[15]
    ok = s2 > 1e-6
    a = fx * s0 / s2 - fx * xt if ok else 0.0
    b = fy * s1 / s2 - fy * yt if ok else 0.0
    n = np.sqrt(a * a + b * b)
    f = max_len / n if n > max_len else 1.0
    return np.float32(a * f), np.float32(b * f), ok


@nb.njit(cache=True, nogil=True, error_model="numpy")  # no zero-division checks: those block vectorising
def _flow_row(depth, i, j0, j1, cam, far, max_len, du, dv):
    """du[j], dv[j]: :func:`_flow` of row i's pixels j0..j1 - 1 at their depths."""
    for j in range(j0, j1):
        du[j], dv[j], _ = _flow(i, j, depth[i, j], cam, far, max_len)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _flow_points(pi, pj, pz, n, cam, far, max_len, du, dv, ok):
    """:func:`_flow` of the first n points (pi, pj) at depths pz."""
    for p in range(n):
        du[p], dv[p], ok[p] = _flow(pi[p], pj[p], pz[p], cam, far, max_len)


@nb.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _segment(md, cd, ks):
    """A segment's m (its length in the main axis, px: round(|md|)), step (+-1 across lines) and run count;
    ks[r] is the last k of run r, which lies on line cross + step * r (k = 0..m, the cross offset of sample k
    is floor(0.5 - k * cd / m): its nearest line, halves up)."""
    m = int(np.rint(abs(md)))
    slope = cd / max(m, 1)
    last = int(np.floor(0.5 - m * slope))
    nl = abs(last)
    step = -1 if last < 0 else 1
    k0 = 0
    for r in range(nl):
        edge = step * r if step < 0 else step * r + 1  # the line's boundary the segment crosses
        k1 = min(int(np.floor((0.5 - edge) / slope)), m)
        k1 -= (step > 0) & ((0.5 - k1 * slope) == edge)
        k1 = max(k1, k0 - 1)
        ks[r] = k1
        k0 = k1 + 1
    ks[nl] = m
    return m, step, nl + 1


@nb.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _pixel_sum(lines, pad, main, cross, n_lines, md, cd, ks):
    """Packed sum of the segment of pixel (cross, main) along (md, cd) from ``lines`` (a prefix array whose
    rows run along the main axis)."""
    m, step, runs = _segment(md, cd, ks)
    back = md > 0  # samples at main - k
    total = np.uint64(0)
    k0 = 0
    for r in range(runs):
        k1 = ks[r]
        if k1 >= k0:
            line = lines[min(max(cross + step * r, 0), n_lines - 1)]
            if back:
                total += line[pad + main - k0 + 1] - line[pad + main - k1]
            else:
                total += line[pad + main + k1 + 1] - line[pad + main + k0]
        k0 = k1 + 1
    return total


@nb.njit(cache=True, nogil=True, inline="always")
def _count(main, m, back, n_main):
    """How many of the segment's m + 1 samples along the main axis lie in the image."""
    e = main - m if back else main + m
    return min(max(e, main), n_main - 1) - max(min(e, main), 0) + 1


@nb.njit(cache=True, nogil=True)
def _band_depths(depth, i0, i1, zlo, zhi, zero):
    """Each column's depth range over rows i0..i1 - 1: its nearest and farthest return, and whether it has holes."""
    inf32 = np.float32(np.inf)
    zlo[:] = inf32
    zhi[:] = 0.0
    zero[:] = 0
    for i in range(i0, i1):
        row = depth[i]
        for j in range(depth.shape[1]):
            v = row[j]
            hole = v <= 0
            zlo[j] = min(zlo[j], inf32 if hole else v)
            zhi[j] = max(zhi[j], v)
            zero[j] |= hole


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _test_tiles(depth, i0, i1, tj0, tj1, n, zlo, zhi, zero, cam, far, max_len, tolerance, pi, pj, pz, fu, fv, fok,
                t_a, t_b, shared):
    """Tiles q < n of rows i0..i1 - 1, columns tj0[q]..tj1[q] - 1: t_a, t_b the flow at the centre pixel, shared
    whether every pixel's flow is within ``tolerance`` px of it. Tested at the corners at the tile's nearest
    and farthest depth (holes read as ``far``): the flow is monotonic in the inverse depth and, over a tile,
    affine in the pixel to a small fraction of a px."""
    for q in range(n):  # the points: the centre at its depth, the corners at the range's ends
        j0, j1 = tj0[q], tj1[q]
        ic, jc = (i0 + i1 - 1) // 2, (j0 + j1 - 1) // 2
        near, far_z, holes = np.float32(np.inf), np.float32(0.0), False
        for j in range(j0, j1):
            near = min(near, zlo[j])
            far_z = max(far_z, zhi[j])
            holes |= zero[j] != 0
        near64, far64 = np.float64(near), np.float64(far_z)
        if holes:
            near64, far64 = min(near64, far), max(far64, far)
        p = 9 * q
        pi[p], pj[p], pz[p] = ic, jc, depth[ic, jc]
        for e in range(8):
            pi[p + 1 + e] = i0 if e & 1 == 0 else i1 - 1
            pj[p + 1 + e] = j0 if e & 2 == 0 else j1 - 1
            pz[p + 1 + e] = near64 if e < 4 else far64
    _flow_points(pi, pj, pz, 9 * n, cam, far, max_len, fu, fv, fok)
    tol2 = tolerance * tolerance
    for q in range(n):
        p = 9 * q
        a, b = np.float64(fu[p]), np.float64(fv[p])
        t_a[q], t_b[q] = fu[p], fv[p]
        ok = fok[p]
        for e in range(1, 9):
            da, db = np.float64(fu[p + e]) - a, np.float64(fv[p + e]) - b
            ok &= fok[p + e] & (da * da + db * db <= tol2)
        shared[q] = ok


@nb.njit(cache=True, nogil=True, error_model="numpy")
def motion_blur(rgb, depth, intr, R, t, far, max_len, prefix, flow):
    """``rgb`` averaged along each pixel's image motion during the exposure (the exposure ends at this frame).

    A pixel at depth ``depth`` (0: ``far``) back-projects to X in the camera at the exposure's end; the camera
    at its start saw it at pi(R X + t), ``(du, dv)`` px away (capped at ``max_len``, at most 4000). The
    pixel's value is the mean of the m + 1 pixels, m = round(max(|du|, |dv|)), one per column (or row, when
    the motion is mostly vertical) on the segment from it back along the motion, each on its nearest row
    (column), the samples outside the image left out, halves rounded up. The image is cut in ``BLUR_TILE``
    tiles; one whose pixels' flows are all within ``BLUR_FLOW_TOLERANCE`` px of its centre's (the rotation's
    smooth field, no depth step that the translation resolves) takes that flow for all its pixels, whose
    runs then share their ends: each run is one pass of prefix-sum differences over a tile row. A tile that
    fails is tested again in halves (``BLUR_SPLITS`` times); what still fails takes each pixel's own flow.
    ``prefix`` is an (H, W + 1 + 2 pad) uint64 scratch for the row sums (pad = ``blur_pad(max_len)``), the
    channels in 21-bit lanes of one integer; ``flow``, when (H, W, 2) float32, receives the flow each pixel
    was blurred with.
    """
    h, w, nc = rgb.shape
    if nc > 3 or not max_len <= 4000.0:
        raise ValueError("motion_blur: needs at most 3 channels (21-bit lanes of a uint64) and max_len <= 4000 px")
    pad = int(np.ceil(max_len)) + 1
    if prefix.shape[0] != h or prefix.shape[1] != w + 1 + 2 * pad:
        raise ValueError("motion_blur: prefix must be (H, W + 1 + 2 blur_pad(max_len))")
    keep_flow = flow.shape[0] == h and flow.shape[1] == w and flow.shape[2] == 2
    _row_prefix(rgb, prefix, pad)
    cam = (np.float64(intr[0]), np.float64(intr[1]), np.float64(intr[2]), np.float64(intr[3]),
           np.float64(R[0, 0]), np.float64(R[0, 1]), np.float64(R[0, 2]), np.float64(R[1, 0]), np.float64(R[1, 1]),
           np.float64(R[1, 2]), np.float64(R[2, 0]), np.float64(R[2, 1]), np.float64(R[2, 2]),
           np.float64(t[0]), np.float64(t[1]), np.float64(t[2]))
    cols = np.zeros((1, 1), dtype=np.uint64)  # the column sums, made when a mostly vertical motion needs them
    magic = division_magic(int(np.rint(max_len)) + 1)  # up to the longest segment's count
    th, tw = BLUR_TILE
    n_tiles = (w + tw - 1) // tw
    n_max = n_tiles << BLUR_SPLITS  # a band's tiles, once those that fail are split
    tj0 = np.empty(n_max, dtype=np.int64)  # the band's tiles: columns, centre flow, whether it is shared
    tj1 = np.empty(n_max, dtype=np.int64)
    t_a = np.empty(n_max, dtype=np.float32)
    t_b = np.empty(n_max, dtype=np.float32)
    t_shared = np.empty(n_max, dtype=np.bool_)
    tested = np.empty(n_max, dtype=np.bool_)
    uj0 = np.empty(n_max, dtype=np.int64)  # the next level's list
    uj1 = np.empty(n_max, dtype=np.int64)
    u_a = np.empty(n_max, dtype=np.float32)
    u_b = np.empty(n_max, dtype=np.float32)
    u_shared = np.empty(n_max, dtype=np.bool_)
    u_tested = np.empty(n_max, dtype=np.bool_)
    hj0 = np.empty(n_max, dtype=np.int64)  # the tiles under test and their results
    hj1 = np.empty(n_max, dtype=np.int64)
    h_a = np.empty(n_max, dtype=np.float32)
    h_b = np.empty(n_max, dtype=np.float32)
    h_shared = np.empty(n_max, dtype=np.bool_)
    kind = np.empty(n_max, dtype=np.int64)  # 0: shared mostly horizontal flow, 1: shared, 2: each pixel's own
    t_runs = np.empty(n_max, dtype=np.int64)
    t_step = np.empty(n_max, dtype=np.int64)
    t_back = np.empty(n_max, dtype=np.bool_)
    t_ks = np.empty((n_max, pad + 2), dtype=np.int64)  # each tile's run ends (at most m + 1 runs)
    ks = np.empty(pad + 2, dtype=np.int64)
    zlo = np.empty(w, dtype=np.float32)  # each column's depth range over a band of tiles, and its holes
    zhi = np.empty(w, dtype=np.float32)
    zero = np.empty(w, dtype=np.uint8)
    pi = np.empty(9 * n_max, dtype=np.int64)  # the test points and their flows
    pj = np.empty(9 * n_max, dtype=np.int64)
    pz = np.empty(9 * n_max, dtype=np.float64)
    fu = np.empty(9 * n_max, dtype=np.float32)
    fv = np.empty(9 * n_max, dtype=np.float32)
    fok = np.empty(9 * n_max, dtype=np.bool_)
    totals = np.empty(w, dtype=np.uint64)
    du = np.empty(w, dtype=np.float32)
    dv = np.empty(w, dtype=np.float32)
    mults = np.empty(w, dtype=np.uint64)  # each pixel's ceil(2^32 / count) and count // 2
    halves = np.empty(w, dtype=np.uint64)
    lane = np.uint64(_LANE)
    shift = np.uint64(_DIV_SHIFT)
    out = np.empty((h, w, nc), dtype=np.uint8)
    flat = out.reshape(h, w * nc)
    for i0 in range(0, h, th):
        i1 = min(i0 + th, h)
        _band_depths(depth, i0, i1, zlo, zhi, zero)
        n = n_tiles
        for q in range(n):
            tj0[q], tj1[q], tested[q] = q * tw, min(q * tw + tw, w), False
        for level in range(BLUR_SPLITS + 1):  # test the new tiles; split those that fail in halves, up to a limit
            k = np.int64(0)  # a literal 0 would make numba compile _test_tiles for it as well
            for q in range(n):
                if not tested[q]:
                    hj0[k], hj1[k] = tj0[q], tj1[q]
                    k += 1
            _test_tiles(depth, i0, i1, hj0, hj1, k, zlo, zhi, zero, cam, far, max_len, BLUR_FLOW_TOLERANCE,
                        pi, pj, pz, fu, fv, fok, h_a, h_b, h_shared)
            k = np.int64(0)
            for q in range(n):
                if not tested[q]:
                    t_a[q], t_b[q], t_shared[q] = h_a[k], h_b[k], h_shared[k]
                    k += 1
            if level == BLUR_SPLITS:
                break
            n_next = 0  # the next list: each failed tile of this level as its two halves, untested
            for q in range(n):
                if not tested[q] and not t_shared[q] and tj1[q] - tj0[q] >= 2:
                    mid = (tj0[q] + tj1[q]) // 2
                    uj0[n_next], uj1[n_next], u_tested[n_next] = tj0[q], mid, False
                    uj0[n_next + 1], uj1[n_next + 1], u_tested[n_next + 1] = mid, tj1[q], False
                    n_next += 2
                else:
                    uj0[n_next], uj1[n_next], u_tested[n_next] = tj0[q], tj1[q], True
                    u_a[n_next], u_b[n_next], u_shared[n_next] = t_a[q], t_b[q], t_shared[q]
                    n_next += 1
            if n_next == n:
                break
            n = n_next
            for q in range(n):  # element by element: a slice copy compiles numba's shape-mismatch error path
                tj0[q], tj1[q], tested[q] = uj0[q], uj1[q], u_tested[q]
                t_a[q], t_b[q], t_shared[q] = u_a[q], u_b[q], u_shared[q]
        for q in range(n):
            j0, j1 = tj0[q], tj1[q]
            a, b = t_a[q], t_b[q]
            kind[q] = (0 if abs(a) >= abs(b) else 1) if t_shared[q] else 2
            if kind[q] == 0:
                m, t_step[q], t_runs[q] = _segment(a, b, t_ks[q])
                t_back[q] = a > 0
                for j in range(j0, j1):
                    count = _count(j, m, a > 0, w)
                    mults[j] = magic[count]
                    halves[j] = count // 2
                if keep_flow:
                    flow[i0:i1, j0:j1, 0] = a
                    flow[i0:i1, j0:j1, 1] = b
        for i in range(i0, i1):
            for q in range(n):
                j0, j1 = tj0[q], tj1[q]
                if kind[q] == 0:  # the tile's runs, each over the tile row at once
                    step, back = t_step[q], t_back[q]
                    tt = totals[j0:j1]
                    k0 = 0
                    first = True  # the first run that has samples sets the sums, the others add to them
                    for r in range(t_runs[q]):
                        k1 = t_ks[q, r]
                        if k1 >= k0:
                            line = prefix[min(max(i + step * r, 0), h - 1)]
                            hi = pad + j0 + (1 - k0 if back else k1 + 1)
                            lo = pad + j0 + (-k1 if back else k0)
                            lh, ll = line[hi: hi + j1 - j0], line[lo: lo + j1 - j0]  # views: short loops vectorise
                            if first:
                                for x in range(j1 - j0):
                                    tt[x] = lh[x] - ll[x]
                            else:
                                for x in range(j1 - j0):
                                    tt[x] += lh[x] - ll[x]
                            first = False
                        k0 = k1 + 1
                    continue
                if kind[q] == 2:  # each pixel's own flow
                    _flow_row(depth, i, j0, j1, cam, far, max_len, du, dv)
                else:
                    du[j0:j1] = t_a[q]
                    dv[j0:j1] = t_b[q]
                for j in range(j0, j1):  # pixel by pixel
                    a, b = du[j], dv[j]
                    if abs(a) >= abs(b):
                        total = _pixel_sum(prefix, pad, j, i, h, a, b, ks)
                        count = _count(j, int(np.rint(abs(a))), a > 0, w)
                    else:
                        if cols.shape[0] != w:
                            cols = _column_prefix(rgb, pad)
                        total = _pixel_sum(cols, pad, i, j, w, b, a, ks)
                        count = _count(i, int(np.rint(abs(b))), b > 0, h)
                    totals[j] = total
                    mults[j] = magic[count]
                    halves[j] = count // 2
                    if keep_flow:
                        flow[i, j, 0] = a
                        flow[i, j, 1] = b
            row = flat[i]  # the means, halves rounded up: (x + n // 2) ceil(2^32 / n) >> 32 = (x + n // 2) // n
            if nc == 3:
                for j in range(w):
                    total, mg, half = totals[j], mults[j], halves[j]
                    row[3 * j] = np.uint8((((total & lane) + half) * mg) >> shift)
                    row[3 * j + 1] = np.uint8(((((total >> np.uint64(21)) & lane) + half) * mg) >> shift)
                    row[3 * j + 2] = np.uint8(((((total >> np.uint64(42)) & lane) + half) * mg) >> shift)
            else:
                for j in range(w):
                    for c in range(nc):
                        row[nc * j + c] = np.uint8(((((totals[j] >> np.uint64(21 * c)) & lane) + halves[j])
                                                    * mults[j]) >> shift)
    return out
