"""voxelize's adjacency against a brute-force 27-neighbourhood, on the dense column table and on both
hash-table fallbacks (a wide x-y extent, far-apart voxels in the columns); voxel means against PCL's
float32 arithmetic; voxel normals against PCA of the explicit index lists, and NaN on exact lines; eigen33's
trigonometry-free roots against atan2, cos and sin, and its eigenpairs against numpy's."""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.kernels import cos_sin_third, eigen33_cubic, morton, smallest_eigenpair
from perception.segmentation import voxel_grid
from perception.segmentation.voxel_grid import voxelize
from perception.segmentation.voxel_normals import compute_voxel_normals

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


@pytest.mark.parametrize("name, hashed", [("compact", False), ("wide", True), ("planes", True)])
def test_neighbour_lists_match_brute_force(name: str, hashed: bool, monkeypatch) -> None:
    pts = _clouds()[name]
    probes, build = [], voxel_grid._rank_hash  # the hash table's builds: each cloud takes its named path
    monkeypatch.setattr(voxel_grid, "_rank_hash", lambda *a: probes.append(1) or build(*a))
    g = voxelize(pts, np.zeros((len(pts), 3), np.uint8), 0.01)
    assert bool(probes) == hashed
    mort = [morton(*k) for k in g.keys.tolist()]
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
    in_r = grids[0].point_voxel == r
    np.testing.assert_array_equal(grids[0].rgb[r], cols[in_r].sum(0).astype(np.float32) / np.float32(in_r.sum()))
    assert grids[0].counts[r] == in_r.sum()


def _pcl_means(pts32: np.ndarray, cols: np.ndarray, point_voxel: np.ndarray, nv: int) -> np.ndarray:
    """PCL's voxel centroid and colour: float32 sums in input order, divided by the float32 count."""
    sums = np.zeros((nv, 6), np.float32)
    feats = np.concatenate([pts32, cols.astype(np.float32)], 1)
    for i in np.flatnonzero(point_voxel >= 0):  # one point at a time: float32 round-off in PCL's order
        sums[point_voxel[i]] += feats[i]
    return sums / np.bincount(point_voxel[point_voxel >= 0], minlength=nv).astype(np.float32)[:, None]


@pytest.mark.parametrize("ratio", [-1.0, 2.0])
def test_means_are_pcls_float32_sums(ratio: float, monkeypatch) -> None:
    """The adjacency container's addPoint / computeData: the same bits as PCL's voxel centroids, on both
    paths (point sort and hash)."""
    import perception.segmentation.voxel_grid as vg

    monkeypatch.setattr(vg, "_RUNS_PER_POINT", ratio)
    rng = np.random.default_rng(6)
    pts = (rng.normal(size=(6000, 3)) * 0.03 + [0.3, -0.2, 2.7]).astype(np.float32)  # ~10 points a voxel
    cols = rng.integers(0, 256, size=(len(pts), 3)).astype(np.uint8)
    g = voxelize(pts, cols, 0.01)
    want = _pcl_means(pts, cols, g.point_voxel, len(g.xyz))
    np.testing.assert_array_equal(g.xyz, want[:, :3].astype(np.float64))
    np.testing.assert_array_equal(g.rgb, want[:, 3:].astype(np.float64))
    assert not np.array_equal(g.xyz, np.stack([pts[g.point_voxel == r].astype(np.float64).mean(0)
                                               for r in range(len(g.xyz))]))  # float64 means differ


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_exact_lines_get_nan_normals(axis: int) -> None:
    """Voxels whose neighbours and neighbours' neighbours share two coordinates to the bit (a row of
    equal-depth pixels): PCL's covariance has two zero rows there and eigen33 gives NaN, so VCCS never
    reaches them; a line that is off by a little anywhere in the 2-ring keeps finite normals."""
    t = np.arange(12) * 0.01 + 0.005
    line = np.zeros((12, 3), np.float32)
    line[:, axis] = t
    line[:, [a for a in range(3) if a != axis]] = np.float32(1.2345)
    bent = line.copy()
    bent[6, (axis + 1) % 3] += np.float32(0.002)  # still in the same voxel row
    plane = np.stack(np.meshgrid(t, t, indexing="ij"), -1).reshape(-1, 2)
    sheet = np.insert(plane, axis, 0.6, axis=1).astype(np.float32)  # far from the lines: other voxels
    pts = np.concatenate([line, bent + np.float32(0.5) * (np.arange(3) != axis), sheet])
    g = voxelize(pts, np.zeros((len(pts), 3), np.uint8), 0.01)
    n = compute_voxel_normals(g)
    on_line = g.point_voxel[:12]
    assert np.isnan(n[on_line]).all()
    bent_ids = g.point_voxel[12:24]
    assert np.isfinite(n[bent_ids[4:9]]).all()  # the bent voxel (6) is in their 2-rings
    assert np.isnan(n[bent_ids[:4]]).all() and np.isnan(n[bent_ids[9:]]).all()  # not in these
    assert np.isfinite(n[g.point_voxel[24:]]).all()


