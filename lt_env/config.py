"""Typed, frozen configuration of the environment, with strict merging of overrides.

Every field has a default and a unit. ``make_config(**kwargs)`` is what ``gym.make(..., **kwargs)``
calls: flat keys for the common options, nested dicts for the parts; an unknown key or a value of
the wrong type raises :class:`ConfigError` naming the key path and the value.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any

# Intel RealSense D435 colour intrinsics at 640x480 (the thesis's camera info, Codeausschnitt 4).
D435_WIDTH = 640
D435_HEIGHT = 480
D435_K = (
    (615.256103515625, 0.0, 322.1002502441406),
    (0.0, 615.34765625, 249.78524780273438),
    (0.0, 0.0, 1.0),
)


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names the key path and the value."""


@dataclass(frozen=True)
class CameraMount:
    """Where a camera sits on the robot: ``camera_<name>_link`` relative to ``base_link``.

    The camera link follows REP-103 body axes (x forward, y left, z up); its optical frame is
    z forward, x right, y down. ``pitch`` > 0 tilts the camera down (rotation about +y).
    """

    name: str
    xyz: tuple[float, float, float]  # m, in base_link
    roll: float = 0.0  # rad
    pitch: float = 0.0  # rad, positive looks down
    yaw: float = 0.0  # rad


DEFAULT_MOUNTS = (
    # High camera above the base, tilted slightly down.
    CameraMount("top", (0.22, 0.0, 1.10), pitch=math.radians(20.0)),
    # Low camera at the front of the base, tilted slightly up.
    CameraMount("bottom", (0.27, 0.0, 0.28), pitch=math.radians(-15.0)),
)


@dataclass(frozen=True)
class DepthNoiseConfig:
    """D435-like depth noise: axial sigma(z) = z^2 * subpixel / (f * baseline), quantisation, edge dropout."""

    enabled: bool = True
    subpixel: float = 0.1  # px, stereo matching RMS subpixel error
    baseline: float = 0.050  # m, D435 stereo baseline
    stereo_hfov_deg: float = 87.0  # deg, horizontal FOV of the D435 depth imagers (sets f in the formula)
    stereo_width: int = 640  # px, width the stereo matcher runs at; smaller renders are views of that stream
    depth_unit: float = 0.001  # m, quantisation step of the reported depth (D435 z16 unit)
    edge_dropout: float = 0.5  # probability of dropping a pixel on a depth discontinuity
    edge_threshold: float = 0.05  # relative depth jump that counts as a discontinuity
    scale: float = 1.0  # multiplier on sigma (sensor ageing)


@dataclass(frozen=True)
class CameraConfig:
    """An RGB-D camera modelled on the D435; K scales with the resolution."""

    width: int = D435_WIDTH  # px
    height: int = D435_HEIGHT  # px
    K: tuple[tuple[float, float, float], ...] = D435_K  # intrinsics at base_width x base_height
    base_width: int = D435_WIDTH  # px, resolution K is given for
    base_height: int = D435_HEIGHT  # px
    min_depth: float = 0.2  # m, closer than this reads 0 (invalid), like a RealSense
    max_depth: float = 10.0  # m, farther than this reads 0
    near: float = 0.05  # m, render near plane
    far: float = 30.0  # m, render far plane
    noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)


@dataclass(frozen=True)
class RobotConfig:
    """Care-O-bot-4-like omni base driven by a normalised twist."""

    urdf: str = "robots/cob4_base.urdf"  # relative to assets/
    max_linear_speed: float = 1.0  # m/s, |vx|, |vy| at action 1
    max_angular_speed: float = 1.5  # rad/s, |wz| at action 1
    max_linear_accel: float = 1.5  # m/s^2
    max_angular_accel: float = 3.0  # rad/s^2
    wheel_radius: float = 0.06  # m
    wheel_base_radius: float = 0.23  # m, centre to wheel contact
    wheel_angles: tuple[float, float, float] = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)  # rad
    base_radius: float = 0.30  # m, collision footprint


