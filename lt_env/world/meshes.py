"""Triangle meshes of the world's primitives, subdivided so that TinyRenderer rasterises them fast.

TinyRenderer loops over the screen bounding box of every triangle, so a long thin triangle seen
at a slant (a shelf beam, a wall, the floor) costs as much as a full-screen one. Cutting faces into
cells no longer than ``max_edge`` keeps the boxes tight. Colours come from a palette texture (one
flat cell per colour) so an object with parts of several colours is still one mesh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ALL_FACES",
    "Mesh",
    "PALETTE_CELLS",
    "box",
    "cylinder",
    "merge",
    "palette_uv",
    "polyline_strip",
    "tiled_quad",
]

PALETTE_CELLS = 8  # palette texture is PALETTE_CELLS x PALETTE_CELLS flat colour cells


@dataclass
class Mesh:
    """Vertices (N, 3), normals (N, 3), uvs (N, 2) and triangle indices (M*3,)."""

    vertices: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    indices: np.ndarray

    def kwargs(self) -> dict[str, list]:
        """Arguments for ``p.createVisualShape(p.GEOM_MESH, **mesh.kwargs())``."""
        return {
            "vertices": self.vertices.tolist(),
            "normals": self.normals.tolist(),
            "uvs": self.uvs.tolist(),
            "indices": [int(i) for i in self.indices],
        }

    def obj_text(self) -> str:
        """Wavefront OBJ text (positions, UVs, normals, triangles) that every PyBullet renderer loads."""
        lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in self.vertices]
        lines += [f"vt {u:.6f} {v:.6f}" for u, v in self.uvs]
        lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in self.normals]
        tri = self.indices.reshape(-1, 3) + 1
        lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in tri]
        return "\n".join(lines) + "\n"

    @property
    def n_triangles(self) -> int:
        """Number of triangles."""
        return len(self.indices) // 3


def palette_uv(cell: int) -> tuple[float, float]:
    """UV at the centre of palette cell ``cell`` (row-major from the image's top row; v points up)."""
    r, c = divmod(cell, PALETTE_CELLS)
    return ((c + 0.5) / PALETTE_CELLS, 1.0 - (r + 0.5) / PALETTE_CELLS)


def _rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    r, p_, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p_), math.sin(p_), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _grid(origin, du, dv, nu: int, nv: int, normal, uv_of) -> Mesh:
    """A face from ``origin`` spanned by ``du``, ``dv`` cut into nu x nv cells (two triangles each)."""
    s = np.linspace(0.0, 1.0, nu + 1)
    t = np.linspace(0.0, 1.0, nv + 1)
    S, T = np.meshgrid(s, t, indexing="ij")
    v = origin + S[..., None] * du + T[..., None] * dv
    v = v.reshape(-1, 3)
    uv = uv_of(S.reshape(-1), T.reshape(-1))
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * (nv + 1) + j).reshape(-1)
    b = a + nv + 1
    tri = np.stack([a, b, b + 1, a, b + 1, a + 1], axis=1).reshape(-1)
    n = np.broadcast_to(np.asarray(normal, dtype=np.float64), v.shape).copy()
    return Mesh(v, n, uv, tri)


ALL_FACES = ("+x", "-x", "+y", "-y", "+z", "-z")


def box(
    size,
    pos=(0.0, 0.0, 0.0),
    rpy=(0.0, 0.0, 0.0),
    *,
    max_edge: float = 1.0,
    uv: tuple[float, float] | None = None,
    side_uv: tuple[float, float] | None = None,
    faces_kept: tuple[str, ...] = ALL_FACES,
) -> Mesh:
    """Box of full extents ``size`` with the ``faces_kept`` sides (hidden ones can be left out).

    Texture: constant ``uv`` (a palette cell; ``side_uv`` for the four vertical faces if given) or,
    if ``uv`` is None, one [0, 1] square per face.
    """
    h = np.asarray(size, dtype=np.float64) / 2.0
    faces = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            if f"{'+' if sign > 0 else '-'}{'xyz'[axis]}" not in faces_kept:
                continue
            u_ax, v_ax = [(1, 2), (2, 0), (0, 1)][axis]
            if sign < 0:
                u_ax, v_ax = v_ax, u_ax  # keep counter-clockwise winding seen from outside
            e = np.eye(3)
            n = e[axis] * sign
            origin = n * h[axis] - e[u_ax] * h[u_ax] - e[v_ax] * h[v_ax]
            nu = max(1, math.ceil(2 * h[u_ax] / max_edge))
            nv = max(1, math.ceil(2 * h[v_ax] / max_edge))
            if uv is None:

                def uv_of(s, t):
                    return np.stack([s, t], axis=1)
            else:
                face_uv = side_uv if (side_uv is not None and axis < 2) else uv

                def uv_of(s, t, _uv=face_uv):
                    return np.tile(np.asarray(_uv, dtype=np.float64), (len(s), 1))

            faces.append(_grid(origin, e[u_ax] * 2 * h[u_ax], e[v_ax] * 2 * h[v_ax], nu, nv, n, uv_of))
    return _place(merge(faces), pos, rpy)


