"""Instance masks rasterised on the CPU from the world's own meshes, instead of the renderer's seg pass.

PyBullet's EGL plugin draws the whole scene a second time for a segmentation mask, which on a CPU
(Mesa's llvmpipe) costs half as much again as the colour and depth render. The masks only need to know
which object is nearest at each pixel centre, so :class:`MaskRasterizer` z-buffers the same triangles
(as loaded from the OBJ files), under the same projection, clipped at the near and far planes,
back faces culled and vertices snapped to llvmpipe's 1/256 px grid. Objects whose bounding sphere
misses the frustum are skipped. Whatever the world does not know (the robot, a user's bodies) is
found through the render's depth buffer: where it is nearer than the world's surface, the pixel is
-1, as in the render's mask. Against the EGL seg pass, ~1 pixel in 10^4 differs: where a pixel centre
lies on the shared edge of two objects (sub-1/256 px float differences) or where two surfaces are
within the depth buffer's precision of each other (far away, beyond the depth range).
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["MaskRasterizer", "rasterize_ids"]

_SNAP = 256.0  # llvmpipe's sub-pixel grid (8 bits)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _rotation(pose, R):
    """``R`` = the rotation matrix of a pose (x, y, z, qx, qy, qz, qw)."""
    x, y, z, w = pose[3], pose[4], pose[5], pose[6]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - z * w)
    R[0, 2] = 2 * (x * z + y * w)
    R[1, 0] = 2 * (x * y + z * w)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - x * w)
    R[2, 0] = 2 * (x * z - y * w)
    R[2, 1] = 2 * (y * z + x * w)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _object_to_clip(PV, R, pose, out):
    """``out = PV @ [R t; 0 1]`` with t the pose's position."""
    for r in range(4):
        for c in range(3):
            out[r, c] = PV[r, 0] * R[0, c] + PV[r, 1] * R[1, c] + PV[r, 2] * R[2, c]
        out[r, 3] = PV[r, 0] * pose[0] + PV[r, 1] * pose[1] + PV[r, 2] * pose[2] + PV[r, 3]


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _sphere_visible(PV, R, pose, sphere):
    """Whether an object's bounding sphere (centre in its frame, radius) reaches into the frustum."""
    c = sphere
    wx = R[0, 0] * c[0] + R[0, 1] * c[1] + R[0, 2] * c[2] + pose[0]
    wy = R[1, 0] * c[0] + R[1, 1] * c[1] + R[1, 2] * c[2] + pose[1]
    wz = R[2, 0] * c[0] + R[2, 1] * c[1] + R[2, 2] * c[2] + pose[2]
    for a in range(3):  # planes w + clip_a >= 0 and w - clip_a >= 0 (Gribb-Hartmann)
        for sgn in (1.0, -1.0):
            nx = PV[3, 0] + sgn * PV[a, 0]
            ny = PV[3, 1] + sgn * PV[a, 1]
            nz = PV[3, 2] + sgn * PV[a, 2]
            d = PV[3, 3] + sgn * PV[a, 3]
            if nx * wx + ny * wy + nz * wz + d < -sphere[3] * np.sqrt(nx * nx + ny * ny + nz * nz):
                return False
    return True


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _clip_polygon(poly, n, tmp, sgn):
    """Sutherland-Hodgman clip of ``poly[:n]`` (clip space) to ``w + sgn * z >= 0``; result in ``poly``."""
    m = 0
    for k in range(n):
        k2 = (k + 1) % n
        da = poly[k, 3] + sgn * poly[k, 2]
        db = poly[k2, 3] + sgn * poly[k2, 2]
        if da >= 0:
            for r in range(4):
                tmp[m, r] = poly[k, r]
            m += 1
        if (da >= 0) != (db >= 0):
            s = da / (da - db)
            for r in range(4):
                tmp[m, r] = poly[k, r] + s * (poly[k2, r] - poly[k, r])
            m += 1
    for k in range(m):
        for r in range(4):
            poly[k, r] = tmp[k, r]
    return m


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _raster_triangle(win, f, oid, width, height, zb, ids):
    """Z-buffer the window-space triangle (win[0], win[f], win[f + 1]) into ``zb``/``ids`` (rows top-down).

    A pixel is covered when its centre is on the inner side of all three edges (or on one). With the
    vertices on the 1/256 px grid the edge functions are exact in float64. Along a row each is linear in
    x, so its sign change bounds the row's span: only the pixels within a pixel of the span's ends are
    tested, the ones between are inside for sure.
    """
    x0, y0, z0 = win[0, 0], win[0, 1], win[0, 2]
    x1, y1, z1 = win[f, 0], win[f, 1], win[f, 2]
    x2, y2, z2 = win[f + 1, 0], win[f + 1, 1], win[f + 1, 2]
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    if not area > 0:
        return  # a back face (counter-clockwise is front, back faces culled) or degenerate
    xmin = max(int(np.floor(min(x0, x1, x2) - 0.5)), 0)
    xmax = min(int(np.ceil(max(x0, x1, x2) - 0.5)), width - 1)
    ymin = max(int(np.floor(min(y0, y1, y2) - 0.5)), 0)
    ymax = min(int(np.ceil(max(y0, y1, y2) - 0.5)), height - 1)
    if xmin > xmax:
        return
    # the depth plane z = z0 + dzdx (x - x0) + dzdy (y - y0)
    dzdx = ((z1 - z0) * (y2 - y0) - (z2 - z0) * (y1 - y0)) / area
    dzdy = ((z2 - z0) * (x1 - x0) - (z1 - z0) * (x2 - x0)) / area
    ax0, ax1, ax2 = -(y2 - y1), -(y0 - y2), -(y1 - y0)
    narrow = xmax - xmin < 4  # then testing every pixel is cheaper than finding the spans
    # 1 / a for the span ends (their rounding is far inside the pixel of margin)
    r0 = 1.0 / ax0 if ax0 != 0 else 0.0
    r1 = 1.0 / ax1 if ax1 != 0 else 0.0
    r2 = 1.0 / ax2 if ax2 != 0 else 0.0
    for py in range(ymin, ymax + 1):
        cy = py + 0.5
        row = height - 1 - py  # GL rows count from the bottom, image rows from the top
        b0 = (x2 - x1) * (cy - y1) - ax0 * x1  # edge function i at centre x: ax_i * x + b_i
        b1 = (x0 - x2) * (cy - y2) - ax1 * x2
        b2 = (x1 - x0) * (cy - y0) - ax2 * x0
        p0, p1, q0, q1 = xmin, xmax, xmax + 1, xmin - 1  # test pixels p0..p1 except q0..q1
        if not narrow:
            lo, hi = xmin - 0.5, xmax + 1.5
            empty = False
            for ax, bx, rx in ((ax0, b0, r0), (ax1, b1, r1), (ax2, b2, r2)):
                if ax > 0:
                    lo = max(lo, -bx * rx)
                elif ax < 0:
                    hi = min(hi, -bx * rx)
                elif bx < 0:
                    empty = True
            if empty or hi < lo:
                continue
            p0 = max(xmin, int(np.floor(lo - 0.5)) - 1)
            p1 = min(xmax, int(np.ceil(hi - 0.5)) + 1)
            q0 = int(np.ceil(lo - 0.5)) + 1  # from q0 to q1 every centre is inside by more than half a pixel
            q1 = int(np.floor(hi - 0.5)) - 1
        zrow = z0 + dzdy * (cy - y0) - dzdx * x0
        for px in range(p0, p1 + 1):
            cx = px + 0.5
            if px < q0 or px > q1:
                if ax0 * cx + b0 < 0 or ax1 * cx + b1 < 0 or ax2 * cx + b2 < 0:
                    continue
            z = zrow + dzdx * cx
            if z < zb[row, px]:
                zb[row, px] = z
                ids[row, px] = oid


