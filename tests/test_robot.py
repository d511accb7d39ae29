"""The PyBullet omni base: URDF frames, commanded motion, collisions, uprightness, wheel joints."""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np
import pybullet as p
import pytest

from lt_env.config import D435_K, DEFAULT_MOUNTS, CameraMount, OdometryConfig, RobotConfig
from lt_env.paths import asset_path
from lt_env.robot.base import OmniBase
from lt_env.robot.kinematics import integrate_se2, limit_twist, relative_pose2d, twist_to_wheel_speeds
from lt_env.robot.odometry import WheelOdometry
from lt_env.robot.urdf import build_urdf, camera_link_name, optical_frame_name, rpy_to_matrix

DT = 1.0 / 240.0
SUBSTEPS = 8
CFG = RobotConfig()


@pytest.fixture()
def world():
    c = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=c)
    p.setTimeStep(DT, physicsClientId=c)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
    floor = p.createMultiBody(0, plane, physicsClientId=c)
    yield c, floor
    p.disconnect(physicsClientId=c)


def _robot(world, **kw) -> OmniBase:
    return OmniBase(world[0], CFG, DEFAULT_MOUNTS, **kw)


def _box(c: int, center, half, mass: float = 0.0) -> int:
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
    return p.createMultiBody(mass, col, basePosition=center, useMaximalCoordinates=True, physicsClientId=c)


def _run(robot: OmniBase, c: int, action, steps: int) -> list[np.ndarray]:
    """Drive ``steps`` env steps; return the wheel speeds of each step."""
    robot.set_command(np.asarray(action, dtype=float))
    out = []
    for _ in range(steps):
        for _ in range(SUBSTEPS):
            robot.substep(DT)
            p.stepSimulation(physicsClientId=c)
        out.append(robot.wheel_speeds())
    return out


def _roll_pitch(q) -> tuple[float, float]:
    r, pch, _ = p.getEulerFromQuaternion(q)
    return r, pch


def test_asset_urdf_is_the_generated_default():
    assert asset_path(CFG.urdf).read_text() == build_urdf(CFG, DEFAULT_MOUNTS)


def test_frames_exist_and_optical_frames_follow_rep103(world):
    robot = _robot(world)
    names = set(robot.link_names)
    for n in ("base_footprint", "base_link", "base_chassis_link", *(f"wheel_{i}_link" for i in range(3))):
        assert n in names
    assert robot.model.joints["base_chassis_link"].parent == "base_link"
    for i in range(3):
        j = robot.model.joints[f"wheel_{i}_link"]
        assert (j.kind, j.parent) == ("continuous", "base_chassis_link")
    for m in DEFAULT_MOUNTS:
        T_cam = robot.T_base_link(camera_link_name(m.name))
        T_opt = robot.T_base_link(optical_frame_name(m.name))
        np.testing.assert_allclose(T_cam[:3, 3], m.xyz, atol=1e-12)
        np.testing.assert_allclose(T_cam[:3, :3], rpy_to_matrix(m.roll, m.pitch, m.yaw), atol=1e-9)
        np.testing.assert_allclose(T_opt[:3, 3], m.xyz, atol=1e-12)
        R = T_cam[:3, :3].T @ T_opt[:3, :3]  # optical axes in the camera link
        np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-9)  # z forward = camera x
        np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-9)  # x right = -camera y
        np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-9)  # y down = -camera z
    # Positive pitch looks down: the top camera's optical axis points below the horizon.
    top = robot.T_base_link("camera_top_optical_frame")
    assert top[2, 2] == pytest.approx(-math.sin(math.radians(20.0)), abs=1e-9)
    with pytest.raises(ValueError, match="link_name"):
        robot.T_base_link("no_such_link")


def test_world_transforms_follow_the_base(world):
    c, _ = world
    robot = _robot(world)
    robot.reset(2.0, -1.0, 0.7)
    T = robot.T_world_link("camera_top_link")
    xy = np.array([2.0 + 0.22 * math.cos(0.7), -1.0 + 0.22 * math.sin(0.7)])
    np.testing.assert_allclose(T[:3, 3], [*xy, 1.10], atol=1e-9)
    R = rpy_to_matrix(0.0, 0.0, 0.7) @ rpy_to_matrix(0.0, math.radians(20), 0.0)
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(robot.pose2d(), [2.0, -1.0, 0.7], atol=1e-12)
    np.testing.assert_allclose(robot.pose()[:3], [2.0, -1.0, 0.0], atol=1e-12)


