"""Pure kinematics of a three-wheel omnidirectional base and exact SE(2) motion.

Wheel ``i`` sits at angle ``theta_i`` on a circle of radius ``R`` (``wheel_base_radius``) around the
base centre and rolls tangentially, along ``(-sin theta_i, cos theta_i)``; a positive wheel speed
drives its contact point counter-clockwise. Twists are body-frame ``(vx, vy, wz)`` in m/s and rad/s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "wheel_jacobian",
    "twist_to_wheel_speeds",
    "wheel_speeds_to_twist",
    "limit_twist",
    "limit_twist_scalar",
    "integrate_se2",
    "se2_exp_displacement",
    "se2_log_twist",
    "relative_pose2d",
    "wrap_angle",
]


def _as3(name: str, value: object) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape[-1:] != (3,):
        raise ValueError(f"{name}: expected a (..., 3) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, got {arr!r}")
    return arr


def wheel_jacobian(
    wheel_angles: Sequence[float], wheel_base_radius: float, wheel_radius: float
) -> np.ndarray:
    """3x3 matrix J with ``wheel_speeds = J @ twist`` for the omni base; raises if singular."""
    angles = np.asarray(wheel_angles, dtype=np.float64)
    if angles.shape != (3,) or not np.all(np.isfinite(angles)):
        raise ValueError(f"wheel_angles: expected 3 finite angles, got {wheel_angles!r}")
    if not (wheel_base_radius > 0 and math.isfinite(wheel_base_radius)):
        raise ValueError(f"wheel_base_radius: must be > 0, got {wheel_base_radius!r}")
    if not (wheel_radius > 0 and math.isfinite(wheel_radius)):
        raise ValueError(f"wheel_radius: must be > 0, got {wheel_radius!r}")
    J = np.stack([-np.sin(angles), np.cos(angles), np.full(3, wheel_base_radius)], axis=1) / wheel_radius
    if abs(np.linalg.det(J)) < 1e-9 / wheel_radius**3:
        raise ValueError(f"wheel_angles: wheel layout {wheel_angles!r} cannot realise every twist")
    return J


def twist_to_wheel_speeds(
    twist: Sequence[float] | np.ndarray,
    wheel_angles: Sequence[float],
    wheel_base_radius: float,
    wheel_radius: float,
) -> np.ndarray:
    """Inverse kinematics: body twist ``(vx, vy, wz)`` -> wheel speeds (rad/s), shape (..., 3)."""
    t = _as3("twist", twist)
    return t @ wheel_jacobian(wheel_angles, wheel_base_radius, wheel_radius).T


def wheel_speeds_to_twist(
    speeds: Sequence[float] | np.ndarray,
    wheel_angles: Sequence[float],
    wheel_base_radius: float,
    wheel_radius: float,
) -> np.ndarray:
    """Forward kinematics: wheel speeds (rad/s) -> body twist ``(vx, vy, wz)``, shape (..., 3)."""
    s = _as3("speeds", speeds)
    J_inv = np.linalg.inv(wheel_jacobian(wheel_angles, wheel_base_radius, wheel_radius))
    return s @ J_inv.T


def limit_twist_scalar(
    vx: float,
    vy: float,
    wz: float,
    tx: float,
    ty: float,
    tw: float,
    max_lin_step: float,
    max_ang_step: float,
) -> tuple[float, float, float]:
    """Float-only core of :func:`limit_twist` (per-step velocity change bounds), for the physics loop."""
    dx = tx - vx
    dy = ty - vy
    n = math.hypot(dx, dy)
    if n > max_lin_step:
        s = max_lin_step / n
        dx *= s
        dy *= s
    dw = tw - wz
    if dw > max_ang_step:
        dw = max_ang_step
    elif dw < -max_ang_step:
        dw = -max_ang_step
    return vx + dx, vy + dy, wz + dw


def limit_twist(
    current: Sequence[float] | np.ndarray,
    target: Sequence[float] | np.ndarray,
    max_lin_acc: float,
    max_ang_acc: float,
    dt: float,
) -> np.ndarray:
    """Move ``current`` toward ``target`` with |d(vx, vy)| <= max_lin_acc*dt and |d wz| <= max_ang_acc*dt.

    The linear limit bounds the norm of the planar change, so the direction of the change is kept.
    """
    c = _as3("current", current)
    t = _as3("target", target)
    if c.shape != (3,) or t.shape != (3,):
        raise ValueError(f"current/target: expected shape (3,), got {c.shape} and {t.shape}")
    for name, v in (("max_lin_acc", max_lin_acc), ("max_ang_acc", max_ang_acc), ("dt", dt)):
        if not (v >= 0 and math.isfinite(v)):
            raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
    out = limit_twist_scalar(*c.tolist(), *t.tolist(), max_lin_acc * dt, max_ang_acc * dt)
    return np.array(out, dtype=np.float64)


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle (rad) to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _v_coeffs(theta: float) -> tuple[float, float]:
    """(sin(t)/t, (1 - cos(t))/t), with series near t = 0."""
    if abs(theta) < 1e-6:
        t2 = theta * theta
        return 1.0 - t2 / 6.0, theta / 2.0 - theta * t2 / 24.0
    return math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta


def se2_exp_displacement(vx: float, vy: float, wz: float, dt: float) -> tuple[float, float, float]:
    """Body-frame displacement ``(dx, dy, dyaw)`` after moving with constant body twist for ``dt``."""
    theta = wz * dt
    a, b = _v_coeffs(theta)
    ux, uy = vx * dt, vy * dt
    return a * ux - b * uy, b * ux + a * uy, theta


def se2_log_twist(dx: float, dy: float, dyaw: float, dt: float) -> tuple[float, float, float]:
    """Constant body twist that moves by the body-frame displacement ``(dx, dy, dyaw)`` in ``dt``.

    Inverse of :func:`se2_exp_displacement` for |dyaw| < pi.
    """
    if not dt > 0:
        raise ValueError(f"dt: must be > 0, got {dt!r}")
    a, b = _v_coeffs(dyaw)
    det = a * a + b * b
    ux = (a * dx + b * dy) / det
    uy = (-b * dx + a * dy) / det
    return ux / dt, uy / dt, dyaw / dt


def relative_pose2d(pose0: Sequence[float], pose1: Sequence[float]) -> tuple[float, float, float]:
    """Pose1 expressed in the frame of pose0: ``(dx, dy, dyaw)`` with dyaw wrapped to [-pi, pi)."""
    x0, y0, th0 = float(pose0[0]), float(pose0[1]), float(pose0[2])
    ddx, ddy = float(pose1[0]) - x0, float(pose1[1]) - y0
    c, s = math.cos(th0), math.sin(th0)
    return c * ddx + s * ddy, -s * ddx + c * ddy, wrap_angle(float(pose1[2]) - th0)


def integrate_se2(
    pose: Sequence[float] | np.ndarray, twist_body: Sequence[float] | np.ndarray, dt: float
) -> np.ndarray:
    """Exact SE(2) integration: pose ``(x, y, yaw)`` after a constant body twist for ``dt`` seconds.

    The path is a circular arc (a straight line when wz = 0); the returned yaw is wrapped to [-pi, pi).
    """
    p = _as3("pose", pose)
    t = _as3("twist_body", twist_body)
    if p.shape != (3,) or t.shape != (3,):
        raise ValueError(f"pose/twist_body: expected shape (3,), got {p.shape} and {t.shape}")
    if not (math.isfinite(dt) and dt >= 0):
        raise ValueError(f"dt: must be a finite number >= 0, got {dt!r}")
    x, y, yaw = p.tolist()
    dx, dy, dth = se2_exp_displacement(*t.tolist(), dt)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle(yaw + dth)], dtype=np.float64)
