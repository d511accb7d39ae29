"""VCCS expansion (PCL 1.13 ``createSupervoxelHelpers`` + ``expandSupervoxels``), exact but lazy.

PCL: each round every supervoxel helper, in label order, tests every neighbour of every voxel in its leaf
set against its centroid (zero before the first update) and steals the voxel when the distance is below
the voxel's stored one; new voxels join the leaf set after the helper's turn; centroids are updated
after each round and empty helpers deleted. A seed voxel taken by a later helper stays in the earlier
helper's leaf set (a "zombie"). ``expansion_reference.expand_reference`` computes exactly that.

``expand_supervoxels`` gives the same result with less work:

- per helper a list of its *targets*, the voxels it does not own next to one it does, each with a bound:
  the helper's drift (summed triangle-inequality bounds on how far its centroid moved) at which the last
  failed test could first succeed. Stored distances only drop, so a target is tested only once its
  helper's drift has caught up with the bound. Lists may hold stale targets (no longer next to the
  helper): a test that would steal one first checks the adjacency. Per voxel a bit mask says which
  helpers own it or hold it in their list, so that no list holds a voxel twice;
- a turn tests its due targets in a batch: their distances first, in a loop without branches (so that
  the voxels' cache misses overlap), then the outcomes and steals in order, then the stolen voxels'
  neighbours as new targets. Within a turn the centroid is fixed and each voxel is tested at most once,
  so this gives what testing one target after the other gives, in any order: due targets leave their
  list in place, the last entries filling their slots;
- a spatial term alone at or above the stored distance ends a test (the other terms are >= 0);
- a helper whose leaves did not change since the start of the previous round is skipped;
- the loop stops after a round without any change;
- centroid sums are exact (``centroids``), so the order in which voxels are visited does not matter.

The final target lists also give the supervoxel adjacency (``with_pairs``) without a pass over every
neighbouring voxel pair (``vccs.csr_adjacency``, its check).

Distances are in float64 (PCL: float32).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from perception.kernels import prefetch, prefetch2

from .centroids import Expansion, add_features, expansion_graph, take_seed, update_centroid
from .expansion_reference import expand_reference
from .workspace import Workspace

__all__ = ["expand_supervoxels"]

_BOUND_EPS = 1e-9  # margin over float64 round-off in the distances and the drift sums
_AHEAD = 8  # batch entries ahead whose voxel data are prefetched in the distance loop


@nb.njit(cache=True)
def _centroid_move(prev, cent, h, gr):
    """Bound on how much a centroid change can lower any voxel's distance to it (triangle inequality on
    each term; the normal term changes by at most |n_new - n_old| for a unit voxel normal). NaN (a NaN
    normal) disables the bounds of this helper for good."""
    sx = sr = sn = 0.0
    for a in range(3):
        sx += (cent[h, a] - prev[a]) ** 2
        sr += (cent[h, 3 + a] - prev[3 + a]) ** 2
        sn += (cent[h, 6 + a] - prev[6 + a]) ** 2
    return gr.ws * np.sqrt(sx) * gr.inv_seed + gr.wc * np.sqrt(sr) / 255.0 + gr.wn * np.sqrt(sn)


@nb.njit(cache=True)
def _try_mask(mask, k, h):
    """Record that h's target list holds voxel k; False if it already does (or h owns k)."""
    b = np.uint64(1) << np.uint64(h & 63)
    if (mask[h >> 6, k] & b) != np.uint64(0):
        return False
    mask[h >> 6, k] |= b
    return True


@nb.njit(cache=True)
def _push(pv, pn, phead, plen, g, v, pused):
    pv[pused] = v
    pn[pused] = phead[g]
    phead[g] = pused
    plen[g] += 1
    return pused + 1


