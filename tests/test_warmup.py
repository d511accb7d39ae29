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
def test_every_workload_runs_and_is_reported(capsys):
    times = warmup.run(jobs=2)
    assert set(times) == set(warmup.WORKLOADS) and all(t > 0 for t in times.values())
    out = capsys.readouterr().out
    assert all(f"[warmup] {name}: " in out for name in warmup.WORKLOADS)
