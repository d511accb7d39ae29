"""Semi-static change schedule: declarative YAML -> seeded, replayable object changes across sessions.

This module holds the data model and the strict parser; :mod:`lt_env.longterm.timeline` plans and replays it.
The world at the start of session ``k`` is a pure function of (records, slots, schedule, seed, k): every
session's draws come from ``SeedSequence(seed, spawn_key=(k, entry))``, so jumping to session 5 equals
walking 0..4 in turn, and an entry's draws do not depend on what the other entries drew. Poses are
``(x, y, z, qx, qy, qz, qw)`` in the world frame (PyBullet order). Change kinds follow ChangeSim:
remove -> ``missing``, appear -> ``new``, move / swap -> ``moved``, replace -> ``replaced`` (two records:
the hidden object with ``pose_after=None`` and the spare with ``pose_before=None``, linked by ``partner``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lt_env.paths import asset_path
from lt_env.reader import DeclarationError, Reader, find_yaml_source, load_yaml_source

__all__ = [
    "ACTIONS", "PATTERNS", "Change", "Destination", "Entry", "ObjectRecord", "ObjectState", "Schedule",
    "ScheduleError", "Selector", "SlotRecord", "Trigger", "load_schedule", "parse_schedule", "schedule_file",
]

Pose = tuple[float, float, float, float, float, float, float]
ACTIONS = ("remove", "appear", "move", "swap", "replace")
PATTERNS = ("full", "random_missing", "empty")
_SELECT_KEYS = ("ids", "tags", "category", "cls", "rack", "level", "area", "variant")
_TARGET_KEYS = ("ids", "tags", "category", "select")


class ScheduleError(DeclarationError):
    """A schedule is invalid; the message names the file, the key path and the value."""

    kind = "schedule"


@dataclass(frozen=True)
class ObjectRecord:
    """A world object the schedule may change; ``slot`` is its home shelf slot (a :class:`SlotRecord` id).

    An object put into a slot keeps its placement relative to the slot: ``slot_offset`` (its pose in
    the slot's frame) if given, else the offset of ``home_pose`` from its home slot, else none.
    """

    id: int
    cls: str  # "static" | "semi_static" | "dynamic"
    category: str  # "box", "pallet", ...
    tags: tuple[str, ...] = ()
    rack: int | None = None
    level: int | None = None
    slot: int | None = None
    area: str | None = None
    home_pose: Pose = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    variant: str | None = None
    slot_offset: Pose | None = None  # pose in a slot's frame, e.g. (0, 0, half height, 0, 0, 0, 1)
    present: bool = True  # False: no home (hidden at first; only appear-to / move / replace place it)


@dataclass
class ObjectState:
    """Mutable state of one object: present or hidden, its pose, the shelf slot it occupies."""

    present: bool
    pose: Pose
    slot: int | None

    def copy(self) -> ObjectState:
        """A detached copy."""
        return ObjectState(self.present, self.pose, self.slot)


@dataclass(frozen=True)
class SlotRecord:
    """A shelf slot objects may be moved to; ``pose`` is the slot's reference pose on its board."""

    id: int
    rack: int | None
    level: int | None
    pose: Pose


@dataclass(frozen=True)
class Selector:
    """Which objects an entry addresses: every given criterion must hold (a list means any of its values)."""

    ids: tuple[int, ...] | None = None
    tags: tuple[str, ...] | None = None  # object has any of these tags
    category: tuple[str, ...] | None = None
    cls: tuple[str, ...] | None = None
    rack: tuple[int, ...] | None = None
    level: tuple[int, ...] | None = None
    area: tuple[str, ...] | None = None
    variant: tuple[str, ...] | None = None

    def matches(self, r: ObjectRecord) -> bool:
        """True when ``r`` satisfies every criterion."""
        if self.tags is not None and not set(self.tags) & set(r.tags):
            return False
        for key in ("ids", "category", "cls", "rack", "level", "area", "variant"):
            want = getattr(self, key)
            if want is not None and getattr(r, "id" if key == "ids" else key) not in want:
                return False
        return True


@dataclass(frozen=True)
class Trigger:
    """When an entry fires: sessions (listed, or every n from ``start`` to ``until``), time, random draw."""

    sessions: tuple[int, ...] | None = None
    every: int | None = None
    start: int = 1
    until: int | None = None
    time: float = 0.0  # s within the session; 0 = before the session starts (robot away)
    probability: float | None = None  # per selected object per firing session
    fraction: float | None = None  # of the selected objects per firing session

    def fires(self, session: int) -> bool:
        """True when the entry acts in ``session``."""
        if self.sessions is not None:
            return session in self.sessions
        if session < self.start or (self.until is not None and session > self.until):
            return False
        return self.every is None or (session - self.start) % self.every == 0


@dataclass(frozen=True)
class Destination:
    """Where ``move`` / ``appear`` put an object: a pose, a slot id, or a random free slot among filters."""

    pose: Pose | None = None
    slot: int | None = None
    free_rack: tuple[int, ...] | None = None
    free_level: tuple[int, ...] | None = None
    free_slot: bool = False


@dataclass(frozen=True)
class Entry:
    """One validated schedule entry: an action or a pattern on selected objects, with its trigger."""

    index: int
    action: str  # one of ACTIONS or "pattern"
    target: Selector
    trigger: Trigger
    out_of_view: bool = True
    to: Destination | None = None
    spare_pool: Selector | None = None  # replace: where the spare comes from
    pattern: str | None = None
    fraction: float | None = None  # random_missing


@dataclass(frozen=True)
class Schedule:
    """A validated schedule; ``spares`` are hidden at session 0 until an appear / replace uses them."""

    entries: tuple[Entry, ...] = ()
    spares: Selector | None = None
    source: str = "<schedule>"
    description: str = ""


@dataclass(frozen=True)
class Change:
    """One object change; ``group`` binds changes that must apply together (a swap, a replace)."""

    session: int
    time: float
    id: int
    kind: str  # "new" | "missing" | "moved" | "replaced"
    pose_before: Pose | None  # None: the object was hidden
    pose_after: Pose | None  # None: the object is hidden afterwards
    slot_before: int | None = None
    slot_after: int | None = None
    action: str = ""  # the schedule action or "pattern:<name>"
    group: int = 0
    partner: int | None = None  # swap / replace: the other object's id
    entry: int = -1  # index of the schedule entry
    out_of_view: bool = True

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly dict: the ChangeSim-style keys plus the bookkeeping fields."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        for k in ("pose_before", "pose_after"):
            d[k] = None if d[k] is None else list(d[k])
        return d


# --------------------------------------------------------------------------------------------- parsing


def _pose(rd: Reader, value: Any, path: str) -> Pose:
    vals = rd.floats(value, path, 7)
    if abs(math.sqrt(sum(v * v for v in vals[3:])) - 1.0) > 1e-6:
        rd.fail(path, value, "quaternion (qx, qy, qz, qw) must have unit norm")
    return tuple(vals)  # type: ignore[return-value]


def _selector(rd: Reader, data: Mapping, path: str, records: Sequence[ObjectRecord],
              vocabulary: Mapping[str, Iterable] | None = None) -> Selector:
    known = {
        "ids": {r.id for r in records},
        "tags": {t for r in records for t in r.tags},
        "category": {r.category for r in records},
        "cls": {r.cls for r in records},
        "rack": {r.rack for r in records} - {None},
        "level": {r.level for r in records} - {None},
        "area": {r.area for r in records} - {None},
        "variant": {r.variant for r in records} - {None},
    }
    for key, vals in (vocabulary or rd.vocabulary or {}).items():
        known[key] = known[key] | set(vals)
    kw: dict[str, tuple] = {}
    for key, value in data.items():
        p = f"{path}.{key}" if path else key
        tp = int if key in ("ids", "rack", "level") else str
        vals = rd.scalar_or_list(value, p, tp)
        for i, v in enumerate(vals):
            if v not in known[key]:
                sub = p if not isinstance(value, list) else f"{p}[{i}]"
                rd.fail(sub, v, f"unknown {key} (known: {sorted(known[key])[:20]})")
        kw[key] = tuple(vals)
    return Selector(**kw)


def _target(rd: Reader, d: Mapping, path: str, records: Sequence[ObjectRecord]) -> Selector | None:
    flat = {k: d[k] for k in ("ids", "tags", "category") if k in d}
    if "select" in d:
        sel = rd.mapping(d["select"], f"{path}.select")
        rd.keys(sel, f"{path}.select", _SELECT_KEYS)
        for k in flat:
            if k in sel:
                rd.fail(f"{path}.select.{k}", sel[k], f"given twice (also as '{path}.{k}')")
        flat.update({k: v for k, v in sel.items()})
        flat_paths = {k: f"{path}.select" for k in sel}
        flat_paths |= {k: path for k in ("ids", "tags", "category") if k in d}
    else:
        flat_paths = {k: path for k in flat}
    if not flat:
        return None
    kw: dict[str, tuple] = {}
    for k, v in flat.items():
        one = _selector(rd, {k: v}, flat_paths[k], records)
        kw.update({f: x for f, x in vars(one).items() if x is not None})
    sel = Selector(**kw)
    if not any(sel.matches(r) for r in records):
        rd.fail(path, {k: d[k] for k in _TARGET_KEYS if k in d}, "selects no object")
    return sel


def _trigger(rd: Reader, data: Any, path: str, pattern: bool) -> Trigger:
    d = rd.mapping(data, path)
    rd.keys(d, path, ("session", "sessions", "every", "start", "until", "time", "probability", "fraction"))
    kw: dict[str, Any] = {}
    which = [k for k in ("session", "sessions", "every") if k in d]
    if len(which) > 1:
        rd.fail(f"{path}.{which[1]}", d[which[1]], f"session/sessions/every: only one, also {which[0]!r}")
    if "session" in d:
        kw["sessions"] = (rd.integer(d["session"], f"{path}.session", lo=0),)
    if "sessions" in d:
        vals = rd.list_of(d["sessions"], f"{path}.sessions")
        kw["sessions"] = tuple(rd.integer(v, f"{path}.sessions[{i}]", lo=0) for i, v in enumerate(vals))
    if "every" in d:
        kw["every"] = rd.integer(d["every"], f"{path}.every", lo=1)
        kw["start"] = kw["every"]
    for key in ("start", "until"):
        if key in d:
            if "sessions" in kw:
                rd.fail(f"{path}.{key}", d[key], "only with 'every' or a random trigger")
            kw[key] = rd.integer(d[key], f"{path}.{key}", lo=0)
    if "until" in kw and kw["until"] < kw.get("start", 1):
        rd.fail(f"{path}.until", kw["until"], f"must be >= start ({kw.get('start', 1)})")
    if "time" in d:
        kw["time"] = rd.number(d["time"], f"{path}.time", lo=0.0, lo_open=True)
    rand = [k for k in ("probability", "fraction") if k in d]
    if rand and pattern:
        rd.fail(f"{path}.{rand[0]}", d[rand[0]], "a pattern has no random trigger (use its fraction)")
    if len(rand) > 1:
        rd.fail(f"{path}.fraction", d["fraction"], "give either 'probability' or 'fraction'")
    for key in rand:
        kw[key] = rd.number(d[key], f"{path}.{key}", lo=0.0, hi=1.0)
    if not which and not rand:
        rd.fail(path, data, "needs 'session', 'sessions', 'every', 'probability' or 'fraction'")
    return Trigger(**kw)


def _destination(rd: Reader, data: Any, path: str, slots: Sequence[SlotRecord]) -> Destination:
    d = rd.mapping(data, path)
    rd.keys(d, path, ("pose", "slot", "free_slot"))
    if len(d) != 1:
        rd.fail(path, data, "give exactly one of 'pose', 'slot', 'free_slot'")
    if "pose" in d:
        return Destination(pose=_pose(rd, d["pose"], f"{path}.pose"))
    if "slot" in d:
        sid = rd.integer(d["slot"], f"{path}.slot")
        if sid not in {s.id for s in slots}:
            rd.fail(f"{path}.slot", sid, f"unknown slot id ({len(slots)} slots)")
        return Destination(slot=sid)
    f = rd.mapping(d["free_slot"] or {}, f"{path}.free_slot")
    rd.keys(f, f"{path}.free_slot", ("rack", "level"))
    kw: dict[str, Any] = {"free_slot": True}
    for key in ("rack", "level"):
        if key in f:
            vals = rd.scalar_or_list(f[key], f"{path}.free_slot.{key}", int)
            known = {getattr(s, key) for s in slots}
            for v in vals:
                if v not in known:
                    rd.fail(f"{path}.free_slot.{key}", v, f"no slot has this {key}")
            kw[f"free_{key}"] = tuple(vals)
    if not slots:
        rd.fail(f"{path}.free_slot", d["free_slot"], "the world has no slot records")
    return Destination(**kw)


def _entry(
    rd: Reader, i: int, data: Any, records: Sequence[ObjectRecord], slots: Sequence[SlotRecord]
) -> Entry:
    path = f"changes[{i}]"
    d = rd.mapping(data, path)
    rd.string(d.get("description", ""), f"{path}.description")
    if ("action" in d) == ("pattern" in d):
        rd.fail(path, data, "give exactly one of 'action' or 'pattern'")
    out_of_view = rd.boolean(d.get("out_of_view", True), f"{path}.out_of_view")
    if "pattern" in d:
        rd.keys(d, path, ("pattern", "trigger", "out_of_view", "description"))
        pp = f"{path}.pattern"
        pd = {"name": d["pattern"]} if isinstance(d["pattern"], str) else rd.mapping(d["pattern"], pp)
        rd.keys(pd, pp, ("name", "fraction", *_TARGET_KEYS))
        name = rd.choice(pd.get("name"), f"{pp}.name", PATTERNS)
        fraction = None
        if name == "random_missing":
            if "fraction" not in pd:
                rd.fail(f"{pp}.fraction", None, "random_missing needs a fraction")
            fraction = rd.number(pd["fraction"], f"{pp}.fraction", lo=0.0, hi=1.0)
        elif "fraction" in pd:
            rd.fail(f"{pp}.fraction", pd["fraction"], f"only random_missing takes a fraction, not {name!r}")
        target = _target(rd, pd, pp, records)
        trig = _trigger(rd, d.get("trigger"), f"{path}.trigger", pattern=True)
        return Entry(i, "pattern", target or Selector(), trig, out_of_view, pattern=name, fraction=fraction)
    rd.keys(d, path, ("action", "trigger", "out_of_view", "description", "to", "with", *_TARGET_KEYS))
    action = rd.choice(d["action"], f"{path}.action", ACTIONS)
    target = _target(rd, d, path, records)
    if target is None:
        rd.fail(path, data, "needs a target: 'ids', 'tags', 'category' or 'select'")
    trig = _trigger(rd, d.get("trigger"), f"{path}.trigger", pattern=False)
    to = None
    if "to" in d:
        if action not in ("move", "appear"):
            rd.fail(f"{path}.to", d["to"], f"only move / appear take 'to', not {action!r}")
        to = _destination(rd, d["to"], f"{path}.to", slots)
        n = sum(target.matches(r) for r in records)
        if (to.pose is not None or to.slot is not None) and n > 1:
            rd.fail(f"{path}.to", d["to"], f"a fixed pose or slot needs a single object, the target has {n}")
    elif action == "move":
        rd.fail(f"{path}.to", None, "move needs 'to' (pose, slot or free_slot)")
    pool = None
    if "with" in d:
        if action != "replace":
            rd.fail(f"{path}.with", d["with"], f"only replace takes 'with', not {action!r}")
        w = rd.mapping(d["with"], f"{path}.with")
        rd.keys(w, f"{path}.with", _SELECT_KEYS)
        pool = _selector(rd, w, f"{path}.with", records)
    return Entry(i, action, target, trig, out_of_view, to=to, spare_pool=pool)


def parse_schedule(
    data: Mapping | None,
    records: Sequence[ObjectRecord],
    slots: Sequence[SlotRecord] = (),
    source: str | os.PathLike = "<schedule>",
    vocabulary: Mapping[str, Iterable] | None = None,
    reader: Reader | None = None,
) -> Schedule:
    """Validate a schedule mapping against the world's objects and slots (strict: unknown keys are errors).

    ``vocabulary`` adds known selector values (key -> values, e.g. every rack of the world) beyond the
    records' own, for worlds whose records depend on a seed; ``reader``, a scenario's for an inline schedule."""
    rd = reader or Reader(ScheduleError, str(source))
    rd.vocabulary = vocabulary
    d = rd.mapping({} if data is None else data, "")
    rd.keys(d, "", ("description", "spares", "changes"))
    desc = rd.string(d.get("description", ""), "description")
    spares = None
    if "spares" in d:
        sp = rd.mapping(d["spares"], "spares")
        rd.keys(sp, "spares", _TARGET_KEYS)
        spares = _target(rd, sp, "spares", records)
    items = rd.list_of(d.get("changes", []), "changes")
    entries = tuple(_entry(rd, i, e, records, slots) for i, e in enumerate(items))
    return Schedule(entries, spares, str(source), desc)


def load_schedule(
    spec: Mapping | str | os.PathLike | None,
    records: Sequence[ObjectRecord],
    slots: Sequence[SlotRecord] = (),
    base_dir: str | os.PathLike | None = None,
    source: str | os.PathLike | None = None,
    vocabulary: Mapping[str, Iterable] | None = None,
    reader: Reader | None = None,
    max_bytes: int | None = None,
) -> Schedule:
    """Load a schedule from a mapping (a scenario section; ``source`` or ``reader`` names it in errors) or a
    YAML file (a path, or a name looked up in ``base_dir`` and then ``assets/scenarios/schedules/``).

    For a file, ``reader`` is the declaration naming it: a file not found is its error (e.g. the scenario's,
    at key ``schedule``); ``max_bytes`` its size limit (see :func:`lt_env.reader.load_yaml`)."""
    if spec is None or isinstance(spec, Mapping):
        return parse_schedule(spec, records, slots, source=source or "<scenario schedule>", vocabulary=vocabulary,
                              reader=reader)
    data, path = load_yaml_source(spec, _search(base_dir), ScheduleError, referrer=reader, max_bytes=max_bytes)
    return parse_schedule(data, records, slots, source=path, vocabulary=vocabulary)


def _search(base_dir: str | os.PathLike | None) -> list[Path]:
    """Where a schedule named in a scenario is looked up: the scenario's folder, then the shipped schedules."""
    return [*([Path(base_dir)] if base_dir is not None else []), asset_path("scenarios/schedules")]


def schedule_file(spec: str | os.PathLike, base_dir: str | os.PathLike | None = None) -> Path | None:
    """The file :func:`load_schedule` reads for the schedule named ``spec``; None when there is none."""
    return find_yaml_source(spec, _search(base_dir))
