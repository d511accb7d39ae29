"""The Care-O-bot-4-like omnidirectional base: URDF, kinematics, PyBullet controller, wheel odometry."""

from __future__ import annotations

from lt_env.robot.base import ROBOT_COLLISION_GROUP, OmniBase
from lt_env.robot.kinematics import (
    integrate_se2,
    limit_twist,
    twist_to_wheel_speeds,
    wheel_speeds_to_twist,
)
from lt_env.robot.odometry import WheelOdometry
from lt_env.robot.urdf import build_urdf, camera_link_name, optical_frame_name

__all__ = [
    "OmniBase",
    "ROBOT_COLLISION_GROUP",
    "WheelOdometry",
    "build_urdf",
    "camera_link_name",
    "optical_frame_name",
    "integrate_se2",
    "limit_twist",
    "twist_to_wheel_speeds",
    "wheel_speeds_to_twist",
]
