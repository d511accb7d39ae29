"""Pinhole camera model from an intrinsic matrix K, and its exact OpenGL/PyBullet equivalents.

Conventions: the optical frame has z forward, x right, y down (REP-103 ``*_optical_frame``); pixel
coordinates follow ROS/OpenCV, integer coordinates are pixel centres, column ``u`` covers
``[u - 0.5, u + 0.5]``. Pure numpy, no simulator import.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "RENDERER_SAMPLE_OFFSETS",
    "T_LINK_OPTICAL",
    "as_intrinsics",
    "backproject",
    "linearize_depth",
    "pixel_rays",
    "project",
    "projection_matrix",
    "projection_matrix_array",
    "scale_intrinsics",
    "view_matrix",
    "view_matrix_array",
]

# Where a renderer samples pixel (u, v), in window coordinates measured in pixels from the image's
# top-left corner: x_win = u + ox, y_win_from_top = v + oy. OpenGL samples at pixel centres (0.5, 0.5).
# PyBullet's TinyRenderer rasterises at integer window coordinates and returns rows flipped with
# ``height - 1 - y``, which puts its samples at (0, 1); measured against ray casts in
# tests/test_rgbd_camera.py. The projection matrix absorbs the offset so that K holds for both.
RENDERER_SAMPLE_OFFSETS: dict[str, tuple[float, float]] = {
    "egl": (0.5, 0.5),
    "tiny": (0.0, 1.0),
}

# Optical frame in the camera link frame (REP-103: link x forward, y left, z up).
T_LINK_OPTICAL = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)
T_LINK_OPTICAL.setflags(write=False)

# Optical frame (x right, y down, z forward) to OpenGL eye frame (x right, y up, z backward).
_OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def as_intrinsics(K: np.ndarray | Sequence[Sequence[float]], name: str = "K") -> np.ndarray:
    """Validate a 3x3 pinhole intrinsic matrix (positive focal lengths, no skew) as float64."""
    arr = np.asarray(K, dtype=np.float64)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected a finite 3x3 intrinsic matrix, got {np.asarray(K).tolist()!r}")
    if arr[0, 0] <= 0 or arr[1, 1] <= 0 or arr[0, 1] != 0 or arr[1, 0] != 0 or np.any(arr[2] != (0, 0, 1)):
        raise ValueError(
            f"{name}: expected [[fx,0,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0, got {arr.tolist()!r}"
        )
    return arr


def _check_size(size: tuple[int, int], name: str) -> tuple[int, int]:
    if (
        len(size) != 2
        or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s <= 0 for s in size)
    ):
        raise ValueError(f"{name}: expected (width, height) as positive integers, got {size!r}")
    return int(size[0]), int(size[1])


def scale_intrinsics(K: np.ndarray, base_size: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """K for an image resampled from ``base_size`` to ``size`` (width, height), pixel-centre convention.

    Focal lengths scale by s; the principal point by ``c' = (c + 0.5) * s - 0.5``, because the image
    edge (at -0.5) stays fixed, not the centre of pixel 0.
    """
    K = as_intrinsics(K)
    w0, h0 = _check_size(base_size, "base_size")
    w, h = _check_size(size, "size")
    sx, sy = w / w0, h / h0
    out = K.copy()
    out[0, 0] *= sx
    out[1, 1] *= sy
    out[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    out[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return out


def projection_matrix_array(
    K: np.ndarray, width: int, height: int, near: float, far: float, renderer: str = "tiny"
) -> np.ndarray:
    """OpenGL projection (4x4, row-major) that renders exactly what K projects, for ``renderer``.

    Pixel (u, v) is sampled at window x = u + ox, y (from top) = v + oy, so NDC
    x = 2 (u + ox) / W - 1 and y = 1 - 2 (v + oy) / H; substituting u = fx x / z + cx gives the rows
    below (with z_eye = -z). Depth uses the standard [near, far] mapping to NDC [-1, 1].
    """
    K = as_intrinsics(K)
    width, height = _check_size((width, height), "width/height")
    if not (np.isfinite(near) and np.isfinite(far) and 0.0 < near < far):
        raise ValueError(f"near/far: need 0 < near < far, got near={near!r}, far={far!r}")
    if renderer not in RENDERER_SAMPLE_OFFSETS:
        raise ValueError(f"renderer: expected one of {sorted(RENDERER_SAMPLE_OFFSETS)}, got {renderer!r}")
    ox, oy = RENDERER_SAMPLE_OFFSETS[renderer]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * fx / width
    P[0, 2] = 1.0 - 2.0 * (cx + ox) / width
    P[1, 1] = 2.0 * fy / height
    P[1, 2] = 2.0 * (cy + oy) / height - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P


def projection_matrix(
    K: np.ndarray, width: int, height: int, near: float, far: float, renderer: str = "tiny"
) -> tuple[float, ...]:
    """:func:`projection_matrix_array` as the 16 column-major floats ``p.getCameraImage`` takes."""
    P = projection_matrix_array(K, width, height, near, far, renderer)
    return tuple(float(x) for x in P.T.reshape(-1))


def _check_pose(T: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(T, dtype=np.float64)
    if arr.shape != (4, 4):
        raise ValueError(f"{name}: expected a finite 4x4 homogeneous transform, got shape {arr.shape}")
    # This runs every frame: unrolled float arithmetic on 16 numbers beats a dozen tiny numpy calls.
    (a, b, c, x), (d, e, f, y), (g, h, k, z), last = arr.tolist()
    if not math.isfinite(a + b + c + d + e + f + g + h + k + x + y + z + sum(last)):
        raise ValueError(f"{name}: expected a finite 4x4 homogeneous transform, got non-finite entries")
    gram = max(abs(a * a + b * b + c * c - 1.0), abs(d * d + e * e + f * f - 1.0), abs(g * g + h * h + k * k - 1.0),
               abs(a * d + b * e + c * f), abs(a * g + b * h + c * k), abs(d * g + e * h + f * k))
    det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
    if not gram <= 1e-6 or det <= 0 or last != [0.0, 0.0, 0.0, 1.0]:
        raise ValueError(f"{name}: rotation part is not orthonormal or last row is not [0,0,0,1]")
    return arr


def _invert_pose(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def view_matrix_array(T_world_optical: np.ndarray, check: bool = True) -> np.ndarray:
    """World -> OpenGL eye transform (4x4, row-major) for a camera whose optical frame pose is given.

    ``check=False`` skips validating the pose (for the per-frame path, where it comes from the robot model).
    """
    T = _check_pose(T_world_optical, "T_world_optical") if check else np.asarray(T_world_optical, dtype=np.float64)
    return _OPTICAL_TO_GL @ _invert_pose(T)


def view_matrix(T_world_optical: np.ndarray, check: bool = True) -> tuple[float, ...]:
    """:func:`view_matrix_array` as the 16 column-major floats ``p.getCameraImage`` takes."""
    return tuple(view_matrix_array(T_world_optical, check).T.reshape(-1).tolist())


def linearize_depth(zbuf: np.ndarray, near: float, far: float) -> np.ndarray:
    """Metric depth along the optical axis (float32) from a [0, 1] OpenGL depth buffer.

    ``z = far * near / (far - (far - near) * d)``, evaluated in float64 because float32 z-buffer
    values crowd near 1 at far range.
    """
    if not (np.isfinite(near) and np.isfinite(far) and 0.0 < near < far):
        raise ValueError(f"near/far: need 0 < near < far, got near={near!r}, far={far!r}")
    d = np.asarray(zbuf, dtype=np.float64)
    z = (far * near) / (far - (far - near) * d)
    return z.astype(np.float32)


def project(K: np.ndarray, T_optical_world: np.ndarray, points_world: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N, 2) of world points; points at or behind the camera (z <= 0) give NaN."""
    K = as_intrinsics(K)
    T = _check_pose(T_optical_world, "T_optical_world")
    pts = np.asarray(points_world, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points_world: expected shape (N, 3), got {pts.shape}")
    pc = pts @ T[:3, :3].T + T[:3, 3]
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * pc[:, 0] / z + K[0, 2]
        v = K[1, 1] * pc[:, 1] / z + K[1, 2]
    uv = np.stack([u, v], axis=1)
    uv[z <= 0] = np.nan
    return uv


def pixel_rays(K: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Ray directions (..., 3) in the optical frame through pixels (u, v), scaled so that z = 1."""
    K = as_intrinsics(K)
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return np.stack(np.broadcast_arrays(x, y, np.ones_like(x)), axis=-1)


def backproject(K: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Points (H, W, 3) in the optical frame from a depth image (z along the axis); 0 stays (0, 0, 0)."""
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected an H x W image, got shape {depth.shape}")
    h, w = depth.shape
    rays = pixel_rays(K, np.arange(w)[None, :], np.arange(h)[:, None])
    return rays * depth[..., None]