def cylinder(
    radius: float,
    length: float,
    pos=(0.0, 0.0, 0.0),
    rpy=(0.0, 0.0, 0.0),
    *,
    uv: tuple[float, float],
    segments: int = 12,
) -> Mesh:
    """Closed cylinder along local z (centred), flat-coloured with palette ``uv``."""
    a = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    z = np.array([0.0, 0.0, length / 2.0])
    verts = np.concatenate([ring * radius - z, ring * radius + z])  # side: bottom ring, top ring
    normals = np.concatenate([ring, ring])
    k = np.arange(segments)
    k1 = (k + 1) % segments
    side = np.stack([k, k1, k1 + segments, k, k1 + segments, k + segments], axis=1).reshape(-1)
    base = len(verts)
    caps_v = np.concatenate([ring * radius + z, ring * radius - z, [z, -z]])
    caps_n = np.concatenate(
        [
            np.tile([0, 0, 1.0], (segments, 1)),
            np.tile([0, 0, -1.0], (segments, 1)),
            [[0, 0, 1.0], [0, 0, -1.0]],
        ]
    )
    ct, cb = base + 2 * segments, base + 2 * segments + 1
    top = np.stack([np.full(segments, ct), base + k, base + k1], axis=1).reshape(-1)
    bot = np.stack([np.full(segments, cb), base + segments + k1, base + segments + k], axis=1).reshape(-1)
    v = np.concatenate([verts, caps_v])
    n = np.concatenate([normals, caps_n])
    m = Mesh(v, n, np.tile(np.asarray(uv, dtype=np.float64), (len(v), 1)), np.concatenate([side, top, bot]))
    return _place(m, pos, rpy)


def tiled_quad(lx: float, ly: float, tile: float, z: float = 0.0, *, max_edge: float = 1.0) -> Mesh:
    """Upward rectangle centred at 0 whose texture repeats every ``tile`` metres."""
    nu, nv = max(1, math.ceil(lx / max_edge)), max(1, math.ceil(ly / max_edge))

    def uv_of(s, t):
        return np.stack([s * lx / tile, t * ly / tile], axis=1)

    return _grid(
        np.array([-lx / 2, -ly / 2, z]),
        np.array([lx, 0, 0.0]),
        np.array([0, ly, 0.0]),
        nu,
        nv,
        (0, 0, 1.0),
        uv_of,
    )


def polyline_strip(points, width: float, closed: bool, z: float, *, max_edge: float = 1.0) -> Mesh:
    """Upward strip of ``width`` along a polyline (ends extended by width/2); texture tile = width."""
    pts = [np.asarray(q, dtype=np.float64) for q in points]
    if closed:
        pts.append(pts[0])
    parts = []
    for a, b in zip(pts[:-1], pts[1:], strict=False):
        d = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([-d[1], d[0], 0.0]) * width
        a2, b2 = a - d * width / 2, b + d * width / 2
        length = float(np.linalg.norm(b2 - a2))
        du = np.array([*(b2 - a2), 0.0])
        origin = np.array([*a2, z]) - nrm / 2

        def uv_of(s, t, _len=length):
            return np.stack([s * _len / width, t], axis=1)

        parts.append(_grid(origin, du, nrm, max(1, math.ceil(length / max_edge)), 1, (0, 0, 1.0), uv_of))
    return merge(parts)


def merge(meshes: list[Mesh]) -> Mesh:
    """One mesh holding all ``meshes``."""
    offs = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.normals for m in meshes]),
        np.concatenate([m.uvs for m in meshes]),
        np.concatenate([m.indices + o for m, o in zip(meshes, offs, strict=True)]).astype(np.int64),
    )


def _place(m: Mesh, pos, rpy) -> Mesh:
    R = _rpy_matrix(rpy)
    return Mesh(m.vertices @ R.T + np.asarray(pos, dtype=np.float64), m.normals @ R.T, m.uvs, m.indices)
