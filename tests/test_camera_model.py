"""Camera model: K scaling, OpenGL matrices against hand math and PyBullet, depth linearisation."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from lt_env.config import D435_HEIGHT, D435_K, D435_WIDTH
from lt_env.sensors.camera_model import (
    RENDERER_SAMPLE_OFFSETS,
    T_LINK_OPTICAL,
    backproject,
    linearize_depth,
    pixel_rays,
    project,
    projection_matrix,
    projection_matrix_array,
    scale_intrinsics,
    view_matrix,
    view_matrix_array,
)

K = np.array(D435_K)
BASE = (D435_WIDTH, D435_HEIGHT)


def _pose(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    R = np.array(p.getMatrixFromQuaternion((q / np.linalg.norm(q)).tolist())).reshape(3, 3)
    return _pose(R, rng.uniform(-3, 3, size=3))


def test_scale_intrinsics_thesis_values_and_pixel_centre_convention():
    same = scale_intrinsics(K, BASE, BASE)
    np.testing.assert_array_equal(same, K)
    half = scale_intrinsics(K, BASE, (320, 240))
    assert half[0, 0] == pytest.approx(615.256103515625 / 2)
    assert half[1, 1] == pytest.approx(615.34765625 / 2)
    assert half[0, 2] == pytest.approx((322.1002502441406 + 0.5) / 2 - 0.5)
    assert half[1, 2] == pytest.approx((249.78524780273438 + 0.5) / 2 - 0.5)
    # A centred principal point stays centred at any size.
    Kc = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    small = scale_intrinsics(Kc, BASE, (128, 96))
    assert small[0, 2] == pytest.approx(63.5) and small[1, 2] == pytest.approx(47.5)
    # Continuous image coordinates: a ray hits u' + 0.5 = (u + 0.5) * s; round trip is exact.
    K2 = scale_intrinsics(K, BASE, (200, 150))
    ray = np.array([0.3, -0.2, 1.0])
    u, v = (K @ ray)[:2]
    u2, v2 = (K2 @ ray)[:2]
    assert u2 + 0.5 == pytest.approx((u + 0.5) * 200 / 640)
    assert v2 + 0.5 == pytest.approx((v + 0.5) * 150 / 480)
    np.testing.assert_allclose(scale_intrinsics(K2, (200, 150), BASE), K, rtol=1e-12)


@pytest.mark.parametrize(
    "args",
    [
        (np.eye(2), BASE, BASE),
        ([[-1, 0, 1], [0, 1, 1], [0, 0, 1]], BASE, BASE),
        (K, (0, 480), BASE),
        (K, BASE, (640.5, 480)),
        (K, BASE, (640,)),
    ],
)
def test_scale_intrinsics_rejects_bad_input(args):
    with pytest.raises(ValueError):
        scale_intrinsics(*args)


@pytest.mark.parametrize("renderer", sorted(RENDERER_SAMPLE_OFFSETS))
@pytest.mark.parametrize("size", [(640, 480), (160, 120), (97, 61)])
def test_projection_maps_points_where_K_does(renderer, size):
    """Clip -> NDC -> window coordinates, minus the renderer's sample offset, equals K's projection."""
    w, h = size
    Ks = scale_intrinsics(K, BASE, size)
    near, far = 0.05, 30.0
    rng = np.random.default_rng(1)
    T_world_optical = _random_pose(rng)
    pts_opt = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-2, 2, 50), rng.uniform(0.3, 25, 50)])
    pts_world = pts_opt @ T_world_optical[:3, :3].T + T_world_optical[:3, 3]
    P = np.array(projection_matrix(Ks, w, h, near, far, renderer)).reshape(4, 4).T  # column-major
    V = np.array(view_matrix(T_world_optical)).reshape(4, 4).T
    np.testing.assert_allclose(P, projection_matrix_array(Ks, w, h, near, far, renderer))
    clip = (P @ V @ np.column_stack([pts_world, np.ones(50)]).T).T
    ndc = clip[:, :3] / clip[:, 3:]
    ox, oy = RENDERER_SAMPLE_OFFSETS[renderer]
    u = (ndc[:, 0] + 1) / 2 * w - ox
    v = (1 - ndc[:, 1]) / 2 * h - oy
    expect = project(Ks, np.linalg.inv(T_world_optical), pts_world)
    np.testing.assert_allclose(np.column_stack([u, v]), expect, atol=1e-7)
    # Depth: NDC z in [-1, 1] linearises back to z along the optical axis.
    zbuf = (ndc[:, 2] + 1) / 2
    np.testing.assert_allclose(linearize_depth(zbuf, near, far), pts_opt[:, 2], rtol=1e-6)


def test_projection_equals_pybullet_fov_matrix_for_centred_principal_point():
    w, h, fov = 640, 480, 50.0
    f = h / 2 / math.tan(math.radians(fov) / 2)
    Kc = np.array([[f, 0, w / 2 - 0.5], [0, f, h / 2 - 0.5], [0, 0, 1]])
    ours = projection_matrix(Kc, w, h, 0.1, 20.0, "egl")
    ref = p.computeProjectionMatrixFOV(fov, w / h, 0.1, 20.0)
    np.testing.assert_allclose(ours, ref, atol=1e-6)


def test_off_centre_principal_point_shifts_the_projection():
    P = projection_matrix_array(K, 640, 480, 0.05, 30.0, "egl")
    assert P[0, 2] == pytest.approx(1 - 2 * (322.1002502441406 + 0.5) / 640)
    assert P[1, 2] == pytest.approx(2 * (249.78524780273438 + 0.5) / 480 - 1)
    assert P[0, 0] == pytest.approx(2 * 615.256103515625 / 640)
    assert P[1, 1] == pytest.approx(2 * 615.34765625 / 480)


def test_view_matrix_equals_pybullet_look_at():
    eye, target, up = np.array([1.0, -2.0, 1.5]), np.array([4.0, 1.0, 0.5]), np.array([0.0, 0.0, 1.0])
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # down in the image
    T = _pose(np.column_stack([x, y, z]), eye)
    ref = p.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist())
    np.testing.assert_allclose(view_matrix(T), ref, atol=1e-6)
    V = view_matrix_array(T)
    # The optical z axis maps to the OpenGL eye's -z (camera looks down -z).
    np.testing.assert_allclose(V @ np.append(eye + z, 1), [0, 0, -1, 1], atol=1e-12)


def test_view_matrix_rejects_non_rigid_pose():
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(ValueError, match="T_world_optical"):
        view_matrix(T)
    with pytest.raises(ValueError, match="T_world_optical"):
        view_matrix(np.eye(3))
    bad = {"nan": (0, 3, np.nan), "inf": (1, 3, np.inf), "skew": (0, 1, 0.01), "last row": (3, 0, 0.1)}
    for name, (i, j, value) in bad.items():
        T = np.eye(4)
        T[i, j] = value
        with pytest.raises(ValueError, match="T_world_optical"):
            view_matrix(T)
            pytest.fail(f"a pose with {name} passed")
    with pytest.raises(ValueError, match="orthonormal"):
        view_matrix(np.diag([1.0, 1.0, -1.0, 1.0]))  # a reflection
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, (1.0, -2.0, 0.5)
    assert np.all(np.isfinite(view_matrix(T)))


def test_link_to_optical_axes():
    # Optical z is the link's x (forward), optical x its -y (right), optical y its -z (down).
    np.testing.assert_array_equal(T_LINK_OPTICAL[:3, 2], [1, 0, 0])
    np.testing.assert_array_equal(T_LINK_OPTICAL[:3, 0], [0, -1, 0])
    np.testing.assert_array_equal(T_LINK_OPTICAL[:3, 1], [0, 0, -1])


def test_linearize_depth_hand_values_and_far_precision():
    near, far = 0.05, 30.0
    z = np.array([0.05, 0.2, 1.0, 10.0, 29.0, 30.0])
    d = (far / (far - near)) * (1.0 - near / z)  # the OpenGL depth of z, in [0, 1]
    out = linearize_depth(d.astype(np.float32), near, far)
    assert out.dtype == np.float32
    # float32 input limits accuracy to ~z^2/near * 6e-8 (0.1 mm at 10 m); the formula must not add more.
    tol = 6e-8 * z**2 / near + 1.2e-7 * z
    assert np.all(np.abs(out - z) <= tol), np.abs(out - z) / tol
    # Computed in float32 the same buffer loses centimetres at 29 m; ours stays at float32 rounding.
    d32 = d.astype(np.float32)
    naive = np.float32(far * near) / (np.float32(far) - np.float32(far - near) * d32)
    exact = (far * near) / (far - (far - near) * d32.astype(np.float64))
    assert abs(float(out[4]) - exact[4]) <= 1e-6 * exact[4]
    assert abs(float(naive[4]) - exact[4]) > abs(float(out[4]) - exact[4])
    with pytest.raises(ValueError, match="near"):
        linearize_depth(d, 1.0, 0.5)


def test_project_backproject_round_trip_and_behind_camera():
    rng = np.random.default_rng(3)
    T_wo = _random_pose(rng)
    T_ow = np.linalg.inv(T_wo)
    h, w = 48, 64
    Ks = scale_intrinsics(K, BASE, (w, h))
    depth = rng.uniform(0.5, 8.0, size=(h, w))
    pts_opt = backproject(Ks, depth)
    np.testing.assert_allclose(pts_opt[..., 2], depth)
    pts_world = pts_opt.reshape(-1, 3) @ T_wo[:3, :3].T + T_wo[:3, 3]
    uv = project(Ks, T_ow, pts_world).reshape(h, w, 2)
    vv, uu = np.mgrid[0:h, 0:w]
    np.testing.assert_allclose(uv[..., 0], uu, atol=1e-8)
    np.testing.assert_allclose(uv[..., 1], vv, atol=1e-8)
    # Principal point: the optical axis lands on (cx, cy); a point behind the camera is NaN.
    uv = project(Ks, np.eye(4), np.array([[0.0, 0.0, 2.0], [0.1, 0.1, -1.0]]))
    np.testing.assert_allclose(uv[0], [Ks[0, 2], Ks[1, 2]])
    assert np.all(np.isnan(uv[1]))
    np.testing.assert_allclose(pixel_rays(Ks, Ks[0, 2], Ks[1, 2]), [0, 0, 1])
    with pytest.raises(ValueError, match="points_world"):
        project(Ks, np.eye(4), np.zeros((3, 2)))


def test_render_kernel_equals_linearize_depth():
    """The camera's compiled per-frame kernel computes exactly :func:`linearize_depth` plus the range check."""
    from lt_env.sensors.kernels import linearize_depth_into

    near, far, zmin, zmax = 0.05, 30.0, 0.2, 10.0
    zbuf = np.random.default_rng(3).uniform(0.0, 1.0, (48, 64)).astype(np.float32)
    ref = linearize_depth(zbuf, near, far)
    z64 = (far * near) / (far - (far - near) * zbuf.astype(np.float64))
    ref[(z64 < zmin) | (z64 > zmax)] = 0.0
    out = np.empty((48, 64), np.float32)
    linearize_depth_into(zbuf.reshape(-1), far * near, far - near, far, zmin, zmax, out)
    np.testing.assert_array_equal(out, ref)


def test_id_lookup_kernel_equals_its_numpy_formulation():
    """The compiled seg -> object id lookup reads the table as the numpy gather does, edge cases included."""
    from lt_env.sensors.kernels import lookup_ids

    rng = np.random.default_rng(4)
    rows, cols = 9, 5
    lut = rng.integers(-1, 50, rows * cols).astype(np.int64)
    lut[(rows - 1) * cols:] = -1
    lut[cols - 1::cols] = -1
    body = rng.integers(0, rows + 3, (40, 60))  # some past the last row
    link1 = rng.integers(0, cols + 2, (40, 60))  # some past the last column
    seg = (body | (link1 << 24)).astype(np.int32)
    seg[rng.random(seg.shape) < 0.2] = -1  # background
    ref = lut[np.minimum(seg & 0xFFFFFF, rows - 1) * cols + np.clip(seg >> 24, 0, cols - 1)]
    np.testing.assert_array_equal(lookup_ids(seg, lut, rows, cols), ref)
