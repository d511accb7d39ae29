"""World builder: bodies built once, seeded layouts, stable ids, masks and rays see only present objects."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from lt_env.scenario import load_scenario
from lt_env.world import World
from lt_env.world.builder import MAX_EDGE
from lt_env.world.layout import sample_layout
from lt_env.world.spec import CATEGORIES, world_spec

SEG_FLAGS = p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX


@pytest.fixture
def client():
    c = p.connect(p.DIRECT)
    yield c
    p.disconnect(physicsClientId=c)


@pytest.fixture
def small(client):
    w = World(client, load_scenario("small"))
    w.build()
    w.reset(np.random.default_rng(0))
    return w


def _render(client: int, eye, target, w: int = 64, h: int = 48, fov: float = 50.0):
    view = p.computeViewMatrix(eye, target, [0, 0, 1])
    proj = p.computeProjectionMatrixFOV(fov, w / h, 0.05, 30.0)
    _, _, rgb, depth, seg = p.getCameraImage(
        w, h, view, proj, renderer=p.ER_TINY_RENDERER, flags=SEG_FLAGS, physicsClientId=client
    )
    return np.reshape(np.asarray(seg, dtype=np.int32), (h, w))


def _table(world: World):
    return [
        (o["id"], o["class"], o["category"], o["present"], tuple(np.round(o["pose"], 12)))
        for o in world.objects()
    ]


def test_default_world_builds_once_and_reset_creates_no_bodies(client) -> None:
    w = World(client, load_scenario("warehouse"))
    assert p.getNumBodies(physicsClientId=client) == 0  # __init__ creates nothing
    w.build()
    n = p.getNumBodies(physicsClientId=client)
    assert n == len(w.body_ids())
    w.build()  # idempotent
    for seed in range(3):
        w.reset(np.random.default_rng(seed))
    assert p.getNumBodies(physicsClientId=client) == n
    cats = {o["category"] for o in w.objects()}
    assert cats == set(CATEGORIES)
    # every object is a body of its own (static ones too: rigid bodies cost the solver nothing)
    statics = [o for o in w.objects() if o["class"] == "static"]
    assert len({w.body_of(o["id"])[0] for o in statics}) == len(statics) > 40
    assert n == len(w.objects())
    assert all(w.body_of(o["id"])[1] == -1 for o in w.objects())


def test_classes_by_category(small) -> None:
    for o in small.objects():
        expected = {"box": "semi_static", "pallet": "semi_static", "forklift": "dynamic"}.get(
            o["category"], "static"
        )
        assert o["class"] == expected, o


def test_same_seed_same_table_different_seed_different_layout(client) -> None:
    s = load_scenario("small")
    a, b = World(client, s), World(client, s)
    a.build()
    b.build()
    a.reset(np.random.default_rng(42))
    b.reset(np.random.default_rng(42))
    assert _table(a) == _table(b)
    b.reset(np.random.default_rng(43))
    ta, tb = _table(a), _table(b)
    assert [r[:3] for r in ta] == [r[:3] for r in tb]  # same ids, classes, categories
    assert [r[3:] for r in ta if r[2] == "box"] != [r[3:] for r in tb if r[2] == "box"]


def test_ids_stable_across_resets_and_worlds(small, client) -> None:
    ids0 = [(o["id"], o["category"], o["class"]) for o in small.objects()]
    assert [i for i, _, _ in ids0] == list(range(len(ids0)))
    for seed in (1, 2, 3):
        small.reset(np.random.default_rng(seed))
        assert [(o["id"], o["category"], o["class"]) for o in small.objects()] == ids0
    other = World(client, load_scenario("small"))
    other.build()
    assert [(o["id"], o["category"], o["class"]) for o in other.objects()] == ids0
    # box size variants are part of the fixed object set, not of the seed
    spec = world_spec(load_scenario("small"))
    assert [o.variant for o in spec.objects] == [o.variant for o in small.spec.objects]


def test_layout_fill_slots_and_fit() -> None:
    s = load_scenario("small")
    spec = world_spec(s)
    lay = sample_layout(s, spec, np.random.default_rng(7))
    boxes = spec.ids("box")
    present = [i for i in boxes if lay.present[i]]
    assert len(present) == min(len(boxes), round(s.randomisation.box_fill * len(spec.slots)))
    slots = [int(lay.slot_of[i]) for i in present]
    assert len(set(slots)) == len(slots) and min(slots) >= 0
    for i in present:
        slot = spec.slots[lay.slot_of[i]]
        sx, sy, sz = spec.objects[i].parts[0].size
        x, y, z = lay.poses[i][:3]
        assert z == pytest.approx(slot.pos[2] + sz / 2)
        # the whole footprint stays inside the slot (so neighbouring boxes never overlap)
        from lt_env.world.spec import world_footprint

        fp = world_footprint(spec.objects[i], lay.poses[i]) - np.asarray(slot.pos[:2])
        c, s_ = math.cos(-slot.yaw), math.sin(-slot.yaw)
        local = fp @ np.array([[c, -s_], [s_, c]]).T
        assert np.all(np.abs(local[:, 0]) <= slot.width / 2 + 1e-9)
        assert np.all(np.abs(local[:, 1]) <= slot.depth / 2 + 1e-9)
    absent = [i for i in boxes if not lay.present[i]]
    parked = {tuple(lay.poses[i][:3]) for i in absent}
    assert len(parked) == len(absent) and all(lay.poses[i][2] < -10 for i in absent)


def test_mask_maps_rendered_box_pixel_to_its_id(small, client) -> None:
    # a box on the lower rack row (front faces -y): look at its centre from 1.2 m in front
    box = next(o for o in small.objects() if o["category"] == "box" and o["present"] and o["pose"][1] < -0.3)
    x, y, z = box["pose"][:3]
    seg = _render(client, [x, y - 1.6, z], [x, y, z])
    ids = small.mask_to_ids(seg)
    assert ids.dtype == np.int32 and ids.shape == seg.shape
    assert ids[24, 32] == box["id"]
    assert small.object_id_of(*small.body_of(box["id"])) == box["id"]
    # every pixel maps to -1 or a present object; the floor is in view too
    present = {o["id"] for o in small.objects() if o["present"]}
    assert set(np.unique(ids)) - {-1} <= present
    floor_id = small.ids("floor")[0]
    seg_down = _render(client, [x, y - 1.6, 1.0], [x, y - 1.6 + 0.01, 0.0])
    assert np.all(small.mask_to_ids(seg_down) == floor_id)


def test_mask_rack_and_foreign_body(small, client) -> None:
    rack_id = small.ids("rack")[0]
    body, link = small.body_of(rack_id)
    assert small.object_id_of(body, link) == rack_id
    # a foreign body (the robot, say) is not an object of the world
    robot = p.createMultiBody(
        0,
        -1,
        p.createVisualShape(p.GEOM_BOX, halfExtents=[0.3, 0.3, 0.3], physicsClientId=client),
        basePosition=[-4.5, -2.0, 0.3],
        physicsClientId=client,
    )
    assert small.object_id_of(robot, -1) == -1
    assert small.object_id_of(body, 10_000) == -1 and small.object_id_of(-1, -1) == -1
    seg = _render(client, [-4.5, -3.2, 0.3], [-4.5, -2.0, 0.3])
    assert np.any((seg & 0xFFFFFF) == robot)
    assert np.all(small.mask_to_ids(seg)[(seg & 0xFFFFFF) == robot] == -1)
    assert np.all(small.mask_to_ids(np.full((2, 2), -1, dtype=np.int32)) == -1)


def _slot_ray(world: World, slot_index: int, client: int):
    """Horizontal ray across the rack depth through the middle of a slot's free volume."""
    slot = world.slots[slot_index]
    z = slot.pos[2] + 0.15
    d = np.array([-math.sin(slot.yaw), math.cos(slot.yaw)]) * slot.depth * 0.45
    a = [slot.pos[0] - d[0], slot.pos[1] - d[1], z]
    b = [slot.pos[0] + d[0], slot.pos[1] + d[1], z]
    return p.rayTest(a, b, physicsClientId=client)[0]


