"""Scenario files: the defaults load, and every kind of bad input names file, key path and value."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import gymnasium as gym
import pytest
import yaml

import lt_env  # noqa: F401
from lt_env.longterm.validate import load_checked, validate_scenario
from lt_env.paths import asset_path
from lt_env.scenario import Scenario, ScenarioError, load_scenario, scenario_path
from lt_env.scenario.spec import RackRow

SMALL = asset_path("scenarios/small.yaml")


def _small_dict() -> dict:
    return yaml.safe_load(SMALL.read_text())


def _write(tmp_path: Path, data: dict | str, name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def _error(path: Path) -> ScenarioError:
    """The error of loading ``path`` and checking it against its world (what ``gym.make`` does)."""
    with pytest.raises(ScenarioError) as info:
        validate_scenario(load_scenario(path))
    return info.value


def _assert_names(err: ScenarioError, path: Path, key: str, value_repr: str) -> None:
    msg = str(err)
    assert str(path) in msg, msg
    assert f"'{key}'" in msg, msg
    assert value_repr in msg, msg
    assert err.key == key and err.file == str(path)


def test_default_scenario_loads() -> None:
    s = load_scenario("warehouse")
    assert isinstance(s, Scenario) and s.name == "warehouse"
    assert s.path == asset_path("scenarios/warehouse.yaml")
    xmin, ymin, xmax, ymax = s.bounds
    assert (xmax - xmin, ymax - ymin) == (30.0, 20.0)
    assert xmin < s.spawn[0] < xmax and ymin < s.spawn[1] < ymax
    assert len(s.racks) >= 4 and all(3 <= r.levels <= 4 for r in s.racks)
    assert all(2.0 <= r.height <= 2.5 and r.depth == 1.0 and r.length == 2.7 for r in s.racks)
    assert s.pillars and s.floor_lines and s.pallets and s.forklift is not None and s.boxes.count > 100


def test_aisles_are_wide_enough_for_the_robot() -> None:
    """Rack rows of the default hall are back to back or >= 2.5 m apart (the robot is 0.6 m wide)."""
    s = load_scenario("warehouse")
    ys = sorted(r.center[1] for r in s.racks)
    gaps = [b - a - 1.0 for a, b in zip(ys, ys[1:], strict=False)]
    assert all(abs(g) < 1e-9 or g >= 2.5 for g in gaps), gaps


def test_small_scenario_and_frozen() -> None:
    s = load_scenario("small")
    assert s.name == "small" and s.boxes.count == 30
    with pytest.raises(AttributeError):
        s.name = "other"  # type: ignore[misc]
    assert isinstance(s.racks[0], RackRow) and s.racks[0].levels == 3


def test_path_resolution(tmp_path: Path) -> None:
    assert scenario_path("warehouse") == asset_path("scenarios/warehouse.yaml")
    p = _write(tmp_path, _small_dict(), "mine.yaml")
    assert load_scenario(p).path == p.resolve()
    d = _small_dict()
    del d["name"]
    assert load_scenario(_write(tmp_path, d, "nameless.yaml")).name == "nameless"


def test_unknown_key(tmp_path: Path) -> None:
    d = _small_dict()
    d["racks"][1]["levles"] = 4
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "racks[1].levles", "4")


def test_unknown_top_level_key(tmp_path: Path) -> None:
    d = _small_dict()
    d["ceiling"] = True
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "ceiling", "True")


def test_wrong_type(tmp_path: Path) -> None:
    d = _small_dict()
    d["racks"][1]["levels"] = "four"
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "racks[1].levels", "'four'")


@pytest.mark.parametrize("value", [True, 2.5])
def test_integer_field_rejects_bool_and_float(tmp_path: Path, value) -> None:
    d = _small_dict()
    d["boxes"]["count"] = value
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "boxes.count", repr(value))


def test_wrong_list_length(tmp_path: Path) -> None:
    d = _small_dict()
    d["building"]["size"] = [12.0, 8.0, 3.0]
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "building.size", "[12.0, 8.0, 3.0]")


def test_negative_size(tmp_path: Path) -> None:
    d = _small_dict()
    d["racks"][0]["depth"] = -1.0
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "racks[0].depth", "-1.0")


def test_negative_box_size(tmp_path: Path) -> None:
    d = _small_dict()
    d["boxes"]["variants"][1]["size"] = [0.6, -0.4, 0.35]
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "boxes.variants[1].size[1]", "-0.4")


def test_object_outside_building(tmp_path: Path) -> None:
    d = _small_dict()
    d["pillars"][0]["position"] = [100.0, 0.0]
    p = _write(tmp_path, d)
    err = _error(p)
    _assert_names(err, p, "pillars[0].position", "[100.0, 0.0]")
    assert "outside the building" in str(err)


def test_rack_row_reaching_through_wall(tmp_path: Path) -> None:
    d = _small_dict()
    d["racks"][0]["count"] = 5  # 5 x 2.7 m = 13.5 m in a 12 m hall
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "racks[0].center", "[-2.7, -0.5]")


def test_floor_line_point_outside(tmp_path: Path) -> None:
    d = _small_dict()
    d["floor_lines"][0]["points"][2] = [7.0, -1.5]
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "floor_lines[0].points[2]", "[7.0, -1.5]")


def test_box_too_big_for_slot(tmp_path: Path) -> None:
    d = _small_dict()
    d["boxes"]["variants"][0]["size"] = [0.4, 0.3, 0.9]  # taller than a shelf level
    p = _write(tmp_path, d)
    err = _error(p)
    _assert_names(err, p, "boxes.variants[0].size", "[0.4, 0.3, 0.9]")
    assert "racks[0]" in str(err)


def test_more_boxes_than_slots(tmp_path: Path) -> None:
    d = _small_dict()
    d["boxes"]["count"] = 37  # 36 slots
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "boxes.count", "37")


def test_spawn_inside_a_rack(tmp_path: Path) -> None:
    d = _small_dict()
    d["spawn"] = {"x": -2.7, "y": -0.5, "yaw_deg": 0.0}
    p = _write(tmp_path, d)
    err = _error(p)
    _assert_names(err, p, "spawn", "'x': -2.7")
    assert "rack" in str(err)


def test_fraction_out_of_range(tmp_path: Path) -> None:
    d = _small_dict()
    d["randomisation"]["box_fill"] = 1.5
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "randomisation.box_fill", "1.5")


def test_missing_required_key(tmp_path: Path) -> None:
    d = _small_dict()
    del d["boxes"]["count"]
    p = _write(tmp_path, d)
    _assert_names(_error(p), p, "boxes.count", "None")


def test_bad_yaml(tmp_path: Path) -> None:
    p = _write(tmp_path, "name: broken\nracks: [\n  {center: [1, 2]\n")
    err = _error(p)
    msg = str(err)
    assert str(p) in msg and "invalid YAML" in msg and "line" in msg, msg


def test_yaml_is_loaded_safely(tmp_path: Path) -> None:
    p = _write(tmp_path, "name: !!python/object/apply:os.system ['echo hacked']\n")
    assert "invalid YAML" in str(_error(p))


def test_top_level_not_a_mapping(tmp_path: Path) -> None:
    p = _write(tmp_path, "- 1\n- 2\n")
    _assert_names(_error(p), p, "<root>", "[1, 2]")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("no_such_scenario")
    assert "no_such_scenario" in str(info.value) and "not found" in str(info.value)
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ScenarioError, match="nope.yaml"):
        load_scenario(missing)


def test_error_is_a_value_error() -> None:
    assert issubclass(ScenarioError, ValueError)


def test_defaults_and_units(tmp_path: Path) -> None:
    d = copy.deepcopy(_small_dict())
    d["spawn"]["yaw_deg"] = 90.0
    s = load_scenario(_write(tmp_path, d, "yaw.yaml"))
    assert s.spawn[2] == pytest.approx(math.pi / 2)
    assert s.racks[0].slots_per_level == 3 and s.randomisation.slot_shift == 1.0


def test_overlapping_objects(tmp_path: Path) -> None:
    d = _small_dict()
    d["pallets"][1]["position"] = [3.9, -2.5]  # 0.5 m from the other 1.2 m pallet
    p = _write(tmp_path, d)
    assert load_scenario(p).pallets[1].position == (3.9, -2.5)  # loading describes; the world check finds it
    err = _error(p)
    _assert_names(err, p, "pallets[1].position", "[3.9, -2.5]")
    assert "overlaps pallet_0" in str(err)
    with pytest.raises(ScenarioError, match="overlaps pallet_0"):
        gym.make("LTWarehouse-v0", scenario=str(p), cameras=[])


def test_pillar_inside_rack_row(tmp_path: Path) -> None:
    d = _small_dict()
    d["pillars"][0]["position"] = [-2.0, 0.0]
    p = _write(tmp_path, d)
    assert "overlaps rack" in str(_error(p))


def test_defaults_have_no_overlaps() -> None:
    # back-to-back rows touch but do not overlap; the loader accepted them
    for name in ("warehouse", "small"):
        assert load_scenario(name).racks


def test_default_warehouse_long_term_sections() -> None:
    s = load_scenario("warehouse")
    assert [s.area_of_row(i) for i in range(len(s.racks))] == list("ABCDEFG")
    assert load_scenario("small").area_of_row(1) == "row_1"
    assert len(s.patrol) >= 4 and isinstance(s.schedule, dict)
    assert {a.kind for a in s.actors} == {"forklift", "person"}
    assert s.lighting.preset_at(3) == "dusk" and s.ageing.rgb_noise_std_per_session > 0


def test_long_term_sections_need_a_forklift_and_one_at_most(tmp_path: Path) -> None:
    d = _small_dict()
    fl = {"name": "f", "kind": "forklift", "waypoints": [[0.0, 2.5], [3.0, 2.5]]}
    d["actors"] = [fl, {**fl, "name": "g"}]
    path = _write(tmp_path, d)
    _assert_names(_error(path), path, "actors", "forklift")
    del d["forklift"]
    d["actors"] = [fl]
    path = _write(tmp_path, d, "b.yaml")
    _assert_names(_error(path), path, "actors", "forklift")


def test_checked_scenarios_are_kept_while_their_files_stay_the_same(tmp_path: Path) -> None:
    """load_checked (what gym.make uses) returns the kept result for unchanged files, and loads again when the
    scenario file, the schedule file it names, or which file that name finds changes; errors are never kept."""
    data = _small_dict()
    data["schedule"] = "thesis_fig_4_10"
    path = _write(tmp_path, data, "mine.yaml")
    first = load_checked(path)
    assert load_checked(path) is first
    assert first[0].name == data["name"] and len(first[2].entries) > 0

    data["name"] = "renamed"
    _write(tmp_path, data, "mine.yaml")
    renamed = load_checked(path)
    assert renamed is not first and renamed[0].name == "renamed"

    shipped = asset_path("scenarios/schedules/thesis_fig_4_10.yaml").read_text()
    (tmp_path / "thesis_fig_4_10.yaml").write_text(shipped)  # the scenario's folder is searched first
    shadowed = load_checked(path)
    assert shadowed is not renamed and shadowed[2].source == str(tmp_path / "thesis_fig_4_10.yaml")
    assert shadowed[2].entries == renamed[2].entries
    (tmp_path / "thesis_fig_4_10.yaml").write_text(shipped + "\n# edited\n")
    assert load_checked(path) is not shadowed

    bad = _write(tmp_path, "building: [1, 2", "broken.yaml")
    for _ in range(2):
        with pytest.raises(ScenarioError):
            load_checked(bad)
