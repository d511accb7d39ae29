"""Semi-static change schedule: declarative YAML -> seeded, replayable object changes across sessions.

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
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from lt_env.paths import asset_path

__all__ = [
    "ACTIONS", "PATTERNS", "Change", "ChangeQueue", "DeclError", "Destination", "Entry", "ObjectRecord",
    "ObjectState", "Reader", "Schedule", "ScheduleError", "Selector", "SlotRecord", "Timeline", "Trigger",
    "apply", "changes_for_session", "due_changes", "initial_state", "load_schedule", "load_yaml_source",
    "parse_schedule", "round_half_up", "session_table", "state_at", "state_at_session",
]

Pose = tuple[float, float, float, float, float, float, float]
ACTIONS = ("remove", "appear", "move", "swap", "replace")
PATTERNS = ("full", "random_missing", "empty")
_KIND = {"remove": "missing", "appear": "new", "move": "moved", "swap": "moved", "replace": "replaced"}
_SELECT_KEYS = ("ids", "tags", "category", "cls", "rack", "level", "area", "variant")
_TARGET_KEYS = ("ids", "tags", "category", "select")
_POSE_TOL = 1e-9
_CHECKPOINT = 16  # sessions between the Timeline's stored states


class DeclError(ValueError):
    """Base of the declaration errors: names the file, the key path and the offending value."""

    kind = "declaration"

    def __init__(self, file: str, key: str, value: Any, problem: str) -> None:
        self.file, self.key, self.value, self.problem = str(file), key, value, problem
        super().__init__(f"{self.kind} {self.file}: key '{key or '<root>'}': {problem} (got {value!r})")


def round_half_up(x: float) -> int:
    """Nearest integer, halves up (``round`` rounds halves to even); tolerant to float noise like 0.3 * 20."""
    return int(math.floor(x + 0.5 + 1e-9))


class Reader:
    """Strict readers for YAML values that raise ``error(file, key path, value, problem)``."""

    def __init__(self, error: type[DeclError], file: str):
        self.error, self.file = error, file
        self.vocabulary: Mapping[str, Iterable] | None = None  # extra known selector values (e.g. all racks)

    def fail(self, path: str, value: Any, problem: str) -> None:
        raise self.error(self.file, path, value, problem)

    def mapping(self, value: Any, path: str) -> Mapping:
        if not isinstance(value, Mapping):
            self.fail(path, value, "expected a mapping")
        return value

    def keys(self, d: Mapping, path: str, known: Iterable[str]) -> None:
        known = tuple(known)
        for k in d:
            if k not in known:
                self.fail(f"{path}.{k}" if path else str(k), d[k], f"unknown key (known: {sorted(known)})")

    def list_of(self, value: Any, path: str) -> list:
        if not isinstance(value, list):
            self.fail(path, value, "expected a list")
        return value

    def number(self, value: Any, path: str, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(path, value, "expected a finite number")
        v = float(value)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            self.fail(path, value, f"must be {'>' if lo_open else '>='} {lo}")
        if hi is not None and v > hi:
            self.fail(path, value, f"must be <= {hi}")
        return v

    def integer(self, value: Any, path: str, lo: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, value, "expected an integer")
        if lo is not None and value < lo:
            self.fail(path, value, f"must be >= {lo}")
        return value

    def boolean(self, value: Any, path: str) -> bool:
        if not isinstance(value, bool):
            self.fail(path, value, "expected true or false")
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            self.fail(path, value, "expected a string")
        return value

    def choice(self, value: Any, path: str, options: Sequence[str]) -> str:
        if value not in options:
            self.fail(path, value, f"expected one of {list(options)}")
        return value

    def floats(self, value: Any, path: str, n: int) -> list[float]:
        if not isinstance(value, list) or len(value) != n:
            self.fail(path, value, f"expected a list of {n} numbers")
        return [self.number(v, f"{path}[{i}]") for i, v in enumerate(value)]

    def scalar_or_list(self, value: Any, path: str, tp: type) -> list:
        vals = value if isinstance(value, list) else [value]
        if not vals:
            self.fail(path, value, "expected a value or a non-empty list")
        for i, v in enumerate(vals):
            if isinstance(v, bool) or not isinstance(v, tp):
                self.fail(path if vals is not value else f"{path}[{i}]", v, f"expected {tp.__name__} values")
        return vals


def load_yaml_source(
    spec: str | os.PathLike, search: Sequence[Path], error: type[DeclError]
) -> tuple[Any, str]:
    """Read a YAML file given as a path or as a name looked up (with or without ``.yaml``) in ``search``."""
    p = Path(spec)
    names = (p, p.with_suffix(p.suffix + ".yaml"))
    tries = [p] if p.is_absolute() else [d / n for d in search for n in names]
    tries.append(p)
    for t in tries:
        if t.is_file():
            try:
                with open(t, encoding="utf-8") as fh:
                    return yaml.safe_load(fh), str(t)
            except yaml.YAMLError as e:
                raise error(str(t), "", str(spec), f"not valid YAML: {e}") from e
    raise error(str(spec), "", str(spec), f"file not found (looked in {[str(d) for d in search]})")


class ScheduleError(DeclError):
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
) -> Schedule:
    """Validate a schedule mapping against the world's objects and slots (strict: unknown keys are errors).

    ``vocabulary`` adds known selector values (key -> values, e.g. every rack of the world) beyond the
    records' own, for worlds whose records depend on a seed."""
    rd = Reader(ScheduleError, str(source))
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
) -> Schedule:
    """Load a schedule from a mapping (a scenario section; ``source`` names it in errors) or a YAML file
    (a path, or a name looked up in ``base_dir`` and then ``assets/scenarios/schedules/``)."""
    if spec is None or isinstance(spec, Mapping):
        return parse_schedule(spec, records, slots, source=source or "<scenario schedule>", vocabulary=vocabulary)
    search = [Path(base_dir)] if base_dir is not None else []
    search.append(asset_path("scenarios/schedules"))
    data, path = load_yaml_source(spec, search, ScheduleError)
    return parse_schedule(data, records, slots, source=path, vocabulary=vocabulary)


