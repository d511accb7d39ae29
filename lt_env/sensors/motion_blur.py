"""Motion blur of a colour frame: the camera's own motion during the exposure, from its last two poses.

The exposure ends at the frame's time and lasts ``exposure`` s; the camera moved between the previous
frame and this one as a constant twist, so at the exposure's start it was the fraction exposure / dt of
that motion back. Each pixel is averaged along the path its scene point took over the image (from the
clean depth: near things smear more when the camera translates; rotation smears everything alike). Where
that path varies by less than ``BLUR_FLOW_TOLERANCE`` px over a small tile (a turn's smooth field), the
tile's pixels share one, which lets the kernel sum their runs together.
"""

from __future__ import annotations

import threading

import numpy as np
from scipy.spatial.transform import Rotation

from lt_env.sensors.blur_kernels import blur_pad, motion_blur
from lt_env.sensors.kernels import positive_min

__all__ = ["MAX_BLUR_PX", "blur", "exposure_motion", "moves"]

MAX_BLUR_PX = 64.0  # px, longest smear (a jump of the pose, e.g. a reset, is not a motion to blur)

_scratch = threading.local()  # each thread's prefix-sum buffer: a fresh 3 MB one per frame costs page faults
_NO_FLOW = np.empty((0, 0, 2), dtype=np.float32)  # the kernel's flow output, not kept


def _prefix_buffer(h: int, w: int) -> np.ndarray:
    """This thread's uint64 scratch for :func:`~lt_env.sensors.blur_kernels.motion_blur`'s padded row sums."""
    shape = (h, w + 1 + 2 * blur_pad(MAX_BLUR_PX))
    buf = getattr(_scratch, "prefix", None)
    if buf is None or buf.shape != shape:
        buf = _scratch.prefix = np.empty(shape, dtype=np.uint64)
    return buf


def exposure_motion(T_prev: np.ndarray, T_now: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) taking points from the camera at the exposure's end (``T_now``) to the camera at its start.

    ``T_prev`` and ``T_now`` are 4 x 4 world <- camera poses one frame apart; the exposure covers the last
    ``fraction`` (0..1] of that interval.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction: expected in (0, 1], got {fraction!r}")
    delta = np.linalg.inv(np.asarray(T_prev, dtype=np.float64)) @ np.asarray(T_now, dtype=np.float64)
    # now -> prev is delta; the exposure's start is the same screw a `fraction` of the way. Poses are rigid
    # (products of rotations, orthonormal to rounding), so scipy's orthogonality check is skipped
    rot = Rotation.from_matrix(delta[:3, :3], assume_valid=True).as_rotvec() * fraction
    return Rotation.from_rotvec(rot).as_matrix(), delta[:3, 3] * fraction


def moves(R: np.ndarray, t: np.ndarray, K: np.ndarray, size: tuple[int, int], depth: np.ndarray, far: float,
          threshold: float = 0.5) -> bool:
    """Whether the motion (R, t) moves the image by ``threshold`` px or more anywhere: tested at the image's
    corners, edge midpoints and centre, at the nearest depth in ``depth`` and at ``far``."""
    near = positive_min(np.ascontiguousarray(depth, dtype=np.float32), far)
    w, h = size
    u = np.array([0.0, w / 2, w, 0.0, w / 2, w, 0.0, w / 2, w] * 2)
    v = np.array([0.0, 0.0, 0.0, h / 2, h / 2, h / 2, h, h, h] * 2)
    K = np.asarray(K, dtype=np.float64)
    z = np.repeat([near, far], 9)  # the nine points at both depths in one product
    pts = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
    s = R @ pts + np.asarray(t, dtype=np.float64)[:, None]
    if np.any(s[2] <= 1e-6):
        return True
    du = K[0, 0] * s[0] / s[2] + K[0, 2] - u
    dv = K[1, 1] * s[1] / s[2] + K[1, 2] - v
    return bool(np.any(du * du + dv * dv >= threshold * threshold))


def blur(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, far: float
         ) -> np.ndarray:
    """``rgb`` (H, W, 3 uint8) blurred by the motion (R, t) of :func:`exposure_motion`; ``depth`` the clean
    depth (0: nothing there, taken at ``far``)."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or depth.shape != rgb.shape[:2]:
        raise ValueError(f"blur: need uint8 H x W x C rgb and H x W depth, got {rgb.shape} and {depth.shape}")
    K = np.asarray(K, dtype=np.float64)
    intr = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    h, w = depth.shape
    # rgb as it comes (a render's is a view of its RGBA buffer): the kernel reads it in place
    return motion_blur(rgb, np.ascontiguousarray(depth, dtype=np.float32), intr,
                       np.ascontiguousarray(R, dtype=np.float64), np.ascontiguousarray(t, dtype=np.float64),
                       float(far), MAX_BLUR_PX, _prefix_buffer(h, w), _NO_FLOW)