class _State(NamedTuple):
    """The pruned expansion's arrays per voxel and per helper (allocated once a run; the pools grow apart)."""

    owner: np.ndarray  # (V,) int32 helper owning each voxel, -1 none
    dist: np.ndarray  # (V,) stored distance of each voxel to its owner's centroid
    mask: np.ndarray  # (ceil(H / 64), V) uint64: bit h = owned by h or in h's list
    stolen: np.ndarray  # (V,) turn in which the voxel was last stolen
    zombie: np.ndarray  # (H,) seed voxel a later helper took but h keeps, -1 none
    size: np.ndarray  # (H,) voxels (zombie included)
    sums: np.ndarray  # (H, 9) exact feature sums
    nbad: np.ndarray  # (H, 3) voxels with a non-finite feature, per feature
    cent: np.ndarray  # (H, 9) centroid xyz, rgb, normal
    last_change: np.ndarray  # (H,) round of the last change of h's leaves
    drift: np.ndarray  # (H,) summed bounds on how far h's centroid moved
    seg0: np.ndarray  # (H,) start of h's target list in the pool
    segn: np.ndarray  # (H,) its length
    phead: np.ndarray  # (H,) head of h's pending list, -1 none
    plen: np.ndarray  # (H,) its length


class _Batch(NamedTuple):
    """A turn's batch of targets: voxel, distance, spatial term, stored distance, owner; the list positions of
    the due targets."""

    bv: np.ndarray  # uint32
    bd: np.ndarray
    bsp: np.ndarray
    bdv: np.ndarray
    bo: np.ndarray  # int32
    bp: np.ndarray  # uint64


class _Work(NamedTuple):
    """The work arrays in the arena: per voxel (see ``_State``), the target pool (voxel, bound) and the pending
    lists' pool (voxel, next)."""

    mask: np.ndarray
    owner: np.ndarray
    dist: np.ndarray
    stolen: np.ndarray
    tv: np.ndarray
    tt: np.ndarray
    pv: np.ndarray
    pn: np.ndarray


@nb.njit(cache=True)
def _batch(n):
    """An empty batch with room for n targets."""
    return _Batch(np.empty(n, np.uint32), np.empty(n), np.empty(n), np.empty(n), np.empty(n, np.int32),
                  np.empty(n, np.uint64))


