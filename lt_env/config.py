"""Typed, frozen configuration of the environment, with strict merging of overrides.

Every field has a default and a unit. ``make_config(**kwargs)`` is what ``gym.make(..., **kwargs)``
calls: flat keys for the common options, nested dicts for the parts; an unknown key or a value of
the wrong type raises :class:`ConfigError` naming the key path and the value (:mod:`lt_env.reader`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from lt_env.reader import DeclarationError, Reader

# Intel RealSense D435 colour intrinsics at 640x480 (the thesis's camera info, Codeausschnitt 4).
D435_WIDTH = 640
D435_HEIGHT = 480
D435_K = (
    (615.256103515625, 0.0, 322.1002502441406),
    (0.0, 615.34765625, 249.78524780273438),
    (0.0, 0.0, 1.0),
)


SENSOR_MODELS = ("d435", "axial")  # CameraConfig.model


class ConfigError(DeclarationError):
    """A configuration value or key is invalid; the message names the key path and the value."""

    kind = "config"


_SOURCE = "<gym.make keyword arguments>"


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
    """D435 depth noise (:mod:`lt_env.sensors.d435`): stereo-matching error in the disparity domain, then dropout.

    Every source has its off switch (0); ``enabled=False`` gives exact depth. With the sources below the
    first block off (or ``CameraConfig.model="axial"``) the model is the white axial one of
    :mod:`lt_env.sensors.depth_noise`, bit for bit.
    """

    enabled: bool = True
    # sigma_z(z) = scale * z^2 * subpixel / (f * baseline): Intel, "Tuning depth cameras for best performance".
    subpixel: float = 0.1  # px, stereo matching RMS subpixel error (Intel's tuning paper: 0.08-0.1 on texture)
    baseline: float = 0.050  # m, D435 stereo baseline (Intel D400 datasheet)
    stereo_hfov_deg: float = 87.0  # deg, horizontal FOV of the D435 depth imagers (sets f in the formula)
    stereo_width: int = 640  # px, width the stereo matcher runs at; smaller renders are views of that stream
    depth_unit: float = 0.001  # m, quantisation step of the reported depth (D435 z16 unit)
    edge_dropout: float = 0.5  # probability of dropping a pixel on a depth discontinuity (measured, issue 24)
    edge_threshold: float = 0.05  # relative depth jump that counts as a discontinuity
    scale: float = 1.0  # multiplier on sigma (sensor ageing)
    # The stereo model's own sources (0 turns each off):
    correlation_window: float = 9.0  # stereo px, the census window errors share (librealsense D400 presets: 9x9)
    disparity_step: float = 1.0 / 32.0  # px, D400 disparity resolution (librealsense: 5 fractional bits)
    incidence_coeff: float = 0.053  # x theta^2/(pi/2-theta)^2 at 1 m (Nguyen, Izadi, Lovell 2012, relative to axial)
    low_return_dropout: float = 0.9  # P(invalid) on low-IR-return materials (black reads as holes: librealsense #9737)


@dataclass(frozen=True)
class ColourConfig:
    """The D435 colour sensor (OV2740): shot and read noise at the auto-exposure's gain, and motion blur.

    Photon transfer (EMVA 1288): var(DN) = K v + (K read_noise)^2 with K = gain * 255 / full_well DN per
    electron. Auto-exposure lengthens the exposure as the light dims, up to ``max_exposure_ms``, and then
    raises the gain; the picture's brightness is the renderer's (the lighting presets set it).
    """

    shot_noise: bool = True  # shot + read noise (off: the colour frame only gets the sensor ageing's noise)
    full_well: float = 10000.0  # e- at grey level 255: 1-2 levels of noise at mid grey in daylight (issue 24)
    read_noise: float = 2.0  # e- RMS, typical of 1.4 um CMOS pixels (EMVA 1288 data sheets)
    exposure_ms: float = 15.6  # ms under the reference daylight: librealsense's colour exposure default 156 x 100 us
    max_exposure_ms: float = 33.3  # ms, one frame at 30 fps: longer needs gain
    max_gain: float = 16.0  # analogue gain ceiling of the auto-exposure
    motion_blur: bool = True  # blur by the camera's motion during the exposure (needs the frame times)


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
    # "d435": every source of `noise` and `colour` as configured; "axial": the sensor model of earlier
    # releases (white axial depth noise, quantisation, edge dropout; colour only with the ageing's noise),
    # which gives their frames bit for bit.
    model: str = "d435"
    noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    colour: ColourConfig = field(default_factory=ColourConfig)


@dataclass(frozen=True)
class RobotConfig:
    """Care-O-bot-4-like omni base driven by a normalised twist."""

    urdf: str = "robots/cob4_base.urdf"  # relative to assets/
    max_linear_speed: float = 1.0  # m/s, |vx|, |vy| at action 1
    max_angular_speed: float = 1.5  # rad/s, |wz| at action 1
    # Shares of max_linear_speed at action vx = -1 (backwards) and |vy| = 1 (sideways): below 1 the base moves
    # mostly where its cameras look, as Habitat's PointNav agents (forward and turns) and nav stacks with a
    # forward-only sensor (move_base's backward speed limit) do
    reverse_share: float = 1.0
    lateral_share: float = 1.0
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


TASKS = ("exploration", "patrol", "pointnav", "changefind")  # names of the tasks (lt_env.tasks.TASKS)
PROFILES = ("rgbd", "depth", "scan", "state")  # observation profiles (lt_env.observations.PROFILES)
SESSION_MODES = ("advancing", "fixed", "random")


@dataclass(frozen=True)
class SessionPolicy:
    """Which session an unseeded ``reset()`` starts (a ``session`` reset option always wins).

    ``advancing``: the run's next session (a seeded reset: session 0); ``fixed``: always ``session``;
    ``random``: uniform over ``low..high`` (inclusive). ``new_run``: an unseeded reset also starts a new run,
    its seed drawn from the env's ``np_random`` (a new base layout every episode).
    """

    mode: str = "advancing"
    session: int = 0
    low: int = 0
    high: int = 0
    new_run: bool = False


@dataclass(frozen=True)
class ExplorationWeights:
    """Weights of the exploration reward terms (same names as the terms)."""

    coverage: float = 1.0  # per newly visited floor cell
    collision: float = -1.0  # per step in contact with the world


@dataclass(frozen=True)
class ExplorationConfig:
    """The bare env's reward (``LTWarehouse-v0``): new floor cells; never ends by itself, reports no measures."""

    coverage_cell: float = 1.0  # m, size of the grid cells counted as explored
    weights: ExplorationWeights = field(default_factory=ExplorationWeights)
    sessions: SessionPolicy = field(default_factory=SessionPolicy)


