"""Planning and replay of a schedule: session k's changes and state as a pure function of (schedule, seed, k).

A :class:`Timeline` plans sessions in order (each from the previous session's state, with draws from
``SeedSequence(seed, spawn_key=(k, entry))``) and caches states, so a jump to session k equals walking
there; a :class:`ChangeQueue` releases a session's timed changes, postponing those whose object is in view.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from lt_env.longterm.schedule import (
    Change,
    Entry,
    ObjectRecord,
    ObjectState,
    Pose,
    Schedule,
    Selector,
    SlotRecord,
)

__all__ = [
    "ChangeQueue", "Timeline", "apply", "changes_for_session", "due_changes", "initial_state", "session_table",
    "state_at", "state_at_session",
]
_KIND = {"remove": "missing", "appear": "new", "move": "moved", "swap": "moved", "replace": "replaced"}
_POSE_TOL = 1e-9
_CHECKPOINT = 16  # sessions between the Timeline's stored states


# -------------------------------------------------------------------------------------------- pose math


def round_half_up(x: float) -> int:
    """Nearest integer, halves up (``round`` rounds halves to even); tolerant to float noise like 0.3 * 20."""
    return int(math.floor(x + 0.5 + 1e-9))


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
        cands = self.tl.targets(e)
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
        self._targets: dict[int, list[int]] = {}  # entry index -> the ids its target selects, ascending

    def targets(self, e: Entry) -> list[int]:
        """The ids of the objects entry ``e`` of the schedule selects, ascending (the records never change)."""
        got = self._targets.get(e.index)
        if got is None:
            got = self._targets[e.index] = sorted(i for i, r in self.records.items() if e.target.matches(r))
        return got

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