# The turn's loops are written out by hand (``_try_mask``, ``_push``, the distance inline): numba's calls and
# IR-inlined helpers with array arguments there cost an atomic reference count per iteration. The bundles'
# arrays are taken out once at the start for the same reason.
@nb.njit(cache=True, error_model="numpy")
def _turn(h, it, turn, pused, gr, s, tv, tt, pv, pn, b):
    """Helper h's turn: its pending targets and its list's due ones are tested, the others kept. The due
    ones leave the list in place (the last entries fill their slots; the order of a list does not change
    the result) and failed tests are appended (the caller made the room; ``b`` holds the batch, ``b.bp`` the
    due positions). Returns (the list's end, pused, changed, ns): the voxels stolen are ``b.bv[:ns]``, for
    ``_new_targets``."""
    xyz, rgb, nrm, ptr, idx = gr.xyz, gr.rgb, gr.nrm, gr.ptr, gr.idx
    wc, ws, wn, inv_seed = gr.wc, gr.ws, gr.wn, gr.inv_seed
    owner, dist, mask, stolen, zombie, size = s.owner, s.dist, s.mask, s.stolen, s.zombie, s.size
    sums, nbad, cent, last_change, drift = s.sums, s.nbad, s.cent, s.last_change, s.drift
    seg0, segn, phead, plen = s.seg0, s.segn, s.phead, s.plen
    bv, bd, bsp, bdv, bo, bp = b.bv, b.bd, b.bsp, b.bdv, b.bo, b.bp
    changed = False
    zt = zombie[h]  # a leaf for the whole turn, even if h steals it back in it
    dh = drift[h]
    mh = mask[h >> 6]
    bit = np.uint64(1) << np.uint64(h & 63)
    nbit = ~bit
    # the batch: pending targets, then the list's due ones; the others are kept as they are
    nd = 0
    e = phead[h]
    phead[h] = -1
    plen[h] = 0
    while e >= 0:
        bv[nd] = pv[e]
        nd += 1
        e = pn[e]
    # list positions unsigned: numba then drops the negative-index wrap from every access
    one = np.uint64(1)
    s0 = np.uint64(seg0[h])
    s1 = s0 + np.uint64(segn[h])
    npos = 0
    for j in range(s0, s1):  # the due entries' positions, without branches (few are due)
        bp[np.uint64(npos)] = j
        npos += np.int64(not tt[j] - dh > _BOUND_EPS)
    uu = s1
    for k in range(npos - 1, -1, -1):  # taken out, the last first: the entries after each are kept ones
        p = bp[k]
        bv[np.uint64(nd)] = tv[p]
        nd += 1
        uu -= one
        tv[p] = tv[uu]
        tt[p] = tt[uu]
    # PCL voxelDataDistance of each, without branches; owner and stored distance cannot change before
    # the voxel's own test below
    c0, c1, c2 = cent[h, 0], cent[h, 1], cent[h, 2]
    c3, c4, c5 = cent[h, 3], cent[h, 4], cent[h, 5]
    c6, c7, c8 = cent[h, 6], cent[h, 7], cent[h, 8]
    for i in range(nd):
        v = bv[i]
        w = bv[min(i + _AHEAD, nd - 1)]
        prefetch(xyz, w)
        prefetch2(xyz, w, 2)  # a 24-byte row may end on the next cache line
        prefetch(rgb, w)
        prefetch2(rgb, w, 2)
        prefetch(nrm, w)
        prefetch2(nrm, w, 2)
        prefetch(dist, w)
        prefetch(owner, w)
        prefetch(ptr, w)
        dx = c0 - xyz[v, 0]
        dy = c1 - xyz[v, 1]
        dz = c2 - xyz[v, 2]
        spatial = np.sqrt(dx * dx + dy * dy + dz * dz) * inv_seed * ws
        dr = c3 - rgb[v, 0]
        dg = c4 - rgb[v, 1]
        db = c5 - rgb[v, 2]
        colour = np.sqrt(dr * dr + dg * dg + db * db) / 255.0
        normal = 1.0 - abs(c6 * nrm[v, 0] + c7 * nrm[v, 1] + c8 * nrm[v, 2])
        bd[i] = normal * wn + colour * wc + spatial
        bsp[i] = spatial
        bdv[i] = dist[v]
        bo[i] = owner[v]
        prefetch(idx, ptr[v])  # for the adjacency check of a steal
    # the outcomes, in order
    ns = 0
    for i in range(nd):
        v = bv[i]
        prefetch(idx, ptr[bv[min(i + 4, nd - 1)] + 1] - one)  # a list's end may lie on the next line
        if bo[i] == h:
            continue
        spatial = bsp[i]
        dv = bdv[i]
        if spatial >= dv:  # the bound from the spatial term alone (the other terms are >= 0, or NaN)
            tv[uu] = v
            tt[uu] = (spatial - dv) + dh
            uu += one
            continue
        d = bd[i]
        if not d < dv:
            tv[uu] = v
            tt[uu] = ((d - dv) if d == d else -np.inf) + dh  # NaN: no bound (a NaN normal may leave)
            uu += one
            continue
        # next to a voxel h owned at the turn's start (2), or only to ones it stole in it (1)? The list is
        # scanned from its end (a hit comes sooner than from its start), without its first entry, v itself
        # (not h's)
        adj = 2 if v == zt else 0
        k0 = np.int64(ptr[v])
        for kk in range(np.int64(ptr[v + 1]) - 1 if adj == 0 else k0, k0, -1):
            m = idx[np.uint64(kk)]
            if m == zt:
                adj = 2
                break
            if owner[m] == h:
                if stolen[m] != turn:
                    adj = 2
                    break
                adj = 1
        if adj < 2:
            if adj == 1:  # a target from the next turn on
                tv[uu] = v
                tt[uu] = -np.inf
                uu += one
            else:
                mh[v] &= nbit
            continue
        dist[v] = d
        g = bo[i]
        owner[v] = h
        stolen[v] = turn
        if g >= 0:
            size[g] -= 1
            last_change[g] = it
            add_features(sums, nbad, g, -1, gr, v)
            # v is now a target of g (it has g's voxels beside it, or is g's zombie); an owned voxel is in
            # no list of its owner, and its bit stays set
            pv[pused] = v
            pn[pused] = phead[g]
            phead[g] = pused
            plen[g] += 1
            pused += 1
        if zombie[h] == v:
            zombie[h] = -1  # already in h's sums
        else:
            size[h] += 1
            add_features(sums, nbad, h, 1, gr, v)
        last_change[h] = it
        changed = True
        bv[ns] = v  # the stolen ones, over spent batch entries (ns <= i)
        ns += 1
    return np.int64(uu), pused, changed, ns