@dataclass(frozen=True)
class PatrolConfig:
    """Patrol: cover the scenario's patrol route (its aisles); success at ``success_coverage`` of its cells."""

    coverage_cell: float = 1.0  # m
    success_coverage: float = 0.9  # fraction of the route's cells visited for success
    end_on_collision: bool = True
    weights: ExplorationWeights = field(default_factory=ExplorationWeights)
    sessions: SessionPolicy = field(default_factory=lambda: SessionPolicy(mode="random", low=0, high=5, new_run=True))


@dataclass(frozen=True)
class PointNavWeights:
    """Weights of the PointNav reward terms (same names as the terms)."""

    progress: float = 1.0  # per metre of geodesic distance to the goal gained
    success: float = 10.0  # once, on reaching the goal
    collision: float = -1.0  # per step in contact with the world
    time: float = -0.01  # per step


@dataclass(frozen=True)
class PointNavConfig:
    """PointNav: reach a goal on the free floor, sampled with the start pose; success within ``success_distance``."""

    success_distance: float = 0.3  # m, Euclidean, robot centre to goal
    min_distance: float = 1.0  # m, geodesic start -> goal
    max_distance: float = 10.0  # m
    clearance: float = 0.5  # m, least distance of a start or a goal from any obstacle
    lane_clearance: float = 1.5  # m, starts and goals keep this far from the actors' paths
    map_resolution: float = 0.2  # m, cell of the free-floor map the geodesic distance runs on
    end_on_collision: bool = True
    weights: PointNavWeights = field(default_factory=PointNavWeights)
    sessions: SessionPolicy = field(default_factory=lambda: SessionPolicy(mode="random", low=0, high=5, new_run=True))


