"""A scenario checked against its own world and schedule: the checks that loading alone cannot make."""

from __future__ import annotations

import os

from lt_env.longterm.records import check_schedule
from lt_env.longterm.schedule import Schedule, schedule_file
from lt_env.reader import YAML_MAX_BYTES_VAR
from lt_env.scenario import Scenario, load_scenario, scenario_path
from lt_env.world.placement import check_placement
from lt_env.world.spec import WorldSpec, world_spec

__all__ = ["forget_checked", "load_checked", "validate_scenario"]

_CHECKED: dict[tuple, tuple] = {}  # (path, its bytes, size limit) -> (schedule file state, checked result)
_CHECKED_MAX = 64


def validate_scenario(scenario: Scenario, spec: WorldSpec | None = None) -> Schedule:
    """Check that the objects of ``scenario`` stand clear of each other and that its schedule fits its world.

    Returns the parsed schedule (empty when the scenario has none). Raises
    :class:`~lt_env.scenario.ScenarioError` (a file schedule's errors: :class:`ScheduleError` naming that file).
    """
    spec = spec or world_spec(scenario)
    check_placement(scenario, spec)
    return check_schedule(scenario, spec) or Schedule()


def load_checked(name_or_path: str | os.PathLike) -> tuple[Scenario, WorldSpec, Schedule]:
    """The scenario file loaded, its world spec and its validated schedule (:func:`validate_scenario`).

    Each env of a process starts from the same few files: the result is kept for as long as the bytes of the
    files read (the scenario and a schedule file it names) stay the same, so only the first env pays for the
    parsing and the checks. The results are frozen dataclasses, shared by the envs that load them.
    """
    path = scenario_path(name_or_path)
    key = (str(path), _read(path), os.environ.get(YAML_MAX_BYTES_VAR))
    kept = _CHECKED.get(key) if key[1] is not None else None
    if kept is not None:
        schedule_state, checked = kept
        if _schedule_state(checked[0]) == schedule_state:
            return checked
    scenario = load_scenario(name_or_path)
    spec = world_spec(scenario)
    checked = (scenario, spec, validate_scenario(scenario, spec))
    if key[1] is not None and _read(path) == key[1]:  # not rewritten while it was read
        if len(_CHECKED) >= _CHECKED_MAX:
            _CHECKED.clear()
        _CHECKED[key] = (_schedule_state(scenario), checked)
    return checked


def forget_checked() -> None:
    """Drop the results :func:`load_checked` keeps: the next env of the process loads and checks again."""
    _CHECKED.clear()


def _read(path) -> bytes | None:
    try:
        return path.read_bytes()
    except OSError:
        return None


def _schedule_state(scenario: Scenario) -> tuple | None:
    """The schedule file ``scenario`` names and its bytes (None for an inline schedule or none)."""
    if not isinstance(scenario.schedule, str):
        return None
    found = schedule_file(scenario.schedule, scenario.path.parent)
    return None if found is None else (str(found), _read(found))