def test_cameras_do_not_see_the_robot(world):
    """Render from each optical frame: no pixel may belong to the robot (no self-occlusion)."""
    c, _ = world
    robot = _robot(world)
    w, h = 160, 120
    fy = D435_K[1][1] * h / 480.0
    proj = p.computeProjectionMatrixFOV(math.degrees(2 * math.atan(h / 2 / fy)), w / h, 0.05, 30.0)
    for m in DEFAULT_MOUNTS:
        T = robot.T_world_link(optical_frame_name(m.name))
        eye, z, y = T[:3, 3], T[:3, 2], T[:3, 1]
        view = p.computeViewMatrix(eye.tolist(), (eye + z).tolist(), (-y).tolist())
        _, _, _, _, seg = p.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=c)
        seg = np.asarray(seg).reshape(h, w)
        assert not np.any(seg == robot.body), f"camera {m.name} sees the robot"
    # The check can fail: a camera turned backwards looks at the mast.
    T = robot.T_world_link("camera_top_link") @ np.diag([-1.0, -1.0, 1.0, 1.0])
    eye = T[:3, 3]
    view = p.computeViewMatrix(eye.tolist(), (eye + T[:3, 0]).tolist(), [0, 0, 1])
    seg = np.asarray(p.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=c)[4])
    assert np.any(seg.reshape(h, w) == robot.body)


def test_forward_one_second_follows_the_accel_ramp(world):
    c, _ = world
    robot = _robot(world)
    robot.reset(0.0, 0.0, 0.0)
    _run(robot, c, (1.0, 0.0, 0.0), 30)
    a = CFG.max_linear_accel * DT
    expected = sum(min(k * a, CFG.max_linear_speed) * DT for k in range(1, 241))
    x, y, yaw = robot.pose2d()
    assert x == pytest.approx(expected, abs=1e-6)
    # Continuous ramp: 1 s at 1 m/s minus v^2 / (2 a) lost while accelerating.
    assert x == pytest.approx(1.0 - 1.0 / (2 * CFG.max_linear_accel), abs=5e-3)
    assert abs(y) < 1e-9 and abs(yaw) < 1e-9
    np.testing.assert_allclose(robot.twist, [1.0, 0.0, 0.0], atol=1e-12)


def test_free_motion_is_the_exact_se2_integral_of_the_limited_twist(world):
    c, _ = world
    robot = _robot(world)
    robot.reset(1.0, 2.0, -0.4)
    pose = np.array([1.0, 2.0, -0.4])
    twist = np.zeros(3)
    rng = np.random.default_rng(4)
    for _ in range(6):
        action = rng.uniform(-1, 1, 3)
        robot.set_command(action)
        target = action * [CFG.max_linear_speed, CFG.max_linear_speed, CFG.max_angular_speed]
        for _ in range(SUBSTEPS * 10):
            twist = limit_twist(twist, target, CFG.max_linear_accel, CFG.max_angular_accel, DT)
            pose = integrate_se2(pose, twist, DT)
            robot.substep(DT)
            p.stepSimulation(physicsClientId=c)
    np.testing.assert_allclose(robot.pose2d()[:2], pose[:2], atol=1e-6)
    assert relative_pose2d(pose, robot.pose2d())[2] == pytest.approx(0.0, abs=1e-6)
    z, (roll, pitch) = robot.pose()[2], _roll_pitch(robot.pose()[3:])
    assert max(abs(z), abs(roll), abs(pitch)) < 1e-9  # gravity compensated, no sag or wobble


def test_wall_blocks_the_base_and_is_reported(world):
    c, floor = world
    robot = _robot(world)
    wall = _box(c, (1.5, 0.0, 0.75), (0.1, 3.0, 0.75))
    robot.reset(0.0, 0.0, 0.0)
    speeds = _run(robot, c, (1.0, 0.0, 0.0), 90)
    x = robot.pose2d()[0]
    face = 1.5 - 0.1 - CFG.base_radius
    assert face - 0.02 < x < face + 0.005, x
    assert (wall, -1) in robot.contacts(exclude_floor_body=floor)
    assert all(b != floor for b, _ in robot.contacts(exclude_floor_body=floor))
    assert np.max(np.abs(speeds[-1])) < 0.05  # encoders of a blocked base read ~0
    _run(robot, c, (-1.0, 0.0, 0.0), 15)
    assert robot.contacts(exclude_floor_body=floor) == []


