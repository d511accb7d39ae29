"""Declaration files read within bounds: size, depth, aliases, duplicate keys, bytes that are not YAML text.

Every failure is the project's own error naming file and key, fast, with the value cut short; libyaml's parser
and the pure-Python one give the same data and the same errors.
"""

from __future__ import annotations

import time
import tracemalloc
from pathlib import Path

import pytest

import lt_env.safe_yaml as safe_yaml
from lt_env.longterm.schedule import ScheduleError, load_schedule
from lt_env.longterm.validate import validate_scenario
from lt_env.paths import asset_path
from lt_env.reader import YAML_MAX_BYTES, YAML_MAX_BYTES_VAR, DeclarationError, load_yaml, short_repr
from lt_env.safe_yaml import YamlProblem, parse_yaml
from lt_env.scenario import ScenarioError, load_scenario

SMALL = asset_path("scenarios/small.yaml").read_text()
DEEP = "[" * 100_000 + "]" * 100_000


def _scenario(tmp_path: Path, extra: str, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(SMALL + extra)
    return p


def _load_error(path: Path, **kw) -> DeclarationError:
    with pytest.raises(DeclarationError) as info:
        validate_scenario(load_scenario(path, **kw))
    return info.value


def _timed_error(path: Path, **kw) -> tuple[DeclarationError, float]:
    t = time.perf_counter()
    err = _load_error(path, **kw)
    return err, time.perf_counter() - t


def test_deep_nesting_is_a_scenario_error_not_a_recursion_error(tmp_path):
    p = _scenario(tmp_path, f"extra: {DEEP}\n")
    err, dt = _timed_error(p)
    assert type(err) is ScenarioError and err.file == str(p)
    assert err.key.startswith("extra[0][0]") and "nested deeper than 64 levels" in str(err)
    assert len(str(err)) < 400 and dt < 5.0, (len(str(err)), dt)


def test_deep_nesting_in_a_schedule_file_names_that_file(tmp_path):
    sched = tmp_path / "deep_schedule.yaml"
    sched.write_text(f"changes: {DEEP}\n")
    err, dt = _timed_error(_scenario(tmp_path, f"schedule: {sched.name}\n"))
    assert type(err) is ScheduleError and err.file == str(sched) and err.key.startswith("changes[0]")
    assert "nested deeper" in str(err) and dt < 5.0


def test_a_binary_schedule_file_is_a_schedule_error(tmp_path):
    blob = tmp_path / "blob.yaml"
    blob.write_bytes(bytes(range(256)) * 8)
    err = _load_error(_scenario(tmp_path, f"schedule: {blob}\n"))
    assert type(err) is ScheduleError and err.file == str(blob) and err.key == "<file>"
    assert "not UTF-8 text" in str(err) and "byte 0x80 at offset 128" in str(err)


def test_duplicate_keys_are_errors_naming_the_key_path(tmp_path):
    p = _scenario(tmp_path, "").with_name("dup.yaml")
    p.write_text(SMALL.replace("wall_height: 4.0", "wall_height: 4.0\n  wall_height: 9.0"))
    err = _load_error(p)
    assert type(err) is ScenarioError and err.key == "building.wall_height"
    assert "duplicate key (first at line 7)" in str(err)
    sched = tmp_path / "dup_schedule.yaml"
    sched.write_text("changes:\n  - {action: remove, ids: [1], trigger: {session: 1, session: 2}}\n")
    err = _load_error(_scenario(tmp_path, f"schedule: {sched.name}\n"))
    assert type(err) is ScheduleError and err.key == "changes[0].trigger.session"


def test_a_2mb_list_is_refused_at_once_with_a_short_message(tmp_path):
    row = ", ".join(f"{i}.5" for i in range(210_000))
    p = tmp_path / "big.yaml"
    p.write_text(SMALL.replace("spawn: {x: -4.5, y: -2.0, yaw_deg: 0.0}", f"spawn: [[{row}]]"))
    assert p.stat().st_size > 1.9e6
    err, dt = _timed_error(p)
    assert type(err) is ScenarioError and err.key == "<file>" and dt < 1.0, dt
    assert f"larger than the limit of {YAML_MAX_BYTES} bytes" in str(err) and YAML_MAX_BYTES_VAR in str(err)
    # a long list under the limit is parsed (libyaml) and refused by its key, the value cut short
    row = ", ".join(f"{i}.5" for i in range(21_000))
    p.write_text(SMALL.replace("spawn: {x: -4.5, y: -2.0, yaw_deg: 0.0}", f"spawn: [[{row}]]"))
    assert p.stat().st_size > 1.7e5
    err = _load_error(p)
    assert type(err) is ScenarioError and err.key == "spawn" and len(str(err)) < 250, str(err)


def test_the_size_limit_is_configurable(tmp_path, monkeypatch):
    p = tmp_path / "s.yaml"
    p.write_text(SMALL)
    n = p.stat().st_size
    assert load_scenario(p).name == "small"
    monkeypatch.setenv(YAML_MAX_BYTES_VAR, str(n - 1))
    assert _load_error(p).key == "<file>"
    assert load_scenario(p, max_bytes=n).name == "small"  # the keyword wins
    monkeypatch.setenv(YAML_MAX_BYTES_VAR, "lots")
    assert YAML_MAX_BYTES_VAR in str(_load_error(p))
    monkeypatch.delenv(YAML_MAX_BYTES_VAR)
    with pytest.raises(ScenarioError, match="max_bytes"):
        load_scenario(p, max_bytes=0)


def test_a_50mb_file_is_refused_without_reading_it(tmp_path):
    p = tmp_path / "huge.yaml"
    with open(p, "wb") as f:
        f.truncate(50_000_000)  # sparse: nothing to write, 50 MB to read
    tracemalloc.start()
    try:
        t = time.perf_counter()
        err = _load_error(p)
        dt = time.perf_counter() - t
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert err.key == "<file>" and "50000000 bytes" in str(err)
    assert dt < 1.0 and peak < 5e6, (dt, peak)


def test_not_a_regular_file_and_not_found(tmp_path):
    with pytest.raises(ScenarioError, match="not a regular file"):
        load_yaml("/dev/zero", ScenarioError)
    with pytest.raises(ScenarioError, match="not a regular file"):
        load_yaml(tmp_path, ScenarioError)
    with pytest.raises(ScheduleError, match="file not found"):
        load_yaml(tmp_path / "nope.yaml", ScheduleError)


def test_a_missing_schedule_file_is_named_with_the_scenario_that_refers_to_it(tmp_path):
    p = _scenario(tmp_path, "schedule: nowhere.yaml\n")
    err = _load_error(p)
    assert type(err) is ScenarioError and err.file == str(p) and err.key == "schedule"
    assert "nowhere.yaml" in str(err) and "file not found" in str(err) and str(tmp_path) in str(err)
    with pytest.raises(ScheduleError, match="file not found"):  # without a scenario: the schedule's own error
        load_schedule("nowhere", [])


def test_alias_bombs_and_recursive_aliases_are_refused_fast(tmp_path):
    levels = ["l0: &l0 [x, x, x, x, x, x, x, x, x, x]"]
    levels += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 10)}]" for i in range(1, 9)]
    p = _scenario(tmp_path, "\n".join(levels) + "\n")  # 10^9 values once expanded
    err, dt = _timed_error(p)
    assert type(err) is ScenarioError and "values with aliases expanded" in str(err) and dt < 5.0, dt
    p = _scenario(tmp_path, "extra: &a {b: [*a]}\n")
    err = _load_error(p)
    assert err.key == "extra.b[0]" and "recursive" in str(err)
    chain = "\n".join(["a0: &a0 " + "[" * 40 + "]" * 40] + [f"a{i}: &a{i} [[*a{i - 1}]]" for i in range(1, 20)])
    err = _load_error(_scenario(tmp_path, chain + "\n"))  # each level shallow, the aliases nest them 78 deep
    assert "deeper than 64 levels" in str(err) and err.key.startswith("a")


