"""The omnidirectional base in PyBullet: a dynamic multibody driven by an accel-limited twist.

Motion is imposed by velocity: before every physics substep the base's world velocity is set to the
one that moves ``base_footprint`` along the exact SE(2) arc of the current body twist (plus the
corrections that hold it at floor height and upright). The contact solver then works on that
velocity, so racks and walls block the base and the base pushes movable objects, while an
unobstructed base follows the commanded arc exactly. The base's collision shell floats
``BASE_CLEARANCE`` above the floor and the wheels have no collision shapes, so there is no floor
friction to fight and no wheel/floor contact to filter. The wheel joints turn by the inverse
kinematics of the measured motion; :meth:`OmniBase.wheel_speeds` is what encoders would report.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet as p

from lt_env.config import DEFAULT_MOUNTS, CameraMount, RobotConfig
from lt_env.paths import asset_path
from lt_env.robot.kinematics import (
    limit_twist_scalar,
    relative_pose2d,
    se2_exp_displacement,
    se2_log_twist,
    wheel_jacobian,
)
from lt_env.robot.urdf import (
    BASE_LINK,
    ROOT_LINK,
    UrdfModel,
    build_urdf,
    camera_link_name,
    optical_frame_name,
    parse_urdf,
    wheel_joint_name,
    wheel_link_name,
)

__all__ = ["OmniBase", "DEFAULT_URDF", "ROBOT_COLLISION_GROUP"]

DEFAULT_URDF = RobotConfig().urdf
# Collision filter group of every robot link (mask: everything). Static world bodies may use group 2
# with mask 1 so that static-static pairs are skipped in the broadphase and still hit the robot.
ROBOT_COLLISION_GROUP = 1
try:
    _LIBC: ctypes.CDLL | None = ctypes.CDLL(None)
except OSError:  # no C runtime handle (e.g. Windows): PyBullet's load messages stay visible
    _LIBC = None


def _quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C-level stdout (PyBullet prints every merged link) for the duration of the block."""
    fd = 1
    if _LIBC is None:
        yield
        return
    try:
        sys.stdout.flush()
        saved = os.dup(fd)
    except (OSError, ValueError):
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        _LIBC.fflush(None)  # C stdio buffers the messages; drop them before fd 1 comes back
        os.dup2(saved, fd)
        os.close(saved)


def _clamp_to(m: float, v: float) -> float:
    """``m`` clamped to the interval between 0 and ``v``."""
    return min(max(m, v), 0.0) if v < 0.0 else max(min(m, v), 0.0)


