"""voxelize's adjacency against a brute-force 27-neighbourhood, on the dense column table and on both
hash-table fallbacks (a wide x-y extent, far-apart voxels in the columns); voxel normals against PCA of
the explicit index lists."""

from __future__ import annotations

import numpy as np
import pytest

from perception.segmentation.voxel_grid import _morton, compute_voxel_normals, voxelize

_FWD = [(0, 0, 1)] + [(dx, dy, dz) for dx, dy in ((0, 1), (1, -1), (1, 0), (1, 1)) for dz in (-1, 0, 1)]


def _expected_lists(keys: np.ndarray) -> list[list[int]]:
    """Self, then per forward offset the voxel behind and the one ahead (PCL's order)."""
    at = {tuple(k): r for r, k in enumerate(keys.tolist())}
    out = []
    for r, k in enumerate(keys.tolist()):
        lst = [r]
        for off in _FWD:
            for s in (-1, 1):
                q = at.get(tuple(k[d] + s * off[d] for d in range(3)))
                if q is not None:
                    lst.append(q)
        out.append(lst)
    return out


def _clouds():
    rng = np.random.default_rng(3)
    compact = rng.normal(size=(4000, 3)) * 0.05 + [0, 0, 1]
    wide = np.concatenate([compact, [[500.0, 500.0, 1.0], [-500.0, 0.0, 1.0]]])  # x-y table too big
    x, y = np.meshgrid(np.arange(0.0, 1.0, 0.01) + 0.005, np.arange(0.0, 1.0, 0.01) + 0.005)
    plane = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], 1)
    planes = np.concatenate([plane, plane + [0, 0, 1.5]])  # every column 150 voxels tall: kz table too big
    return {"compact": compact, "wide": wide, "planes": planes}


@pytest.mark.parametrize("name", ["compact", "wide", "planes"])
def test_neighbour_lists_match_brute_force(name: str) -> None:
    pts = _clouds()[name]
    g = voxelize(pts, np.zeros((len(pts), 3), np.uint8), 0.01)
    mort = [_morton(*k) for k in g.keys.tolist()]
    assert mort == sorted(mort)
    got = [g.nbr_idx[g.nbr_ptr[r]:g.nbr_ptr[r + 1]].tolist() for r in range(len(g.keys))]
    assert got == _expected_lists(g.keys)
    assert g.nbr_idx.dtype == np.int32 and g.nbr_ptr[-1] == len(g.nbr_idx)
    np.testing.assert_array_equal(np.bincount(g.point_voxel, minlength=len(g.keys)), g.counts)
    for r in (0, len(g.keys) // 2, len(g.keys) - 1):
        np.testing.assert_allclose(g.xyz[r], pts[g.point_voxel == r].astype(np.float32).mean(0), rtol=1e-6)


def test_normals_match_pca_of_index_lists() -> None:
    """Normals = smallest-eigenvalue eigenvector of [v] + for each neighbour n: [n] + neighbours(n),
    facing the viewpoint; NaN only for an isolated voxel (a single repeated point)."""
    rng = np.random.default_rng(4)
    pts = np.concatenate([rng.normal(size=(3000, 3)) * [0.05, 0.05, 0.01] + [0, 0, 1], [[1.0, 1.0, 1.0]]])
    g = voxelize(pts, np.zeros((len(pts), 3), np.uint8), 0.01)
    vp = np.array([0.1, -0.2, 0.0])
    normals = compute_voxel_normals(g, vp)
    lists = [g.nbr_idx[g.nbr_ptr[r]:g.nbr_ptr[r + 1]] for r in range(len(g.xyz))]
    for r in range(len(g.xyz)):
        ids = np.concatenate([[r]] + [np.concatenate([[n], lists[n]]) for n in lists[r]])
        w, e = np.linalg.eigh(np.cov(g.xyz[ids].T, bias=True))
        if len(lists[r]) == 1:
            assert np.isnan(normals[r]).all()
            continue
        ref = e[:, 0] if np.dot(vp - g.xyz[r], e[:, 0]) >= 0 else -e[:, 0]
        if w[1] - w[0] > 1e-3 * w[2]:  # a well-defined smallest direction
            np.testing.assert_allclose(normals[r], ref, atol=1e-4)


@pytest.mark.parametrize("name", ["compact", "wide", "planes", "image-ordered"])
def test_point_sort_and_hash_agree(name: str, monkeypatch) -> None:
    """voxelize sorts the points (short runs of points in one voxel) or hashes the runs (long runs): the
    same grid, bit for bit, either way; the means are summed in input order."""
    import perception.segmentation.voxel_grid as vg

    rng = np.random.default_rng(5)
    if name == "image-ordered":  # a depth image's rows: long runs, some invalid points
        u, v = np.meshgrid(np.linspace(-0.5, 0.5, 160), np.linspace(-0.4, 0.4, 120))
        z = 1.5 + 0.1 * np.sin(4 * u) + rng.normal(scale=0.002, size=u.shape)
        pts = np.stack([u * z, v * z, z], -1).reshape(-1, 3)
        pts[rng.random(len(pts)) < 0.05] = np.nan
    else:
        pts = _clouds()[name]
    cols = rng.integers(0, 256, size=(len(pts), 3)).astype(np.uint8)
    grids = []
    for ratio in (-1.0, 2.0):  # always the point sort / always the hash
        monkeypatch.setattr(vg, "_RUNS_PER_POINT", ratio)
        grids.append(voxelize(pts, cols, 0.01))
    for f in ("xyz", "rgb", "keys", "point_voxel", "counts", "nbr_ptr", "nbr_idx"):
        np.testing.assert_array_equal(getattr(grids[0], f), getattr(grids[1], f), err_msg=f)
    ok = grids[0].point_voxel >= 0
    assert ok.sum() == np.isfinite(pts).all(1).sum()
    r = grids[0].point_voxel[ok][0]
    np.testing.assert_array_equal(grids[0].rgb[r], cols[grids[0].point_voxel == r].astype(np.float64).mean(0))
    assert grids[0].counts[r] == (grids[0].point_voxel == r).sum()