@dataclass(frozen=True)
class ChangeFindWeights:
    """Weights of the ChangeFind reward terms (same names as the terms)."""

    found: float = 1.0  # per changed object brought into view for the first time
    success: float = 5.0  # once, when every changed object of the areas was seen
    collision: float = -1.0  # per step in contact with the world
    time: float = -0.01  # per step


@dataclass(frozen=True)
class ChangeFindConfig:
    """ChangeFind: in session k >= 1, see every object of ``areas`` that changed since session k-1."""

    areas: tuple[str, ...] = ("C", "D")  # rack areas (scenario ``racks[].area``) whose changes count
    view_distance: float = 4.0  # m, camera to object centre, farthest a sighting counts
    end_on_collision: bool = True
    weights: ChangeFindWeights = field(default_factory=ChangeFindWeights)
    sessions: SessionPolicy = field(default_factory=lambda: SessionPolicy(mode="random", low=1, high=3, new_run=True))


@dataclass(frozen=True)
class ObservationConfig:
    """The observation profile (``obs=``) and its parameters; the table in the README lists the spaces."""

    profile: str = "rgbd"  # "rgbd" (the sensors' dict) | "depth" | "scan" | "state"
    max_range: float = 5.0  # m, depth images and scan ranges saturate here
    depth_downscale: int = 1  # "depth": keep every n-th pixel
    scan_camera: str = ""  # "scan": the camera it reads ("": the first enabled one)
    scan_beams: int = 32  # "scan": range bins across the image width
    scan_rows: int = 12  # "scan": rows of the depth image read, evenly spaced
    scan_heights: tuple[float, float] = (0.05, 2.0)  # m above the floor: points between count as obstacles
    # "scan": past scans kept in the odom frame (0: none); > 0 appends the nearest remembered obstacle in each of
    # scan_sectors sectors all around the base (lt_env.sensors.scan_memory), / max_range
    scan_memory: int = 0
    scan_sectors: int = 16  # "scan" with scan_memory: sectors of 360 deg / scan_sectors, the first behind (-180 deg)
    scan_memory_range: float = 1.2  # m, "scan" with scan_memory: only points nearer than this when seen are kept
    # light profiles: the state also holds the pose in the map frame as the robot knows it (the episode's start
    # pose, which the robot is told, composed with odometry) and the goal's map position (PointNav), both / the
    # building's half size
    map_pose: bool = False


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
    task: str = "exploration"  # one of TASKS; its section below configures it
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    patrol: PatrolConfig = field(default_factory=PatrolConfig)
    pointnav: PointNavConfig = field(default_factory=PointNavConfig)
    changefind: ChangeFindConfig = field(default_factory=ChangeFindConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    # info["ground_truth"] every step (robot pose, objects, masks); False leaves it out (vector envs' workers)
    info_ground_truth: bool = True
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
    "sensor_model": ("camera", "model"),
    "odometry_noise": ("odometry", "enabled_noise"),
    "obs": ("observation", "profile"),
}