@nb.njit(cache=True, error_model="numpy")
def _new_targets(h, ns, bv, bt, mask, ptr, idx):
    """The neighbours of the voxels h stole in its turn (``bv[:ns]``) that it neither owns nor lists: its
    targets from the next turn on, written to ``bt`` without branches (room for 26 per voxel + 1); returns
    how many."""
    mh = mask[h >> 6]
    bit = np.uint64(1) << np.uint64(h & 63)
    zero = np.uint64(0)
    one = np.uint64(1)
    uu = np.uint64(0)
    for i in range(ns):
        v = bv[i]
        w = bv[min(i + 4, ns - 1)]
        prefetch(idx, ptr[w])
        prefetch(idx, ptr[w + 1] - one)
        prefetch(mh, w)
        for k in range(ptr[v] + one, ptr[v + 1]):  # v itself (first) is h's now
            m = idx[k]
            x = mh[m]
            add = (x & bit) == zero
            bt[uu] = m
            mh[m] = x | (bit * np.uint64(add))
            uu += np.uint64(add)
    return np.int64(uu)


@nb.njit(cache=True)
def _append_due(tv, tt, at, bt, n):
    """``bt[:n]`` appended to the pool at ``at`` as targets due at once."""
    for r in range(n):
        tv[at + r] = bt[r]
        tt[at + r] = -np.inf


@nb.njit(cache=True)
def _grown(tv, tt, used, need):
    """The pool (tv, tt) moved to one with room for ``need`` entries (at least twice as large)."""
    c2 = max(need, 2 * tv.shape[0])
    a2 = np.empty(c2, np.uint32)
    b2 = np.empty(c2)
    for r in range(used):  # element by element: a slice copy compiles numba's shape-mismatch error path
        a2[r] = tv[r]
        b2[r] = tt[r]
    return a2, b2


@nb.njit(cache=True)
def _moved(tv, tt, used, seg0, segn, segc, h, cap):
    """h's list moved to the pool's end with room for ``cap`` entries (the pool grown if need be)."""
    if used + cap > tv.shape[0]:
        tv, tt = _grown(tv, tt, used, used + cap)
    a0 = seg0[h]
    for r in range(segn[h]):
        tv[used + r] = tv[a0 + r]
        tt[used + r] = tt[a0 + r]
    seg0[h] = used
    segc[h] = cap
    return tv, tt, used + cap



@nb.njit(cache=True, error_model="numpy")
def _target_pairs(alive, s, tv, pv, pn, gr):
    """Adjacent helper pairs (a < b, each at most twice) from the final target lists: every voxel next to a
    helper's leaves (its zombie included, as PCL's ``getNeighborLabels``) is one of its targets."""
    zombie, owner, seg0, segn, phead = s.zombie, s.owner, s.seg0, s.segn, s.phead
    ptr, idx = gr.ptr, gr.idx
    nh = alive.shape[0]
    mark = np.full(nh, -1, np.int64)
    out = np.empty((64, 2), np.int64)
    n = 0
    for h in range(nh):
        if not alive[h]:
            continue
        zt = zombie[h]
        j = seg0[h]
        j_end = j + segn[h]
        e = phead[h]
        while True:
            if j < j_end:
                t = tv[j]
                j += 1
            elif e >= 0:
                t = pv[e]
                e = pn[e]
            else:
                break
            o = owner[t]
            if o < 0 or o == h or mark[o] == h:
                continue
            for k in range(ptr[t], ptr[t + 1]):  # stale targets are not next to h any more
                m = idx[k]
                if owner[m] == h or m == zt:
                    mark[o] = h
                    if n == out.shape[0]:
                        bigger = np.empty((2 * n, 2), np.int64)
                        for r in range(n):
                            bigger[r, 0], bigger[r, 1] = out[r, 0], out[r, 1]
                        out = bigger
                    out[n, 0], out[n, 1] = min(h, o), max(h, o)
                    n += 1
                    break
    return out[:n]


