"""segment_normals against its definition: brute-force k nearest (ties to the lower index) + numpy PCA."""

import numpy as np
import pytest

from perception.segment_normals import segment_normals


def _brute(points, labels, k):
    """k least (squared distance, index) pairs within each point's segment, -1 padded."""
    out = np.full((points.shape[0], k), -1, np.int64)
    for s in np.unique(labels[labels >= 0]):
        same = np.flatnonzero(labels == s)
        for i in same:
            d = ((points[same] - points[i]) ** 2).sum(axis=1)
            nb = same[np.lexsort((same, d))][:k]
            out[i, :nb.size] = nb
    return out


def _check(points, labels, k, cell) -> int:
    """Assert neighbours and normals against the definition; the number of well-defined normals compared."""
    nb = np.zeros((len(points), k), np.int64)
    normals = segment_normals(points, labels, k, cell, nb)
    np.testing.assert_array_equal(nb, _brute(points, labels, k))
    np.testing.assert_array_equal(normals, segment_normals(points, labels, k, cell))
    compared = 0
    for i in range(len(points)):
        n = nb[i][nb[i] >= 0]
        if n.size < 3:
            assert np.all(normals[i] == 0.0)
            continue
        diff = points[n] - points[i]
        cov = diff.T @ diff / n.size - np.outer(diff.mean(0), diff.mean(0))
        w, v = np.linalg.eigh(cov)
        assert abs(np.linalg.norm(normals[i]) - 1.0) < 1e-12 and normals[i] @ points[i] <= 0.0
        if w[1] - w[0] > 1e-9 * max(w[2], 1e-30):  # a well-defined normal: LAPACK's, up to sign
            assert abs(abs(normals[i] @ v[:, 0]) - 1.0) < 1e-9
            compared += 1
    return compared


def _clouds():
    rng = np.random.default_rng(7)
    lat = np.stack(np.meshgrid(*[np.arange(7)] * 3, indexing="ij"), -1).reshape(-1, 3) * 0.02
    dup = np.round(rng.uniform(-1, 1, (1500, 3)) * 5) / 5 * 0.1  # many duplicates, points on cell boundaries
    plane = np.c_[rng.uniform(-0.2, 0.2, (400, 2)), np.full(400, 2.0)]
    line = np.outer(rng.uniform(-0.3, 0.3, 60), [1.0, 2.0, 3.0]) + [0.0, 0.0, 1.0]
    blob = rng.normal([0.3, 0.0, 2.5], [0.1, 0.1, 0.01], (500, 3))
    tiny = [[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.1, 0.1, 1.0]]  # a 1-point and a 2-point segment
    pts = np.r_[lat + [0, 0, 1], dup, plane, line, blob, tiny]
    lab = np.r_[np.zeros(len(lat)), rng.integers(10, 12, len(dup)), np.full(len(plane), 2), np.full(len(line), 3),
                rng.integers(4, 7, len(blob)), [8], [9, 9]].astype(np.int64)
    lab[::13] = -1
    return pts, lab


@pytest.mark.parametrize("cell", [0.0, 0.005, 0.01, 0.02, 0.05, 1.0])
@pytest.mark.parametrize("k", [1, 3, 12, 20])
def test_neighbours_and_normals_match_the_brute_force_definition(k, cell):
    pts, lab = _clouds()
    compared = _check(pts, lab, k, cell)
    assert compared == 0 if k < 3 else compared > 1500  # k = 1: no normal (fewer than 3 neighbours)


@pytest.mark.parametrize("cell", [0.0, 0.01, 0.05, 3.0])
def test_lattice_ties_a_noisy_patch_and_outliers(cell):
    rng = np.random.default_rng(4)
    lattice = np.stack(np.meshgrid(np.arange(12), np.arange(10), indexing="ij"), -1).reshape(-1, 2) * 0.01
    pts = np.r_[np.c_[lattice, np.full(len(lattice), 2.0)],  # exact ties everywhere
                rng.normal([0.3, 0.0, 2.5], [0.1, 0.1, 0.01], (300, 3)),  # a noisy patch
                [[0.3, 0.0, 2.5], [0.3, 0.0, 2.5], [2.0, 1.0, 3.0]],  # a duplicate and a far outlier
                rng.uniform(-1, 1, (5, 3)) + [0, 0, 3], [[0.0, 0.0, 1.0], [0.0, 0.1, 1.0]]]
    labels = np.r_[np.zeros(len(lattice), np.int64), np.full(303, 2), np.full(5, 5), [7, 7]]
    labels[::17] = -1
    assert _check(pts, labels, 1, cell) == 0
    for k in (6, 20):
        assert _check(pts, labels, k, cell) > 300


def test_empty_and_unlabelled_input():
    assert segment_normals(np.zeros((0, 3)), np.zeros(0, np.int64), 12).shape == (0, 3)
    out = segment_normals(np.ones((4, 3)), np.full(4, -1), 3)
    assert np.all(out == 0.0)


def test_non_finite_points_of_a_segment_are_refused_and_ignored_when_unlabelled():
    pts = np.random.default_rng(0).uniform(-1, 1, (50, 3))
    pts[5] = np.nan
    lab = np.zeros(50, np.int64)
    with pytest.raises(ValueError, match="finite"):
        segment_normals(pts, lab, 8, 0.1)
    lab[5] = -1
    assert _check(pts, lab, 8, 0.1) > 40