def test_absent_boxes_never_leak(small, client) -> None:
    before = {
        o["id"]: small.slot_of(o["id"]) for o in small.objects() if o["category"] == "box" and o["present"]
    }
    # the ray through an occupied slot hits the box in it
    oid, slot = next(iter(before.items()))
    hit = _slot_ray(small, slot, client)
    assert small.object_id_of(hit[0], hit[1]) == oid
    small.reset(np.random.default_rng(99))
    now = {o["id"]: o for o in small.objects()}
    gone = [(i, s) for i, s in before.items() if not now[i]["present"]]
    assert gone, "the new layout removed none of the earlier boxes"
    absent_bodies = {
        small.body_of(i)[0] for i, o in now.items() if o["category"] == "box" and not o["present"]
    }
    for i, slot in gone:
        hit = _slot_ray(small, slot, client)
        assert hit[0] not in absent_bodies, (i, slot, hit)
    # nothing absent shows up in views along both aisles and from above
    for eye, target in [
        ([-4.5, -2.0, 1.1], [-1.0, -0.5, 0.8]),
        ([-4.5, 2.0, 1.1], [-1.0, 0.5, 0.8]),
        ([0.0, 0.0, 9.0], [0.0, 0.01, 0.0]),
    ]:
        seg = _render(client, eye, target, 160, 120, fov=70.0)
        raw_bodies = set(np.unique(seg[seg >= 0] & 0xFFFFFF).tolist())
        assert not raw_bodies & absent_bodies
        assert not set(np.unique(small.mask_to_ids(seg)).tolist()) & {
            i for i, o in now.items() if not o["present"]
        }