def test_base_stays_upright_through_collisions(world):
    c, floor = world
    robot = _robot(world)
    _box(c, (1.2, 0.0, 0.5), (0.1, 2.0, 0.5))
    _box(c, (0.0, 1.2, 0.15), (2.0, 0.1, 0.15))  # low kerb hitting only the base
    robot.reset(0.0, 0.0, 0.0)
    worst, touched = 0.0, 0
    for action in ((1, 0.6, 0.5), (0.3, 1, -1), (-1, -0.1, 1), (1, 1, 1), (-1, 0.2, -0.3)):
        for _ in range(45):
            _run(robot, c, action, 1)
            touched += bool(robot.contacts(exclude_floor_body=floor))
            pose = robot.pose()
            worst = max(worst, abs(pose[2]), *map(abs, _roll_pitch(pose[3:])))
    assert touched > 20  # the drive did hit the obstacles
    assert worst < 1e-3


def test_base_pushes_a_movable_crate(world):
    c, floor = world
    robot = _robot(world)
    crate = _box(c, (1.0, 0.0, 0.2), (0.2, 0.2, 0.2), mass=5.0)
    robot.reset(0.0, 0.0, 0.0)
    _run(robot, c, (0.5, 0.0, 0.0), 60)
    assert p.getBasePositionAndOrientation(crate, physicsClientId=c)[0][0] > 1.3
    assert robot.pose2d()[0] > 0.6


def test_wheel_joints_turn_by_inverse_kinematics(world):
    c, _ = world
    for merge in (True, False):
        robot = _robot(world, merge_fixed_links=merge)
        robot.reset(0.0, 0.0, 0.0)
        speeds = _run(robot, c, (0.0, 0.0, 1.0), 20)
        np.testing.assert_allclose(speeds[-1], np.full(3, speeds[-1][0]), rtol=1e-6)
        geom = (CFG.wheel_angles, CFG.wheel_base_radius, CFG.wheel_radius)
        expected = twist_to_wheel_speeds(robot.twist, *geom)
        np.testing.assert_allclose(speeds[-1], expected, rtol=1e-6)
        joints = [robot.link_index(f"wheel_{i}_link") for i in range(3)]
        angles = [p.getJointState(robot.body, j, physicsClientId=c)[0] for j in joints]
        total = sum(s[0] for s in speeds) * SUBSTEPS * DT
        np.testing.assert_allclose(angles, math.remainder(total, 2 * math.pi), atol=1e-6)
        p.removeBody(robot.body, physicsClientId=c)


def test_odometry_without_noise_equals_ground_truth(world):
    c, floor = world
    robot = _robot(world)
    _box(c, (2.0, 0.0, 0.5), (0.1, 2.0, 0.5))
    start = (0.5, -0.5, 1.0)
    robot.reset(*start)
    odom = WheelOdometry(OdometryConfig(enabled_noise=False), CFG)
    odom.reset(np.random.default_rng(0))
    rng = np.random.default_rng(5)
    for _ in range(8):
        for ws in _run(robot, c, rng.uniform(-1, 1, 3), 12):
            state = odom.update(ws, SUBSTEPS * DT)
    truth = relative_pose2d(start, robot.pose2d())
    np.testing.assert_allclose(state[:2], truth[:2], atol=1e-6)
    assert relative_pose2d(state[:3], truth)[2] == pytest.approx(0.0, abs=1e-6)


def test_custom_mounts_build_a_temporary_urdf(world):
    c, _ = world
    mounts = (*DEFAULT_MOUNTS, CameraMount("rear", (-0.2, 0.0, 0.9), pitch=0.1, yaw=math.pi))
    before = set(os.listdir(tempfile.gettempdir()))
    robot = OmniBase(c, CFG, mounts)
    assert {n for n in os.listdir(tempfile.gettempdir()) if n.startswith("lt_cob4_")} <= before
    T = robot.T_base_link("camera_rear_optical_frame")
    np.testing.assert_allclose(T[:3, 3], [-0.2, 0.0, 0.9], atol=1e-12)
    assert T[0, 2] < -0.9  # looks backwards
    with pytest.raises(ValueError, match="mounts"):
        OmniBase(c, CFG, (CameraMount("bad name", (0.1, 0.0, 1.0)),))