def make_config(config: EnvConfig | None = None, **kwargs: Any) -> EnvConfig:
    """Build an :class:`EnvConfig` from defaults plus keyword overrides (flat shortcuts or nested dicts)."""
    rd = Reader(ConfigError, _SOURCE)
    nested: dict[str, Any] = {}
    for key, value in kwargs.items():
        path = _SHORTCUTS.get(key, (key,))
        node = nested
        for part in path[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                rd.fail(key, value, f"conflicts with '{part}' given as a value")
        _put(rd, node, path[-1], value, key)
    cfg = rd.merge(config or EnvConfig(), nested)
    validate(cfg)
    return cfg


def _plain(value: Any) -> Any:
    """Nested mappings copied into dicts (the caller's stay untouched when sections are merged)."""
    return {k: _plain(v) for k, v in value.items()} if isinstance(value, Mapping) else value


def _put(rd: Reader, node: dict, key: str, value: Any, given_as: str) -> None:
    """``node[key] = value``, merging mappings key by key (a shortcut and a nested dict may both set parts of
    one section); the same key set twice to different values fails."""
    if key not in node:
        node[key] = _plain(value)
        return
    old = node[key]
    if isinstance(old, dict) and isinstance(value, Mapping):
        for k, v in value.items():
            _put(rd, old, k, v, f"{given_as}.{k}")
    elif old != value:
        rd.fail(given_as, value, f"set twice (also {old!r}, through another keyword)")


def validate(cfg: EnvConfig) -> None:
    """Range checks that types alone cannot express."""
    fail = Reader(ConfigError, _SOURCE).fail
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
            fail(key, value, "must be > 0")
    for key in ("reverse_share", "lateral_share"):
        value = getattr(cfg.robot, key)
        if not 0.0 <= value <= 1.0:
            fail(f"robot.{key}", value, "must be in [0, 1]")
    ratio = cfg.physics_hz / cfg.control_hz
    if abs(ratio - round(ratio)) > 1e-9:
        fail("control_hz", f"{cfg.physics_hz}/{cfg.control_hz}", "physics_hz / control_hz must be an integer")
    cam = cfg.camera
    if not cam.near < cam.min_depth < cam.max_depth < cam.far:
        fail("camera", [cam.near, cam.min_depth, cam.max_depth, cam.far], "need near < min_depth < max_depth < far")
    if not 0.0 < cam.noise.stereo_hfov_deg < 180.0:
        fail("camera.noise.stereo_hfov_deg", cam.noise.stereo_hfov_deg, "must be in (0, 180)")
    if cam.noise.stereo_width <= 0:
        fail("camera.noise.stereo_width", cam.noise.stereo_width, "must be > 0")
    if cam.model not in SENSOR_MODELS:
        fail("camera.model", cam.model, f"expected one of {list(SENSOR_MODELS)}")
    for key in ("correlation_window", "disparity_step", "incidence_coeff"):
        value = getattr(cam.noise, key)
        if not (math.isfinite(value) and value >= 0):
            fail(f"camera.noise.{key}", value, "must be a finite number >= 0")
    if not 0.0 <= cam.noise.low_return_dropout <= 1.0:
        fail("camera.noise.low_return_dropout", cam.noise.low_return_dropout, "must be in [0, 1]")
    col = cam.colour
    for key in ("full_well", "exposure_ms", "max_exposure_ms"):
        if not (math.isfinite(getattr(col, key)) and getattr(col, key) > 0):
            fail(f"camera.colour.{key}", getattr(col, key), "must be a finite number > 0")
    if not (math.isfinite(col.read_noise) and col.read_noise >= 0):
        fail("camera.colour.read_noise", col.read_noise, "must be a finite number >= 0")
    if not (math.isfinite(col.max_gain) and col.max_gain >= 1):
        fail("camera.colour.max_gain", col.max_gain, "must be a finite number >= 1")
    names = [m.name for m in cfg.mounts]
    for name in cfg.cameras:
        if name not in names:
            fail("cameras", name, f"unknown camera (mounts: {names})")
    if len(set(cfg.cameras)) != len(cfg.cameras):
        fail("cameras", list(cfg.cameras), "duplicate names")
    for key, options in (("renderer", ("auto", "tiny", "egl")), ("mask_source", ("auto", "render", "raster")),
                         ("render_view", ("follow", "top")), ("task", TASKS)):
        if getattr(cfg, key) not in options:
            fail(key, getattr(cfg, key), f"expected one of {list(options)}")
    _validate_tasks(cfg, fail)
    _validate_observation(cfg, fail)


def _validate_sessions(key: str, sp: SessionPolicy, fail) -> None:
    if sp.mode not in SESSION_MODES:
        fail(f"{key}.mode", sp.mode, f"expected one of {list(SESSION_MODES)}")
    if sp.session < 0:
        fail(f"{key}.session", sp.session, "must be >= 0")
    if not 0 <= sp.low <= sp.high:
        fail(f"{key}.low", [sp.low, sp.high], "need 0 <= low <= high")


def _validate_tasks(cfg: EnvConfig, fail) -> None:
    for name in TASKS:
        _validate_sessions(f"{name}.sessions", getattr(cfg, name).sessions, fail)
    for name in ("exploration", "patrol"):
        if getattr(cfg, name).coverage_cell <= 0:
            fail(f"{name}.coverage_cell", getattr(cfg, name).coverage_cell, "must be > 0")
    if not 0 < cfg.patrol.success_coverage <= 1:
        fail("patrol.success_coverage", cfg.patrol.success_coverage, "must be in (0, 1]")
    pn = cfg.pointnav
    for key in ("success_distance", "min_distance", "map_resolution", "clearance"):
        if getattr(pn, key) <= 0:
            fail(f"pointnav.{key}", getattr(pn, key), "must be > 0")
    if pn.max_distance < pn.min_distance:
        fail("pointnav.max_distance", pn.max_distance, f"must be >= min_distance ({pn.min_distance})")
    if pn.lane_clearance < 0:
        fail("pointnav.lane_clearance", pn.lane_clearance, "must be >= 0")
    cf = cfg.changefind
    if not cf.areas:
        fail("changefind.areas", list(cf.areas), "name at least one rack area")
    if cf.view_distance <= 0:
        fail("changefind.view_distance", cf.view_distance, "must be > 0")
    if cfg.task == "changefind" and not cfg.cameras:
        fail("cameras", [], "ChangeFind sees the changes through a camera: enable one")
    sp = cf.sessions
    first = {"fixed": sp.session, "random": sp.low}.get(sp.mode, 1)
    if first < 1:
        fail("changefind.sessions", sp, "ChangeFind needs sessions >= 1 (it finds the changes since the one before)")


def _validate_observation(cfg: EnvConfig, fail) -> None:
    ob = cfg.observation
    if ob.profile not in PROFILES:
        fail("observation.profile", ob.profile, f"expected one of {list(PROFILES)}")
    if ob.max_range <= 0:
        fail("observation.max_range", ob.max_range, "must be > 0")
    if ob.scan_memory < 0:
        fail("observation.scan_memory", ob.scan_memory, "must be >= 0 (0: no memory)")
    if not ob.scan_memory_range > 0:
        fail("observation.scan_memory_range", ob.scan_memory_range, "must be > 0")
    for key in ("depth_downscale", "scan_beams", "scan_rows", "scan_sectors"):
        if getattr(ob, key) < 1:
            fail(f"observation.{key}", getattr(ob, key), "must be >= 1")
    lo, hi = ob.scan_heights
    if not lo < hi:
        fail("observation.scan_heights", list(ob.scan_heights), "need low < high")
    if ob.scan_camera and ob.scan_camera not in cfg.cameras:
        fail("observation.scan_camera", ob.scan_camera, f"not an enabled camera (cameras: {list(cfg.cameras)})")
    if ob.profile in ("depth", "scan") and not cfg.cameras:
        fail("observation.profile", ob.profile, "needs an enabled camera (cameras is empty)")
    if ob.profile == "scan" and ob.scan_beams > cfg.camera.width:
        fail("observation.scan_beams", ob.scan_beams, f"must be <= camera.width ({cfg.camera.width})")