# -------------------------------------------------------------------------------------------- pose math


def _qmul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _rotate(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    x, y, z, _ = _qmul(_qmul(q, (*v, 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def _compose(a: Pose, b: Pose) -> Pose:
    t = _rotate(a[3:], b[:3])
    return (a[0] + t[0], a[1] + t[1], a[2] + t[2], *_qmul(a[3:], b[3:]))  # type: ignore[return-value]


def _inverse(a: Pose) -> Pose:
    qi = (-a[3], -a[4], -a[5], a[6])
    t = _rotate(qi, a[:3])
    return (-t[0], -t[1], -t[2], *qi)  # type: ignore[return-value]


def _same_pose(a: Pose, b: Pose) -> bool:
    return all(abs(x - y) <= _POSE_TOL for x, y in zip(a, b, strict=True))


# -------------------------------------------------------------------------------------------- planning


def initial_state(records: Sequence[ObjectRecord], schedule: Schedule) -> dict[int, ObjectState]:
    """State before session 0's changes: every object at its home pose, spares hidden."""
    out = {}
    for r in records:
        hidden = not r.present or (schedule.spares is not None and schedule.spares.matches(r))
        out[r.id] = ObjectState(not hidden, r.home_pose, None if hidden else r.slot)
    return out


def apply(change: Change, state: dict[int, ObjectState]) -> dict[int, ObjectState]:
    """Apply one change to ``state`` in place (and return it); raises ``ValueError`` if it does not fit."""
    st = state.get(change.id)
    if st is None:
        raise ValueError(f"apply: change for unknown object id {change.id}")
    if change.pose_before is None and st.present:
        raise ValueError(f"apply: object {change.id} should be hidden before {change.kind!r}, it is present")
    if change.pose_before is not None and not (st.present and _same_pose(st.pose, change.pose_before)):
        raise ValueError(f"apply: object {change.id} is not at pose_before of {change.kind!r} (out of order)")
    if change.pose_after is None:
        st.present, st.slot = False, None
    else:
        st.present, st.pose, st.slot = True, change.pose_after, change.slot_after
    return state


class _Planner:
    """Plans one session's changes entry by entry against a running state."""

    def __init__(self, tl: Timeline, session: int, state: dict[int, ObjectState]):
        self.tl, self.k, self.state = tl, session, state
        self.changes: list[Change] = []
        self.group = 0

    def occupied(self) -> set[int]:
        return {s.slot for s in self.state.values() if s.present and s.slot is not None}

    def emit(self, e: Entry, oid: int, kind: str, after: Pose | None, slot: int | None,
             partner: int | None = None, action: str | None = None, new_group: bool = True) -> None:
        st = self.state[oid]
        if new_group:
            self.group += 1
        c = Change(self.k, e.trigger.time, oid, kind, st.pose if st.present else None, after,
                   st.slot if st.present else None, slot if after is not None else None,
                   action or e.action, self.group, partner, e.index, e.out_of_view)
        self.changes.append(c)
        apply(c, self.state)

    def place(self, oid: int, slot: SlotRecord) -> Pose:
        """Pose of object ``oid`` in ``slot``, keeping its placement relative to its home slot."""
        r = self.tl.records[oid]
        if r.slot_offset is not None:
            return _compose(slot.pose, r.slot_offset)
        home = self.tl.slots.get(r.slot) if r.slot is not None else None
        if home is None:
            return slot.pose
        return _compose(slot.pose, _compose(_inverse(home.pose), r.home_pose))

    def pose_in(self, oid: int, slot: int | None, pose: Pose) -> Pose:
        """Pose of ``oid`` placed where ``pose`` / ``slot`` are: via the slot when it is known."""
        return self.place(oid, self.tl.slots[slot]) if slot in self.tl.slots else pose

    def pick(self, e: Entry, cands: list[int], ok: Callable[[int], bool],
             rng: np.random.Generator) -> list[int]:
        t = e.trigger
        if t.probability is not None:
            u = rng.random(len(cands))
            return [c for c, x in zip(cands, u, strict=True) if x < t.probability and ok(c)]
        if t.fraction is not None:
            order = [cands[i] for i in rng.permutation(len(cands))]
            return [c for c in order if ok(c)][: round_half_up(t.fraction * len(cands))]
        return [c for c in cands if ok(c)]

    def destination(self, e: Entry, oid: int, rng: np.random.Generator) -> tuple[Pose, int | None] | None:
        r, to = self.tl.records[oid], e.to
        if to is None:
            if not r.present or (r.slot is not None and r.slot in self.occupied()):
                return None
            return r.home_pose, r.slot
        if to.pose is not None:
            return to.pose, None
        if to.slot is not None:
            return None if to.slot in self.occupied() else (self.place(oid, self.tl.slots[to.slot]), to.slot)
        occ = self.occupied()
        free = [s for s in self.tl.slots.values() if s.id not in occ
                and (to.free_rack is None or s.rack in to.free_rack)
                and (to.free_level is None or s.level in to.free_level)]
        if not free:
            return None
        s = free[int(rng.integers(len(free)))]
        return self.place(oid, s), s.id

    def run(self, e: Entry, rng: np.random.Generator) -> None:
        recs, st = self.tl.records, self.state
        cands = sorted(i for i, r in recs.items() if e.target.matches(r))
        if e.action == "pattern":
            self.pattern(e, cands, rng)
            return
        present = (lambda i: st[i].present) if e.action != "appear" else (lambda i: not st[i].present)
        chosen = self.pick(e, cands, present, rng)
        if e.action == "remove":
            for i in chosen:
                self.emit(e, i, "missing", None, None)
        elif e.action in ("appear", "move"):
            for i in chosen:
                dest = self.destination(e, i, rng)
                if dest is not None:
                    self.emit(e, i, _KIND[e.action], dest[0], dest[1])
        elif e.action == "swap":
            for a, b in zip(chosen[0::2], chosen[1::2], strict=False):
                pa, sa, pb, sb = st[a].pose, st[a].slot, st[b].pose, st[b].slot
                self.emit(e, a, "moved", self.pose_in(a, sb, pb), sb, partner=b)
                self.emit(e, b, "moved", self.pose_in(b, sa, pa), sa, partner=a, new_group=False)
        else:
            used: set[int] = set()
            for i in chosen:
                old = recs[i]
                pool = [j for j, r in recs.items() if not st[j].present and j not in used
                        and r.variant != old.variant
                        and (r.category == old.category if e.spare_pool is None else e.spare_pool.matches(r))]
                if not pool:
                    continue
                j = sorted(pool)[int(rng.integers(len(pool)))]
                used.add(j)
                slot = st[i].slot
                pose = self.pose_in(j, slot, st[i].pose)
                self.emit(e, i, "replaced", None, None, partner=j)
                self.emit(e, j, "replaced", pose, slot, partner=i, new_group=False)

    def pattern(self, e: Entry, cands: list[int], rng: np.random.Generator) -> None:
        recs, st = self.tl.records, self.state
        if e.target == Selector() and self.tl.schedule.spares is not None:
            cands = [i for i in cands if not self.tl.schedule.spares.matches(recs[i])]
        cands = [i for i in cands if recs[i].present]  # objects without a home take no part in patterns
        missing: set[int] = set(cands) if e.pattern == "empty" else set()
        if e.pattern == "random_missing":
            m = round_half_up((e.fraction or 0.0) * len(cands))
            missing = {cands[i] for i in rng.permutation(len(cands))[:m]}
        action = f"pattern:{e.pattern}"
        homes = {recs[i].slot for i in cands if i not in missing and recs[i].slot is not None}
        sel = set(cands)
        for j in sorted(st):  # objects outside the selection that sit in a home slot being restored
            if j not in sel and st[j].present and st[j].slot in homes:
                self.emit(e, j, "missing", None, None, action=action)
        for i in cands:
            s = st[i]
            if i in missing:
                if s.present:
                    self.emit(e, i, "missing", None, None, action=action)
            elif not s.present:
                self.emit(e, i, "new", recs[i].home_pose, recs[i].slot, action=action)
            elif not _same_pose(s.pose, recs[i].home_pose) or s.slot != recs[i].slot:
                self.emit(e, i, "moved", recs[i].home_pose, recs[i].slot, action=action)


class Timeline:
    """Replays a schedule over sessions for one world and seed, caching the states it walked through."""

    def __init__(self, records: Sequence[ObjectRecord], slots: Sequence[SlotRecord], schedule: Schedule,
                 seed: int):
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.records = {r.id: r for r in records}
        if len(self.records) != len(records):
            raise ValueError("records: object ids must be unique")
        self.slots = {s.id: s for s in slots}
        if len(self.slots) != len(slots):
            raise ValueError("slots: slot ids must be unique")
        self.schedule, self.seed = schedule, int(seed)
        # States before a session's changes are kept only every _CHECKPOINT sessions (and at the head),
        # so a long run's memory grows by its changes alone; other states are replayed from a checkpoint.
        first = initial_state(records, schedule)
        self._checkpoints: dict[int, dict[int, ObjectState]] = {0: first}
        self._head = {i: s.copy() for i, s in first.items()}  # state before session len(self._changes)
        self._changes: list[list[Change]] = []

    def _walk(self, session: int) -> None:
        if isinstance(session, bool) or not isinstance(session, (int, np.integer)) or session < 0:
            raise ValueError(f"session must be a non-negative integer, got {session!r}")
        while len(self._changes) <= session:
            k = len(self._changes)
            state = self._head
            plan = _Planner(self, k, state)
            fired = [e for e in self.schedule.entries if e.trigger.fires(k)]
            for e in sorted(fired, key=lambda e: (e.trigger.time, e.index)):
                plan.run(e, np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(k, e.index))))
            self._changes.append(plan.changes)
            self._head = state
            if (k + 1) % _CHECKPOINT == 0:
                self._checkpoints[k + 1] = {i: s.copy() for i, s in state.items()}

    def _before(self, session: int) -> dict[int, ObjectState]:
        """A fresh copy of the state before ``session``'s changes (replayed from the nearest checkpoint)."""
        self._walk(session)
        base = session - session % _CHECKPOINT
        state = {i: s.copy() for i, s in self._checkpoints[base].items()}
        for j in range(base, session):
            for c in self._changes[j]:
                apply(c, state)
        return state

    def changes(self, session: int) -> list[Change]:
        """All changes of ``session`` in application order (time 0 first, then by time)."""
        self._walk(session)
        return list(self._changes[session])

    def state_at(self, session: int, time: float = 0.0) -> dict[int, ObjectState]:
        """State at ``time`` s into ``session``: earlier sessions, start changes, timed changes up to it."""
        self._walk(session)
        state = self._before(session)
        for c in self._changes[session]:
            if c.time <= time:
                apply(c, state)
        return state

    def due_changes(self, session: int, t_prev: float, t_now: float) -> list[Change]:
        """Timed changes of ``session`` with ``t_prev < time <= t_now``."""
        return [c for c in self.changes(session) if t_prev < c.time <= t_now]

    def queue(self, session: int) -> ChangeQueue:
        """A postponement queue over the timed changes of ``session``."""
        return ChangeQueue([c for c in self.changes(session) if c.time > 0.0])

    def table(self, session: int, time: float = 0.0) -> list[dict[str, Any]]:
        """Per-object ground truth table for scoring change detection."""
        st = self.state_at(session, time)
        return [
            {"id": i, "class": r.cls, "category": r.category, "present": st[i].present,
             "pose": list(st[i].pose)}
            for i, r in sorted(self.records.items())
        ]


class ChangeQueue:
    """Releases timed changes once due and allowed; a held group holds later ones sharing an object or slot.

    Postponing only delays application: the changes themselves (and all random draws) were fixed when
    the session was planned, so holding one group never alters another.
    """

    def __init__(self, changes: Iterable[Change]):
        groups: dict[tuple[int, int], list[Change]] = {}
        for c in changes:
            groups.setdefault((c.session, c.group), []).append(c)
        self._groups = sorted(groups.values(), key=lambda g: (g[0].time, g[0].group))
        self._released: set[int] = set()

    @staticmethod
    def _keys(group: list[Change]) -> set[tuple[str, int]]:
        keys = {("obj", c.id) for c in group}
        keys |= {("slot", s) for c in group for s in (c.slot_before, c.slot_after) if s is not None}
        return keys

    def release(self, t_now: float, blocked: Callable[[Change], bool] | None = None) -> list[Change]:
        """Changes to apply now: due (time <= t_now), not yet released, ``blocked`` false for all of the group
        (only checked for ``out_of_view`` changes), and no conflict with an earlier held group."""
        out: list[Change] = []
        held: set[tuple[str, int]] = set()
        for n, g in enumerate(self._groups):
            if n in self._released or g[0].time > t_now:
                continue
            keys = self._keys(g)
            if keys & held or (blocked is not None and any(c.out_of_view and blocked(c) for c in g)):
                held |= keys
                continue
            self._released.add(n)
            out.extend(g)
        return out

    def pending(self, t_now: float) -> list[Change]:
        """Due changes still held back."""
        gs = [g for n, g in enumerate(self._groups) if n not in self._released and g[0].time <= t_now]
        return [c for g in gs for c in g]

    def flush(self) -> list[Change]:
        """Release everything left, in order (e.g. at the session's end, while the robot is away)."""
        return self.release(math.inf)

    def next_time(self) -> float:
        """Time of the earliest change not yet released (``inf`` when none): a cheap per-step test."""
        return min((g[0].time for n, g in enumerate(self._groups) if n not in self._released), default=math.inf)

    @property
    def done(self) -> bool:
        """True when every change was released."""
        return len(self._released) == len(self._groups)


# ------------------------------------------------------------------------------------ pure function API


def state_at_session(records: Sequence[ObjectRecord], slots: Sequence[SlotRecord], schedule: Schedule,
                     seed: int, session: int) -> dict[int, ObjectState]:
    """World at the start of ``session`` (all earlier sessions plus this session's time-0 changes)."""
    return Timeline(records, slots, schedule, seed).state_at(session)


def state_at(records: Sequence[ObjectRecord], slots: Sequence[SlotRecord], schedule: Schedule, seed: int,
             session: int, time: float) -> dict[int, ObjectState]:
    """World at ``time`` s into ``session``."""
    return Timeline(records, slots, schedule, seed).state_at(session, time)


def changes_for_session(records: Sequence[ObjectRecord], slots: Sequence[SlotRecord], schedule: Schedule,
                        seed: int, session: int) -> list[Change]:
    """All changes of ``session``, time-0 ones first."""
    return Timeline(records, slots, schedule, seed).changes(session)


def due_changes(changes: Iterable[Change], t_prev: float, t_now: float) -> list[Change]:
    """Changes whose time falls in ``(t_prev, t_now]``."""
    return [c for c in changes if t_prev < c.time <= t_now]


def session_table(records: Sequence[ObjectRecord], slots: Sequence[SlotRecord], schedule: Schedule, seed: int,
                  session: int, time: float = 0.0) -> list[dict[str, Any]]:
    """Per-object table (id, class, category, present, pose) at ``time`` s into ``session``."""
    return Timeline(records, slots, schedule, seed).table(session, time)

