"""View-frustum culling for PyBullet's TinyRenderer, which draws every triangle of the scene each frame.

TinyRenderer has no object-level culling, so a 128x96 frame of the warehouse costs as much as its
~20k triangles, most of them behind or beside the camera. It does skip visuals whose alpha is 0, so
before each render the links whose bounding sphere lies wholly outside the camera's frustum are made
transparent and the others restored to their original colour. The test is conservative (spheres, a
margin), so a culled render is bit-identical to a full one; only changed links are touched.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pybullet as p

__all__ = ["FrustumCuller"]

_MARGIN = 0.05  # m, added to every bounding-sphere radius


@cache
def _obj_bounds(filename: str) -> tuple[np.ndarray, float] | None:
    """Centre and radius of the vertices of an OBJ file, or None if it cannot be read."""
    try:
        with open(filename, encoding="utf-8", errors="replace") as f:
            verts = [line.split()[1:4] for line in f if line.startswith("v ")]
    except OSError:
        return None
    if not verts:
        return None
    v = np.asarray(verts, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = 0.5 * (lo + hi)
    return centre, float(np.linalg.norm(hi - centre))


def _local_sphere(shape) -> tuple[np.ndarray, float] | None:
    """Bounding sphere of one visual shape in its link frame (None: unknown geometry, never culled)."""
    geom, dims, filename, pos, orn = shape[2], shape[3], shape[4], shape[5], shape[6]
    scale = np.asarray(dims[:3], dtype=np.float64)
    if geom == p.GEOM_BOX:
        centre, radius = np.zeros(3), float(np.linalg.norm(scale) / 2.0)  # dims are full extents
    elif geom == p.GEOM_SPHERE:
        centre, radius = np.zeros(3), float(dims[0])
    elif geom in (p.GEOM_CYLINDER, p.GEOM_CAPSULE):
        length, r = float(dims[0]), float(dims[1])
        centre, radius = np.zeros(3), float(np.hypot(length / 2.0 + r, r))
    elif geom == p.GEOM_MESH:
        name = filename.decode() if isinstance(filename, bytes) else str(filename)
        bounds = _obj_bounds(name)
        if bounds is None:
            return None
        c, r = bounds
        centre, radius = c * scale, r * float(np.max(np.abs(scale)))
    else:
        return None
    R = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    return R @ centre + np.asarray(pos, dtype=np.float64), radius


class FrustumCuller:
    """Hides (alpha 0) the visuals of the given bodies that a camera cannot see, before it renders."""

    def __init__(self, client: int, bodies: list[int]):
        self.client = client
        self._keys: list[tuple[int, int, int]] = []  # body, link, shape index
        self._rgba: list[list[float]] = []
        centres, radii, movable, owners = [], [], [], []
        self._movable_bodies = sorted({b for b in bodies if p.getNumJoints(b, physicsClientId=client) == 0})
        body_slot = {b: i for i, b in enumerate(self._movable_bodies)}
        for body in bodies:
            per_link: dict[int, int] = {}
            for shape in p.getVisualShapeData(body, physicsClientId=client):
                link = int(shape[1])
                index = per_link.get(link, 0)
                per_link[link] = index + 1
                local = _local_sphere(shape)
                if local is None or float(shape[7][3]) == 0.0:
                    continue  # unknown bounds or already invisible: never touched
                self._keys.append((body, link, index))
                self._rgba.append(list(shape[7]))
                centres.append(local[0])
                radii.append(local[1] + _MARGIN)
                if body in body_slot and link == -1:
                    movable.append(True)
                    owners.append(body_slot[body])
                else:
                    movable.append(False)
                    owners.append(-1)
                    # Static links: fold the (fixed) link pose into the centre once.
                    if link == -1:
                        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
                    else:
                        state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
                        pos, orn = state[4], state[5]
                    R = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
                    centres[-1] = R @ centres[-1] + np.asarray(pos)
        n = len(self._keys)
        self._local = np.asarray(centres, dtype=np.float64).reshape(n, 3)
        self._centres = self._local.copy()
        self._radii = np.asarray(radii, dtype=np.float64)
        self._movable = np.asarray(movable, dtype=bool)
        self._owner = np.asarray(owners, dtype=np.int64)
        self._shown = np.ones(n, dtype=bool)
        self._slot_of = body_slot
        self._body_pos = np.zeros((len(self._movable_bodies), 3))
        self._body_rot = np.zeros((len(self._movable_bodies), 3, 3))
        self.update()

    def __len__(self) -> int:
        return len(self._keys)

    def update(self, bodies: set[int] | None = None) -> None:
        """Re-read the poses of the movable ``bodies`` (default: all) before the cameras render."""
        slots = self._slot_of
        chosen = range(len(self._movable_bodies)) if bodies is None else [slots[b] for b in bodies if b in slots]
        if not chosen:
            return
        c = self.client
        for s in chosen:
            pos, orn = p.getBasePositionAndOrientation(self._movable_bodies[s], physicsClientId=c)
            self._body_pos[s] = pos
            self._body_rot[s] = np.reshape(p.getMatrixFromQuaternion(orn), (3, 3))
        idx = np.nonzero(self._movable & np.isin(self._owner, np.fromiter(chosen, dtype=np.int64)))[0]
        own = self._owner[idx]
        self._centres[idx] = np.einsum("nij,nj->ni", self._body_rot[own], self._local[idx]) + self._body_pos[own]

    def cull(self, T_world_optical: np.ndarray, K: np.ndarray, width: int, height: int, near: float, far: float):
        """Show exactly the visuals whose bounding sphere may intersect this camera's frustum."""
        T = np.asarray(T_world_optical, dtype=np.float64)
        pc = (self._centres - T[:3, 3]) @ T[:3, :3]  # centres in the optical frame
        x, y, z = pc[:, 0], pc[:, 1], pc[:, 2]
        r = self._radii
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        visible = (z > near - r) & (z < far + r)
        # Side planes through the optical centre and the outer edges of the border pixels.
        for nx, ny, nz in (
            (1.0, 0.0, (cx + 0.5) / fx),
            (-1.0, 0.0, (width - 0.5 - cx) / fx),
            (0.0, 1.0, (cy + 0.5) / fy),
            (0.0, -1.0, (height - 0.5 - cy) / fy),
        ):
            norm = np.sqrt(nx * nx + ny * ny + nz * nz)
            visible &= (nx * x + ny * y + nz * z) / norm > -r
        self._apply(visible)

    def reveal_all(self) -> None:
        """Restore every visual (for renders that are not this culler's cameras)."""
        self._apply(np.ones(len(self._keys), dtype=bool))

    def _apply(self, visible: np.ndarray) -> None:
        c = self.client
        for i in np.nonzero(visible != self._shown)[0]:
            body, link, index = self._keys[i]
            rgba = self._rgba[i] if visible[i] else [1.0, 1.0, 1.0, 0.0]
            p.changeVisualShape(body, link, shapeIndex=index, rgbaColor=rgba, physicsClientId=c)
        self._shown = visible