def _yaw(q: Sequence[float]) -> float:
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class OmniBase:
    """Care-O-bot-4-like three-wheel omni base; loads its URDF once, then only moves.

    Args:
        client: PyBullet physics client id.
        config: wheel geometry, speed and acceleration limits.
        mounts: camera mounts; each becomes ``camera_<name>_link`` and ``camera_<name>_optical_frame``.
        merge_fixed_links: load with ``URDF_MERGE_FIXED_LINKS`` (fewer PyBullet links, faster); the
            frames stay available by name through :meth:`T_world_link` / :meth:`T_base_link`.
        contact_tolerance: m, contact points farther apart than this do not count as touching.
    """

    def __init__(
        self,
        client: int,
        config: RobotConfig | None = None,
        mounts: Sequence[CameraMount] = DEFAULT_MOUNTS,
        *,
        merge_fixed_links: bool = True,
        contact_tolerance: float = 0.005,
    ):
        if not isinstance(client, int) or isinstance(client, bool) or client < 0:
            raise ValueError(f"client: expected a PyBullet client id (int >= 0), got {client!r}")
        self.client = client
        self.config = config = config or RobotConfig()
        self.mounts = tuple(mounts)
        self.contact_tolerance = float(contact_tolerance)
        self._J = wheel_jacobian(config.wheel_angles, config.wheel_base_radius, config.wheel_radius)
        self._J_rows = tuple(tuple(float(v) for v in row) for row in self._J)

        text, path, is_temp = self._urdf_source()
        self.model: UrdfModel = parse_urdf(text)
        self._check_frames()
        flags = p.URDF_USE_INERTIA_FROM_FILE | (p.URDF_MERGE_FIXED_LINKS if merge_fixed_links else 0)
        try:
            with _quiet_stdout():
                body = p.loadURDF(str(path), [0, 0, 0], [0, 0, 0, 1], flags=flags, physicsClientId=client)
        except p.error as e:
            raise ValueError(f"robot.urdf: PyBullet could not load {path}: {e}") from e
        finally:
            if is_temp:
                os.unlink(path)
        self.body: int = body

        self._link_index: dict[str, int] = {ROOT_LINK: -1}
        joint_index: dict[str, int] = {}
        for j in range(p.getNumJoints(body, physicsClientId=client)):
            info = p.getJointInfo(body, j, physicsClientId=client)
            joint_index[info[1].decode()] = j
            self._link_index[info[12].decode()] = j
        try:
            self._wheel_joints = [joint_index[wheel_joint_name(i)] for i in range(3)]
        except KeyError as e:
            raise ValueError(f"robot.urdf: {path} lacks wheel joint {e.args[0]!r}") from e
        self._wheel_links = {wheel_link_name(i): i for i in range(3)}
        self._wheel_axes = [np.asarray(self.model.joints[wheel_link_name(i)].axis) for i in range(3)]
        for link in (-1, *range(p.getNumJoints(body, physicsClientId=client))):
            p.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=client)
            p.setCollisionFilterGroupMask(body, link, ROBOT_COLLISION_GROUP, -1, physicsClientId=client)
        for j in self._wheel_joints:
            # The wheels are driven kinematically; no motor holds them.
            p.setJointMotorControl2(body, j, p.VELOCITY_CONTROL, force=0.0, physicsClientId=client)

        self._lin_acc = float(config.max_linear_accel)
        self._ang_acc = float(config.max_angular_accel)
        self._gz = -9.81
        self._target = (0.0, 0.0, 0.0)
        self._twist = (0.0, 0.0, 0.0)
        self._wheel_angles = [0.0, 0.0, 0.0]
        self._speeds = np.zeros(3)
        self._meas_pose = (0.0, 0.0, 0.0)
        self._elapsed = 0.0
        self._sub_pose = (0.0, 0.0, 0.0)
        self._sub_dt = 0.0
        self.reset(0.0, 0.0, 0.0)

    # -- loading -----------------------------------------------------------------------------------
    def _urdf_source(self) -> tuple[str, Path, bool]:
        """URDF text, the file to load and whether it is a temp file to delete after loading.

        A custom ``config.urdf`` loads as is; the default loads the asset when it matches what the
        config and mounts generate, else the generated text from a temp file.
        """
        if self.config.urdf != DEFAULT_URDF:
            path = asset_path(self.config.urdf)
            if not path.is_file():
                raise ValueError(f"robot.urdf: file not found: {path}")
            return path.read_text(), path, False
        text = build_urdf(self.config, self.mounts)
        path = asset_path(self.config.urdf)
        if path.is_file() and path.read_text() == text:
            return text, path, False
        fd, name = tempfile.mkstemp(prefix="lt_cob4_", suffix=".urdf")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        return text, Path(name), True

    def _check_frames(self) -> None:
        needed = [ROOT_LINK, BASE_LINK] + [wheel_link_name(i) for i in range(3)]
        for m in self.mounts:
            needed += [camera_link_name(m.name), optical_frame_name(m.name)]
        missing = [n for n in needed if n not in self.model.links]
        if missing:
            raise ValueError(f"robot.urdf: {self.config.urdf} lacks links {missing!r}")
        if self.model.root != ROOT_LINK:
            raise ValueError(f"robot.urdf: root link must be {ROOT_LINK!r}, got {self.model.root!r}")

    # -- episode control ---------------------------------------------------------------------------
    def reset(self, x: float, y: float, yaw: float) -> None:
        """Teleport base_footprint to ``(x, y, yaw)`` on the floor (z = 0); zero velocities and command."""
        for name, v in (("x", x), ("y", y), ("yaw", yaw)):
            if not math.isfinite(v):
                raise ValueError(f"{name}: expected a finite number, got {v!r}")
        c = self.client
        q = (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
        p.resetBasePositionAndOrientation(self.body, (x, y, 0.0), q, physicsClientId=c)
        p.resetBaseVelocity(self.body, (0, 0, 0), (0, 0, 0), physicsClientId=c)
        self._gz = float(p.getPhysicsEngineParameters(physicsClientId=c)["gravityAccelerationZ"])
        self._target = (0.0, 0.0, 0.0)
        self._twist = (0.0, 0.0, 0.0)
        self._speeds = np.zeros(3)
        self._meas_pose = (float(x), float(y), math.atan2(math.sin(yaw), math.cos(yaw)))
        self._elapsed = 0.0
        self._sub_pose = self._meas_pose
        self._sub_dt = 0.0
        self._set_wheels([0.0, 0.0, 0.0])

    def set_command(self, action: np.ndarray | Sequence[float]) -> None:
        """Set the target twist from a normalised action ``(vx, vy, wz)`` in [-1, 1]^3 (clipped); backwards and
        sideways scaled by ``reverse_share`` and ``lateral_share``."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action: expected 3 finite numbers, got {action!r}")
        ax, ay, aw = (min(1.0, max(-1.0, v)) for v in a.tolist())
        cfg = self.config
        back = cfg.reverse_share if ax < 0.0 else 1.0
        self._target = (ax * cfg.max_linear_speed * back, ay * cfg.max_linear_speed * cfg.lateral_share,
                        aw * cfg.max_angular_speed)

    # -- physics loop ------------------------------------------------------------------------------
    def substep(self, dt: float) -> None:
        """Call before each ``p.stepSimulation`` (exactly one per substep): accel-limit and impose the twist.

        The limiter starts from the twist measured over the previous substep, clamped between 0 and
        the previous command per axis: an obstacle that stopped the base makes it ramp up again from
        rest (like a wheel-speed controller with encoder feedback), but a push never speeds it up.
        """
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        c, body = self.client, self.body
        (x, y, z), (qx, qy, qz, qw) = p.getBasePositionAndOrientation(body, physicsClientId=c)
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        if self._sub_dt > 0.0:
            x0, y0, yaw0 = self._sub_pose
            c0, s0 = math.cos(yaw0), math.sin(yaw0)
            ddx, ddy = x - x0, y - y0
            dyaw = (yaw - yaw0 + math.pi) % (2.0 * math.pi) - math.pi
            meas = se2_log_twist(c0 * ddx + s0 * ddy, -s0 * ddx + c0 * ddy, dyaw, self._sub_dt)
            cur = (_clamp_to(meas[0], self._twist[0]), _clamp_to(meas[1], self._twist[1]),
                   _clamp_to(meas[2], self._twist[2]))  # fmt: skip
        else:
            cur = self._twist
        vx, vy, wz = limit_twist_scalar(*cur, *self._target, self._lin_acc * dt, self._ang_acc * dt)
        self._twist = (vx, vy, wz)
        self._sub_pose = (x, y, yaw)
        self._sub_dt = dt
        dx, dy, dth = se2_exp_displacement(vx, vy, wz, dt)
        cy, sy = math.cos(yaw), math.sin(yaw)
        inv_dt = 1.0 / dt
        lin = ((cy * dx - sy * dy) * inv_dt, (sy * dx + cy * dy) * inv_dt, -z * inv_dt - self._gz * dt)
        # Angular velocity taking the current orientation to upright at yaw + dth within dt.
        h = 0.5 * (yaw + dth)
        az, aw = math.sin(h), math.cos(h)
        ex, ey = -aw * qx + az * qy, -aw * qy - az * qx
        ez, ew = -aw * qz + az * qw, aw * qw + az * qz
        if ew < 0.0:
            ex, ey, ez, ew = -ex, -ey, -ez, -ew
        n = math.sqrt(ex * ex + ey * ey + ez * ez)
        k = (2.0 * math.atan2(n, ew) / n if n > 1e-12 else 2.0) * inv_dt
        p.resetBaseVelocity(body, lin, (k * ex, k * ey, k * ez), physicsClientId=c)
        self._elapsed += dt

    def wheel_speeds(self) -> np.ndarray:
        """Wheel speeds (rad/s) over the substeps since the last call, as encoders would count them.

        Computed by inverse kinematics from the measured motion of ``base_footprint`` (the SE(2) log
        of its displacement), so a blocked base reads ~0. Also turns the wheel joints. Call once per
        env step after the substeps; without new substeps it returns the previous value.
        """
        if self._elapsed <= 0.0:
            return self._speeds.copy()
        (x, y, _), q = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        now = (x, y, _yaw(q))
        dx, dy, dyaw = relative_pose2d(self._meas_pose, now)
        vx, vy, wz = se2_log_twist(dx, dy, dyaw, self._elapsed)
        speeds = [r[0] * vx + r[1] * vy + r[2] * wz for r in self._J_rows]
        self._set_wheels([a + s * self._elapsed for a, s in zip(self._wheel_angles, speeds, strict=True)])
        self._speeds = np.array(speeds)
        self._meas_pose = now
        self._elapsed = 0.0
        return self._speeds.copy()

    def _set_wheels(self, angles: list[float]) -> None:
        self._wheel_angles = [math.remainder(a, 2.0 * math.pi) for a in angles]
        p.resetJointStatesMultiDof(
            self.body,
            self._wheel_joints,
            [[a] for a in self._wheel_angles],
            targetVelocities=[[0.0]] * 3,
            physicsClientId=self.client,
        )

    # -- state -------------------------------------------------------------------------------------
    @property
    def twist(self) -> np.ndarray:
        """The accel-limited body twist ``(vx, vy, wz)`` applied in the last substep."""
        return np.array(self._twist)

    @property
    def target_twist(self) -> np.ndarray:
        """The body twist the current command asks for."""
        return np.array(self._target)

    def pose(self) -> np.ndarray:
        """base_footprint in the world: ``[x, y, z, qx, qy, qz, qw]``."""
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        return np.array((*pos, *orn), dtype=np.float64)

    def pose2d(self) -> np.ndarray:
        """base_footprint in the world as ``(x, y, yaw)``."""
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        return np.array((pos[0], pos[1], _yaw(orn)), dtype=np.float64)

    def velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """World linear (m/s) and angular (rad/s) velocity of base_footprint after the last step."""
        lin, ang = p.getBaseVelocity(self.body, physicsClientId=self.client)
        return np.array(lin), np.array(ang)

    @property
    def link_names(self) -> tuple[str, ...]:
        """Every frame of the URDF (also those merged away in PyBullet)."""
        return self.model.links

    def link_index(self, link_name: str) -> int | None:
        """PyBullet link index of a frame (-1 for the root), or None if it was merged into its parent."""
        if link_name not in self.model.links:
            raise ValueError(f"link_name: unknown link {link_name!r} (known: {sorted(self.model.links)})")
        return self._link_index.get(link_name)

    def _T_root_link(self, link_name: str) -> np.ndarray:
        T = self.model.T_root(link_name)
        i = self._wheel_links.get(link_name)
        if i is not None:
            R = np.eye(4)
            ax = self._wheel_axes[i]
            a = self._wheel_angles[i]
            K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
            R[:3, :3] = np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * (K @ K)
            T = T @ R
        return T

    def T_world_link(self, link_name: str) -> np.ndarray:
        """4x4 current world transform of a URDF frame (wheels at their current angle)."""
        T_rel = self._T_root_link(link_name)
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = _quat_to_matrix(orn)
        T[:3, 3] = pos
        return T @ T_rel

    def T_base_link(self, link_name: str) -> np.ndarray:
        """4x4 fixed transform base_link -> ``link_name`` (wheels at angle 0)."""
        return self.model.T(BASE_LINK, link_name)

    def contacts(
        self, exclude_floor_body: int | None = None, floor_link: int | None = -1
    ) -> list[tuple[int, int]]:
        """Sorted unique ``(body, link)`` pairs the robot touches after the last step.

        Contacts with link ``floor_link`` of ``exclude_floor_body`` are dropped (``floor_link=None``
        drops every link of that body), so a floor that is the base of a multibody whose links are
        racks keeps the racks. The base floats above the floor, so the floor is rarely touched at all.
        """
        pts = p.getContactPoints(bodyA=self.body, physicsClientId=self.client)
        tol = self.contact_tolerance
        pairs = set()
        for c in pts:
            body, link = c[2], c[4]
            if c[8] > tol or body == self.body:
                continue
            if body == exclude_floor_body and (floor_link is None or link == floor_link):
                continue
            pairs.add((body, link))
        return sorted(pairs)
