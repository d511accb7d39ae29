"""Wheel odometry: exact SE(2) integration of encoder wheel speeds with seeded slip noise.

Each control step the three wheel speeds are corrupted by a per-episode wheel-radius error
(``bias_std``, one draw per wheel at :meth:`WheelOdometry.reset`) and a per-step multiplicative slip
(``slip_std``), mapped to a body twist by the nominal forward kinematics and integrated exactly, so
the estimate drifts from ground truth the way a real base's odometry does. The state lives in the
``odom`` frame: where base_footprint stood when the episode started.
"""

from __future__ import annotations

import math

import numpy as np

from lt_env.config import OdometryConfig, RobotConfig
from lt_env.robot.kinematics import se2_exp_displacement, wheel_jacobian

__all__ = ["WheelOdometry"]


class WheelOdometry:
    """Dead reckoning from wheel speeds; state ``(x, y, yaw, vx, vy, wz)`` in the odom frame."""

    def __init__(self, config: OdometryConfig | None = None, robot: RobotConfig | None = None):
        self.config = config = config or OdometryConfig()
        self.robot = robot = robot or RobotConfig()
        for name in ("slip_std", "bias_std"):
            v = getattr(config, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"odometry.{name}: must be a finite number >= 0, got {v!r}")
        self._J_inv = np.linalg.inv(
            wheel_jacobian(robot.wheel_angles, robot.wheel_base_radius, robot.wheel_radius)
        )
        self._J_inv_rows = tuple(tuple(float(v) for v in row) for row in self._J_inv)
        self._rng: np.random.Generator | None = None
        self._bias = np.ones(3)
        self._state = np.zeros(6)

    @property
    def noisy(self) -> bool:
        """Whether any noise is applied."""
        c = self.config
        return c.enabled_noise and (c.slip_std > 0 or c.bias_std > 0)

    @property
    def wheel_scale(self) -> np.ndarray:
        """The per-episode wheel-radius factors (1 = exact) drawn at reset."""
        return self._bias.copy()

    @property
    def state(self) -> np.ndarray:
        """Current ``(x, y, yaw, vx, vy, wz)``."""
        return self._state.copy()

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Zero the pose and velocity; draw the per-episode wheel-radius errors from ``rng``."""
        if self.noisy:
            if not isinstance(rng, np.random.Generator):
                raise ValueError(f"rng: a numpy.random.Generator is needed when noise is on, got {rng!r}")
            self._bias = 1.0 + self.config.bias_std * rng.standard_normal(3)
        else:
            self._bias = np.ones(3)
        self._rng = rng
        self._state = np.zeros(6)

    def update(self, wheel_speeds: np.ndarray, dt: float) -> np.ndarray:
        """Integrate one control step of wheel speeds (rad/s) over ``dt`` s; return the new state."""
        w = np.asarray(wheel_speeds, dtype=np.float64)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise ValueError(f"wheel_speeds: expected 3 finite numbers, got {wheel_speeds!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: must be a finite number > 0, got {dt!r}")
        if self.noisy:
            if self._rng is None:
                raise ValueError("rng: call reset(rng) before update() when noise is on")
            w = w * self._bias
            if self.config.slip_std > 0:
                w = w * (1.0 + self.config.slip_std * self._rng.standard_normal(3))
        w0, w1, w2 = w.tolist()
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._J_inv_rows
        vx, vy, wz = a0 * w0 + a1 * w1 + a2 * w2, b0 * w0 + b1 * w1 + b2 * w2, c0 * w0 + c1 * w1 + c2 * w2
        x, y, yaw = self._state[:3].tolist()
        dx, dy, dth = se2_exp_displacement(vx, vy, wz, dt)
        c, s = math.cos(yaw), math.sin(yaw)
        yaw = (yaw + dth + math.pi) % (2.0 * math.pi) - math.pi
        self._state = np.array([x + c * dx - s * dy, y + s * dx + c * dy, yaw, vx, vy, wz])
        return self._state.copy()