@nb.njit(cache=True, nogil=True, error_model="numpy")
def rasterize_ids(PV, eye, poses, present, spheres, tris, planes, starts, width, height, zb, ids):
    """Nearest object id per pixel (-1: none) and its window depth (inf: none) into ``ids`` and ``zb``.

    ``PV``: 4x4 projection @ view (row-major, OpenGL clip space) of a camera at world point ``eye``;
    ``poses`` (N, 7) and ``present`` (N,) per object; ``spheres`` (N, 4) bounding spheres in the object
    frames; ``tris`` (T, 3, 3) object-frame triangles, object o's at ``starts[o]:starts[o + 1]``, and
    their planes (T, 4: n, n . v0 with n = (v1 - v0) x (v2 - v0)). Returns the number of objects drawn.
    """
    zb[:] = np.inf
    ids[:] = -1
    M = np.empty((4, 4))
    R = np.empty((3, 3))
    poly = np.empty((9, 4))
    tmp = np.empty((9, 4))
    win = np.empty((9, 3))
    drawn = 0
    for o in range(poses.shape[0]):
        if not present[o] or starts[o] == starts[o + 1]:
            continue
        pose = poses[o]
        _rotation(pose, R)
        if not _sphere_visible(PV, R, pose, spheres[o]):
            continue
        drawn += 1
        _object_to_clip(PV, R, pose, M)
        # the eye in the object's frame, R^T (eye - t)
        dx, dy, dz = eye[0] - pose[0], eye[1] - pose[1], eye[2] - pose[2]
        ex = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
        ey = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
        ez = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
        for t in range(starts[o], starts[o + 1]):
            # clearly facing away (the exact test is the window-space one below): skip the projection
            pl = planes[t]
            if pl[0] * ex + pl[1] * ey + pl[2] * ez - pl[3] < -1e-9 * (abs(pl[3]) + 1.0):
                continue
            for k in range(3):
                vx, vy, vz = tris[t, k, 0], tris[t, k, 1], tris[t, k, 2]
                for r in range(4):
                    poly[k, r] = M[r, 0] * vx + M[r, 1] * vy + M[r, 2] * vz + M[r, 3]
            outside = False
            for a in range(3):
                for sgn in (1.0, -1.0):
                    if (poly[0, 3] + sgn * poly[0, a] < 0) and (poly[1, 3] + sgn * poly[1, a] < 0) and (
                        poly[2, 3] + sgn * poly[2, a] < 0
                    ):
                        outside = True
            if outside:
                continue
            n = 3
            for k in range(3):
                if poly[k, 3] + poly[k, 2] < 0 or poly[k, 3] - poly[k, 2] < 0:
                    n = 0
            if n == 0:  # crosses the near or the far plane
                n = _clip_polygon(poly, np.int64(3), tmp, 1.0)  # int64: one compile for both calls
                if n >= 3:
                    n = _clip_polygon(poly, n, tmp, -1.0)
                if n < 3:
                    continue
            for k in range(n):
                iw = 1.0 / poly[k, 3]
                win[k, 0] = np.rint((poly[k, 0] * iw * 0.5 + 0.5) * width * _SNAP) / _SNAP
                win[k, 1] = np.rint((poly[k, 1] * iw * 0.5 + 0.5) * height * _SNAP) / _SNAP
                win[k, 2] = poly[k, 2] * iw * 0.5 + 0.5
            for f in range(1, n - 1):
                _raster_triangle(win, f, o, width, height, zb, ids)
    return drawn


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _any_visible(PV, poses, present, spheres, starts):
    """Whether any present object with triangles has its bounding sphere in the frustum of ``PV``."""
    R = np.empty((3, 3))
    for o in range(poses.shape[0]):
        if present[o] and starts[o] != starts[o + 1]:
            _rotation(poses[o], R)
            if _sphere_visible(PV, R, poses[o], spheres[o]):
                return True
    return False


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _occluded_by_others(ids, zb, zbuf, near, far):
    """-1 where the render shows nothing (depth buffer 1) or something nearer than the world's surface.

    Compared as metric depth with a margin (1 cm + 1 %) far above both z-buffers' rounding.
    """
    h, w = ids.shape
    a, b = far * near, far - near
    for i in range(h):
        for j in range(w):
            g = np.float64(zbuf[i * w + j])
            if g >= 1.0:
                ids[i, j] = -1
            elif ids[i, j] >= 0 and g < zb[i, j]:  # (only a nearer render can be nearer by the margin)
                z_render = a / (far - b * g)
                z_world = a / (far - b * zb[i, j])
                if z_render < 0.99 * z_world - 0.01:
                    ids[i, j] = -1


