"""lt-train and lt-evaluate: short runs write their files; the same seed and arguments give the same model bytes."""

from __future__ import annotations

import json

import gymnasium as gym
import pytest
import yaml

from lt_env.app.evaluate import main as evaluate_main
from lt_env.app.train import bare_env_rate
from lt_env.app.train import main as train_main
from lt_env.rl.hyperparams import HyperparamsError, hyperparams_for, load_hyperparams
from lt_env.rl.stats import mean_ci, wilson

TRAIN = ["--task", "pointnav", "--obs", "state", "--steps", "256", "--envs", "1", "--seed", "3", "--no-progress",
         "--no-measure-env", "--hyperparams"]
HP = """
LTWarehouse-PointNav-v0:
  policy: MlpPolicy
  n_timesteps: 1000
  n_steps: 128
  batch_size: 64
  n_epochs: 2
  policy_kwargs: {net_arch: [16, 16]}
"""


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    hp = root / "ppo.yml"
    hp.write_text(HP)
    assert train_main([*TRAIN, str(hp), "--out", str(root / "a")]) == 0
    return root


def test_train_writes_model_config_logs_and_curve(trained):
    out = trained / "a"
    for name in ("model.zip", "config.yaml", "curve.png", "curve.csv", "summary.json"):
        assert (out / name).is_file(), name
    assert any((out / "tb").rglob("events.out.tfevents.*")), "TensorBoard logs"
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["task"] == "LTWarehouse-PointNav-v0" and cfg["obs"] == "state" and cfg["seed"] == 3
    assert cfg["hyperparams"]["n_steps"] == 128 and cfg["env_config"]["task"] == "pointnav"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timesteps"] >= 256 and summary["interrupted"] is False
    assert summary["timesteps_this_run"] == summary["timesteps"]


def test_resumed_training_counts_on_and_rates_its_own_steps(trained):
    first = json.loads((trained / "a" / "summary.json").read_text())["timesteps"]
    args = [a for a in TRAIN if a != "256"]
    args[args.index("--steps") + 1:args.index("--steps") + 1] = ["128"]
    assert train_main([*args, str(trained / "ppo.yml"), "--resume", str(trained / "a" / "model.zip"),
                       "--out", str(trained / "resumed")]) == 0
    s = json.loads((trained / "resumed" / "summary.json").read_text())
    assert s["timesteps"] == first + s["timesteps_this_run"] and s["timesteps_this_run"] >= 128
    assert s["steps_per_s"] == pytest.approx(s["timesteps_this_run"] / s["wall_s"])


@pytest.mark.slow
def test_same_seed_and_arguments_give_the_same_model_bytes(trained):
    assert train_main([*TRAIN, str(trained / "ppo.yml"), "--out", str(trained / "b")]) == 0
    assert (trained / "a" / "model.zip").read_bytes() == (trained / "b" / "model.zip").read_bytes()


def test_evaluate_a_model_and_a_baseline(trained, tmp_path, capsys):
    assert evaluate_main([str(trained / "a" / "model.zip"), "--episodes", "2", "--video-frames", "12",
                          "--out", str(tmp_path / "m")]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("success 0.") or first.startswith("success 1.")
    report = json.loads((tmp_path / "m" / "eval.json").read_text())
    assert report["summary"]["episodes"] == 2 and [e["seed"] for e in report["episodes"]] == [1000, 1001]
    assert (tmp_path / "m" / "episode.gif").stat().st_size > 1000 and (tmp_path / "m" / "eval.md").is_file()
    assert evaluate_main(["--policy", "random", "--task", "pointnav", "--obs", "state", "--episodes", "2",
                          "--no-video", "--out", str(tmp_path / "r")]) == 0
    rand = json.loads((tmp_path / "r" / "eval.json").read_text())["summary"]
    assert 0.0 <= rand["success"]["lo"] <= rand["success"]["mean"] <= rand["success"]["hi"] <= 1.0


def test_bare_env_rate_times_steps_after_a_warm_up():
    rate = bare_env_rate("LTWarehouse-PointNav-v0", {"obs": "state", "info_ground_truth": False}, steps=30, warmup=5)
    assert 0.0 < rate < float("inf")


def test_hyperparams_errors_name_the_file_and_key(tmp_path):
    data, src = load_hyperparams("ppo")
    entry = hyperparams_for(data, src, "LTWarehouse-PointNav-v0", "depth")
    assert entry["policy"] == "MultiInputPolicy", "the profile's override"
    with pytest.raises(HyperparamsError, match="no entry for 'Nope-v0'"):
        hyperparams_for(data, src, "Nope-v0", "state")
    bad = tmp_path / "bad.yml"
    bad.write_text("LTWarehouse-PointNav-v0: {n_timesteps: 5}\n")
    with pytest.raises(HyperparamsError, match=r"bad.yml: key 'LTWarehouse-PointNav-v0.policy'"):
        hyperparams_for(*load_hyperparams("ppo", bad), "LTWarehouse-PointNav-v0", "state")
    with pytest.raises(HyperparamsError, match="file not found"):
        load_hyperparams("ppo", tmp_path / "missing.yml")


def test_confidence_intervals():
    p, lo, hi = wilson(45, 50)
    assert p == 0.9 and lo == pytest.approx(0.7864, abs=1e-3) and hi == pytest.approx(0.9565, abs=1e-3)
    assert wilson(0, 10)[1] == pytest.approx(0.0, abs=1e-12) and wilson(10, 10)[2] == pytest.approx(1.0)
    m, lo, hi = mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0 and hi - m == pytest.approx(4.303 * 1.0 / 3 ** 0.5, rel=1e-3)


def test_the_shipped_pointnav_scan_recipe_builds_its_env():
    data, src = load_hyperparams("ppo")
    entry = hyperparams_for(data, src, "LTWarehouse-PointNav-v0", "scan")
    assert entry["env_kwargs"] == {"observation": {"scan_memory": 30, "map_pose": True}}
    assert entry["policy_kwargs"]["net_arch"] == [128, 128], "the profile's policy_kwargs replace the entry's whole"
    env = gym.make("LTWarehouse-PointNav-v0", obs="scan", **entry["env_kwargs"])
    try:
        assert env.observation_space.shape == (32 + 16 + 10 + 6,)
        o, _ = env.reset(seed=0)
        assert env.observation_space.contains(o)
    finally:
        env.close()