@pytest.mark.parametrize("text, key, problem", [
    ("count: " + "1" * 5000, "count", "cannot build a int"),
    ("when: !!timestamp noon", "when", "cannot build a timestamp"),
    ("x: !!python/object/apply:os.system [echo]", "x", "could not determine a constructor"),
    ("a: \x00", "<yaml>", "character U+0000 is not allowed"),
    ("a: [1, 2", "<yaml>", "invalid YAML"),
    ("1: a\n0x1: b\n", "0x1", "duplicate key"),
    ("n: !!int\n", "n", "cannot build a int"),  # PyYAML's own IndexError
    ("size\t", "<yaml>", "a tab is not allowed"),  # libyaml reads 'size', PyYAML refuses: both refuse
    ("a: \ufeffb", "<yaml>", "byte order mark"),  # libyaml drops it, PyYAML keeps it: both refuse
])
def test_values_the_constructor_cannot_build_name_their_key(text, key, problem):
    for c in (True, False):
        with pytest.raises(YamlProblem) as info:
            parse_yaml(text, c_parser=c)
        assert info.value.key == key and problem in info.value.problem, info.value


def test_short_repr_never_builds_the_whole_repr():
    calls = {"n": 0}

    class Counted:
        def __repr__(self):
            calls["n"] += 1
            return "c"

    huge = [[Counted()] * 2_000_000]
    t = time.perf_counter()
    r = short_repr({"k": huge})
    assert time.perf_counter() - t < 0.1 and calls["n"] <= 30 and len(r) <= 80, (calls, r)
    assert short_repr(10 ** 5000) == "<int of 16610 bits>"
    assert short_repr("x" * 10_000).startswith("'xxx") and len(short_repr("x" * 10_000)) <= 80


def test_the_c_parser_is_used_where_present(monkeypatch):
    if not safe_yaml.c_parser_available():
        pytest.skip("PyYAML built without libyaml")
    made = []

    class Spy(safe_yaml.CLoader):
        def __init__(self, stream):
            made.append(1)
            super().__init__(stream)

    monkeypatch.setattr(safe_yaml, "CLoader", Spy)
    assert parse_yaml("a: [1, 2]") == {"a": [1, 2]} and made