class MaskRasterizer:
    """Object-id masks of one world for cameras of one size, from the world's meshes and poses.

    ``triangles(oid)`` picks which of an object's triangles count (default: all of its visual mesh,
    ``world.local_triangles``); with a subset, the mask shows an object only where one of those is the
    surface the render shows (the low-IR-return parts of :mod:`lt_env.sensors.d435`, for instance).
    """

    def __init__(self, world, width: int, height: int, triangles=None) -> None:
        n = len(world.objects())
        pick = world.local_triangles if triangles is None else triangles
        tris = [np.asarray(pick(oid), dtype=np.float64).reshape(-1, 3, 3) for oid in range(n)]
        counts = np.array([len(t) for t in tris], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(counts)])
        self.world = world
        self.width, self.height = int(width), int(height)
        self._tris = np.ascontiguousarray(np.concatenate(tris) if tris else np.zeros((0, 3, 3)))
        spheres = np.zeros((n, 4))  # each object's bounding sphere: its vertices' box centre, farthest vertex
        has = counts > 0
        if has.any():
            v = self._tris.reshape(-1, 3)
            first = 3 * starts[:-1][has]  # each object's first vertex row
            lo, hi = np.minimum.reduceat(v, first), np.maximum.reduceat(v, first)
            centre = 0.5 * (lo + hi)
            spheres[has, :3] = centre
            dist = np.linalg.norm(v - np.repeat(centre, 3 * counts[has], axis=0), axis=1)
            spheres[has, 3] = np.maximum.reduceat(dist, first) + 1e-3
        nrm = np.cross(self._tris[:, 1] - self._tris[:, 0], self._tris[:, 2] - self._tris[:, 0])
        self._planes = np.ascontiguousarray(np.column_stack([nrm, np.einsum("ij,ij->i", nrm, self._tris[:, 0])]))
        self._starts = np.asarray(starts, dtype=np.int64)
        self._spheres = spheres
        self._zb = np.empty((self.height, self.width))
        self.n_triangles = len(self._tris)
        self.drawn = 0  # objects the last mask drew (0: it is all -1)

    def any_visible(self, PV: np.ndarray) -> bool:
        """Whether :meth:`mask` with ``PV`` could show any object (a bounding sphere reaches into the frustum)."""
        poses, present = self.world.poses_and_presence()
        return bool(_any_visible(np.ascontiguousarray(PV, dtype=np.float64), poses, present, self._spheres,
                                 self._starts))

    def mask(
        self, PV: np.ndarray, T_world_optical: np.ndarray, zbuf: np.ndarray | None = None, near: float = 0.0,
        far: float = 0.0,
    ) -> np.ndarray:
        """Object id per pixel (H, W) int32 for the camera at ``T_world_optical`` with ``PV`` (projection @
        view, 4x4 row-major).

        With the render's raw depth buffer ``zbuf`` (H*W, [0, 1], rows top-down) and its ``near``/``far``,
        pixels where the render shows no world object (background, the robot, other bodies) read -1.
        """
        poses, present = self.world.poses_and_presence()
        ids = np.empty((self.height, self.width), np.int32)
        eye = np.asarray(T_world_optical, dtype=np.float64)[:3, 3].copy()
        self.drawn = rasterize_ids(
            np.ascontiguousarray(PV, dtype=np.float64), eye, poses, present, self._spheres, self._tris,
            self._planes, self._starts, self.width, self.height, self._zb, ids,
        )
        if zbuf is not None and self.drawn:  # nothing drawn: every pixel is -1 already
            _occluded_by_others(ids, self._zb, np.asarray(zbuf).reshape(-1), float(near), float(far))
        return ids
