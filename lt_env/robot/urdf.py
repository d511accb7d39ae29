"""URDF of the Care-O-bot-4-like base, generated from :class:`RobotConfig` and the camera mounts.

The camera mounts are configurable, so the URDF text is built here; ``assets/robots/cob4_base.urdf``
is this generator's output for the defaults (a test keeps the two equal). The frame tree follows
REP-105 / REP-103::

    base_footprint (root, on the floor)
      base_link (same origin; mount positions are given in it)
        base_chassis_link (wheel axle height)  -> wheel_<i>_link (continuous)
        torso_link (mast and camera arms)
        camera_<name>_link (x forward, y left, z up) -> camera_<name>_optical_frame (z fwd, x right, y down)

Visuals are a handful of primitives, and nothing of the robot lies in front of a camera lens, so the
robot never occludes its own cameras.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lt_env.config import CameraMount, RobotConfig

__all__ = [
    "ROOT_LINK",
    "BASE_LINK",
    "CHASSIS_LINK",
    "TORSO_LINK",
    "OPTICAL_RPY",
    "BASE_CLEARANCE",
    "BASE_TOP",
    "TILT_INERTIA_SCALE",
    "UrdfJoint",
    "UrdfModel",
    "build_urdf",
    "parse_urdf",
    "camera_link_name",
    "optical_frame_name",
    "wheel_link_name",
    "wheel_joint_name",
    "rpy_to_matrix",
    "transform",
]

ROOT_LINK = "base_footprint"
BASE_LINK = "base_link"
CHASSIS_LINK = "base_chassis_link"
TORSO_LINK = "torso_link"
OPTICAL_RPY = (-math.pi / 2.0, 0.0, -math.pi / 2.0)  # camera link -> optical frame (REP-103)

BASE_CLEARANCE = 0.03  # m, gap between floor and the base's collision shell (wheels have no collision)
BASE_TOP = 0.40  # m, top of the round base
SKIRT_TOP = 0.22  # m, top of the full-radius lower skirt (below the low camera's view)
UPPER_RADIUS = 0.22  # m, radius of the upper base shell
MAST_RADIUS = 0.09  # m
BASE_MASS = 120.0  # kg, round base (Care-O-bot 4 base is ~ 150 kg with batteries)
TORSO_MASS = 25.0  # kg
# Roll/pitch inertia factor of base and torso: stands in for the wheel support the floating collision
# shell lacks, so a side impact barely rocks the base before the upright correction acts.
TILT_INERTIA_SCALE = 50.0
WHEEL_WIDTH = 0.04  # m
WHEEL_MASS = 1.5  # kg
_ROOT_MASS = 0.01  # kg, base_footprint (a zero-mass root would make PyBullet fix the body to the world)
_NAME_RE = re.compile(r"^[A-Za-z0-9_]+$")

_MATERIALS = {
    "dark": (0.15, 0.15, 0.17, 1.0),
    "light": (0.82, 0.83, 0.85, 1.0),
    "white": (0.95, 0.95, 0.95, 1.0),
    "black": (0.05, 0.05, 0.05, 1.0),
}


def camera_link_name(name: str) -> str:
    """``camera_<name>_link``."""
    return f"camera_{name}_link"


def optical_frame_name(name: str) -> str:
    """``camera_<name>_optical_frame``."""
    return f"camera_{name}_optical_frame"


def wheel_link_name(i: int) -> str:
    """``wheel_<i>_link``."""
    return f"wheel_{i}_link"


def wheel_joint_name(i: int) -> str:
    """``wheel_<i>_joint``."""
    return f"wheel_{i}_joint"


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def transform(xyz: Sequence[float], rpy: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 homogeneous transform from a translation and URDF rpy."""
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(*rpy)
    T[:3, 3] = xyz
    return T


def _f(v: float) -> str:
    s = f"{v:.9f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _vec(v: Sequence[float]) -> str:
    return " ".join(_f(x) for x in v)


def _inertial(mass: float, xyz: Sequence[float], ixx: float, iyy: float, izz: float) -> str:
    return (
        f'    <inertial><origin xyz="{_vec(xyz)}" rpy="0 0 0"/><mass value="{_f(mass)}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>\n'
    )


