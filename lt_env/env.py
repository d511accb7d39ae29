"""``LTWarehouse-v0``: a Care-O-bot-like omni base with two D435 RGB-D cameras in a PyBullet warehouse.

The env is a thin template composed of parts built once: the world (scenario -> bodies), the robot
(base + odometry), the camera chains (render -> depth noise -> relight -> motion blur -> colour noise,
at the drifted pose), the task (reward terms) and the sessions (long-term change: schedule, actors, light, sensor
ageing). ``reset`` only moves things and re-seeds; ``step`` acts, moves the actors, simulates the
substeps, observes, applies due changes and scores.

Seeds and sessions: ``reset(seed=s)`` starts a new long-term run at session 0 (base layout and every
schedule draw from ``s``); ``reset()`` starts the next session of the current run; ``options={"session":
k}`` jumps to session ``k`` (of run ``s`` if a seed is given too). Session ``k`` starts in the same state
however it is reached: everything in it is drawn from (seed, k).
"""

from __future__ import annotations

import math
import numbers
import os
from contextlib import nullcontext
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as p
from gymnasium import spaces

import lt_env.sensors.egl_context as egl_context
from lt_env.app.renderer_bench import measure_renderers
from lt_env.config import EnvConfig, make_config
from lt_env.longterm.sessions import SessionManager, check_session
from lt_env.longterm.validate import load_checked
from lt_env.observations import make_observation, sensor_defaults
from lt_env.reader import short_repr
from lt_env.robot.base import OmniBase
from lt_env.robot.odometry import WheelOdometry
from lt_env.sensors.chain import CameraChain
from lt_env.sensors.culling import FrustumCuller
from lt_env.sensors.mask_raster import MaskRasterizer
from lt_env.sensors.renderer import select_renderer
from lt_env.sensors.rgbd_camera import RGBDCamera
from lt_env.sensors.views import render_view
from lt_env.tasks.registry import make_task
from lt_env.world.builder import MAX_EDGE, World
from lt_env.world.materials import LOW_IR_RETURN

__all__ = ["LTWarehouseEnv", "ODOM_KEYS"]

ODOM_KEYS = ("x", "y", "yaw", "vx", "vy", "wz")
_ODOM_LIMIT = 1.0e4  # m or m/s: finite Box bounds on odometry, far beyond any warehouse
_NON_COLLIDING = ("floor", "floor_line")


