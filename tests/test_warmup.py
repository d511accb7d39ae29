"""lt-warmup: the set-up's first compile of the kernels, each workload in its own process."""

from __future__ import annotations

import pytest

from lt_env.app import warmup


def test_jobs_below_one_is_refused_by_name(capsys):
    with pytest.raises(SystemExit) as e:
        warmup.main(["--jobs", "0"])
    assert e.value.code == 2
    assert "--jobs must be >= 1, got 0" in capsys.readouterr().err


@pytest.mark.slow
def test_every_workload_runs_and_is_reported_and_keeps_no_renderer_choice(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # the workers inherit it unless they replace it
    times = warmup.run(jobs=2)
    assert set(times) == set(warmup.WORKLOADS) and all(t > 0 for t in times.values())
    out = capsys.readouterr().out
    assert all(f"[warmup] {name}: " in out for name in warmup.WORKLOADS)
    assert list(tmp_path.iterdir()) == []  # "auto" timed on busy cores is not cached for later processes