@nb.njit(cache=True, error_model="numpy")
def _expand(seeds, gr, depth, work):
    nh = seeds.shape[0]
    ptr, idx = gr.ptr, gr.idx
    mask, owner, dist, stolen = work.mask, work.owner, work.dist, work.stolen
    tv, tt, pv, pn = work.tv, work.tt, work.pv, work.pn
    owner[:] = -1
    dist[:] = np.inf
    mask[:] = 0
    zombie = np.full(nh, -1, np.int64)
    alive = np.ones(nh, np.bool_)
    size = np.zeros(nh, np.int64)
    sums = np.zeros((nh, 9), np.int64)
    nbad = np.zeros((nh, 3), np.int64)
    cent = np.zeros((nh, 9))  # PCL's helpers start with a zero centroid
    last_change = np.zeros(nh, np.int64)
    stolen[:] = -1  # turn in which a voxel was last stolen
    drift = np.zeros(nh)
    prev = np.empty(9)
    # target lists: helper h's is (tv, tt)[seg0[h]:seg0[h] + segn[h]], voxel and bound, in a place of segc[h]
    # entries; a list that outgrows its place moves to the pool's end, compacted when more than half dead
    seg0 = np.zeros(nh, np.int64)
    segn = np.zeros(nh, np.int64)
    segc = np.zeros(nh, np.int64)
    used = np.int64(0)  # not a literal 0: numba would compile _moved, _turn and _push for it as well
    # pending targets (due at once) per helper, linked lists: voxels it lost, and those of its seeding
    phead = np.full(nh, -1, np.int64)
    plen = np.zeros(nh, np.int64)
    pused = np.int64(0)
    s = _State(owner, dist, mask, stolen, zombie, size, sums, nbad, cent, last_change, drift, seg0, segn, phead,
               plen)
    b = _batch(np.int64(1024))
    bt = np.empty(1024, np.uint32)  # a turn's new targets
    for h in range(nh):
        n = seeds[h]
        g = take_seed(h, n, owner, zombie, size, sums, nbad, gr)
        if g >= 0:  # g keeps n in its leaf set (and sums) although h owns it now
            pused = _push(pv, pn, phead, plen, g, n, pused)
        mask[h >> 6, n] |= np.uint64(1) << np.uint64(h & 63)
        for k in range(ptr[n], ptr[n + 1]):
            m = idx[k]
            if owner[m] != h and _try_mask(mask, m, h):
                pused = _push(pv, pn, phead, plen, h, m, pused)
    rounds = 0
    turn = 0
    for it in range(1, depth):
        changed = False
        for h in range(nh):
            if not alive[h]:
                continue
            if it >= 3 and last_change[h] < it - 1:
                continue  # same leaves and centroid as in the previous round: no steal possible
            turn += 1
            # room: the list and pending re-added, 1 lost voxel per steal
            m_in = segn[h] + plen[h]
            if m_in + 1 > segc[h]:
                tv, tt, used = _moved(tv, tt, used, seg0, segn, segc, h, max(2 * segc[h], m_in + 1))
            if pused + m_in + 1 > pv.shape[0]:
                pv = np.concatenate((pv, np.empty(pused + m_in + 1, np.uint32)))
                pn = np.concatenate((pn, np.empty(pused + m_in + 1, np.int32)))
            if b.bv.shape[0] < m_in:
                b = _batch(max(m_in, 2 * b.bv.shape[0]))
            end, pused, ch, ns = _turn(h, it, turn, pused, gr, s, tv, tt, pv, pn, b)
            segn[h] = end - seg0[h]
            if bt.shape[0] < 26 * ns + 1:  # <= 26 new targets per steal
                bt = np.empty(max(26 * ns + 1, 2 * bt.shape[0]), np.uint32)
            nn = _new_targets(h, ns, b.bv, bt, mask, ptr, idx)
            if segn[h] + nn > segc[h]:
                tv, tt, used = _moved(tv, tt, used, seg0, segn, segc, h, max(2 * segc[h], segn[h] + nn))
            _append_due(tv, tt, seg0[h] + segn[h], bt, nn)
            segn[h] += nn
            if ch:
                changed = True
        # PCL updateCentroid for the helpers whose leaves changed; empty ones are deleted
        for h in range(nh):
            if not alive[h] or (it >= 2 and last_change[h] != it):
                continue
            if size[h] == 0:
                alive[h] = False
                phead[h] = -1
                segn[h] = 0
                segc[h] = 0
                continue
            for a in range(9):
                prev[a] = cent[h, a]
            update_centroid(sums, nbad, size, gr.scale, cent, h)
            drift[h] += _centroid_move(prev, cent, h, gr)
        rounds = it
        live = 0
        for h in range(nh):
            live += segc[h]
        if used > 2 * live + 1024:  # compact the pool in place: lists in pool order, each moves down
            u2 = np.uint64(0)
            for h in np.argsort(seg0):
                a0 = np.uint64(seg0[h])
                seg0[h] = u2
                for r in range(a0, a0 + np.uint64(segn[h])):
                    tv[u2] = tv[r]
                    tt[u2] = tt[r]
                    u2 += np.uint64(1)
                u2 += np.uint64(segc[h] - segn[h])
            used = np.int64(u2)
        if pused > pv.shape[0] // 2:  # compact the pending lists
            p2v = np.empty(pv.shape[0], np.uint32)
            p2n = np.empty(pv.shape[0], np.int32)
            u2 = 0
            for h in range(nh):
                e = phead[h]
                phead[h] = -1
                while e >= 0:
                    p2v[u2] = pv[e]
                    p2n[u2] = phead[h]
                    phead[h] = u2
                    u2 += 1
                    e = pn[e]
            pv, pn, pused = p2v, p2n, u2
        if not changed and it >= 2:
            break
    pairs = _target_pairs(alive, s, tv, pv, pn, gr)
    return owner, alive, zombie, cent[:, :3].copy(), cent[:, 3:6].copy(), cent[:, 6:].copy(), rounds, pairs


