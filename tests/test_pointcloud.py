"""Tests of perception.pointcloud: back-projection, voxel grid, cutoff, normals, Open3D conversion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from perception.pointcloud import (
    PointCloud,
    distance_cutoff,
    estimate_normals,
    from_open3d,
    from_rgbd,
    to_open3d,
    voxel_grid,
)

K = np.array([[615.256103515625, 0, 322.1002502441406], [0, 615.34765625, 249.78524780273438], [0, 0, 1]])


def _frame(rng: np.random.Generator, h: int = 480, w: int = 640) -> tuple[np.ndarray, np.ndarray]:
    depth = rng.uniform(0.3, 8.0, (h, w)).astype(np.float32)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    return rgb, depth


def _cloud(pts: np.ndarray, cols: np.ndarray | None = None) -> PointCloud:
    n = pts.shape[0]
    cols = np.zeros((n, 3), np.uint8) if cols is None else cols
    return PointCloud(pts, cols, np.zeros((n, 2), np.int32))


def test_pixel_centre_convention_and_pose():
    depth = np.zeros((480, 640), np.float32)
    depth[249, 322] = 2.0  # the pixel nearest the principal point
    depth[10, 600] = 3.0
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[10, 600] = (1, 2, 3)
    c = from_rgbd(rgb, depth, K)
    assert len(c) == 2
    # row-major order: (600, 10) comes first
    np.testing.assert_array_equal(c.pixels, [[600, 10], [322, 249]])
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    np.testing.assert_allclose(c.points[0], [(600 - cx) * 3 / fx, (10 - cy) * 3 / fy, 3.0])
    np.testing.assert_allclose(c.points[1], [(322 - cx) * 2 / fx, (249 - cy) * 2 / fy, 2.0])
    np.testing.assert_array_equal(c.colors[0], [1, 2, 3])
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [1.0, 2.0, 3.0]
    cw = from_rgbd(rgb, depth, K, T)
    np.testing.assert_allclose(cw.points, c.points @ T[:3, :3].T + T[:3, 3])


def test_invalid_depth_dropped():
    depth = np.array([[0.0, np.nan, np.inf, -1.0], [0.1, 0.5, 9.0, 11.0]], np.float32)
    rgb = np.zeros((2, 4, 3), np.uint8)
    c = from_rgbd(rgb, depth, K, min_depth=0.2, max_depth=10.0)
    np.testing.assert_array_equal(c.pixels, [[1, 1], [2, 1]])
    assert np.all(np.isfinite(c.points))
    assert len(from_rgbd(rgb, np.zeros((2, 4)), K)) == 0
    assert len(from_rgbd(rgb, np.full((2, 4), np.nan), K)) == 0
    c_inf = from_rgbd(rgb, depth, K)  # default range keeps all finite positive depths
    assert len(c_inf) == 4 and np.all(np.isfinite(c_inf.points))


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"rgb": np.zeros((4, 4, 3), np.float32)}, "rgb"),
        ({"rgb": np.zeros((4, 5, 3), np.uint8)}, "rgb"),
        ({"depth": np.zeros((4, 4, 1))}, "depth"),
        ({"K": np.eye(2)}, "K"),
        ({"K": np.diag([0.0, 1.0, 1.0])}, "K"),
        ({"K": np.full((3, 3), np.nan)}, "K"),
        ({"pose": np.zeros((4, 4))}, "pose"),
        ({"pose": np.eye(3)}, "pose"),
        ({"min_depth": 2.0, "max_depth": 1.0}, "max_depth"),
    ],
)
def test_bad_inputs_name_the_argument(kwargs, word):
    args = {"rgb": np.zeros((4, 4, 3), np.uint8), "depth": np.ones((4, 4)), "K": K, "pose": None}
    args.update(kwargs)
    with pytest.raises(ValueError, match=word):
        from_rgbd(args["rgb"], args["depth"], args["K"], args["pose"], **{k: v for k, v in kwargs.items()
                                                                         if k in ("min_depth", "max_depth")})


def test_frame_to_cloud_keeps_every_valid_pixel():
    # Speed is measured by scripts/bench_perception.py, not here.
    rgb, depth = _frame(np.random.default_rng(0))
    depth[::7, ::3] = 0
    c = from_rgbd(rgb, depth, K, min_depth=0.2, max_depth=10.0)
    assert len(c) == np.count_nonzero(depth)


def test_voxel_grid_centroids_and_colours():
    pts = np.array([[0.01, 0.01, 0.01], [0.03, 0.02, 0.04], [0.11, 0.0, 0.0], [-0.01, 0.0, 0.0]])
    cols = np.array([[0, 0, 0], [10, 20, 31], [5, 5, 5], [255, 255, 255]], np.uint8)
    c = PointCloud(pts, cols, np.array([[0, 0], [1, 0], [2, 0], [3, 0]], np.int32))
    v = voxel_grid(c, 0.05)
    assert len(v) == 3
    # output sorted by voxel index (x fastest): voxel x=-1, x=0, x=2
    np.testing.assert_allclose(v.points, [[-0.01, 0, 0], [0.02, 0.015, 0.025], [0.11, 0, 0]])
    np.testing.assert_array_equal(v.colors, [[255, 255, 255], [5, 10, 15], [5, 5, 5]])  # truncated
    np.testing.assert_array_equal(v.pixels, [[3, 0], [0, 0], [2, 0]])


def test_voxel_grid_matches_a_reference_and_handles_edges():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (5000, 3))
    cols = rng.integers(0, 256, (5000, 3), dtype=np.uint8)
    v = voxel_grid(_cloud(pts, cols), 0.1)
    cells: dict[tuple[int, int, int], list[int]] = {}
    for i, p in enumerate(pts):  # PCL's grid: voxel floor(p / leaf), anchored at the origin
        cells.setdefault(tuple(np.floor(p / 0.1).astype(int)), []).append(i)
    keys = sorted(cells, key=lambda c: (c[2], c[1], c[0]))  # PCL order: x fastest
    assert len(v) == len(keys)
    np.testing.assert_allclose(v.points, [pts[cells[c]].mean(axis=0) for c in keys], atol=1e-12)
    np.testing.assert_array_equal(v.colors, [np.floor(cols[cells[c]].mean(axis=0)) for c in keys])
    assert len(voxel_grid(PointCloud.empty(), 0.1)) == 0
    with pytest.raises(ValueError, match="leaf_size"):
        voxel_grid(_cloud(pts), 0.0)
    with pytest.raises(ValueError, match="leaf_size"):
        voxel_grid(_cloud(np.array([[0, 0, 0], [1e9, 1e9, 1e9]])), 1e-9)
    nan = _cloud(np.array([[np.nan, 0, 0], [0.0, 0.0, 0.0]]))
    assert len(voxel_grid(nan, 0.1)) == 1


def test_distance_cutoff():
    c = _cloud(np.array([[0, 0, 1.0], [0, 0, 3.0], [np.nan, 0, 0], [1.0, 1.0, 1.0]]))
    np.testing.assert_allclose(distance_cutoff(c, 2.0).points, [[0, 0, 1.0], [1.0, 1.0, 1.0]])
    assert len(distance_cutoff(c, 2.0, origin=np.array([0, 0, 3.0]))) == 2
    with pytest.raises(ValueError, match="max_distance"):
        distance_cutoff(c, -1.0)


@pytest.mark.parametrize("mode", [{"k": 12}, {"radius": 0.08}])
def test_normals_of_a_plane_face_the_viewpoint(mode):
    rng = np.random.default_rng(2)
    xy = rng.uniform(-0.5, 0.5, (2000, 2))
    n_true = np.array([1.0, 2.0, 3.0]) / np.linalg.norm([1.0, 2.0, 3.0])
    u = np.cross(n_true, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(n_true, u)
    pts = xy[:, :1] * u + xy[:, 1:] * w + np.array([0, 0, 2.0])
    c = estimate_normals(_cloud(pts), viewpoint=np.zeros(3), **mode)
    assert c.normals is not None
    cos = c.normals @ n_true
    assert np.all(np.abs(np.abs(cos) - 1) < 1e-6)
    assert np.all(np.einsum("ni,ni->n", c.normals, -pts) > 0)  # towards the viewpoint


def test_normals_degenerate_and_bad_args():
    c = estimate_normals(_cloud(np.array([[0, 0, 0], [1, 0, 0], [np.nan, 0, 0], [5, 5, 5.0]])), radius=0.1)
    np.testing.assert_array_equal(c.normals, 0.0)  # fewer than 3 neighbours: zero, not NaN
    assert estimate_normals(PointCloud.empty(), k=5).normals.shape == (0, 3)
    for kwargs in ({}, {"k": 5, "radius": 0.1}, {"k": 2}, {"radius": -1.0}):
        with pytest.raises(ValueError, match="radius|k"):
            estimate_normals(c, **kwargs)


def test_open3d_round_trip():
    rng = np.random.default_rng(3)
    c = PointCloud(rng.normal(size=(50, 3)), rng.integers(0, 256, (50, 3), dtype=np.uint8),
                   np.zeros((50, 2), np.int32), rng.normal(size=(50, 3)))
    back = from_open3d(to_open3d(c))
    np.testing.assert_allclose(back.points, c.points)
    np.testing.assert_array_equal(back.colors, c.colors)
    np.testing.assert_allclose(back.normals, c.normals)
    np.testing.assert_array_equal(back.pixels, -1)


def test_pointcloud_validation():
    with pytest.raises(ValueError, match="points"):
        PointCloud(np.zeros((3, 2)), np.zeros((3, 3), np.uint8), np.zeros((3, 2), np.int32))
    with pytest.raises(ValueError, match="colors"):
        PointCloud(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 2), np.int32))
    with pytest.raises(ValueError, match="pixels"):
        PointCloud(np.zeros((3, 3)), np.zeros((3, 3), np.uint8), np.zeros((2, 2), np.int32))


@settings(max_examples=40, deadline=None)
@given(
    depth=hnp.arrays(
        np.float32, (6, 7),
        elements=st.floats(-1, 20, width=32) | st.just(np.float32(np.nan)) | st.just(np.float32(np.inf)),
    ),
    lo=st.floats(0, 2),
)
def test_property_cloud_is_finite_and_in_range(depth, lo):
    rgb = np.zeros((6, 7, 3), np.uint8)
    c = from_rgbd(rgb, depth, K, min_depth=lo, max_depth=10.0)
    assert np.all(np.isfinite(c.points))
    assert np.all((c.points[:, 2] >= lo) & (c.points[:, 2] <= 10.0) & (c.points[:, 2] > 0))
    z = depth[c.pixels[:, 1], c.pixels[:, 0]]
    np.testing.assert_array_equal(c.points[:, 2], z.astype(np.float64))
    v = voxel_grid(c, 0.25)
    assert len(v) <= len(c) and np.all(np.isfinite(v.points))
    n = estimate_normals(c, k=3) if len(c) >= 3 else c
    assert n.normals is None or np.all(np.isfinite(n.normals))
