"""Localizer: planar pose from odometry and registration of depth frames to a voxel map built over sessions."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from perception.localization import Localizer, LocalizerConfig, odometry_delta, planar, planar_of

W, H = 160, 120
K = np.array([[150.0, 0.0, 80.0], [0.0, 150.0, 60.0], [0.0, 0.0, 1.0]])
T_BO = np.array([[0, 0, 1, 0.2], [-1, 0, 0, 0], [0, -1, 0, 1.0], [0, 0, 0, 1]], float)  # looks along base +x


def warehouse_like(seed: int = 0) -> o3d.t.geometry.RaycastingScene:
    """Boxes of random sizes on both sides of a 3 m aisle along +x, and a back wall."""
    rng = np.random.default_rng(seed)
    scene = o3d.t.geometry.RaycastingScene()
    boxes = [((14.0, -3.0, 0.0), (0.3, 6.0, 3.0))]
    for x in np.arange(0.0, 14.0, 0.9):
        for side in (-1, 1):
            w, d, h = rng.uniform(0.3, 0.8, 3)
            boxes.append(((x, side * 1.5 + (0 if side > 0 else -d), rng.uniform(0.0, 1.5)), (w, d, h)))
    for (x, y, z), (w, d, h) in boxes:
        mesh = o3d.geometry.TriangleMesh.create_box(w, d, h).translate((x, y, z))
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


def render(scene, T_map_base: np.ndarray) -> np.ndarray:
    T = T_map_base @ T_BO
    rays = scene.create_rays_pinhole(o3d.core.Tensor(K), o3d.core.Tensor(np.linalg.inv(T)), W, H)
    t = scene.cast_rays(rays)["t_hit"].numpy()
    d = rays.numpy()[..., 3:]
    axis = T[:3, 2]
    z = t * (d @ axis)  # the rays are K^-1 (u, v, 1) turned into the map: t_hit is the depth
    return np.where(np.isfinite(z), z, 0.0).astype(np.float32)


def drive(loc: Localizer, scene, steps: int, odo_scale: float) -> tuple[list[float], list[float]]:
    """Drive along the aisle at 0.1 m a step; odometry reads odo_scale times the motion. Errors (m) per step."""
    truth = np.array([0.5, 0.0, 0.0])
    odom = np.zeros(3)
    loc.start(tuple(truth), odom)
    loc.update(odom, {"top": render(scene, planar(*truth))})
    err_loc, err_odo = [], []
    for _ in range(steps):
        truth = truth + (0.1, 0.0, 0.0)
        odom = odom + (0.1 * odo_scale, 0.0, 0.004)  # and a yaw drift
        T = loc.update(odom, {"top": render(scene, planar(*truth))})
        err_loc.append(float(np.hypot(*(T[:2, 3] - truth[:2]))))
        err_odo.append(float(np.hypot(*((planar(0.5, 0, 0) @ planar(*odom))[:2, 3] - truth[:2]))))
    return err_loc, err_odo


def test_registration_holds_the_pose_where_odometry_drifts():
    scene = warehouse_like()
    loc, odo = drive(Localizer({"top": (K, T_BO)}), scene, 40, odo_scale=1.05)
    assert odo[-1] > 0.2
    assert max(loc) < 0.5 * odo[-1] and np.sqrt(np.mean(np.square(loc))) < 0.1


def test_a_later_session_localises_against_the_earlier_map():
    scene = warehouse_like()
    loc = Localizer({"top": (K, T_BO)})
    drive(loc, scene, 40, odo_scale=1.0)
    err, odo = drive(loc, scene, 40, odo_scale=0.93)
    # the map carries session 0's error (the robot's first visit); the estimate drifts on it at half odometry's rate
    assert odo[-1] > 0.2 and err[-1] < 0.6 * odo[-1]
    assert np.sqrt(np.mean(np.square(err))) < np.sqrt(np.mean(np.square(odo)))


def corridor() -> o3d.t.geometry.RaycastingScene:
    """Two 2 m high walls along +x, 3.2 m apart: a uniform aisle."""
    scene = o3d.t.geometry.RaycastingScene()
    for y in (1.5, -1.7):
        mesh = o3d.geometry.TriangleMesh.create_box(20.0, 0.2, 2.0).translate((0.0, y, 0.0))
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


def drive_yaw(loc: Localizer, scene, steps: int, yaw_drift: float) -> list[float]:
    """Drive along +x at 0.1 m a step with odometry whose yaw gains yaw_drift a step; |yaw error| per step."""
    truth, odom = np.array([0.5, 0.0, 0.0]), np.zeros(3)
    loc.start(tuple(truth), odom)
    loc.update(odom, {"top": render(scene, planar(*truth))})
    err = []
    for _ in range(steps):
        truth, odom = truth + (0.1, 0.0, 0.0), odom + (0.1, 0.0, yaw_drift)
        err.append(abs(planar_of(loc.update(odom, {"top": render(scene, planar(*truth))}))[2]))
    return err


def test_the_structure_direction_bounds_the_heading_without_registration():
    # every registration refused (max_correction ~ 0): only odometry and the walls' direction against the dock's
    scene = corridor()
    on = Localizer({"top": (K, T_BO)}, LocalizerConfig(max_correction=1e-9))
    off = Localizer({"top": (K, T_BO)}, LocalizerConfig(max_correction=1e-9, heading_sigma=0.0))
    err_on, err_off = drive_yaw(on, scene, 60, 0.004), drive_yaw(off, scene, 60, 0.004)
    assert on.accepted == 0 and off.accepted == 0
    assert err_off[-1] > 0.23  # odometry's 0.24 rad
    assert max(err_on) < 0.3 * err_off[-1]


def test_the_heading_drift_per_metre_is_estimated():
    # unequal wheels turn the odometry's heading by 0.004 rad every 0.1 m: -0.04 rad/m is the correction
    scene = corridor()
    est = Localizer({"top": (K, T_BO)}, LocalizerConfig(max_correction=1e-9))
    fixed = Localizer({"top": (K, T_BO)}, LocalizerConfig(max_correction=1e-9, drift_sigma=0.0))
    err_est, err_fixed = drive_yaw(est, scene, 60, 0.004), drive_yaw(fixed, scene, 60, 0.004)
    assert abs(est.drift + 0.04) < 0.01 and fixed.drift == 0.0
    assert np.mean(err_est[-20:]) < 0.5 * np.mean(err_fixed[-20:])
    est.start((0.5, 0.0, 0.0), np.zeros(3))  # a new session: the wheels may have changed
    assert est.drift == 0.0 and est._P[3, 3] == pytest.approx(est.config.drift_sigma ** 2)


def test_the_covariance_follows_the_kalman_filter():
    scene = warehouse_like()
    loc = Localizer({"top": (K, T_BO)})
    loc.start((0.5, 0.0, 0.0), np.zeros(3))
    assert np.allclose(loc.covariance, 0.0)
    loc.update(np.zeros(3), {"top": render(scene, planar(0.5, 0.0, 0.0))})
    sxy, syaw = loc.config.odometry_sigma
    assert np.allclose(np.diag(loc.covariance), [sxy ** 2, sxy ** 2, syaw ** 2])  # the first frame: no map yet
    blind = Localizer({"top": (K, T_BO)}, LocalizerConfig(max_correction=1e-9, heading_sigma=0.0,
                                                         drift_sigma=0.0))
    blind.start((0.0, 0.0, 0.0), np.zeros(3))
    for i in range(1, 11):
        blind.update(np.array([0.1 * i, 0.0, 0.0]), {"top": np.zeros((H, W), np.float32)})
    P = blind.covariance  # prediction only: the heading's variance swings the lateral one as the base drives
    assert P[1, 1] > 10 * sxy ** 2 and P[1, 2] > 0 and np.isclose(P[2, 2], 10 * syaw ** 2)
    assert np.all(np.linalg.eigvalsh(P) > 0)
    for _ in range(5):
        loc.update(np.zeros(3), {"top": render(scene, planar(0.5, 0.0, 0.0))})
    assert np.all(np.diag(loc.covariance) < np.diag(P))  # the registrations shrink it
    assert np.all(np.linalg.eigvalsh(loc.covariance) > 0)


def test_helpers_and_bad_input():
    a, b = np.array([1.0, 2.0, 0.3]), np.array([1.5, 2.2, 0.5])
    assert np.allclose(planar(*a) @ odometry_delta(a, b), planar(*b))
    assert np.allclose(planar_of(planar(*b)), b)
    with pytest.raises(ValueError, match="cameras"):
        Localizer({})
    with pytest.raises(ValueError, match="min_fitness"):
        LocalizerConfig(min_fitness=1.5)
    with pytest.raises(ValueError, match="odometry_sigma"):
        LocalizerConfig(odometry_sigma=(0.003,))
    with pytest.raises(ValueError, match="heading_sigma"):
        LocalizerConfig(heading_sigma=-0.1)
    with pytest.raises(ValueError, match="drift_sigma"):
        LocalizerConfig(drift_sigma=-1.0)
    with pytest.raises(ValueError, match="registration_inflation"):
        LocalizerConfig(registration_inflation=0.0)
    loc = Localizer({"top": (K, T_BO)})
    with pytest.raises(RuntimeError, match="start"):
        loc.update(np.zeros(3), {"top": np.zeros((H, W), np.float32)})
    with pytest.raises(ValueError, match="pose"):
        loc.start((0.0, np.nan, 0.0), np.zeros(3))
    loc.start((0.0, 0.0, 0.0), np.zeros(3))
    with pytest.raises(ValueError, match="odom"):
        loc.update(np.array([np.nan, 0, 0]), {"top": np.zeros((H, W), np.float32)})
    with pytest.raises(ValueError, match="unknown camera"):
        loc.update(np.zeros(3), {"side": np.zeros((H, W), np.float32)})
    assert np.allclose(loc.update(np.zeros(3), {"top": np.zeros((H, W), np.float32)}), np.eye(4))
