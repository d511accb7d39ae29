"""Benchmark the perception wrapper's matching step as its store of segments grows: DescriptorStore against
rebuilding a VFHIndex per frame, in the same run.

Per frame, as ``PerceptionObservation`` does with its default config: the frame's 16 segment VFHs are matched
(k = 6, mutual, threshold 100) against every stored one, then added to the store. Stored and query descriptors
are perturbed copies of 36 synthetic VFH-shaped segments (``bench_perception.py``'s generators). Two ways:

* store: :class:`~perception.descriptor_store.DescriptorStore` (indexed runs, amortised) and
  ``match_segments``, which asks the mutual check of the best rows only;
* baseline, the wrapper's step before the store: a :class:`VFHIndex` over the whole store built per frame,
  its query, and the mutual check asked of every stored row.

Prints, per store size, the median step of each way, their ratio, the store's slowest step in the timed frames
(the one that merges indexed runs), the amortised cost of filling the store frame by frame, the rows indexed
per stored row, and whether both ways gave the same best matches. At the largest size the store runs at its
cap, evicting the oldest rows.

Usage: ``python scripts/bench_store.py [--sizes 1000 10000 100000] [--frames 7]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_perception import _perturbed, _vfh_shaped  # noqa: E402

from perception.descriptor_store import DescriptorStore  # noqa: E402
from perception.matching import VFHIndex  # noqa: E402
from perception.pipeline import PipelineConfig, match_segments  # noqa: E402

SEGMENTS = 16  # per frame, as the wrapper's reference frame gives
CONFIG = PipelineConfig(mutual=True)  # k = 6, threshold 100: the wrapper's matching


def _baseline_step(desc: np.ndarray, ids: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The best matches as the wrapper found them before: an index per frame, the mutual check of every row."""
    index = VFHIndex(desc, ids)
    rows, dist = index.query_rows(q, CONFIG.k)
    ok = (rows[:, 0] >= 0) & (dist[:, 0] <= CONFIG.threshold)
    back = VFHIndex(q, np.arange(q.shape[0])).query_rows(desc, k=1)[0][:, 0]
    ok &= back[np.maximum(rows[:, 0], 0)] == np.arange(q.shape[0])
    return np.where(ok, ids[rows[:, 0]], -1)


def bench(n: int, frames: int, cap: int, base: np.ndarray, rng: np.random.Generator) -> None:
    store = DescriptorStore(base.shape[1], cap)
    fill = _perturbed(base, n, rng)
    t0 = time.perf_counter()
    for i in range(0, n, SEGMENTS):
        store.add(fill[i:i + SEGMENTS], np.arange(i, min(i + SEGMENTS, n)))
    t_fill = (time.perf_counter() - t0) / max(1, -(-n // SEGMENTS))
    t_store, t_base, same, next_id = [], [], True, n
    for _ in range(frames):
        q = _perturbed(base, SEGMENTS, rng)
        desc, ids = store.descriptors.copy(), store.ids.copy()
        t0 = time.perf_counter()
        best = match_segments(q, (store.descriptors, store.ids), CONFIG, store).best
        store.add(q, np.arange(next_id, next_id + SEGMENTS))
        t_store.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        want = _baseline_step(desc, ids, q)
        t_base.append(time.perf_counter() - t0)
        same &= bool(np.array_equal(best, want))
        next_id += SEGMENTS
    s, b = float(np.median(t_store)), float(np.median(t_base))
    print(f"  {len(store):>7} stored{' (at the cap)' if cap <= n else ''}: store {s * 1e3:8.2f} ms a frame "
          f"(slowest {max(t_store) * 1e3:7.1f} ms), rebuilt index {b * 1e3:8.1f} ms, ratio {b / s:6.1f}x; filling "
          f"{t_fill * 1e3:.2f} ms a frame, {store.indexed_rows / len(store):.1f} rows indexed per row, runs "
          f"{store.runs}; same best matches {same}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000, 100_000])
    ap.add_argument("--frames", type=int, default=7, help="timed frames per size")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    base = _vfh_shaped(36, rng).astype(np.float64)
    cap = max(args.sizes)
    print(f"matching step of the wrapper: {SEGMENTS} segments a frame, k = {CONFIG.k}, mutual; max_stored {cap}")
    for n in args.sizes:
        bench(n, args.frames, cap, base, rng)


if __name__ == "__main__":
    main()
