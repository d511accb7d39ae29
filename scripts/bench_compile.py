#!/usr/bin/env python
"""Benchmark of numba's first compile: a pytest selection on a fresh kernel cache, then again on the cache it left.

A fresh clone compiles every kernel it runs once; the package's caches make later runs skip that. Each run here is
a child process with ``NUMBA_CACHE_DIR`` set to a new temporary folder (the package's own caches are left alone)
and a listener on numba's compile events. Printed: both wall times and their ratio (fresh / cached), the compile
time per kernel (less the kernels compiled inside it), and the kernels compiled for more than one signature: each
extra one is compile time a fresh clone pays again (a literal argument, another array layout or dtype).

    python scripts/bench_compile.py                                   # tests/test_pinned_digests.py
    python scripts/bench_compile.py -m "not slow"                     # the fast suite (what a fresh clone pays)
    python scripts/bench_compile.py tests/test_vccs.py --top 10 --json out/compile.json
    python scripts/bench_compile.py --warmup -m "not slow"            # also: lt-warmup first, then the selection

With ``--warmup`` a third run starts on another fresh cache that ``lt-warmup`` (what ``scripts/setup_env.sh`` runs
after installing) fills first: its time, the selection's time after it and the compiles it left are printed too.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _child(out: str, pytest_args: list[str]) -> int:
    """Run pytest here with a listener on numba's compile events; write (kernel, signature, start, end) rows."""
    import pytest
    from numba.core import event

    rows: list[tuple[str, str, float, float]] = []
    started: dict[int, list[float]] = collections.defaultdict(list)

    class Listener(event.Listener):
        def on_start(self, ev):
            started[id(ev.data["dispatcher"])].append(time.perf_counter())

        def on_end(self, ev):
            d = ev.data["dispatcher"]
            f = getattr(d, "py_func", None)
            name = f"{f.__module__}.{f.__qualname__}" if f is not None else str(d)
            rows.append((name, str(ev.data.get("args")), started[id(d)].pop(), time.perf_counter()))

    event.register("numba:compile", Listener())
    code = pytest.main(["-q", "-p", "no:cacheprovider", *pytest_args])
    Path(out).write_text(json.dumps(rows))
    return int(code)


def _run(cache: Path, pytest_args: list[str], rows_file: Path) -> tuple[float, int]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--child", str(rows_file), "--", *pytest_args], cwd=ROOT,
                          env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t, proc.returncode


def _warmup(cache: Path) -> float:
    """Seconds ``python -m lt_env.app.warmup`` takes to fill ``cache``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "lt_env.app.warmup"], cwd=ROOT, env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def exclusive_times(rows: list) -> list[tuple[str, str, float]]:
    """Each compile's time less that of the compiles nested in it (numba compiles a callee inside its caller)."""
    rows = sorted(rows, key=lambda r: r[2])
    own = [r[3] - r[2] for r in rows]
    open_: list[int] = []  # the compiles that contain the current one, innermost last
    for i, (_, _, t0, t1) in enumerate(rows):
        while open_ and rows[open_[-1]][3] < t0:
            open_.pop()
        if open_:
            own[open_[-1]] -= t1 - t0
        open_.append(i)
    return [(r[0], r[1], s) for r, s in zip(rows, own, strict=True)]


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        sys.exit(_child(sys.argv[2], sys.argv[4:]))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=20, help="kernels listed by compile time")
    ap.add_argument("--json", type=Path, help="write the compile rows and the figures here")
    ap.add_argument("--warmup", action="store_true", help="also run the selection after lt-warmup on a fresh cache")
    args, pytest_args = ap.parse_known_args()
    pytest_args = pytest_args or ["tests/test_pinned_digests.py", "-m", "not slow"]
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as tmp:
        cache, rows_file = Path(tmp) / "cache", Path(tmp) / "rows.json"
        fresh_s, code = _run(cache, pytest_args, rows_file)
        rows = json.loads(rows_file.read_text())
        cached_s, code2 = _run(cache, pytest_args, rows_file)
        again = json.loads(rows_file.read_text())
        if args.warmup:
            warm_cache = Path(tmp) / "warm"
            warmup_s = _warmup(warm_cache)
            after_s, code3 = _run(warm_cache, pytest_args, rows_file)
            left = exclusive_times(json.loads(rows_file.read_text()))
            code = code or code3
    if code or code2:
        print(f"warning: pytest exited with {code} (fresh) and {code2} (cached)", file=sys.stderr)
    own = exclusive_times(rows)
    total = sum(s for *_, s in own)
    print(f"pytest {' '.join(pytest_args)}")
    print(f"fresh cache  {fresh_s:8.1f} s   ({len(rows)} compiles, {total:.1f} s compiling)")
    print(f"cached       {cached_s:8.1f} s   ({len(again)} compiles)")
    print(f"ratio fresh / cached: {fresh_s / cached_s:.2f}")
    if args.warmup:
        print(f"lt-warmup    {warmup_s:8.1f} s   (another fresh cache), then the selection {after_s:.1f} s "
              f"({len(left)} compiles left, {sum(s for *_, s in left):.1f} s compiling)")
        rest: dict[str, float] = collections.defaultdict(float)
        for name, _, s in left:
            rest[name] += s
        for name, s in sorted(rest.items(), key=lambda kv: -kv[1])[: args.top]:
            print(f"    left {s:6.2f}  {name}")
    per: dict[str, list] = collections.defaultdict(lambda: [0, 0.0, []])
    for name, sig, s in own:
        per[name][0] += 1
        per[name][1] += s
        per[name][2].append(sig)
    print(f"\n{'s':>7}  sigs  kernel (the top {args.top} by compile time)")
    for name, (n, s, _) in sorted(per.items(), key=lambda kv: -kv[1][1])[: args.top]:
        print(f"{s:7.2f}  {n:4d}  {name}")
    ours = {k: v for k, v in per.items() if k.startswith(("lt_env.", "perception.")) and v[0] > 1}
    print(f"\nour kernels compiled for more than one signature: {len(ours)}")
    for name, (_, s, sigs) in sorted(ours.items(), key=lambda kv: -kv[1][1]):
        print(f"{s:7.2f}  {name}")
        for sig in sigs:
            print(f"           {sig[:150]}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        figures = {"pytest_args": pytest_args, "fresh_s": fresh_s, "cached_s": cached_s, "compile_s": total}
        if args.warmup:
            figures.update(warmup_s=warmup_s, after_warmup_s=after_s)
        args.json.write_text(json.dumps({**figures, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