def test_bad_inputs_raise(world):
    robot = _robot(world)
    with pytest.raises(ValueError, match="action"):
        robot.set_command(np.zeros(2))
    with pytest.raises(ValueError, match="action"):
        robot.set_command([0.0, float("nan"), 0.0])
    with pytest.raises(ValueError, match="x"):
        robot.reset(float("inf"), 0.0, 0.0)
    with pytest.raises(ValueError, match="robot.urdf"):
        OmniBase(world[0], RobotConfig(urdf="robots/missing.urdf"))
    with pytest.raises(ValueError, match="link_name"):
        robot.T_world_link("camera_side_link")


def test_reset_zeroes_the_command(world):
    c, _ = world
    robot = _robot(world)
    _run(robot, c, (1.0, 0.5, 1.0), 10)
    robot.reset(0.0, 0.0, 0.0)
    np.testing.assert_array_equal(robot.twist, np.zeros(3))
    _run(robot, c, (0.0, 0.0, 0.0), 5)
    np.testing.assert_allclose(robot.pose2d(), [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(robot.wheel_speeds(), np.zeros(3), atol=1e-9)


def test_floor_exclusion_keeps_racks_of_the_same_body(world):
    c, _ = world
    robot = _robot(world)
    # A static multibody: a floor slab base with a wall link (the world builder's merge_static=True layout).
    slab = p.createCollisionShape(p.GEOM_BOX, halfExtents=[5, 5, 0.05], physicsClientId=c)
    wall = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1, 2, 0.5], physicsClientId=c)
    ground = p.createMultiBody(
        0, slab, basePosition=[0, 0, -0.05], linkMasses=[0], linkCollisionShapeIndices=[wall],
        linkVisualShapeIndices=[-1], linkPositions=[[1.0, 0, 0.55]], linkOrientations=[[0, 0, 0, 1]],
        linkInertialFramePositions=[[0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
        linkParentIndices=[0], linkJointTypes=[p.JOINT_FIXED], linkJointAxis=[[0, 0, 1]], physicsClientId=c,
    )  # fmt: skip
    robot.reset(0.0, 0.0, 0.0)
    _run(robot, c, (1.0, 0.0, 0.0), 40)
    assert robot.contacts(exclude_floor_body=ground) == [(ground, 0)]
    assert robot.contacts(exclude_floor_body=ground, floor_link=None) == []


def test_custom_urdf_file_loads_and_must_have_the_frames(world, tmp_path):
    c, _ = world
    good = tmp_path / "robot.urdf"
    good.write_text(build_urdf(CFG, DEFAULT_MOUNTS))
    robot = OmniBase(c, RobotConfig(urdf=str(good)), DEFAULT_MOUNTS)
    assert good.exists()  # a user's file is never deleted
    np.testing.assert_allclose(robot.T_base_link("camera_bottom_link")[:3, 3], DEFAULT_MOUNTS[1].xyz)
    bad = tmp_path / "bad.urdf"
    bad.write_text(build_urdf(CFG, DEFAULT_MOUNTS[:1]))
    with pytest.raises(ValueError, match="camera_bottom_link"):
        OmniBase(c, RobotConfig(urdf=str(bad)), DEFAULT_MOUNTS)


def test_wheel_frames_turn_in_world_transforms(world):
    c, _ = world
    robot = _robot(world)
    T0 = robot.T_world_link("wheel_0_link")
    _run(robot, c, (0.0, 0.0, 0.5), 6)
    robot.reset(0.0, 0.0, 0.0)  # back to the start pose; wheel angles restart at 0
    np.testing.assert_allclose(robot.T_world_link("wheel_0_link"), T0, atol=1e-12)
    _run(robot, c, (0.0, 1.0, 0.0), 6)  # wheel 0 rolls along +y
    T1 = robot.T_world_link("wheel_0_link")
    angle = robot._wheel_angles[0]
    assert angle > 0.5
    axis_world = T1[:3, :3] @ np.array([1.0, 0.0, 0.0])  # wheel axle stays radial (world x at yaw 0)
    np.testing.assert_allclose(axis_world, [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(T1[:3, 3], T0[:3, 3] + [0.0, robot.pose2d()[1], 0.0], atol=1e-9)
    # Rolling toward +y turns the wheel's top toward +y by the rolled angle.
    up_dir = T1[:3, :3] @ np.array([0.0, 0.0, 1.0])
    assert math.atan2(up_dir[1], up_dir[2]) == pytest.approx(angle, abs=1e-9)
    assert angle == pytest.approx(math.remainder(robot.pose2d()[1] / CFG.wheel_radius, 2 * math.pi), abs=1e-9)


def test_overlap_or_push_never_launches_the_base(world):
    c, floor = world
    robot = _robot(world)
    _box(c, (0.35, 0.0, 0.5), (0.1, 2.0, 0.5))  # overlaps the base's front by 5 cm
    robot.reset(0.0, 0.0, 0.0)
    _run(robot, c, (0.0, 0.0, 0.0), 30)
    x = robot.pose2d()[0]
    assert -0.07 < x < -0.03  # pushed out of the overlap, not thrown away
    np.testing.assert_allclose(robot.twist, np.zeros(3), atol=1e-12)
    # A heavy crate sliding into the parked base shoves it, and the base does not keep going.
    robot.reset(-2.0, 0.0, 0.0)
    crate = _box(c, (-3.0, 0.0, 0.25), (0.25, 0.25, 0.25), mass=200.0)
    p.resetBaseVelocity(crate, [3.0, 0, 0], [0, 0, 0], physicsClientId=c)
    hit = False
    for _ in range(30):
        _run(robot, c, (0.0, 0.0, 0.0), 1)
        hit = hit or (crate, -1) in robot.contacts()
    assert hit
    np.testing.assert_allclose(robot.twist, np.zeros(3), atol=1e-12)
    assert abs(robot.pose2d()[0] + 2.0) < 0.05 and np.hypot(*robot.velocity()[0][:2]) < 0.05


def test_frames_agree_with_pybullet_link_states(world):
    c, _ = world
    robot = _robot(world, merge_fixed_links=False)
    robot.reset(1.0, 0.5, -2.0)
    _run(robot, c, (0.4, -0.3, 0.8), 10)
    for name in ("base_link", "camera_top_optical_frame", "camera_bottom_link", "wheel_1_link"):
        link = robot.link_index(name)
        state = p.getLinkState(robot.body, link, computeForwardKinematics=True, physicsClientId=c)
        T = robot.T_world_link(name)
        np.testing.assert_allclose(T[:3, 3], state[4], atol=1e-9)
        R = np.asarray(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        np.testing.assert_allclose(T[:3, :3], R, atol=1e-6)  # PyBullet reports link orientations to ~1e-7


def test_reverse_and_lateral_shares_scale_backwards_and_sideways_only(world):
    c, _ = world
    robot = OmniBase(c, RobotConfig(reverse_share=0.25, lateral_share=0.5), DEFAULT_MOUNTS)
    robot.set_command((-1.0, -1.0, 1.0))
    np.testing.assert_allclose(robot.target_twist, [-0.25, -0.5, CFG.max_angular_speed])
    robot.set_command((0.8, 0.4, -0.5))
    np.testing.assert_allclose(robot.target_twist, [0.8, 0.2, -0.5 * CFG.max_angular_speed])
    _run(robot, c, (-1.0, 0.0, 0.0), 30)  # 1 s: past the accel ramp
    assert robot.twist[0] == pytest.approx(-0.25, abs=0.01)
    full = _robot(world)
    full.set_command((-0.3, 0.7, 0.0))
    assert full.target_twist.tolist() == [-0.3 * CFG.max_linear_speed, 0.7 * CFG.max_linear_speed, 0.0]


def test_bad_shares_name_their_key():
    from lt_env.config import ConfigError, make_config

    for key in ("reverse_share", "lateral_share"):
        with pytest.raises(ConfigError, match=f"robot.{key}"):
            make_config(robot={key: 1.5})