def _arena(specs, workspace=None):
    """Arrays of the given (length, dtype) as 64-byte aligned views of one buffer: the workspace's
    "expansion" buffer, or a fresh one."""
    offsets, total = [], 0
    for n, dtype in specs:
        total = -(-total // 64) * 64
        offsets.append(total)
        total += n * np.dtype(dtype).itemsize
    buf = (workspace if workspace is not None else Workspace()).buffer("expansion", total)
    return [buf[o:o + n * np.dtype(dt).itemsize].view(dt) for (n, dt), o in zip(specs, offsets, strict=True)]


def expand_supervoxels(seeds, xyz, rgb, nrm, ptr, idx, wc, ws, wn, seed_res, depth, prune=True,
                       with_pairs=False, workspace=None) -> Expansion:
    """VCCS expansion of the seeds over the voxel graph (CSR ``ptr``/``idx``, self included), ``depth`` - 1
    rounds at most.

    ``with_pairs``: the result also holds the adjacent helper pairs, as PCL's supervoxel adjacency.
    ``prune=False`` runs ``expand_reference``, PCL's loop as written (no pairs). ``workspace`` (a
    ``Workspace``): its buffer holds the work arrays, reused by the next call (the caller holds its lock).
    """
    if not prune:
        if with_pairs:
            raise ValueError("with_pairs needs prune=True (the pairs come from the target lists)")
        return expand_reference(seeds, xyz, rgb, nrm, ptr, idx, wc, ws, wn, seed_res, depth)
    gr = expansion_graph(xyz, rgb, nrm, ptr, idx, wc, ws, wn, seed_res)
    seeds = np.ascontiguousarray(seeds, np.int64)
    nv, nh = len(gr.xyz), len(seeds)
    cap = max(1024, 4 * nv)
    # work arrays in one numpy buffer (a workspace's, kept from frame to frame, or one freed whole, whose pages
    # usually come back for the next frame; numba's separate allocations each fault in fresh pages)
    work = _arena([((nh + 63) // 64 * nv, np.uint64), (nv, np.int32), (nv, np.float64), (nv, np.int32),
                   (cap, np.uint32), (cap, np.float64), (max(1024, nv, 28 * nh), np.uint32),
                   (max(1024, nv, 28 * nh), np.int32)], workspace)
    work[0] = work[0].reshape((nh + 63) // 64, nv)
    owner, alive, zombie, cx, cr, cn, rounds, pairs = _expand(seeds, gr, int(depth), _Work(*work))
    # the owners are a view of the work buffer
    return Expansion(owner.copy(), alive, zombie, cx, cr, cn, rounds, pairs if with_pairs else None)
