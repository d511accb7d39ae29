"""Verdoja et al. merging: stopping rule, lambda modes, convexity, graph bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from perception.segmentation.colour import LAB_RANGE, ciede2000, rgb_to_lab
from perception.segmentation.merging import RegionMerger
from perception.segmentation.synthetic import two_boxes_scene
from perception.segmentation.vccs import supervoxel_clustering


@pytest.fixture(scope="module")
def sv():
    pts, cols, gt = two_boxes_scene(np.random.default_rng(0))
    r = supervoxel_clustering(pts, cols.astype(np.float32), 0.015, 0.1, 0.2, 0.4, 1.0)
    return r, gt


def _merge(r, **kw):
    m = RegionMerger(**kw)
    return m.merge(r.voxel_labels, r.grid.xyz, r.grid.rgb, r.centroid_xyz, r.centroid_normal, r.adjacency)


def _components(r) -> int:
    k = len(r.pcl_labels)
    a = r.adjacency
    g = coo_matrix((np.ones(len(a)), (a[:, 0], a[:, 1])), shape=(k, k))
    return connected_components(g, directed=False)[0]


def test_threshold_zero_merges_nothing(sv) -> None:
    r, _ = sv
    res = _merge(r, threshold=0.0)
    assert res.n_merges == 0 and res.n_regions == len(r.pcl_labels)


@pytest.mark.parametrize("mode", [dict(adapt_lambda=True), dict(adapt_lambda=False, lambda_=0.3),
                                  dict(adapt_lambda=False, equalization=True)])
def test_huge_threshold_leaves_one_region_per_component(sv, mode) -> None:
    r, _ = sv
    res = _merge(r, threshold=1e9, **mode)
    assert res.n_regions == _components(r)


def test_merging_reduces_count_and_keeps_boxes_apart(sv) -> None:
    r, gt = sv
    res = _merge(r, threshold=0.2)
    assert 0 < res.n_regions < len(r.pcl_labels)
    assert np.all(res.merge_weights < 0.2)
    region = np.where(r.point_labels >= 0, res.region_of[np.maximum(r.point_labels, 0)], -1)
    major = []
    for g in (0, 1, 2):
        v, c = np.unique(region[(gt == g) & (region >= 0)], return_counts=True)
        major.append(v[c.argmax()])
        assert c.max() >= 0.9 * (gt == g).sum()  # a few edge voxels go to the plane's supervoxels
        assert np.mean(gt[region == v[c.argmax()]] == g) >= 0.9
    assert len(set(major)) == 3


def _geometric(n1, n2, c1, c2) -> np.ndarray:
    c = (c1 - c2) / np.linalg.norm(c1 - c2, axis=1, keepdims=True)
    cross = np.linalg.norm(np.cross(n1, n2), axis=1)
    return (cross + np.abs(np.sum(n1 * c, 1)) + np.abs(np.sum(n2 * c, 1))) / 3


def _final_edges(r, res) -> np.ndarray:
    a = res.region_of[r.adjacency]
    a = a[a[:, 0] != a[:, 1]]
    return np.unique(np.sort(a, axis=1), axis=0)


@pytest.mark.parametrize("rgb", [False, True])
def test_adaptive_lambda_and_stopping_rule(sv, rgb: bool) -> None:
    r, _ = sv
    res = _merge(r, threshold=0.15, rgb_color_space=rgb)
    # lambda = mean(d_g) / (mean(d_c) + mean(d_g)) over the initial edges, recomputed here
    k = len(r.pcl_labels)
    ok = r.voxel_labels >= 0
    mean_rgb = np.stack([np.bincount(r.voxel_labels[ok], np.floor(r.grid.rgb[ok, a]), minlength=k)
                         for a in range(3)], 1) / np.bincount(r.voxel_labels[ok], minlength=k)[:, None]
    i, j = r.adjacency[:, 0], r.adjacency[:, 1]
    if rgb:
        dc = np.linalg.norm(mean_rgb[i] - mean_rgb[j], axis=1) / 441.672943
    else:
        dc = ciede2000(rgb_to_lab(mean_rgb[i]), rgb_to_lab(mean_rgb[j])) / LAB_RANGE
    dg = _geometric(r.centroid_normal[i], r.centroid_normal[j], r.centroid_xyz[i], r.centroid_xyz[j])
    lam = dg.mean() / (dc.mean() + dg.mean())
    assert res.lambda_used == pytest.approx(lam, rel=1e-9)
    # no remaining adjacent pair is cheaper than the threshold
    e = _final_edges(r, res)
    if rgb:
        dc2 = np.linalg.norm(res.region_rgb[e[:, 0]] - res.region_rgb[e[:, 1]], axis=1) / 441.672943
    else:
        dc2 = ciede2000(rgb_to_lab(res.region_rgb[e[:, 0]]), rgb_to_lab(res.region_rgb[e[:, 1]])) / LAB_RANGE
    dg2 = _geometric(res.region_normal[e[:, 0]], res.region_normal[e[:, 1]], res.region_centroid[e[:, 0]],
                     res.region_centroid[e[:, 1]])
    w = lam * dc2 + (1 - lam) * dg2
    assert np.all(np.nan_to_num(w, nan=np.inf) >= 0.15 - 1e-12)


def test_manual_lambda_extremes(sv) -> None:
    r, gt = sv
    colour_only = _merge(r, threshold=0.05, adapt_lambda=False, lambda_=1.0)
    geometry_only = _merge(r, threshold=0.05, adapt_lambda=False, lambda_=0.0)
    assert colour_only.lambda_used == 1.0 and geometry_only.lambda_used == 0.0
    # by colour alone the flat grey plane and the coloured boxes stay apart, by geometry the box sides split
    assert colour_only.n_regions <= 3 * _components(r) + 3
    assert geometry_only.n_regions > colour_only.n_regions


def test_equalization_weights_are_cdf_halves(sv) -> None:
    r, _ = sv
    res = _merge(r, threshold=1.0001, adapt_lambda=False, equalization=True)
    assert res.lambda_used is None
    assert np.all((res.merge_weights >= 0) & (res.merge_weights <= 1.0))


def _two_patches(convex: bool):
    """Two tilted square patches meeting at x = 0 (a roof if convex, a valley otherwise), camera above."""
    s = np.linspace(0.0, 0.2, 11)
    a, b = np.meshgrid(s, s)
    a, b = a.ravel(), b.ravel()
    h = 0.05 * (1 if convex else -1)
    left = np.stack([-a, b, 1.0 + h * (a / 0.2)], 1)  # z grows away from the camera at the origin
    right = np.stack([a, b, 1.0 + h * (a / 0.2)], 1)
    xyz = np.concatenate([left, right])
    labels = np.repeat([0, 1], len(a))
    t = np.array([-h / 0.2, 0.0, -1.0])
    n_left = t / np.linalg.norm(t)
    n_right = n_left * [-1, 1, 1]
    cen = np.stack([left.mean(0), right.mean(0)])
    return labels, xyz, np.full_like(xyz, 128.0), cen, np.stack([n_left, n_right]), np.array([[0, 1]])


def test_convexity_halves_geometric_distance_for_convex_pairs() -> None:
    for convex in (True, False):
        args = _two_patches(convex)
        plain = RegionMerger(threshold=10, adapt_lambda=False, lambda_=0.0)
        halved = RegionMerger(threshold=10, adapt_lambda=False, lambda_=0.0, convexity_criterion=True)
        w_plain = plain.merge(*args).merge_weights[0]
        w_cvx = halved.merge(*args).merge_weights[0]
        assert w_plain > 0
        assert w_cvx == pytest.approx(w_plain * (0.5 if convex else 1.0))


def test_convexity_tolerance_counts_nearly_parallel_normals_as_convex() -> None:
    """A valley's geometric distance is halved once the angle of its normals lies within the tolerance (as LCCP's
    concavity tolerance), not before; tolerance 0 is the strict test; a roof is halved either way."""
    kw = dict(threshold=10, adapt_lambda=False, lambda_=0.0, convexity_criterion=True)
    valley = _two_patches(False)
    n = valley[4]
    angle = float(np.degrees(np.arccos(np.clip(n[0] @ n[1], -1.0, 1.0))))  # 28.1 deg
    strict = RegionMerger(**kw).merge(*valley).merge_weights[0]
    assert RegionMerger(**kw, convexity_tolerance=angle - 1).merge(*valley).merge_weights[0] == strict
    wide = RegionMerger(**kw, convexity_tolerance=angle + 1).merge(*valley).merge_weights[0]
    assert wide == pytest.approx(0.5 * strict)
    roof = _two_patches(True)
    assert (RegionMerger(**kw, convexity_tolerance=angle + 1).merge(*roof).merge_weights[0]
            == RegionMerger(**kw).merge(*roof).merge_weights[0])
    plain = dict(kw, convexity_criterion=False)  # the tolerance only widens the convexity criterion
    assert (RegionMerger(**plain, convexity_tolerance=angle + 1).merge(*valley).merge_weights[0]
            == RegionMerger(**plain).merge(*valley).merge_weights[0])


def test_nan_normals_never_merge() -> None:
    labels, xyz, rgb, cen, nrm, adj = _two_patches(True)
    nrm[0] = np.nan
    res = RegionMerger(threshold=1e9).merge(labels, xyz, rgb, cen, nrm, adj)
    assert res.n_regions == 2


def _coplanar_patches(tilt: float):
    """Two side-by-side patches of the plane z = 1 (camera at the origin) given normals tilted by ``tilt``
    rad about x, as summed voxel normals lean under depth noise; one 2-voxel supervoxel beside them."""
    s = np.linspace(0.0, 0.2, 11)
    a, b = (g.ravel() for g in np.meshgrid(s, s))
    xyz = np.concatenate([np.stack([-0.01 - a, b, np.ones_like(a)], 1), np.stack([0.01 + a, b, np.ones_like(a)], 1),
                          [[0.5, 0.0, 1.0], [0.51, 0.0, 1.0]]])
    labels = np.repeat([0, 1, 2], [a.size, a.size, 2])
    cen = np.stack([xyz[labels == r].mean(0) for r in range(3)])
    nrm = np.array([[0.0, np.sin(tilt), -np.cos(tilt)], [0.0, -np.sin(tilt), -np.cos(tilt)], [0.0, 0.6, -0.8]])
    return labels, xyz, np.full_like(xyz, 128.0), cen, nrm, np.array([[0, 1], [1, 2]])


def test_pca_supervoxel_normals_remove_a_normal_bias() -> None:
    args = _coplanar_patches(0.3)
    kw = dict(threshold=10, adapt_lambda=False, lambda_=0.0)
    given = RegionMerger(**kw).merge(*args)
    pca = RegionMerger(supervoxel_normals="pca", **kw).merge(*args)
    assert given.merge_weights[0] == pytest.approx(np.sin(0.6) / 3)  # |n1 x n2| / 3, both normals in-plane
    assert pca.merge_weights[0] == pytest.approx(0.0, abs=1e-9)  # both get the plane's normal (0, 0, -1)
    # the 2-voxel supervoxel has no PCA normal and keeps the given one; it is then merged last
    c01 = args[1][args[0] < 2].mean(0, keepdims=True)
    w_last = _geometric(np.array([[0.0, 0.0, -1.0]]), args[4][2:], c01, args[3][2:])[0]
    assert pca.merge_weights[1] == pytest.approx(w_last) and w_last > 0.2


def test_empty_graph() -> None:
    res = RegionMerger().merge(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)),
                               np.zeros((0, 3)), np.zeros((0, 2), np.int64))
    assert res.n_regions == 0 and res.region_of.shape == (0,)


@pytest.mark.parametrize("kw,name", [(dict(threshold=-1), "threshold"), (dict(lambda_=2.0), "lambda_"),
                                     (dict(adapt_lambda=True, equalization=True), "adapt_lambda"),
                                     (dict(supervoxel_normals="sum"), "supervoxel_normals"),
                                     (dict(convexity_tolerance=90.0), "convexity_tolerance"),
                                     (dict(convexity_tolerance=-1.0), "convexity_tolerance")])
def test_merger_validation(kw, name) -> None:
    with pytest.raises(ValueError, match=name):
        RegionMerger(**kw)