def test_set_pose_hide_and_place(small, client) -> None:
    boxes = small.ids("box")
    free = small.free_slots()
    oid = boxes[0]
    small.place_in_slot(oid, free[0])
    assert small.slot_of(oid) == free[0] and small.objects()[oid]["present"]
    pos, _ = p.getBasePositionAndOrientation(small.body_of(oid)[0], physicsClientId=client)
    assert np.allclose(pos[:2], small.slots[free[0]].pos[:2])
    other = next(b for b in boxes if small.slot_of(b) >= 0 and b != oid)
    with pytest.raises(ValueError, match="taken"):
        small.place_in_slot(oid, small.slot_of(other))
    small.hide(oid)
    assert not small.objects()[oid]["present"] and small.slot_of(oid) == -1
    assert free[0] in small.free_slots()
    fork = small.ids("forklift")[0]
    small.set_base_pose(fork, 1.0, 2.5, math.pi / 2)
    pos, orn = p.getBasePositionAndOrientation(small.body_of(fork)[0], physicsClientId=client)
    assert np.allclose(pos, [1.0, 2.5, 0.0]) and p.getEulerFromQuaternion(orn)[2] == pytest.approx(
        math.pi / 2
    )
    with pytest.raises(ValueError, match="static"):
        small.set_pose(small.ids("rack")[0], [0, 0, 0, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="pose"):
        small.set_pose(fork, [0, 0, 0])
    with pytest.raises(ValueError, match="out of range"):
        small.hide(10_000)


def test_footprints(small) -> None:
    fps = small.footprints()
    objs = small.objects()
    assert [f["id"] for f in fps] == [o["id"] for o in objs]
    for f, o in zip(fps, objs, strict=True):
        assert f["category"] == o["category"] and f["present"] == o["present"]
        poly = np.asarray(f["polygon"])
        assert poly.ndim == 2 and poly.shape[1] == 2 and len(poly) >= 2
        if o["category"] in ("box", "pallet", "forklift") and o["present"]:
            assert np.allclose(poly.mean(axis=0), o["pose"][:2], atol=0.6)
    xmin, ymin, xmax, ymax = small.scenario.bounds
    inside = [f for f in fps if f["present"] and f["category"] not in ("wall",)]
    for f in inside:
        poly = np.asarray(f["polygon"])
        assert np.all((poly[:, 0] >= xmin - 1e-6) & (poly[:, 0] <= xmax + 1e-6)), f
        assert np.all((poly[:, 1] >= ymin - 1e-6) & (poly[:, 1] <= ymax + 1e-6)), f


def test_robot_falls_on_floor_not_through(small, client) -> None:
    """The static floor collides: a dynamic body dropped at the spawn comes to rest on the floor."""
    x, y, _ = small.scenario.spawn
    ball = p.createMultiBody(
        1.0,
        p.createCollisionShape(p.GEOM_SPHERE, radius=0.2, physicsClientId=client),
        basePosition=[x, y, 1.0],
        physicsClientId=client,
    )
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    for _ in range(240):
        p.stepSimulation(physicsClientId=client)
    z = p.getBasePositionAndOrientation(ball, physicsClientId=client)[0][2]
    assert z == pytest.approx(0.2, abs=0.02)


def test_requires_build(client) -> None:
    w = World(client, load_scenario("small"))
    with pytest.raises(RuntimeError, match="build"):
        w.reset(np.random.default_rng(0))


def test_world_bodies_never_touch_each_other(small, client) -> None:
    """Boxes resting on boards cost no contact solving; the robot's default group still collides."""
    for _ in range(10):
        p.stepSimulation(physicsClientId=client)
    assert p.getContactPoints(physicsClientId=client) == ()
    x, y, _ = small.scenario.spawn
    ball = p.createMultiBody(
        1.0,
        p.createCollisionShape(p.GEOM_SPHERE, radius=0.2, physicsClientId=client),
        basePosition=[x, y, 0.19],
        physicsClientId=client,
    )
    p.stepSimulation(physicsClientId=client)
    touched = {small.object_id_of(c[2], c[4]) for c in p.getContactPoints(bodyA=ball, physicsClientId=client)}
    assert touched == {small.ids("floor")[0]}


def test_palette_colours_render(small, client) -> None:
    """Flat-coloured parts show their colour (guards the palette texture's UV convention)."""
    from lt_env.world.models import GUARD_RGBA

    pillar = small.scenario.pillars[0]
    px, py = pillar.position
    _, _, rgb, _, _ = p.getCameraImage(
        32,
        32,
        p.computeViewMatrix([px - 1.5, py, 0.5], [px, py, 0.5], [0, 0, 1]),
        p.computeProjectionMatrixFOV(20, 1.0, 0.05, 30.0),
        renderer=p.ER_TINY_RENDERER,
        physicsClientId=client,
    )
    centre = np.reshape(np.asarray(rgb, dtype=np.uint8), (32, 32, 4))[16, 16, :3].astype(float) / 255
    hue = centre / max(centre.max(), 1e-6)
    expected = np.asarray(GUARD_RGBA[:3]) / max(GUARD_RGBA[:3])
    assert np.allclose(hue, expected, atol=0.15), (centre, GUARD_RGBA)


def test_textures_reproducible(tmp_path) -> None:
    from PIL import Image

    from lt_env.paths import asset_path
    from lt_env.world.textures import TEXTURE_SEED, generate_textures

    for path in generate_textures(tmp_path, np.random.default_rng(TEXTURE_SEED)):
        committed = np.asarray(Image.open(asset_path("textures") / path.name))
        assert np.array_equal(np.asarray(Image.open(path)), committed), path.name


def test_hidden_object_vanishes_from_masks_and_table(small, client) -> None:
    box = next(o for o in small.objects() if o["category"] == "box" and o["present"] and o["pose"][1] < -0.3)
    body, link = small.body_of(box["id"])
    raw = np.array([[body + ((link + 1) << 24)]], dtype=np.int32)
    assert small.mask_to_ids(raw)[0, 0] == box["id"]
    x, y, z = box["pose"][:3]
    small.hide(box["id"])
    assert small.mask_to_ids(raw)[0, 0] == -1
    seg = _render(client, [x, y - 1.6, z], [x, y, z])
    assert not np.any((seg & 0xFFFFFF) == body)
    small.set_pose(box["id"], box["pose"])
    assert small.mask_to_ids(raw)[0, 0] == box["id"]
    assert small.mask_to_ids(_render(client, [x, y - 1.6, z], [x, y, z]))[24, 32] == box["id"]


def test_box_rows_name_their_slot(small) -> None:
    slots = {s["id"]: s for s in small.slot_table()}
    assert len(slots) == len(small.slots) == 36
    racks = set(small.ids("rack"))
    for o in small.objects():
        if o["category"] != "box":
            assert o["slot"] is None and o["variant"] is None
            continue
        assert o["variant"] in ("small", "medium") and len(o["size"]) == 3
        if not o["present"]:
            assert o["slot"] is None
            continue
        s = slots[o["slot"]]
        assert s["rack"] == o["rack"] and s["rack"] in racks and s["level"] == o["level"]
        assert o["pose"][2] == pytest.approx(s["pose"][2] + o["size"][2] / 2)
        assert math.dist(o["pose"][:2], s["pose"][:2]) <= s["width"] / 2


def test_floor_line_footprint_is_a_ring(small) -> None:
    line = next(f for f in small.footprints() if f["category"] == "floor_line")
    assert line["closed"] and line["width"] == pytest.approx(0.12)
    poly = np.asarray(line["polygon"])
    xs, ys = poly[:, 0], poly[:, 1]
    # outer ring reaches width/2 beyond the centre line, inner ring width/2 inside it
    assert xs.max() == pytest.approx(5.5 + 0.06) and xs.min() == pytest.approx(2.5 - 0.06)
    assert np.any(np.isclose(xs, 5.5 - 0.06)) and np.any(np.isclose(ys, -1.5 - 0.06))


def test_apply_states_moves_only_what_changed_and_hides(small) -> None:
    boxes = [o for o in small.objects() if o["category"] == "box" and o["present"]]
    a, b = boxes[0]["id"], boxes[1]["id"]
    pa = np.array(small.objects()[a]["pose"])
    states = {a: (False, pa, None), b: (True, small.objects()[b]["pose"], small.slot_of(b))}
    assert small.apply_states(states) == [a], "b is already there: nothing to move"
    assert not small.objects()[a]["present"] and small.slot_of(a) == -1
    body = small.body_of(a)[0]
    top = pa[:3] + (0.0, 0.0, boxes[0]["size"][2] / 2 + 0.05)

    def ray() -> int:
        return p.rayTest(top, pa[:3] - (0.0, 0.0, 0.5), physicsClientId=small.client)[0][0]

    assert ray() != body, "a hidden box blocks no ray"
    assert small.apply_states({a: (True, pa, 3)}) == [a]
    assert small.objects()[a]["present"] and small.slot_of(a) == 3
    assert ray() == body
    with pytest.raises(ValueError, match="static"):
        small.apply_states({0: (True, pa, None)})


def test_set_planar_entry_and_corners(small) -> None:
    fid = small.ids("forklift")[0]
    small.set_planar(fid, 1.0, 2.0, math.pi / 2)
    e = small.object_entry(fid)
    assert e == small.objects()[fid] and np.allclose(e["pose"][:3], (1.0, 2.0, 0.0))
    assert np.allclose(small.pose_of(fid)[5:], (math.sin(math.pi / 4), math.cos(math.pi / 4)))
    box = next(o for o in small.objects() if o["category"] == "box" and o["present"])
    c = small.corners_at(box["id"], box["pose"])
    size = np.asarray(box["size"])
    assert c.shape == (8, 3) and np.allclose(c.mean(axis=0), box["pose"][:3])
    assert np.isclose(c[:, 2].max() - c[:, 2].min(), size[2])
    assert np.isclose(np.linalg.norm(c[0] - c[7]), np.linalg.norm(size))
    fp = small.footprint_at(box["id"], box["pose"])
    assert np.allclose(fp.mean(axis=0), box["pose"][:2])


def test_people_are_dynamic_bodies_of_their_own(client) -> None:
    w = World(client, load_scenario("warehouse"))
    w.build()
    people = [o for o in w.objects() if o["category"] == "person"]
    assert people and all(o["class"] == "dynamic" for o in people)
    assert people[0]["name"] == "worker_0" and np.allclose(people[0]["pose"][:2], (6.8, -4.5))
    assert len({w.body_of(o["id"])[0] for o in people}) == len(people)
    seg = _render(client, (6.8, -7.5, 1.0), (6.8, -4.5, 1.0))
    assert people[0]["id"] in set(w.mask_to_ids(seg).ravel().tolist())


def _small_world_frames(**world_kwargs) -> tuple[list, list, int]:
    """Two TinyRenderer views (rgb, depth, object ids) of the small scenario's seed-3 layout, built with
    ``world_kwargs`` in a client of its own, its object table and its triangle count."""
    views = [((0.0, -3.5, 1.2), (0.0, 0.0, 0.8)), ((-4.0, 2.0, 2.5), (2.0, -1.0, 0.5))]
    c = p.connect(p.DIRECT)
    try:
        w = World(c, load_scenario("small"), **world_kwargs)
        w.build()
        w.reset(np.random.default_rng(3))
        frames = []
        for eye, target in views:
            view = p.computeViewMatrix(eye, target, [0, 0, 1])
            proj = p.computeProjectionMatrixFOV(60.0, 4 / 3, 0.05, 30.0)
            _, _, rgb, depth, seg = p.getCameraImage(
                80, 60, view, proj, renderer=p.ER_TINY_RENDERER, flags=SEG_FLAGS, physicsClientId=c
            )
            seg = np.reshape(np.asarray(seg, dtype=np.int32), (60, 80))
            depth = np.reshape(np.asarray(depth, np.float32), (60, 80))
            frames.append((np.asarray(rgb, np.uint8), depth, w.mask_to_ids(seg)))
        return frames, _table(w), sum(w.n_triangles.values())
    finally:
        p.disconnect(c)


def test_unsubdivided_meshes_render_the_same_scene_with_fewer_triangles() -> None:
    """``max_edge=math.inf`` (the EGL worlds) only drops TinyRenderer's mesh cells: same surfaces."""
    a, table_a, tris_a = _small_world_frames(max_edge=MAX_EDGE)
    b, table_b, tris_b = _small_world_frames(max_edge=math.inf)
    assert table_a == table_b
    assert tris_b < 0.9 * tris_a
    for (_, depth_a, ids_a), (_, depth_b, ids_b) in zip(a, b, strict=True):
        assert len(np.unique(ids_a)) > 5
        # Only where a silhouette crosses a pixel centre may the other triangulation decide otherwise.
        assert (ids_a != ids_b).mean() < 0.01
        same = ids_a == ids_b
        assert np.allclose(depth_a[same], depth_b[same], rtol=0, atol=1e-4)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_max_edge_must_be_positive(client, bad) -> None:
    with pytest.raises(ValueError, match="max_edge"):
        World(client, load_scenario("small"), max_edge=bad)


def test_worlds_of_a_process_share_their_meshes_and_remake_deleted_files(tmp_path, monkeypatch) -> None:
    """A second world of the same scenario reuses the first one's mesh files and triangles (read-only, so no
    world can change another's); a mesh folder emptied in between is written again, and so is another folder."""
    scenario = load_scenario("small")
    monkeypatch.setenv("LT_ENV_MESH_CACHE", str(tmp_path / "before"))
    c = p.connect(p.DIRECT)
    World(c, scenario).build()
    p.disconnect(physicsClientId=c)
    monkeypatch.setenv("LT_ENV_MESH_CACHE", str(tmp_path / "meshes"))
    worlds, clients = [], []
    for k in range(2):
        clients.append(p.connect(p.DIRECT))
        worlds.append(World(clients[-1], scenario))
        worlds[-1].build()
        if k == 0:
            files = sorted((tmp_path / "meshes").glob("*.obj"))
            assert files
            for f in files:
                f.unlink()
    try:
        a, b = worlds
        assert sorted((tmp_path / "meshes").glob("*.obj")) == files  # written again, same content names
        for oid in range(len(a.objects())):
            ta, tb = a.local_triangles(oid), b.local_triangles(oid)
            assert np.array_equal(ta, tb) and not ta.flags.writeable and not tb.flags.writeable
        with pytest.raises(ValueError):
            a.local_triangles(0)[0, 0, 0] = 1.0
        assert _table(a) == _table(b)
    finally:
        for c in clients:
            p.disconnect(physicsClientId=c)