def _cyl_inertial(mass: float, xyz: Sequence[float], r: float, h: float, tilt: float = 1.0) -> str:
    i_side = tilt * mass * (3 * r * r + h * h) / 12.0
    return _inertial(mass, xyz, i_side, i_side, 0.5 * mass * r * r)


def _geom(kind: str, dims: Sequence[float]) -> str:
    if kind == "cylinder":
        return f'<cylinder radius="{_f(dims[0])}" length="{_f(dims[1])}"/>'
    return f'<box size="{_vec(dims)}"/>'


def _visual(kind: str, dims: Sequence[float], xyz: Sequence[float], rpy: Sequence[float], mat: str) -> str:
    return (
        f'    <visual><origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/><geometry>{_geom(kind, dims)}</geometry>'
        f'<material name="{mat}"/></visual>\n'
    )


def _collision(kind: str, dims: Sequence[float], xyz: Sequence[float], rpy: Sequence[float]) -> str:
    return (
        f'    <collision><origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>'
        f"<geometry>{_geom(kind, dims)}</geometry></collision>\n"
    )


def _frame_link(name: str, body: str = "", mass: float = 0.0) -> str:
    # Frames under fixed joints are massless, so merging them leaves the root's inertial frame at the
    # base_footprint origin (PyBullet's pose of a body is its root's inertial frame).
    inertial = _inertial(mass, (0, 0, 0), 1e-6 * mass, 1e-6 * mass, 1e-6 * mass)
    return f'  <link name="{name}">\n{inertial}{body}  </link>\n'


def _joint(name: str, kind: str, parent: str, child: str, xyz, rpy=(0.0, 0.0, 0.0), axis=None) -> str:
    ax = f'<axis xyz="{_vec(axis)}"/>' if axis is not None else ""
    return (
        f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>{ax}</joint>\n'
    )


def _check(config: RobotConfig, mounts: Sequence[CameraMount]) -> None:
    if not config.base_radius > 0:
        raise ValueError(f"robot.base_radius: must be > 0, got {config.base_radius!r}")
    if not 0 < config.wheel_base_radius < config.base_radius:
        raise ValueError(
            f"robot.wheel_base_radius: must be in (0, base_radius={config.base_radius}), "
            f"got {config.wheel_base_radius!r}"
        )
    if not 0 < config.wheel_radius < BASE_TOP / 2:
        raise ValueError(f"robot.wheel_radius: must be in (0, {BASE_TOP / 2}), got {config.wheel_radius!r}")
    names = [m.name for m in mounts]
    for n in names:
        if not _NAME_RE.match(n):
            raise ValueError(f"mounts: camera name {n!r} must match [A-Za-z0-9_]+")
    if len(set(names)) != len(names):
        raise ValueError(f"mounts: duplicate camera names in {names!r}")
    for m in mounts:
        if len(m.xyz) != 3 or not all(math.isfinite(v) for v in (*m.xyz, m.roll, m.pitch, m.yaw)):
            raise ValueError(f"mounts: camera {m.name!r} needs a finite xyz (3) and angles, got {m!r}")
        if m.xyz[2] <= 0:
            raise ValueError(f"mounts: camera {m.name!r} must be above the floor, got z={m.xyz[2]!r}")