@dataclass(frozen=True)
class OdometryConfig:
    """Wheel odometry from wheel speeds with seeded multiplicative slip noise."""

    enabled_noise: bool = True
    slip_std: float = 0.02  # relative std of each wheel's speed per control step
    bias_std: float = 0.01  # relative std of a per-episode wheel-radius error


@dataclass(frozen=True)
class TaskConfig:
    """Weights of the reward terms."""

    coverage_cell: float = 1.0  # m, size of the grid cells counted as explored
    coverage_weight: float = 1.0  # reward per newly visited cell
    collision_weight: float = -1.0  # reward per step in contact with the world


@dataclass(frozen=True)
class EnvConfig:
    """Top-level environment configuration."""

    scenario: str = "warehouse"  # name in assets/scenarios/ or a path to a YAML file
    control_hz: float = 30.0  # env steps per simulated second
    physics_hz: float = 240.0  # physics substeps per simulated second
    cameras: tuple[str, ...] = ("top", "bottom")  # enabled cameras, subset of mount names
    mounts: tuple[CameraMount, ...] = DEFAULT_MOUNTS
    camera: CameraConfig = field(default_factory=CameraConfig)
    renderer: str = "auto"  # "auto" | "tiny" | "egl"
    robot: RobotConfig = field(default_factory=RobotConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    render_width: int = 640  # px, render_mode="rgb_array" picture
    render_height: int = 480  # px
    render_view: str = "follow"  # "follow" (third person) | "top"
    # Per-camera instance masks in info / ground_truth(); False makes them only on the steps the schedule
    # needs them and leaves "masks" empty.
    ground_truth_masks: bool = True
    # How masks are made: "render" (the renderer's seg pass), "raster" (the world's meshes z-buffered on the
    # CPU: no second EGL draw; ~1 pixel in 10^4 differs from the seg pass), "auto" (raster with EGL).
    mask_source: str = "auto"


# Flat shortcuts accepted by make_config / gym.make, mapped to key paths.
_SHORTCUTS: dict[str, tuple[str, ...]] = {
    "width": ("camera", "width"),
    "height": ("camera", "height"),
    "depth_noise": ("camera", "noise", "enabled"),
    "odometry_noise": ("odometry", "enabled_noise"),
}


def _check_type(value: Any, tp: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key '{path}': expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(f"config key '{path}': expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key '{path}': expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{path}': expected true/false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{path}': expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config key '{path}': expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check_type(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"config key '{path}': expected {len(args)} values, got {value!r}")
        return tuple(_check_type(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=False)))
    if origin in (typing.Union, types.UnionType):
        errors = []
        for a in typing.get_args(tp):
            if a is type(None) and value is None:
                return None
            try:
                return _check_type(value, a, path)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(f"config key '{path}': {value!r} matches none of {tp}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"config key '{path}': expected a mapping, got {value!r}")
        return merge(tp(), value, path) if _has_defaults(tp) else from_dict(tp, value, path)
    return value


def _has_defaults(cls: type) -> bool:
    return all(
        f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        for f in dataclasses.fields(cls)
    )


def from_dict(cls: type, data: dict, path: str = "") -> Any:
    """Build dataclass ``cls`` from a dict, strictly (every required key, no unknown key)."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise ConfigError(f"config key '{_join(path, key)}': unknown key (known: {sorted(names)})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            kwargs[f.name] = _check_type(data[f.name], hints[f.name], _join(path, f.name))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"config key '{_join(path, f.name)}': required key missing")
    return cls(**kwargs)


def merge(base: Any, overrides: dict, path: str = "") -> Any:
    """Return ``base`` (a dataclass instance) with ``overrides`` applied strictly and recursively."""
    hints = typing.get_type_hints(type(base))
    names = {f.name for f in dataclasses.fields(base)}
    changes = {}
    for key, value in overrides.items():
        if key not in names:
            raise ConfigError(f"config key '{_join(path, key)}': unknown key (known: {sorted(names)})")
        current = getattr(base, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            changes[key] = merge(current, value, _join(path, key))
        else:
            changes[key] = _check_type(value, hints[key], _join(path, key))
    return dataclasses.replace(base, **changes)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def make_config(config: EnvConfig | None = None, **kwargs: Any) -> EnvConfig:
    """Build an :class:`EnvConfig` from defaults plus keyword overrides (flat shortcuts or nested dicts)."""
    nested: dict[str, Any] = {}
    for key, value in kwargs.items():
        path = _SHORTCUTS.get(key, (key,))
        node = nested
        for part in path[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"config key '{key}': conflicts with '{part}' given as a value")
        node[path[-1]] = value
    cfg = merge(config or EnvConfig(), nested)
    validate(cfg)
    return cfg


def validate(cfg: EnvConfig) -> None:
    """Range checks that types alone cannot express."""
    positive = {
        "control_hz": cfg.control_hz,
        "physics_hz": cfg.physics_hz,
        "camera.width": cfg.camera.width,
        "camera.height": cfg.camera.height,
        "camera.near": cfg.camera.near,
        "robot.max_linear_speed": cfg.robot.max_linear_speed,
        "robot.max_angular_speed": cfg.robot.max_angular_speed,
        "robot.max_linear_accel": cfg.robot.max_linear_accel,
        "robot.max_angular_accel": cfg.robot.max_angular_accel,
        "robot.wheel_radius": cfg.robot.wheel_radius,
        "render_width": cfg.render_width,
        "render_height": cfg.render_height,
    }
    for key, value in positive.items():
        if value <= 0:
            raise ConfigError(f"config key '{key}': must be > 0, got {value!r}")
    ratio = cfg.physics_hz / cfg.control_hz
    if abs(ratio - round(ratio)) > 1e-9:
        raise ConfigError(
            "config key 'control_hz': physics_hz / control_hz must be an integer, "
            f"got {cfg.physics_hz}/{cfg.control_hz}"
        )
    if not cfg.camera.near < cfg.camera.min_depth < cfg.camera.max_depth < cfg.camera.far:
        raise ConfigError(
            "config key 'camera': need near < min_depth < max_depth < far, got "
            f"{cfg.camera.near}, {cfg.camera.min_depth}, {cfg.camera.max_depth}, {cfg.camera.far}"
        )
    if not 0.0 < cfg.camera.noise.stereo_hfov_deg < 180.0:
        raise ConfigError(
            f"config key 'camera.noise.stereo_hfov_deg': must be in (0, 180), got {cfg.camera.noise.stereo_hfov_deg!r}"
        )
    if cfg.camera.noise.stereo_width <= 0:
        raise ConfigError(
            f"config key 'camera.noise.stereo_width': must be > 0, got {cfg.camera.noise.stereo_width!r}"
        )
    names = [m.name for m in cfg.mounts]
    for cam in cfg.cameras:
        if cam not in names:
            raise ConfigError(f"config key 'cameras': unknown camera {cam!r} (mounts: {names})")
    if len(set(cfg.cameras)) != len(cfg.cameras):
        raise ConfigError(f"config key 'cameras': duplicate names in {cfg.cameras!r}")
    if cfg.renderer not in ("auto", "tiny", "egl"):
        raise ConfigError(f"config key 'renderer': expected 'auto', 'tiny' or 'egl', got {cfg.renderer!r}")
    if cfg.mask_source not in ("auto", "render", "raster"):
        raise ConfigError(
            f"config key 'mask_source': expected 'auto', 'render' or 'raster', got {cfg.mask_source!r}"
        )
    if cfg.render_view not in ("follow", "top"):
        raise ConfigError(f"config key 'render_view': expected 'follow' or 'top', got {cfg.render_view!r}")
