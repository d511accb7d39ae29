"""PyBullet world of a scenario: bodies are created once by :meth:`World.build`, moved on every reset.

Every object is a mass-0 body of its own: boxes, pallets and the forklift so they can be moved or hidden
(an absent one is parked at its own spot far under the floor, never rendered, never touched), and the static
ones (floor, walls, racks, pillars, extinguishers, bins, floor lines) because rigid bodies cost the solver
nothing per substep. Every object is one textured mesh (flat colours through a palette texture), written once
as OBJ + MTL (:mod:`lt_env.world.mesh_files`) so TinyRenderer and the EGL renderer both load it. Masks map to
object ids through :class:`~lt_env.world.ids.ObjectIdTable` (or are rasterised from the same meshes on the CPU:
:mod:`lt_env.sensors.mask_raster`). The world keeps the ground-truth object table; the rows of moved objects are
made again on demand.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pybullet as p

import lt_env.world.meshes as meshes
from lt_env.scenario import Scenario
from lt_env.world.geometry import line_outline, pose7
from lt_env.world.ids import ObjectIdTable
from lt_env.world.layout import Layout, box_pose_in_slot, nominal_layout, park_pose, sample_layout
from lt_env.world.mesh_files import mesh_cache_dir, obj_file
from lt_env.world.models import CARDBOARD_TEXTURES, PALETTE, Part
from lt_env.world.spec import (
    ObjectSpec,
    Slot,
    WorldSpec,
    box_corners_at,
    object_extent,
    world_footprint,
    world_spec,
)
from lt_env.world.textures import ensure_textures

__all__ = ["MAX_EDGE", "WORLD_COLLISION_GROUP", "WORLD_COLLISION_MASK", "World", "forget_mesh_files"]

_MESH_KINDS = ("floor", "cardboard", "stripes")
_TEXTURES = (*CARDBOARD_TEXTURES, "concrete.png", "stripes.png", "palette.png")
_DRAW_ORDER = ("rack", "pillar", "fire_extinguisher", "trash_bin", "floor_line", "wall", "floor", "ceiling")
# World bodies never touch each other (boxes rest on boards without contact solving); anything in
# another group (the robot: PyBullet's default group 1, mask -1) still collides with them.
WORLD_COLLISION_GROUP = 2
WORLD_COLLISION_MASK = -1 ^ WORLD_COLLISION_GROUP
MAX_EDGE = 2.0  # m, longest mesh cell edge: TinyRenderer pays per triangle and per bounding-box pixel, EGL per
# vertex (its worlds are not subdivided: math.inf); the choice is measured in BENCHMARKS.md (Environment).


class _MeshFile(NamedTuple):
    """One visual mesh on disk: its OBJ file, texture name, triangles (T, 3, 3) as the renderers load them, and
    each part's cumulative triangle count."""

    obj: Path
    texture: str
    triangles: np.ndarray
    part_ends: np.ndarray


_MESH_FILES: dict[tuple, _MeshFile] = {}  # (parts, mesh settings, folders) -> its file: pure, per process
_MESH_FILES_MAX = 4096


def forget_mesh_files() -> None:
    """Drop the mesh files this process keeps: the next world makes (and checks) its meshes again."""
    _MESH_FILES.clear()