def build_urdf(config: RobotConfig, mounts: Sequence[CameraMount]) -> str:
    """URDF text of the base for these wheel dimensions and camera mounts (deterministic)."""
    _check(config, mounts)
    r_base = config.base_radius
    low = [m for m in mounts if m.xyz[2] < BASE_TOP + 0.02]
    high = [m for m in mounts if m.xyz[2] >= BASE_TOP + 0.02]
    # Keep the base visuals out of the low cameras' view: skirt below them, upper shell behind them.
    skirt_top = min([SKIRT_TOP] + [m.xyz[2] - 0.06 for m in low])
    skirt_top = max(skirt_top, BASE_CLEARANCE + 0.05)
    upper_r = min([UPPER_RADIUS] + [math.hypot(m.xyz[0], m.xyz[1]) - 0.04 for m in low])
    upper_r = max(upper_r, 0.05)

    out = ['<?xml version="1.0"?>\n', "<!-- Generated by lt_env/robot/urdf.py; do not edit by hand. -->\n"]
    out.append('<robot name="cob4_base">\n')
    for name, rgba in _MATERIALS.items():
        out.append(f'  <material name="{name}"><color rgba="{_vec(rgba)}"/></material>\n')

    out.append(_frame_link(ROOT_LINK, mass=_ROOT_MASS))
    out.append(_joint("base_footprint_joint", "fixed", ROOT_LINK, BASE_LINK, (0, 0, 0)))

    # Round base: full-radius skirt, narrower upper shell, one collision cylinder for the whole base.
    h_skirt = skirt_top - BASE_CLEARANCE
    h_upper = BASE_TOP - skirt_top
    h_col = BASE_TOP - BASE_CLEARANCE
    body = _cyl_inertial(BASE_MASS, (0, 0, BASE_CLEARANCE + h_col / 2), r_base, h_col, TILT_INERTIA_SCALE)
    body += _visual("cylinder", (r_base, h_skirt), (0, 0, BASE_CLEARANCE + h_skirt / 2), (0, 0, 0), "dark")
    body += _visual("cylinder", (upper_r, h_upper), (0, 0, skirt_top + h_upper / 2), (0, 0, 0), "light")
    body += _collision("cylinder", (r_base, h_col), (0, 0, BASE_CLEARANCE + h_col / 2), (0, 0, 0))
    out.append(f'  <link name="{BASE_LINK}">\n{body}  </link>\n')

    out.append(_frame_link(CHASSIS_LINK))
    out.append(_joint("base_chassis_joint", "fixed", BASE_LINK, CHASSIS_LINK, (0, 0, config.wheel_radius)))
    r_w, w_w = config.wheel_radius, WHEEL_WIDTH
    for i, th in enumerate(config.wheel_angles):
        i_ax = 0.5 * WHEEL_MASS * r_w * r_w
        i_sd = WHEEL_MASS * (3 * r_w * r_w + w_w * w_w) / 12.0
        wheel = _inertial(WHEEL_MASS, (0, 0, 0), i_ax, i_sd, i_sd)
        wheel += _visual("cylinder", (r_w, w_w), (0, 0, 0), (0, math.pi / 2, 0), "black")
        out.append(f'  <link name="{wheel_link_name(i)}">\n{wheel}  </link>\n')
        # Joint x axis points radially outward; rotating about -x rolls the wheel along +tangent.
        xyz = (config.wheel_base_radius * math.cos(th), config.wheel_base_radius * math.sin(th), 0.0)
        out.append(
            _joint(
                wheel_joint_name(i),
                "continuous",
                CHASSIS_LINK,
                wheel_link_name(i),
                xyz,
                (0, 0, th),
                (-1, 0, 0),
            )
        )

    # Mast up to the highest camera, with one arm per high camera ending just behind its lens.
    torso = ""
    if high:
        mast_top = max(m.xyz[2] for m in high) + 0.06
        h_mast = mast_top - BASE_TOP
        torso += _cyl_inertial(
            TORSO_MASS, (0, 0, BASE_TOP + h_mast / 2), MAST_RADIUS, h_mast, TILT_INERTIA_SCALE
        )
        torso += _visual("cylinder", (MAST_RADIUS, h_mast), (0, 0, BASE_TOP + h_mast / 2), (0, 0, 0), "light")
        torso += _collision("cylinder", (MAST_RADIUS, h_mast), (0, 0, BASE_TOP + h_mast / 2), (0, 0, 0))
        for m in high:
            fwd = rpy_to_matrix(m.roll, m.pitch, m.yaw)[:, 0]
            hx, hy = fwd[0], fwd[1]
            hn = math.hypot(hx, hy) or 1.0
            ex, ey = m.xyz[0] - 0.04 * hx / hn, m.xyz[1] - 0.04 * hy / hn
            length = math.hypot(ex, ey)
            if length > MAST_RADIUS:
                c = (ex / 2, ey / 2, m.xyz[2])
                rpy = (0.0, 0.0, math.atan2(ey, ex))
                torso += _visual("box", (length, 0.10, 0.08), c, rpy, "white")
                torso += _collision("box", (length, 0.10, 0.08), c, rpy)
    else:
        torso += _inertial(TORSO_MASS, (0, 0, BASE_TOP), 0.1, 0.1, 0.1)
    out.append(f'  <link name="{TORSO_LINK}">\n{torso}  </link>\n')
    out.append(_joint("torso_joint", "fixed", BASE_LINK, TORSO_LINK, (0, 0, 0)))

    for m in mounts:
        # D435-sized housing behind the lens (x < 0 in the camera link), never in its own view.
        housing = _visual("box", (0.025, 0.09, 0.025), (-0.0135, 0, 0), (0, 0, 0), "dark")
        out.append(_frame_link(camera_link_name(m.name), housing))
        out.append(
            _joint(
                f"camera_{m.name}_joint",
                "fixed",
                BASE_LINK,
                camera_link_name(m.name),
                m.xyz,
                (m.roll, m.pitch, m.yaw),
            )
        )
        out.append(_frame_link(optical_frame_name(m.name)))
        out.append(
            _joint(
                f"camera_{m.name}_optical_joint",
                "fixed",
                camera_link_name(m.name),
                optical_frame_name(m.name),
                (0, 0, 0),
                OPTICAL_RPY,
            )
        )
    out.append("</robot>\n")
    return "".join(out)


