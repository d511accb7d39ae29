"""Planar localisation in the map frame: wheel odometry predicts, point-to-plane ICP against a voxel map corrects.

The map frame is the world frame. A session starts at a known pose (the robot's dock); from there the
odometry increment predicts the base pose and its covariance (an EKF on x, y, yaw and the odometry's heading drift
per metre, which unequal wheels make systematic within a session), and each frame's depth points
(all cameras, base frame, floor and low clutter removed, on a voxel grid) are registered by a planar Gauss-Newton
point-to-plane ICP (Tukey loss) against the map near the robot. The registration updates the prediction as a
Kalman measurement with its Gauss-Newton covariance, so directions the scene leaves unconstrained keep the
odometry; the heading is further updated by the dominant direction of the frame's vertical surfaces against the
one seen at the dock, which keeps odometry's main error, its heading, from bending the map. The frame's points
then join the map, which persists over sessions, so later visits localise against what earlier visits mapped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from perception.checks import check_number, check_positive_int

__all__ = ["LocalizerConfig", "Localizer", "planar", "planar_of", "odometry_delta"]


def planar(x: float, y: float, yaw: float) -> np.ndarray:
    """4x4 transform of a planar pose (x, y, yaw)."""
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = x, y
    return T


def planar_of(T: np.ndarray) -> tuple[float, float, float]:
    """(x, y, yaw) of a 4x4 transform (its projection onto the floor)."""
    return float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0])


def odometry_delta(prev: np.ndarray, cur: np.ndarray) -> np.ndarray:
    """The base motion between two odometry poses (x, y, yaw), as a 4x4 transform in the earlier base frame."""
    return np.linalg.inv(planar(*prev[:3])) @ planar(*cur[:3])


@dataclass(frozen=True)
class LocalizerConfig:
    """Parameters of :class:`Localizer` (lengths in metres)."""

    voxel: float = 0.05  # grid of the scan points and of the map
    max_range: float = 4.0  # horizontal range (base frame) of the points registered to the map
    map_range: float = 6.0  # depth (and range) of the points that enter the map: farther than max_range, so that the
    # map reaches past the registered points' range (else its edge, which moves with the robot, pulls it back)
    min_height: float = 0.3  # base-frame z: points below are the floor (which fixes no planar motion, and whose
    # depth noise at grazing incidence beyond 3 m is decimetres) and low clutter
    stride: int = 2  # every stride-th pixel of each row and column is back-projected
    max_correspondence: float = 0.15  # ICP pairs farther apart are ignored (the finest stage)
    tukey: float = 0.1  # Tukey loss scale of the point-to-plane residuals (the finest stage)
    coarse: tuple[float, ...] = ()  # earlier stages at these multiples of max_correspondence and tukey: a
    # frame whose prediction is off by more than the fine window still converges
    iterations: int = 20  # per stage
    submap_radius: float = 6.0  # map voxels within this distance of the robot are the ICP target
    min_fitness: float = 0.4  # share of scan points with a pair, below which the correction is refused
    max_correction: float = 0.3  # m, corrections larger than this from the odometry prediction are refused
    max_map_points: int = 2_000_000
    odometry_sigma: tuple[float, float] = (0.003, 0.004)  # m and rad per step: the prediction's noise (x, y; yaw)
    registration_inflation: float = 3.0  # the registration's covariance is this times its Gauss-Newton one
    # (residual variance times the inverse Hessian), which neighbouring points' correlated depth errors make
    # too confident
    normal_radius: float = 0.15  # neighbourhood of the map's normals
    drift_sigma: float = 0.02  # rad/m, prior of the odometry's heading drift per metre driven (0: not estimated)
    drift_walk: float = 1e-5  # rad/m per step, its random walk (while drift_sigma > 0)
    heading_sigma: float = 0.05  # rad, noise of the yaw measured from the structure's dominant direction (0: off)
    heading_reference_frames: int = 5  # the first frames of each session (at the dock, the pose known) set the
    # map's structure direction for the heading update
    heading_min_concentration: float = 0.5  # modulus of _structure's mean below which a frame gives no heading

    def __post_init__(self) -> None:
        for name in ("voxel", "max_range", "map_range", "normal_radius", "max_correspondence", "tukey", "submap_radius",
                     "max_correction"):
            check_number(name, getattr(self, name))
        check_number("min_height", self.min_height, allow_zero=True)
        check_number("heading_sigma", self.heading_sigma, allow_zero=True)
        for name in ("drift_sigma", "drift_walk"):
            check_number(name, getattr(self, name), allow_zero=True)
        check_number("heading_min_concentration", self.heading_min_concentration)
        check_positive_int("stride", self.stride)
        check_positive_int("heading_reference_frames", self.heading_reference_frames)
        check_positive_int("iterations", self.iterations)
        check_positive_int("max_map_points", self.max_map_points)
        if len(self.odometry_sigma) != 2:
            raise ValueError(f"odometry_sigma must be (m, rad) per step, got {self.odometry_sigma!r}")
        for v in self.odometry_sigma:
            check_number("odometry_sigma", v)
        check_number("registration_inflation", self.registration_inflation)
        for name in ("min_fitness",):
            if not 0.0 <= check_number(name, getattr(self, name), allow_zero=True) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")


class Localizer:
    """Base pose in the map frame from odometry and depth frames (see the module docstring).

    ``cameras`` maps a camera name to ``(K (3, 3), T_base_optical (4, 4))``. Call :meth:`start` with the dock
    pose at each session's start, then :meth:`update` once per step.
    """

    def __init__(self, cameras: dict[str, tuple[np.ndarray, np.ndarray]], config: LocalizerConfig | None = None):
        if not cameras:
            raise ValueError("cameras: need at least one (K, T_base_optical)")
        self.config = config or LocalizerConfig()
        self.cameras = {}
        for name, (K, T) in cameras.items():
            K, T = np.asarray(K, np.float64), np.asarray(T, np.float64)
            if K.shape != (3, 3) or T.shape != (4, 4) or not (np.all(np.isfinite(K)) and np.all(np.isfinite(T))):
                raise ValueError(f"cameras[{name!r}]: need a finite 3x3 K and 4x4 T_base_optical, got {K.shape}, "
                                 f"{T.shape}")
            self.cameras[name] = (K, T)
        self._rays: dict[tuple[str, tuple[int, int]], np.ndarray] = {}
        self._keys: dict[int, int] = {}
        self._map_sum = np.zeros((0, 3))  # per voxel: the weighted sum of its points (map frame) and the weights'
        self._map_cnt = np.zeros(0)
        self._map_nrm = np.zeros((0, 3))  # per voxel: the normal seen from nearest, and that range
        self._map_rng = np.zeros(0)
        self._n = 0
        self.T_map_base = np.eye(4)
        self._P = np.zeros((4, 4))  # covariance of (x, y, yaw, drift) in the map frame
        self.drift = 0.0  # rad per metre driven forward: the odometry's heading bias (unequal wheels), estimated
        self._frames = 0  # updates since start()
        self._reference: complex | None = None  # the structure's exp(4i phi) mean in the map frame (see _structure)
        self._odom: np.ndarray | None = None
        self.accepted = self.refused = 0

    @property
    def map_size(self) -> int:
        """Voxels in the map."""
        return self._n

    def start(self, pose: tuple[float, float, float], odom: np.ndarray) -> np.ndarray:
        """Begin a session at the known map pose ``pose`` (x, y, yaw) with the odometry reading ``odom``."""
        p = np.asarray(pose, np.float64)
        o = np.asarray(odom, np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)) or o.shape[0] < 3 or not np.all(np.isfinite(o[:3])):
            raise ValueError(f"start: pose must be a finite (x, y, yaw) and odom a finite (x, y, yaw, ...), got "
                             f"{pose!r}, {odom!r}")
        self.T_map_base = planar(*p)
        self._P = np.diag([0.0, 0.0, 0.0, self.config.drift_sigma ** 2])
        self.drift = 0.0  # wheels may have changed between sessions: estimated afresh
        self._frames = 0
        self._odom = o[:3].copy()
        return self.T_map_base.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Covariance (3, 3) of the pose estimate (x, y, yaw) in the map frame."""
        return self._P[:3, :3].copy()

    def camera_pose(self, name: str) -> np.ndarray:
        """T_map_optical of a camera at the current estimate."""
        return self.T_map_base @ self.cameras[name][1]

    def update(self, odom: np.ndarray, depths: dict[str, np.ndarray]) -> np.ndarray:
        """Predict from ``odom``, correct by registering the ``depths`` (metres, per camera) to the map; T_map_base."""
        if self._odom is None:
            raise RuntimeError("update() before start()")
        o = np.asarray(odom, np.float64)
        if o.ndim != 1 or o.shape[0] < 3 or not np.all(np.isfinite(o[:3])):
            raise ValueError(f"odom must be a finite (x, y, yaw, ...) vector, got {odom!r}")
        dx, dy, dth = planar_of(odometry_delta(self._odom, o))
        pred = self.T_map_base @ planar(dx, dy, dth + self.drift * dx)
        self._odom = o[:3].copy()
        self._frames += 1
        self._predict_covariance(pred, dx)
        pts = self._scan(depths)
        est = pred
        if self._n and len(pts.points) >= 30:
            est = self._register(pts, pred)
        est = self._heading_update(pts, est)
        self.T_map_base = planar(*planar_of(est))
        self._insert(pts)
        return self.T_map_base.copy()

    def _structure(self, scan: o3d.geometry.PointCloud) -> complex | None:
        """Mean of exp(4i phi) over the scan's vertical surfaces' normal headings phi (base frame): its angle is
        their dominant direction modulo 90 deg, its modulus how strongly they share it; None without such surfaces."""
        cfg = self.config
        if not cfg.heading_sigma or not scan.has_normals():
            return None
        n = np.asarray(scan.normals)
        p = np.asarray(scan.points)
        ok = (np.hypot(n[:, 0], n[:, 1]) > 0.9) & (np.hypot(p[:, 0], p[:, 1]) <= cfg.max_range)
        if ok.sum() < 30:
            return None
        return complex(np.mean(np.exp(4j * np.arctan2(n[ok, 1], n[ok, 0]))))

    def _heading_update(self, scan: o3d.geometry.PointCloud, est: np.ndarray) -> np.ndarray:
        """Kalman update of the yaw by the structure's dominant direction against the map's (a warehouse's racks
        and walls share two perpendicular directions): the reference is taken where the pose is known (the dock),
        so the heading, odometry's main error, stays absolute instead of drifting with the map."""
        cfg = self.config
        m = self._structure(scan)
        if m is None or abs(m) < cfg.heading_min_concentration:
            return est
        x, y, th = planar_of(est)
        if self._frames <= cfg.heading_reference_frames:
            self._reference = (self._reference or 0j) + m * complex(math.cos(4 * th), math.sin(4 * th))
            return est
        if self._reference is None:
            return est
        innovation = math.remainder(np.angle(self._reference) - np.angle(m) - 4 * th, 2 * math.pi) / 4
        return self._correct(est, np.array([[0.0, 0.0, 1.0, 0.0]]), np.array([innovation]),
                             np.array([[cfg.heading_sigma ** 2]]))

    def _predict_covariance(self, pred: np.ndarray, forward: float) -> None:
        """EKF propagation: a heading error swings the step's translation, the drift turns the heading per metre."""
        sxy, syaw = self.config.odometry_sigma
        walk = self.config.drift_walk if self.config.drift_sigma else 0.0
        d = pred[:2, 3] - self.T_map_base[:2, 3]
        F = np.eye(4)
        F[0, 2], F[1, 2], F[2, 3] = -d[1], d[0], forward
        self._P = F @ self._P @ F.T + np.diag([sxy * sxy, sxy * sxy, syaw * syaw, walk * walk])

    def _correct(self, est: np.ndarray, H: np.ndarray, innovation: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Kalman update of (pose, drift) by a measurement of H @ state with covariance R; the corrected pose."""
        P = self._P
        gain = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        dx = gain @ innovation
        self._P = (np.eye(4) - gain @ H) @ P
        self._P = 0.5 * (self._P + self._P.T)
        self.drift += float(dx[3])
        x, y, th = planar_of(est)
        return planar(x + dx[0], y + dx[1], th + dx[2])

    # ------------------------------------------------------------------ internals
    def _scan(self, depths: dict[str, np.ndarray]) -> o3d.geometry.PointCloud:
        cfg = self.config
        chunks = []
        for name, depth in depths.items():
            if name not in self.cameras:
                raise ValueError(f"depths: unknown camera {name!r} (known: {list(self.cameras)})")
            z = np.asarray(depth, np.float64)
            if z.ndim != 2:
                raise ValueError(f"depths[{name!r}] must be a 2-D depth image in metres, got shape {z.shape}")
            K, T = self.cameras[name]
            s = cfg.stride
            zs = z[::s, ::s]
            rays = self._rays_of(name, z.shape)
            ok = np.isfinite(zs) & (zs > 0) & (zs <= cfg.map_range)
            p = rays[ok] * zs[ok][:, None]
            p = p @ T[:3, :3].T + T[:3, 3]
            chunks.append(p[p[:, 2] > cfg.min_height])
        pts = np.concatenate(chunks) if chunks else np.zeros((0, 3))
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        pc = pc.voxel_down_sample(cfg.voxel)
        if len(pc.points) >= 10:
            pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.normal_radius, max_nn=30))
        return pc

    def _rays_of(self, name: str, shape: tuple[int, int]) -> np.ndarray:
        key = (name, shape)
        if key not in self._rays:
            K = self.cameras[name][0]
            s = self.config.stride
            v, u = np.mgrid[0:shape[0]:s, 0:shape[1]:s]
            self._rays[key] = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1],  # as perception.pointcloud
                                        np.ones(u.shape)], axis=-1)
        return self._rays[key]

    def _register(self, scan: o3d.geometry.PointCloud, pred: np.ndarray) -> np.ndarray:
        """Planar point-to-plane ICP (x, y, yaw; Gauss-Newton with Tukey weights) of the scan to the map near it."""
        cfg = self.config
        xy = pred[:2, 3]
        mean = self._map_sum[: self._n] / self._map_cnt[: self._n, None]
        d = mean[:, :2] - xy
        r = cfg.submap_radius
        box = np.flatnonzero((np.abs(d[:, 0]) < r) & (np.abs(d[:, 1]) < r))  # the disc's square first: hypot is slow
        near = box[np.hypot(d[box, 0], d[box, 1]) < r]
        tp, tn = mean[near], self._map_nrm[near]
        tree = cKDTree(tp, balanced_tree=False, compact_nodes=False)  # built every frame: ~2x faster, the same pairs
        if tp.shape[0] < 30:
            self.refused += 1
            return pred
        src = np.asarray(scan.points)
        src = src[np.hypot(src[:, 0], src[:, 1]) <= cfg.max_range]
        if src.shape[0] < 30:
            self.refused += 1
            return pred
        x, y, th = planar_of(pred)
        fit, info = 0.0, None
        for scale in (*cfg.coarse, 1.0):
            x, y, th, fit, info = self._gauss_newton(src, tree, tp, tn, (x, y, th), scale * cfg.max_correspondence,
                                                     scale * cfg.tukey)
        T = planar(x, y, th)
        if info is None or fit < cfg.min_fitness or np.hypot(*(T[:2, 3] - pred[:2, 3])) > cfg.max_correction:
            self.refused += 1
            return pred
        self.accepted += 1
        # Kalman update of the prediction (covariance P) by the registration (covariance R): directions the
        # scene leaves unconstrained (along a uniform aisle) keep the odometry.
        px, py, pth = planar_of(pred)
        return self._correct(pred, np.eye(3, 4), np.array([x - px, y - py, math.remainder(th - pth, 2 * math.pi)]),
                             cfg.registration_inflation * np.linalg.inv(info))

    def _gauss_newton(self, src, tree, tp, tn, pose, max_corr, tukey):
        x, y, th = pose
        fit, info = 0.0, None
        for _ in range(self.config.iterations):
            c, s = math.cos(th), math.sin(th)
            p = src @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T + (x, y, 0.0)
            d, j = tree.query(p, distance_upper_bound=max_corr)
            ok = np.isfinite(d)
            fit = float(ok.mean())
            if ok.sum() < 30:
                break
            n, q, pp, ps = tn[j[ok]], tp[j[ok]], p[ok], src[ok]
            r = np.einsum("ij,ij->i", n, pp - q)
            dth = np.column_stack([-s * ps[:, 0] - c * ps[:, 1], c * ps[:, 0] - s * ps[:, 1]])
            J = np.column_stack([n[:, 0], n[:, 1], n[:, 0] * dth[:, 0] + n[:, 1] * dth[:, 1]])
            w = np.where(np.abs(r) < tukey, (1.0 - (r / tukey) ** 2) ** 2, 0.0)
            A = J.T @ (J * w[:, None]) + 1e-9 * np.eye(3)
            step = -np.linalg.solve(A, J.T @ (w * r))
            info = A / max(float(np.sum(w * r * r) / max(np.sum(w), 1e-9)), 1e-6)
            x, y, th = x + step[0], y + step[1], th + step[2]
            if np.abs(step[:2]).max() < 1e-4 and abs(step[2]) < 1e-5:
                break
        return x, y, th, fit, info

    def _insert(self, scan: o3d.geometry.PointCloud) -> None:
        """Each scan point joins its map voxel's running mean weighted by 1/range^4 (averaging the depth noise)."""
        cfg = self.config
        if len(scan.points) == 0:
            return
        T = self.T_map_base
        if not scan.has_normals():
            return
        base = np.asarray(scan.points)
        rng = np.hypot(base[:, 0], base[:, 1])
        keep = rng <= cfg.map_range
        base, rng = base[keep], rng[keep]
        nrm = np.asarray(scan.normals)[keep] @ T[:3, :3].T
        pts = base @ T[:3, :3].T + T[:3, 3]
        cell = np.floor(pts / cfg.voxel).astype(np.int64) + (1 << 20)
        keys, inv = np.unique((cell[:, 0] << 42) | (cell[:, 1] << 21) | cell[:, 2], return_inverse=True)
        at = np.array([self._keys.get(k, -1) for k in keys.tolist()], np.int64)
        fresh = np.flatnonzero(at < 0)[: cfg.max_map_points - self._n]
        if self._n + fresh.size > len(self._map_sum):
            cap = max(2 * len(self._map_sum), self._n + fresh.size, 4096)
            self._map_sum = np.resize(self._map_sum, (cap, 3))
            self._map_cnt = np.resize(self._map_cnt, cap)
            self._map_nrm = np.resize(self._map_nrm, (cap, 3))
            self._map_rng = np.resize(self._map_rng, cap)
        at[fresh] = np.arange(self._n, self._n + fresh.size)
        self._map_sum[at[fresh]] = 0.0
        self._map_cnt[at[fresh]] = 0
        self._map_rng[at[fresh]] = np.inf
        self._keys.update(zip(keys[fresh].tolist(), at[fresh].tolist(), strict=True))
        self._n += fresh.size
        row = at[inv]
        ok = row >= 0
        w = 1.0 / np.maximum(rng, 0.5) ** 4  # depth noise variance grows as z^4
        np.add.at(self._map_sum, row[ok], pts[ok] * w[ok, None])
        np.add.at(self._map_cnt, row[ok], w[ok])
        nearer = np.flatnonzero(ok & (rng < self._map_rng[np.maximum(row, 0)]))
        self._map_nrm[row[nearer]], self._map_rng[row[nearer]] = nrm[nearer], rng[nearer]