@nb.njit(cache=False)
def _cos_sin_third_array(s: np.ndarray, h: np.ndarray) -> np.ndarray:
    out = np.empty((s.shape[0], 2))
    for i in range(s.shape[0]):
        out[i, 0], out[i, 1] = cos_sin_third(s[i], h[i])
    return out


def test_cube_root_angles_match_the_trigonometry() -> None:
    """eigen33's (cos, sin) of atan2(s, h) / 3 without trigonometry: within 2 ulp of the libm value over the
    whole half circle and its radii (the ends included), atan2(0, 0) = 0, and NaN in gives NaN out."""
    a = np.concatenate([np.linspace(0.0, np.pi, 200_001), [np.pi / 3, np.nextafter(np.pi, 0.0)]])
    for r in (1e-30, 1e-8, 1.0, 3.7, 1e20):
        got = _cos_sin_third_array(r * np.sin(a), r * np.cos(a))
        exp = np.stack([np.cos(np.arctan2(r * np.sin(a), r * np.cos(a)) / 3.0),
                        np.sin(np.arctan2(r * np.sin(a), r * np.cos(a)) / 3.0)], axis=1)
        assert np.abs(got - exp).max() <= 2 * np.finfo(float).eps, r
    special = _cos_sin_third_array(np.array([0.0, 0.0, np.nan, 1.0]), np.array([0.0, -2.0, 1.0, np.nan]))
    np.testing.assert_allclose(special[:2], [[1.0, 0.0], [0.5, np.sqrt(3.0) / 2.0]], rtol=0,
                               atol=2 * np.finfo(float).eps)
    assert np.isnan(special[2:]).all()


def _eigen33_of(m: np.ndarray) -> tuple[float, float, float, float]:
    """``eigen33`` of ``m`` through the package's cached array form."""
    vec = np.empty(3)
    lam = smallest_eigenpair(np.ascontiguousarray(m, dtype=np.float64), vec)
    return lam, vec[0], vec[1], vec[2]


@nb.njit(cache=False)
def _trigonometric_root(m: np.ndarray) -> float:
    """The smallest root as PCL's computeRoots writes it, with atan2, cos and sin."""
    scale, _, _, _, _, _, _, c2_3, rho, sqrt_q, half_b, quadratic = eigen33_cubic(
        m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2])
    if quadratic:
        return 0.0
    t = np.arctan2(sqrt_q, half_b) / 3.0
    r0 = min(c2_3 + 2.0 * rho * np.cos(t), c2_3 - rho * (np.cos(t) + np.sqrt(3.0) * np.sin(t)),
             c2_3 - rho * (np.cos(t) - np.sqrt(3.0) * np.sin(t)))
    return scale * max(r0, 0.0)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=9, max_size=9), st.floats(-6.0, 6.0),
       st.lists(st.floats(0.0, 1.0), min_size=2, max_size=2))
def test_eigen33_matches_numpy(entries: list[float], log_scale: float, spread: list[float]) -> None:
    """Smallest eigenvalue and (where it is well separated) its eigenvector of a symmetric positive
    semi-definite matrix (largest eigenvalue 10^log_scale). The eigenvalue equals PCL's trigonometric closed form
    to 1e-13 of the largest, and numpy's eigh to what that closed form gives: 1e-5 of the largest in general
    (near a triple root its error grows to eps^(1/3), with trigonometry as without),
    1e-9 where the two least are apart; zero, as PCL gives it, where the scaled determinant is below FLT_EPSILON."""
    q, _ = np.linalg.qr(np.array(entries).reshape(3, 3) + 1e-3 * np.eye(3))
    lam = np.sort(np.array(spread + [1.0])) * 10.0**log_scale
    m = (q * lam) @ q.T
    m = (m + m.T) / 2.0
    w, e = np.linalg.eigh(m)
    got = _eigen33_of(m)
    assert abs(got[0] - _trigonometric_root(m)) <= 1e-13 * w[2]
    if abs(np.linalg.det(m / np.abs(m).max())) < np.finfo(np.float32).eps:
        assert got[0] == 0.0  # PCL's computeRoots2: a determinant below FLT_EPSILON makes one root zero
        return
    assert abs(got[0] - w[0]) <= 1e-5 * w[2]
    if w[1] - w[0] > 1e-3 * w[2]:
        assert abs(got[0] - w[0]) <= 1e-9 * w[2]
        assert abs(abs(np.dot(got[1:], e[:, 0])) - 1.0) <= 1e-6