class World:
    """The warehouse of one scenario inside one PyBullet client."""

    def __init__(self, client: int, scenario: Scenario, *, spec: WorldSpec | None = None,
                 max_edge: float = MAX_EDGE) -> None:
        self.client = int(client)
        self.scenario = scenario
        if not max_edge > 0:
            raise ValueError(f"World: max_edge must be > 0 (math.inf: no subdivision), got {max_edge!r}")
        self.max_edge = float(max_edge)  # mesh cells no longer than this; see MAX_EDGE
        self.spec = spec if spec is not None else world_spec(scenario)  # given: the one validated
        self._objects = self.spec.objects
        self._layout: Layout = nominal_layout(self.spec)
        self._built = False
        self._where: list[tuple[int, int]] = []  # object id -> (body, link); link -1 is a base
        self._moved_bodies: set[int] = set()  # bodies moved since the last pop_moved_bodies()
        self._movable: list[int] = [o.id for o in self._objects if o.cls != "static"]
        self._tex_dir = Path()
        self._ids: ObjectIdTable | None = None
        self._table: list[dict] = []  # the ground-truth rows of objects()
        self._stale: set[int] = set(range(len(self._objects)))  # rows to make again (their object moved)
        self._shape_cache: dict[Any, Any] = {}
        self._triangles: dict[tuple[Part, ...], np.ndarray] = {}  # parts -> (T, 3, 3) as in their OBJ file
        self._part_ends: dict[tuple[Part, ...], np.ndarray] = {}  # parts -> cumulative triangles per part
        self.n_triangles: dict[int, int] = {}  # visual shape id -> triangles (for benchmarks)

    # ------------------------------------------------------------------ building
    def build(self) -> None:
        """Create every body once (idempotent); objects start at their nominal poses, boxes parked."""
        if self._built:
            return
        self._tex_dir = ensure_textures(_TEXTURES)
        self._where = [(-1, -1)] * len(self._objects)
        # TinyRenderer draws in creation order and skips shading of fragments behind the depth buffer:
        # small things first (boxes, pallets, forklift, racks, ...), the big walls and the floor last.
        for o in self._objects:
            if o.cls != "static":
                self._where[o.id] = (self._build_movable(o), -1)
        statics = sorted(
            (o for o in self._objects if o.cls == "static"),
            key=lambda o: (_DRAW_ORDER.index(o.category), o.id),
        )
        for o in statics:
            self._where[o.id] = (self._build_movable(o), -1)
        for body, link in self._where:
            p.setCollisionFilterGroupMask(
                body, link, WORLD_COLLISION_GROUP, WORLD_COLLISION_MASK, physicsClientId=self.client
            )
        # Bullet never deactivates a mass-0 body, so it would refresh every one's bounding box in the
        # broadphase on every substep (two thirds of the substep here). Asleep, they still collide with
        # the (awake) robot and rays, and a pose reset updates the moved body's box at once.
        for body in {b for b, _ in self._where}:
            p.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_SLEEP, physicsClientId=self.client)
        self._built = True
        self._ids = ObjectIdTable(self._where)
        self._apply(self._layout)

    def _mesh(self, parts: tuple[Part, ...]) -> tuple[meshes.Mesh, str, list[int]]:
        """One mesh for all ``parts``, the texture it uses and each part's number of triangles (in order)."""
        kinds = {q.kind for q in parts}
        if kinds & set(_MESH_KINDS):
            if len(parts) != 1:
                raise ValueError(f"part kind {parts[0].kind!r} must be an object's only part")
            q = parts[0]
            if q.kind == "cardboard":
                mesh = meshes.box(q.size, max_edge=self.max_edge, faces_kept=q.faces)
            elif q.kind == "floor":
                t = self.scenario.building.wall_thickness
                mesh = meshes.tiled_quad(
                    q.size[0] + 2 * t, q.size[1] + 2 * t, self.scenario.building.floor_tile, max_edge=self.max_edge
                )
            else:
                mesh = meshes.polyline_strip(q.points, q.size[0], q.closed, q.pos[2], max_edge=self.max_edge)
            return mesh, q.texture, [mesh.n_triangles]
        out = []
        for q in parts:
            uv = meshes.palette_uv(PALETTE.index(q.rgba))
            if q.kind == "box":
                side = None if q.side_rgba is None else meshes.palette_uv(PALETTE.index(q.side_rgba))
                out.append(
                    meshes.box(
                        q.size, q.pos, q.rpy, max_edge=self.max_edge, uv=uv, side_uv=side, faces_kept=q.faces
                    )
                )
            elif q.kind == "cylinder":
                out.append(meshes.cylinder(q.size[0], q.size[2], q.pos, q.rpy, uv=uv))
            else:
                raise ValueError(f"unknown part kind {q.kind!r}")
        return meshes.merge(out), "palette.png", [m.n_triangles for m in out]

    def _mesh_file(self, parts: tuple[Part, ...]) -> _MeshFile:
        """The OBJ file of ``parts`` and its triangles, made once per process for each distinct geometry."""
        b = self.scenario.building
        key = (parts, self.max_edge, b.wall_thickness, b.floor_tile, str(self._tex_dir), str(mesh_cache_dir()))
        made = _MESH_FILES.get(key)
        if made is None or not made.obj.is_file():  # a cache folder emptied meanwhile is filled again
            mesh, tex, counts = self._mesh(parts)
            # The OBJ file keeps 6 decimals and the renderers load float32 vertices.
            verts = np.round(mesh.vertices, 6).astype(np.float32).astype(np.float64)
            tris = verts[np.asarray(mesh.indices).reshape(-1, 3)]
            ends = np.cumsum(counts)  # part k's triangles end here
            tris.flags.writeable = ends.flags.writeable = False  # shared by every world of this process
            made = _MeshFile(obj_file(mesh, self._tex_dir / tex), tex, tris, ends)
            if len(_MESH_FILES) >= _MESH_FILES_MAX:
                _MESH_FILES.clear()
            _MESH_FILES[key] = made
        return made

    def _visual(self, parts: tuple[Part, ...]) -> tuple[int, str]:
        """Visual shape id (cached per distinct parts) and its texture name."""
        key = ("v", parts)
        if key not in self._shape_cache:
            made = self._mesh_file(parts)
            vid = p.createVisualShape(
                p.GEOM_MESH, fileName=str(made.obj), meshScale=[1.0, 1.0, 1.0], physicsClientId=self.client
            )
            if vid < 0:
                raise RuntimeError(f"PyBullet could not create a visual shape for {parts[0].kind!r}")
            self._shape_cache[key] = (vid, made.texture)
            self.n_triangles[vid] = len(made.triangles)
            self._triangles[parts] = made.triangles
            self._part_ends[parts] = made.part_ends
        return self._shape_cache[key]

    def _collision(self, parts: tuple[Part, ...]) -> int:
        """Collision shape id (cached per distinct parts) of the colliding parts, -1 if none."""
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
            cid = p.createCollisionShape(
                p.GEOM_BOX, halfExtents=he, collisionFramePosition=[0, 0, -0.05], physicsClientId=c
            )
        else:
            solid = tuple(Part("box", q.size, q.pos, q.rpy) if q.kind == "cardboard" else q for q in solid)
            types, he, radii, lengths, pos, orn = self._prims(solid, c)
            cid = p.createCollisionShapeArray(
                shapeTypes=types,
                halfExtents=he,
                radii=radii,
                lengths=lengths,
                collisionFramePositions=pos,
                collisionFrameOrientations=orn,
                physicsClientId=c,
            )
        self._shape_cache[key] = cid
        return cid

    @staticmethod
    def _prims(parts: tuple[Part, ...], client: int) -> tuple[list, ...]:
        """Argument lists of ``createCollisionShapeArray`` for box and cylinder parts."""
        types, he, radii, lengths, pos, orn = [], [], [], [], [], []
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
            orn.append(list(p.getQuaternionFromEuler(q.rpy, physicsClientId=client)))
        return types, he, radii, lengths, pos, orn

    def _build_movable(self, o: ObjectSpec) -> int:
        """A mass-0 body of its own for ``o``, at its current layout pose."""
        c = self.client
        pose = self._layout.poses[o.id]
        vid, _ = self._visual(o.parts)
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=self._collision(o.parts),
            baseVisualShapeIndex=vid,
            basePosition=pose[:3].tolist(),
            baseOrientation=pose[3:].tolist(),
            # A single rigid body, not a reduced-coordinate multibody that the solver steps every substep.
            useMaximalCoordinates=True,
            physicsClientId=c,
        )
        if body < 0:
            raise RuntimeError(f"PyBullet could not create a body for {o.name}")
        return body

    def _refresh_visible(self) -> None:
        """Masks show present objects only."""
        self._ids.set_present(self._layout.present)

    # ------------------------------------------------------------------ layout
    def reset(self, rng: np.random.Generator) -> None:
        """Draw a new layout from ``rng`` and move the bodies there (creates no bodies)."""
        self._require_built()
        self._apply(sample_layout(self.scenario, self.spec, rng))

    def set_layout(self, layout: Layout) -> None:
        """Move the bodies to ``layout`` (copied; creates no bodies)."""
        self._require_built()
        self._apply(Layout(layout.present.copy(), layout.poses.copy(), layout.slot_of.copy()))

    def _apply(self, layout: Layout) -> None:
        self._layout = layout
        for oid in self._movable:
            self._move(oid, layout.poses[oid])
        if self._built:
            self._refresh_visible()

    def _move(self, oid: int, pose: np.ndarray) -> None:
        body, _ = self._where[oid]
        self._moved_bodies.add(body)
        self._stale.add(oid)
        p.resetBasePositionAndOrientation(
            body, pose[:3].tolist(), pose[3:].tolist(), physicsClientId=self.client
        )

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
        self._refresh_visible()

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
        self._refresh_visible()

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
        """Ground-truth table by id: id, name, class, category, present, pose (x, y, z, qx, qy, qz, qw).

        Boxes also give ``slot`` (index or None), ``rack`` / ``level`` of that slot, ``variant`` (size
        name) and ``size`` (m); other objects have None there.
        """
        if self._stale:
            if not self._table:
                self._table = [self._entry(o.id) for o in self._objects]
            else:
                for oid in self._stale:
                    self._table[oid] = self._entry(oid)
            self._stale.clear()
        return list(self._table)

    def object_entry(self, oid: int) -> dict:
        """One row of :meth:`objects` (a new dict)."""
        return self._entry(oid)

    def _entry(self, oid: int) -> dict:
        lay = self._layout
        o = self._objects[oid]
        slot = int(lay.slot_of[oid])
        s = self.spec.slots[slot] if slot >= 0 else None
        return {
            "id": o.id,
            "name": o.name,
            "class": o.cls,
            "category": o.category,
            "present": bool(lay.present[oid]),
            "pose": [float(v) for v in lay.poses[oid]],
            "slot": slot if s is not None else None,
            "rack": s.rack_id if s is not None else None,
            "level": s.level if s is not None else None,
            "variant": self.scenario.boxes.variants[o.variant].name if o.variant >= 0 else None,
            "size": list(o.parts[0].size) if o.category == "box" else None,
        }

    def set_planar(self, oid: int, x: float, y: float, yaw: float) -> None:
        """Move present movable object ``oid`` on the floor (an actor's step): no checks, no mask refresh."""
        o = self._objects[oid]
        pose = pose7(x, y, o.z, yaw)
        self._layout.poses[oid] = pose
        self._move(oid, pose)

    def apply_states(self, states: dict[int, tuple[bool, Any, int | None]]) -> list[int]:
        """Set many movable objects at once: id -> (present, pose, slot); returns the ids that changed.

        Only bodies whose presence, pose or slot differ are moved; the mask table is refreshed once.
        """
        self._require_built()
        lay = self._layout
        changed = []
        for oid, (present, pose, slot) in states.items():
            self._check_movable(oid)
            arr = np.asarray(pose, dtype=np.float64) if present else park_pose(oid)
            s = -1 if (slot is None or not present) else int(slot)
            if bool(lay.present[oid]) == bool(present) and lay.slot_of[oid] == s and np.array_equal(
                lay.poses[oid], arr
            ):
                continue
            lay.present[oid] = bool(present)
            lay.poses[oid] = arr
            lay.slot_of[oid] = s
            self._move(oid, arr)
            changed.append(oid)
        if changed:
            self._refresh_visible()
        return changed

    def local_triangles(self, oid: int) -> np.ndarray:
        """Triangles (T, 3, 3) of object ``oid``'s visual mesh in its body frame, vertices as rendered."""
        self._require_built()
        return self._triangles[self._objects[oid].parts]

    def material_triangles(self, oid: int, materials: frozenset[str]) -> np.ndarray:
        """The triangles (T, 3, 3) of object ``oid``'s parts whose material is one of ``materials``."""
        self._require_built()
        parts = self._objects[oid].parts
        tris, ends = self._triangles[parts], self._part_ends[parts]
        keep = [tris[end - n:end] for q, end, n in zip(parts, ends, np.diff(ends, prepend=0), strict=True)
                if q.material in materials]
        return np.concatenate(keep) if keep else np.zeros((0, 3, 3))

    def poses_and_presence(self) -> tuple[np.ndarray, np.ndarray]:
        """Every object's current pose (N, 7) and presence (N,): the live arrays, read-only by convention."""
        return self._layout.poses, self._layout.present

    def pose_of(self, oid: int) -> np.ndarray:
        """Current pose (x, y, z, qx, qy, qz, qw) of object ``oid`` (its parking spot when absent)."""
        return self._layout.poses[oid]

    def layout(self) -> Layout:
        """A copy of the current arrangement."""
        lay = self._layout
        return Layout(lay.present.copy(), lay.poses.copy(), lay.slot_of.copy())

    def footprint_at(self, oid: int, pose: Any) -> np.ndarray:
        """Footprint polygon (N, 2) of object ``oid`` at ``pose`` (x, y, z, quat), for maps."""
        return world_footprint(self._objects[oid], np.asarray(pose, dtype=np.float64))

    def corners_at(self, oid: int, pose: Any) -> np.ndarray:
        """The 8 corners (8, 3) of object ``oid``'s bounding box at ``pose``, in the world (view checks)."""
        key = ("extent", oid)
        if key not in self._shape_cache:
            self._shape_cache[key] = object_extent(self._objects[oid])
        return box_corners_at(*self._shape_cache[key], pose)

    def slot_table(self) -> list[dict]:
        """Shelf slots: id, rack (object id), level, width/depth/clear_height (m), pose on the board top."""
        return [
            {
                "id": s.index,
                "rack": s.rack_id,
                "level": s.level,
                "width": s.width,
                "depth": s.depth,
                "clear_height": s.clear_height,
                "pose": [float(v) for v in pose7(*s.pos, s.yaw)],
            }
            for s in self.spec.slots
        ]

    def footprints(self) -> list[dict]:
        """Top-down footprints (world xy polygons) for the map picture.

        A floor line's polygon is the outline of its strip; ``centerline``, ``closed`` and ``width``
        describe the line itself.
        """
        out = []
        for o in self._objects:
            d = {
                "id": o.id,
                "category": o.category,
                "class": o.cls,
                "present": bool(self._layout.present[o.id]),
            }
            if o.category == "floor_line":
                q = o.parts[0]
                d |= {
                    "polygon": line_outline(q.points, q.size[0], q.closed),
                    "centerline": np.asarray(q.points, dtype=np.float64),
                    "closed": q.closed,
                    "width": q.size[0],
                }
            else:
                d["polygon"] = world_footprint(o, self._layout.poses[o.id])
            out.append(d)
        return out

    def mask_to_ids(self, seg: np.ndarray) -> np.ndarray:
        """Object id per pixel of a raw seg buffer rendered with ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX.

        Pixels of no object (background, the robot, other bodies) and of absent objects read -1.
        """
        self._require_built()
        return self._ids.mask_to_ids(seg)

    def pop_moved_bodies(self) -> set[int]:
        """Bodies this world has moved since the last call (for caches of body poses, e.g. the culler)."""
        moved, self._moved_bodies = self._moved_bodies, set()
        return moved

    def object_id_of(self, body: int, link: int) -> int:
        """Object id of PyBullet ``body``/``link`` (-1 for the base), -1 if not an object of this world."""
        self._require_built()
        return self._ids.object_id_of(body, link)

    def body_of(self, oid: int) -> tuple[int, int]:
        """(body, link) holding object ``oid``; link -1 is a body's base."""
        self._require_built()
        return self._where[oid]

    def body_ids(self) -> list[int]:
        """All bodies of the world, for collision checks."""
        self._require_built()
        return sorted({b for b, _ in self._where})

    def _require_built(self) -> None:
        if not self._built:
            raise RuntimeError("World.build() must be called first")

    def __repr__(self) -> str:
        n = len(self._objects)
        slots = len(self.spec.slots)
        return f"World(scenario={self.scenario.name!r}, objects={n}, slots={slots}, built={self._built})"