def _describe(action: Any) -> str:
    """What was passed as an action, for an error: its type, and the first element that is not a real number."""
    if isinstance(action, np.ndarray):
        return f"a numpy array of {action.dtype}"
    if isinstance(action, (list, tuple)):
        for v in action:
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
                return f"a {type(action).__name__} holding a {type(v).__name__} ({short_repr(v)})"
        return f"a {type(action).__name__} {short_repr(action)}"
    return f"{short_repr(action)} of type {type(action).__name__}"


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class LTWarehouseEnv(gym.Env):
    """Gymnasium env of a long-term SLAM warehouse.

    Observation: ``rgb_<cam>`` (uint8 HxWx3), ``depth_<cam>`` (float32 HxW, metres, 0 = invalid) for
    each enabled camera, and ``odom`` (x, y, yaw, vx, vy, wz in the odom frame, float64).
    Action: normalised twist ``(vx, vy, wz)`` in [-1, 1]^3 as real numbers (ints, floats, numpy real arrays);
    values outside are clipped; NaN/inf, a wrong shape or anything else (strings, booleans, complex numbers,
    None, object arrays) raise ``ValueError`` naming what was passed. Ground truth is only in ``info`` and
    :meth:`ground_truth`.
    """

    # "human" (the PyBullet GUI) is offered only where a display exists; asked for without one it fails clearly.
    metadata = {"render_modes": ["rgb_array", *(["human"] if _has_display() else [])], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, config: EnvConfig | None = None, **kwargs: Any):
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode must be 'rgb_array', 'human' or None, got {render_mode!r}")
        self.config = cfg = make_config(config, **(kwargs if config is not None else sensor_defaults(kwargs)))
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": cfg.control_hz}
        self.scenario, spec, schedule = load_checked(cfg.scenario)
        self._client: int | None = None
        self._client = self._connect(render_mode)
        c = self._client
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=1.0 / cfg.physics_hz, physicsClientId=c)

        # The EGL plugin must be loaded before any body exists, so the renderer is chosen first.
        size = (cfg.camera.width, cfg.camera.height)
        self.renderer = (select_renderer(c, cfg.renderer, size=size, measure=measure_renderers)
                         if cfg.cameras else "none")
        # TinyRenderer wants small mesh cells (MAX_EDGE); EGL clips large triangles and pays per vertex.
        self.world = World(c, self.scenario, spec=spec, max_edge=math.inf if self.renderer == "egl" else MAX_EDGE)
        self.world.build()
        self.robot = OmniBase(c, cfg.robot, cfg.mounts)
        self.odometry = WheelOdometry(cfg.odometry, cfg.robot)
        # TinyRenderer draws every triangle of the scene: cull what a camera cannot see (bit-identical result).
        self._culler = FrustumCuller(c, self.world.body_ids()) if self.renderer == "tiny" else None
        self._optical = {name: f"camera_{name}_optical_frame" for name in cfg.cameras}
        low_return = self._low_return_rasterizer(size) if cfg.cameras else None
        self.chains = {
            name: CameraChain(RGBDCamera(c, name, cfg.camera, self.renderer, culler=self._culler),
                              self.robot.model.T(f"camera_{name}_link", self._optical[name]), low_return)
            for name in cfg.cameras
        }
        self.cameras = {name: chain.camera for name, chain in self.chains.items()}
        # EGL draws the scene again for a seg mask; the world's meshes z-buffered on the CPU cost far less.
        raster = cfg.mask_source == "raster" or (cfg.mask_source == "auto" and self.renderer == "egl")
        self._rasterizer = MaskRasterizer(self.world, *size) if raster and self.chains else None
        self.sessions = SessionManager(self.world, self.scenario, schedule)
        self._substeps = int(round(cfg.physics_hz / cfg.control_hz))
        self._dt = 1.0 / cfg.control_hz

        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        obs: dict[str, spaces.Space] = {}
        h, w = cfg.camera.height, cfg.camera.width
        for name in self.cameras:
            obs[f"rgb_{name}"] = spaces.Box(0, 255, shape=(h, w, 3), dtype=np.uint8)
            obs[f"depth_{name}"] = spaces.Box(
                0.0, np.float32(cfg.camera.max_depth), shape=(h, w), dtype=np.float32
            )
        obs["odom"] = spaces.Box(-_ODOM_LIMIT, _ODOM_LIMIT, shape=(6,), dtype=np.float64)
        self.sensor_space = spaces.Dict(obs)  # what the sensors give; the profile makes the observation of it
        self.task = make_task(self)
        self._observation = make_observation(self)
        self.observation_space = self._observation.space()

        self._odometry_rng: np.random.Generator | None = None
        self._time = 0.0
        self._session = 0
        self._masks: dict[str, np.ndarray] = {}
        self._category = {o.id: o.category for o in spec.objects}
        self._odom = np.zeros(6)
        self._start_pose = tuple(float(v) for v in self.scenario.spawn)
        self._collisions: list[int] = []
        self._has_reset = False
        self._step_changes: list[dict] = []

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a session: ``seed`` starts a new run at session 0, no seed the run's next session.

        Options: ``session`` (jump to that session of the run), ``robot_pose`` ((x, y, yaw) instead of
        the task's start pose). ``info["changes"]`` lists the changes the session started with. Without a
        ``session`` option the task's session policy picks the session (``<task>.sessions``).
        """
        super().reset(seed=seed)
        known = ["robot_pose", "session"]
        unknown = set(options or {}) - set(known)
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)} (known: {known})")
        self._require_open()
        options = options or {}
        policy = self.task.sessions
        new_run = seed is not None or self.sessions.run_seed is None or ("session" not in options and policy.new_run)
        if "session" in options:
            session = options["session"]
            check_session(session)  # before anything changes
        if new_run:
            self.sessions.start_run(seed if seed is not None else int(self.np_random.integers(0, 2**62)))
        if "session" not in options:
            session = self._policy_session(new_run)
        self._step_changes = self.sessions.start_session(session, self._time)
        self._session = self.sessions.session
        self._start_streams()

        start = self.task.start_pose(self.np_random, options.get("robot_pose"))
        x, y, yaw = self.scenario.spawn if start is None else start
        self.robot.reset(float(x), float(y), float(yaw))
        self._start_pose = (float(x), float(y), float(yaw))
        self.odometry.reset(self._odometry_rng)
        self._odom = np.zeros(6)
        self._time = 0.0
        self._collisions = []
        self.task.reset()
        self._observation.reset()
        self._has_reset = True
        obs = self._observe()
        return obs, self._info({})

    def step(self, action):
        self._require_open()
        if not self._has_reset:
            raise RuntimeError("step() called before reset()")
        a = self._check_action(action)
        self.robot.set_command(a)
        c = self._client
        x, y, _ = self.robot.pose2d()
        self.sessions.advance_actors(self._dt, (float(x), float(y)))
        for _ in range(self._substeps):
            self.robot.substep(1.0 / self.config.physics_hz)
            p.stepSimulation(physicsClientId=c)
        self._time += self._dt
        self._odom = self.odometry.update(self.robot.wheel_speeds(), self._dt)
        self._collisions = self._contacts()
        obs = self._observe()
        reward, terms, terminated = self.task.step()
        # The light and due schedule changes act after the frame; changes only on objects no camera saw in it.
        if self.sessions.light_switched(self._time):
            self._configure_cameras()
        self._step_changes = self.sessions.update(self._time, self._masks, self._seen_by_a_camera)
        return obs, reward, terminated, False, self._info(terms)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        self._require_open()
        if self._culler is not None:
            self._culler.reveal_all()
        cfg = self.config
        egl = self.renderer == "egl"
        with egl_context.bound(self._client, cfg.render_width, cfg.render_height) if egl else nullcontext():
            return render_view(self._client, cfg, self.scenario, self.robot.pose2d())

    def close(self):
        if self._client is not None:
            try:
                egl_context.release(self._client)
                p.disconnect(physicsClientId=self._client)
            finally:
                self._client = None

    # ------------------------------------------------------------------ public extras
    def ground_truth(self) -> dict:
        """Ground truth for evaluation only: time, session, robot pose (map frame), objects, masks (empty
        with ``ground_truth_masks=False``), the cameras' true optical poses (``cameras``: 4x4 T_map_optical
        of the last frame, mount drift included), the run's applied changes so far (``changes``) and the
        actors' states (``actors``)."""
        self._require_open()
        gt = self._ground_truth()
        gt["objects"] = [dict(o) for o in gt["objects"]]
        gt["changes"] = self.sessions.changes()
        gt["actors"] = self.sessions.actor_states()
        gt["seed"] = self.sessions.run_seed
        return gt

    def session_table(self, session: int | None = None) -> list[dict]:
        """Per-object table (id, class, category, present, pose) at the start of ``session`` (default: now)."""
        self._require_open()
        return self.sessions.session_table(self._session if session is None else session)

    def _ground_truth(self) -> dict:
        # For info: the object entries are shared between steps (treat as read-only); ground_truth() copies.
        return {
            "time": self._time,
            "session": self._session,
            "robot": {"pose": self.robot.pose().tolist()},
            "objects": self.world.objects(),
            "masks": dict(self._masks) if self.config.ground_truth_masks else {},
            "cameras": {name: self._camera_pose(name) for name in self.chains},
        }

    def camera_info(self, name: str) -> dict:
        """K, size, frame id and the 4x4 transform ``base_link -> <name> optical frame`` of a camera."""
        if name not in self.cameras:
            raise ValueError(f"camera_info: unknown camera {name!r} (enabled: {list(self.cameras)})")
        return self.cameras[name].info(self.robot.T_base_link(self._optical[name]))

    @property
    def start_pose(self) -> tuple[float, float, float]:
        """Where the episode started (map frame x, y, yaw): the odom frame's origin, known to the robot."""
        return self._start_pose

    @property
    def odom(self) -> np.ndarray:
        """The odometry estimate (x, y, yaw, vx, vy, wz) in the odom frame, as last observed."""
        return self._odom

    @property
    def collision_ids(self) -> list[int]:
        """Ids of the objects the robot touched in the last step."""
        return self._collisions

    @property
    def client(self) -> int:
        """The PyBullet physics client id of this env."""
        self._require_open()
        return self._client  # type: ignore[return-value]

    # ------------------------------------------------------------------ internals
    def _connect(self, render_mode: str | None) -> int:
        if render_mode == "human":
            if not _has_display():
                raise RuntimeError(
                    "render_mode='human' opens the PyBullet GUI and needs a display; DISPLAY is not set"
                )
            return p.connect(p.GUI)
        return p.connect(p.DIRECT)

    def _require_open(self) -> None:
        if self._client is None:
            raise RuntimeError("the environment is closed")

    @staticmethod
    def _check_action(action) -> np.ndarray:
        try:
            seq = isinstance(action, (list, tuple))
            kind = np.asarray(action).dtype.kind
            flags = seq and any(isinstance(v, (bool, np.bool_)) for v in action)
            if kind == "O" and seq and all(isinstance(v, (int, float, np.integer, np.floating)) for v in action):
                kind = "f"  # Python ints beyond int64 make an object array; float() takes them exactly enough
            if kind not in "iuf" or flags:  # bool, complex, str, object: numpy would cast them to float
                raise ValueError(f"not real numbers ({kind})")
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError, OverflowError) as e:  # also ragged lists
            raise ValueError(f"action must be 3 real numbers (vx, vy, wz), got {_describe(action)}") from e
        if a.shape != (3,):
            raise ValueError(f"action must have shape (3,) (vx, vy, wz), got {_describe(action)} of shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        return np.clip(a, -1.0, 1.0)

    def _low_return_rasterizer(self, size: tuple[int, int]) -> MaskRasterizer | None:
        """A rasteriser of the world's low-IR-return surfaces when the depth model makes holes there."""
        cam = self.config.camera
        if cam.model == "axial" or not cam.noise.enabled or cam.noise.low_return_dropout == 0:
            return None
        raster = MaskRasterizer(self.world, *size,
                                triangles=lambda oid: self.world.material_triangles(oid, LOW_IR_RETURN))
        return raster if raster.n_triangles else None

    def _policy_session(self, new_run: bool) -> int:
        """The session the task's policy picks for a reset without a ``session`` option."""
        policy = self.task.sessions
        if policy.mode == "fixed":
            return policy.session
        if policy.mode == "random":
            return int(policy.low + self.np_random.integers(policy.high - policy.low + 1))
        return 0 if new_run else self._session + 1

    def _start_streams(self) -> None:
        """This session's seeded streams: odometry, each camera's depth and RGB noise (child 1 is unused)."""
        children = self.sessions.session_seed(self._session).spawn(2 + len(self.chains))
        rgb = self.sessions.session_seed(self._session, 1).spawn(len(self.chains))
        self._odometry_rng = np.random.default_rng(children[0])
        for i, chain in enumerate(self.chains.values()):
            chain.start(np.random.default_rng(children[2 + i]), np.random.default_rng(rgb[i]))
        self._configure_cameras()

    def _configure_cameras(self) -> None:
        for name, chain in self.chains.items():
            chain.configure(self.sessions.conditions(name))

    def _seen_by_a_camera(self, points: np.ndarray) -> bool:
        return any(chain.sees(points) for chain in self.chains.values())

    def _camera_pose(self, name: str) -> np.ndarray | None:
        frame = self.chains[name].last
        return None if frame is None else frame.T_world_optical.copy()

    def _observe(self) -> dict[str, np.ndarray]:
        obs: dict[str, np.ndarray] = {}
        self._masks = {}
        if self._culler is not None:
            self._culler.update(self.world.pop_moved_bodies())
        # Masks also when a timed change may be due: the schedule only changes what no camera sees.
        masks = self.config.ground_truth_masks or self.sessions.masks_needed(self._time)
        seg_pass = masks and self._rasterizer is None
        for name, chain in self.chains.items():
            f = chain.observe(self.robot.T_world_link(self._optical[name]), seg_pass, self._time)
            obs[f"rgb_{name}"] = f.rgb
            obs[f"depth_{name}"] = f.depth
            if seg_pass:
                self._masks[name] = self.world.mask_to_ids(f.seg)
            elif masks:
                cam = chain.camera
                PV = cam.raster_projection @ f.view
                self._masks[name] = self._rasterizer.mask(PV, f.T_world_optical, f.zbuf, cam.near, cam.far)
        obs["odom"] = np.clip(self._odom, -_ODOM_LIMIT, _ODOM_LIMIT)
        return self._observation.observe(obs)

    def _contacts(self) -> list[int]:
        ids = set()
        for body, link in self.robot.contacts():
            oid = self.world.object_id_of(body, link)
            if oid >= 0 and self._category.get(oid) not in _NON_COLLIDING:
                ids.add(oid)
        return sorted(ids)

    def _info(self, reward_terms: dict[str, float]) -> dict:
        info = {
            "time": self._time,
            "session": self._session,
            "collision": bool(self._collisions),
            "collision_ids": list(self._collisions),
            "reward_terms": reward_terms,
            "changes": self._step_changes,
            "lighting": self.sessions.light_name(),
        }
        if self.config.info_ground_truth:
            info["ground_truth"] = self._ground_truth()
        return info | self.task.info()
