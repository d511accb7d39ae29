"""PyBullet world of a scenario: bodies are created once by :meth:`World.build`, moved on every reset.

All static objects (walls, racks, pillars, extinguishers, bins, floor lines) are links of ONE fixed
multibody whose base is the floor: fewer bodies render faster in TinyRenderer and the segmentation
mask (``ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX``: ``body + ((link + 1) << 24)``) still tells every
object apart. Boxes, pallets and the forklift are separate mass-0 bodies so they can be moved or
hidden; an absent one is parked at its own spot far under the floor (never rendered, never touched).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pybullet as p

from lt_env.scenario import Scenario
from lt_env.world import meshes
from lt_env.world.layout import (
    CARDBOARD_TEXTURES,
    PALETTE,
    Layout,
    ObjectSpec,
    Part,
    Slot,
    box_pose_in_slot,
    nominal_layout,
    park_pose,
    pose7,
    sample_layout,
    world_footprint,
    world_spec,
)
from lt_env.world.textures import ensure_textures

__all__ = ["MAX_EDGE", "World"]

_MESH_KINDS = ("floor", "cardboard", "stripes")
_TEXTURES = (*CARDBOARD_TEXTURES, "concrete.png", "stripes.png", "palette.png")
_LINK_MASK = (1 << 24) - 1
MAX_EDGE = 1.0  # m, longest mesh cell edge (TinyRenderer cost grows with triangles' screen bounding boxes)


class World:
    """The warehouse of one scenario inside one PyBullet client."""

    def __init__(self, client: int, scenario: Scenario) -> None:
        self.client = int(client)
        self.scenario = scenario
        self.spec = world_spec(scenario)
        self._objects = self.spec.objects
        self._layout: Layout = nominal_layout(self.spec)
        self._built = False
        self._static_body = -1
        self._where: list[tuple[int, int]] = []  # object id -> (body, first link)
        self._links: list[list[int]] = []  # object id -> all its links
        self._movable: list[int] = [o.id for o in self._objects if o.cls != "static"]
        self._textures: dict[str, int] = {}
        self._shape_cache: dict[Any, Any] = {}
        self.n_triangles: dict[int, int] = {}  # visual shape id -> triangles (for benchmarks)

    # ------------------------------------------------------------------ building
    def build(self) -> None:
        """Create every body once (idempotent); objects start at their nominal poses, boxes parked."""
        if self._built:
            return
        tex_dir = ensure_textures(_TEXTURES)
        for name in _TEXTURES:
            self._textures[name] = p.loadTexture(str(tex_dir / name), physicsClientId=self.client)
        statics = [o for o in self._objects if o.cls == "static" and o.category != "floor"]
        floor = next(o for o in self._objects if o.category == "floor")
        self._static_body = self._build_static(floor, statics)
        self._where = [(-1, -1)] * len(self._objects)
        self._links = [[] for _ in self._objects]
        self._where[floor.id] = (self._static_body, -1)
        self._links[floor.id] = [-1]
        for k, o in enumerate(statics):
            self._where[o.id] = (self._static_body, k)
            self._links[o.id] = [k]
        for o in self._objects:
            if o.cls != "static":
                self._where[o.id] = (self._build_movable(o), -1)
                self._links[o.id] = [-1]
        self._built = True
        self._build_lut()
        self._apply(self._layout)

    def _mesh(self, parts: tuple[Part, ...]) -> tuple[meshes.Mesh, str]:
        """One mesh for all ``parts`` and the texture it uses."""
        kinds = {q.kind for q in parts}
        if kinds & set(_MESH_KINDS):
            if len(parts) != 1:
                raise ValueError(f"part kind {parts[0].kind!r} must be an object's only part")
            q = parts[0]
            if q.kind == "cardboard":
                return meshes.box(q.size, max_edge=MAX_EDGE), q.texture
            if q.kind == "floor":
                t = self.scenario.building.wall_thickness
                return meshes.tiled_quad(q.size[0] + 2 * t, q.size[1] + 2 * t, self.scenario.building.floor_tile,
                                         max_edge=MAX_EDGE), q.texture
            return meshes.polyline_strip(q.points, q.size[0], q.closed, q.pos[2], max_edge=MAX_EDGE), q.texture
        out = []
        for q in parts:
            uv = meshes.palette_uv(PALETTE.index(q.rgba))
            if q.kind == "box":
                out.append(meshes.box(q.size, q.pos, q.rpy, max_edge=MAX_EDGE, uv=uv))
            elif q.kind == "cylinder":
                out.append(meshes.cylinder(q.size[0], q.size[2], q.pos, q.rpy, uv=uv))
            else:
                raise ValueError(f"unknown part kind {q.kind!r}")
        return meshes.merge(out), "palette.png"

    def _visual(self, parts: tuple[Part, ...]) -> tuple[int, str]:
        key = ("v", parts)
        if key not in self._shape_cache:
            mesh, tex = self._mesh(parts)
            vid = p.createVisualShape(p.GEOM_MESH, physicsClientId=self.client, **mesh.kwargs())
            if vid < 0:
                raise RuntimeError(f"PyBullet could not create a visual shape for {parts[0].kind!r}")
            self._shape_cache[key] = (vid, tex)
            self.n_triangles[vid] = mesh.n_triangles
        return self._shape_cache[key]

    def _collision(self, parts: tuple[Part, ...]) -> int:
        key = ("c", parts)
        if key in self._shape_cache:
            return self._shape_cache[key]
        c = self.client
        solid = tuple(q for q in parts if q.collide)
        if not solid:
            cid = -1
        elif solid[0].kind == "floor":
            t = self.scenario.building.wall_thickness
            he = [solid[0].size[0] / 2 + t, solid[0].size[1] / 2 + t, 0.05]
            cid = p.createCollisionShape(p.GEOM_BOX, halfExtents=he, collisionFramePosition=[0, 0, -0.05],
                                         physicsClientId=c)
        else:
            solid = tuple(Part("box", q.size, q.pos, q.rpy) if q.kind == "cardboard" else q for q in solid)
            types, he, radii, lengths, pos, orn, _ = self._prims(solid)
            cid = p.createCollisionShapeArray(shapeTypes=types, halfExtents=he, radii=radii, lengths=lengths,
                                              collisionFramePositions=pos, collisionFrameOrientations=orn,
                                              physicsClientId=c)
        self._shape_cache[key] = cid
        return cid

    def _prims(self, parts):
        types, he, radii, lengths, pos, orn, rgba = [], [], [], [], [], [], []
        for q in parts:
            if q.kind == "box":
                types.append(p.GEOM_BOX)
                he.append([s / 2.0 for s in q.size])
                radii.append(0.0)
                lengths.append(0.0)
            elif q.kind == "cylinder":
                types.append(p.GEOM_CYLINDER)
                he.append([0.0, 0.0, 0.0])
                radii.append(q.size[0])
                lengths.append(q.size[2])
            else:
                raise ValueError(f"part kind {q.kind!r} cannot be combined with other parts")
            pos.append(list(q.pos))
            orn.append(list(p.getQuaternionFromEuler(q.rpy)))
            rgba.append(list(q.rgba))
        return types, he, radii, lengths, pos, orn, rgba

    def _build_static(self, floor: ObjectSpec, statics: list[ObjectSpec]) -> int:
        c = self.client
        n = len(statics)
        visuals = [self._visual(o.parts) for o in [floor, *statics]]
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=self._collision(floor.parts),
            baseVisualShapeIndex=visuals[0][0],
            basePosition=[0.0, 0.0, 0.0],
            linkMasses=[0.0] * n,
            linkCollisionShapeIndices=[self._collision(o.parts) for o in statics],
            linkVisualShapeIndices=[v for v, _ in visuals[1:]],
            linkPositions=[[o.xy[0], o.xy[1], o.z] for o in statics],
            linkOrientations=[list(pose7(0, 0, 0, o.yaw)[3:]) for o in statics],
            linkInertialFramePositions=[[0.0, 0.0, 0.0]] * n,
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * n,
            linkParentIndices=[0] * n,
            linkJointTypes=[p.JOINT_FIXED] * n,
            linkJointAxis=[[0.0, 0.0, 1.0]] * n,
            physicsClientId=c,
        )
        if body < 0:
            raise RuntimeError("PyBullet could not create the static warehouse body")
        for link, (_, tex) in zip(range(-1, n), visuals):
            p.changeVisualShape(body, link, textureUniqueId=self._textures[tex], rgbaColor=[1, 1, 1, 1],
                                physicsClientId=c)
        return body

    def _build_movable(self, o: ObjectSpec) -> int:
        c = self.client
        pose = self._layout.poses[o.id]
        vid, tex = self._visual(o.parts)
        body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=self._collision(o.parts),
                                 baseVisualShapeIndex=vid, basePosition=pose[:3].tolist(),
                                 baseOrientation=pose[3:].tolist(), physicsClientId=c)
        if body < 0:
            raise RuntimeError(f"PyBullet could not create a body for {o.name}")
        p.changeVisualShape(body, -1, textureUniqueId=self._textures[tex], rgbaColor=[1, 1, 1, 1], physicsClientId=c)
        return body

    def _build_lut(self) -> None:
        bodies = sorted({b for b, _ in self._where})
        n_links = {b: 0 for b in bodies}
        for (b, _), links in zip(self._where, self._links):
            n_links[b] = max(n_links[b], max(links) + 2)
        self._lut_offset = np.full(max(bodies) + 1, -1, dtype=np.int64)
        self._lut_len = np.zeros(max(bodies) + 1, dtype=np.int64)
        total = 0
        for b in bodies:
            self._lut_offset[b], self._lut_len[b] = total, n_links[b]
            total += n_links[b]
        self._lut = np.full(total, -1, dtype=np.int32)
        for oid, ((b, _), links) in enumerate(zip(self._where, self._links)):
            for link in links:
                self._lut[self._lut_offset[b] + link + 1] = oid

    # ------------------------------------------------------------------ layout
    def reset(self, rng: np.random.Generator) -> None:
        """Draw a new layout from ``rng`` and move the bodies there (creates no bodies)."""
        self._require_built()
        self._apply(sample_layout(self.scenario, self.spec, rng))

    def _apply(self, layout: Layout) -> None:
        self._layout = layout
        for oid in self._movable:
            self._move(oid, layout.poses[oid])

    def _move(self, oid: int, pose: np.ndarray) -> None:
        body, _ = self._where[oid]
        p.resetBasePositionAndOrientation(body, pose[:3].tolist(), pose[3:].tolist(), physicsClientId=self.client)

    def _check_movable(self, oid: int) -> ObjectSpec:
        self._require_built()
        if not 0 <= oid < len(self._objects):
            raise ValueError(f"object id {oid!r} out of range [0, {len(self._objects)})")
        o = self._objects[oid]
        if o.cls == "static":
            raise ValueError(f"object id {oid} ({o.name}) is static and cannot be moved")
        return o

    def set_pose(self, oid: int, pose: Any) -> None:
        """Put movable object ``oid`` at ``pose`` (x, y, z, qx, qy, qz, qw) and mark it present."""
        self._check_movable(oid)
        arr = np.asarray(pose, dtype=np.float64)
        if arr.shape != (7,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"pose must be 7 finite numbers (x, y, z, qx, qy, qz, qw), got {pose!r}")
        self._layout.present[oid] = True
        self._layout.poses[oid] = arr
        self._layout.slot_of[oid] = -1
        self._move(oid, arr)

    def set_base_pose(self, oid: int, x: float, y: float, yaw: float) -> None:
        """Put movable object ``oid`` on the floor at (x, y) with heading ``yaw`` (e.g. the forklift)."""
        o = self._check_movable(oid)
        self.set_pose(oid, pose7(x, y, o.z, yaw))

    def hide(self, oid: int) -> None:
        """Remove movable object ``oid``: park it at its own spot far under the floor."""
        self._check_movable(oid)
        self._layout.present[oid] = False
        self._layout.poses[oid] = park_pose(oid)
        self._layout.slot_of[oid] = -1
        self._move(oid, self._layout.poses[oid])

    def place_in_slot(self, oid: int, slot: int, shift: float = 0.0) -> None:
        """Put box ``oid`` into free shelf ``slot``, shifted by ``shift`` in [-1, 1] of the free width."""
        o = self._check_movable(oid)
        if o.category != "box":
            raise ValueError(f"object id {oid} ({o.name}) is not a box")
        if not 0 <= slot < len(self.spec.slots):
            raise ValueError(f"slot {slot!r} out of range [0, {len(self.spec.slots)})")
        holder = np.flatnonzero(self._layout.slot_of == slot)
        if holder.size and holder[0] != oid:
            raise ValueError(f"slot {slot} is taken by object id {int(holder[0])}")
        if not -1.0 <= shift <= 1.0:
            raise ValueError(f"shift must be in [-1, 1], got {shift!r}")
        pose = box_pose_in_slot(o.parts[0].size, self.spec.slots[slot], shift, 0.0, 0.0, 0.0)
        self.set_pose(oid, pose)
        self._layout.slot_of[oid] = slot

    @property
    def slots(self) -> tuple[Slot, ...]:
        """All shelf slots (index = position in the tuple)."""
        return self.spec.slots

    def slot_of(self, oid: int) -> int:
        """Slot index box ``oid`` stands in, -1 if none."""
        return int(self._layout.slot_of[oid])

    def free_slots(self) -> list[int]:
        """Indices of the shelf slots holding no box."""
        taken = set(self._layout.slot_of[self._layout.slot_of >= 0].tolist())
        return [s.index for s in self.spec.slots if s.index not in taken]

    def ids(self, category: str | None = None) -> list[int]:
        """Object ids (of one category, if given), ascending."""
        return [o.id for o in self._objects if category is None or o.category == category]

    # ------------------------------------------------------------------ queries
    def objects(self) -> list[dict]:
        """Ground-truth table: id, name, class, category, present, pose (x, y, z, qx, qy, qz, qw), by id."""
        lay = self._layout
        return [
            {"id": o.id, "name": o.name, "class": o.cls, "category": o.category,
             "present": bool(lay.present[o.id]), "pose": [float(v) for v in lay.poses[o.id]]}
            for o in self._objects
        ]

    def footprints(self) -> list[dict]:
        """Top-down footprints for the map picture; floor lines give their centre polyline and width."""
        out = []
        for o in self._objects:
            d = {"id": o.id, "category": o.category, "class": o.cls, "present": bool(self._layout.present[o.id])}
            if o.category == "floor_line":
                q = o.parts[0]
                d |= {"polygon": np.asarray(q.points, dtype=np.float64), "closed": q.closed, "width": q.size[0]}
            else:
                d |= {"polygon": world_footprint(o, self._layout.poses[o.id]), "closed": True, "width": 0.0}
            out.append(d)
        return out

    def mask_to_ids(self, seg: np.ndarray) -> np.ndarray:
        """Object id per pixel of a raw seg buffer rendered with ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX.

        Pixels of no object (background, the robot, other bodies) and of absent objects read -1.
        """
        self._require_built()
        s = np.asarray(seg, dtype=np.int64)
        out = np.full(s.shape, -1, dtype=np.int32)
        body = s & _LINK_MASK
        link1 = s >> 24
        ok = (s >= 0) & (body < self._lut_offset.size)
        b = np.where(ok, body, 0)
        ok &= (self._lut_offset[b] >= 0) & (link1 < self._lut_len[b])
        ids = self._lut[np.where(ok, self._lut_offset[b] + link1, 0)]
        ok &= ids >= 0
        out[ok] = ids[ok]
        absent = ~self._layout.present
        out[(out >= 0) & absent[np.maximum(out, 0)]] = -1
        return out

    def object_id_of(self, body: int, link: int) -> int:
        """Object id of PyBullet ``body``/``link`` (-1 for the base), -1 if not an object of this world."""
        self._require_built()
        if not 0 <= body < self._lut_offset.size or self._lut_offset[body] < 0:
            return -1
        if not -1 <= link < self._lut_len[body] - 1:
            return -1
        return int(self._lut[self._lut_offset[body] + link + 1])

    def body_of(self, oid: int) -> tuple[int, int]:
        """(body, first link) holding object ``oid``; link -1 is a body's base."""
        self._require_built()
        return self._where[oid]

    def static_body_ids(self) -> list[int]:
        """Bodies that never move (the merged static multibody)."""
        self._require_built()
        return [self._static_body]

    def body_ids(self) -> list[int]:
        """All bodies of the world, for collision checks."""
        self._require_built()
        return sorted({b for b, _ in self._where})

    def _require_built(self) -> None:
        if not self._built:
            raise RuntimeError("World.build() must be called first")

    def __repr__(self) -> str:
        n = len(self._objects)
        return f"World(scenario={self.scenario.name!r}, objects={n}, slots={len(self.spec.slots)}, built={self._built})"


def yaw_of(quat: Any) -> float:
    """Heading (rad) of a quaternion (x, y, z, w)."""
    x, y, z, w = quat
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