@dataclass(frozen=True)
class UrdfJoint:
    """One joint of a parsed URDF: its type, parent/child links, origin transform and axis."""

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray  # 4x4, parent link -> child link at joint position 0
    axis: tuple[float, float, float]


class UrdfModel:
    """The kinematic tree of a URDF (links, joints), for fixed transforms between named frames."""

    def __init__(self, links: Sequence[str], joints: Sequence[UrdfJoint]):
        self.links = tuple(links)
        self.joints = {j.child: j for j in joints}
        children = set(self.joints)
        roots = [name for name in self.links if name not in children]
        if len(roots) != 1:
            raise ValueError(f"urdf: expected exactly one root link, got {roots!r}")
        self.root = roots[0]
        self._cache: dict[str, np.ndarray] = {}

    def T_root(self, link: str) -> np.ndarray:
        """4x4 transform root -> ``link`` with every movable joint at position 0."""
        if link not in self.links:
            raise ValueError(f"link_name: unknown link {link!r} (known: {sorted(self.links)})")
        if link not in self._cache:
            T = np.eye(4)
            name = link
            while name != self.root:
                j = self.joints[name]
                T = j.origin @ T
                name = j.parent
            self._cache[link] = T
        return self._cache[link].copy()

    def T(self, parent: str, link: str) -> np.ndarray:
        """4x4 transform ``parent`` -> ``link`` (movable joints at position 0)."""
        return np.linalg.inv(self.T_root(parent)) @ self.T_root(link)


def _floats(text: str | None, n: int, default: float, where: str) -> tuple[float, ...]:
    if text is None:
        return (default,) * n
    vals = text.split()
    if len(vals) != n:
        raise ValueError(f"urdf: {where}: expected {n} numbers, got {text!r}")
    return tuple(float(v) for v in vals)


def parse_urdf(text: str) -> UrdfModel:
    """Parse link names and joint origins of a URDF (only what frame transforms need)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise ValueError(f"urdf: not valid XML: {e}") from e
    links = [el.get("name", "") for el in root.findall("link")]
    joints = []
    for el in root.findall("joint"):
        name = el.get("name", "?")
        parent, child, origin = el.find("parent"), el.find("child"), el.find("origin")
        if parent is None or child is None:
            raise ValueError(f"urdf: joint {name!r} needs a parent and a child")
        xyz = _floats(None if origin is None else origin.get("xyz"), 3, 0.0, f"joint {name!r} origin xyz")
        rpy = _floats(None if origin is None else origin.get("rpy"), 3, 0.0, f"joint {name!r} origin rpy")
        ax = el.find("axis")
        axis = _floats(None if ax is None else ax.get("xyz"), 3, 0.0, f"joint {name!r} axis")
        if ax is None:
            axis = (1.0, 0.0, 0.0)
        joints.append(
            UrdfJoint(
                name,
                el.get("type", "fixed"),
                parent.get("link", ""),
                child.get("link", ""),
                transform(xyz, rpy),
                axis,
            )  # fmt: skip
        )
    return UrdfModel(links, joints)
