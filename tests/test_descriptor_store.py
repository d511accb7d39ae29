"""Tests of perception.descriptor_store: exact against brute force over the live rows while rows come and go."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.descriptor_store import DescriptorStore
from perception.matching import VFHIndex, brute_force_query


def _rows(rng: np.random.Generator, n: int, d: int, clusters: int = 6) -> np.ndarray:
    """Clustered histograms with empty bins and exact duplicates (ties between rows)."""
    centres = rng.gamma(0.7, 1.0, (clusters, d))
    x = centres[rng.integers(0, clusters, n)] * rng.gamma(30.0, 1.0 / 30.0, (n, d))
    x[rng.random((n, d)) < 0.2] = 0.0
    if n > 3:
        x[rng.integers(0, n, n // 4)] = x[rng.integers(0, n, n // 4)]
    return x.astype(np.float32)


def _check(store: DescriptorStore, live: np.ndarray, live_ids: np.ndarray, queries: np.ndarray, k: int) -> None:
    assert len(store) == live.shape[0]
    np.testing.assert_array_equal(store.descriptors, live)
    np.testing.assert_array_equal(store.ids, live_ids)
    rows, dist = store.query_rows(queries, k)
    ref_rows, ref_dist = brute_force_query(live, queries, k)
    np.testing.assert_array_equal(rows, ref_rows)
    np.testing.assert_array_equal(dist, ref_dist)  # bit-identical: the same summation everywhere
    ids, _ = store.query(queries, k)
    want = np.full(ref_rows.shape, -1, np.int64)
    want[ref_rows >= 0] = live_ids[ref_rows[ref_rows >= 0]]
    np.testing.assert_array_equal(ids, want)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), batches=st.lists(st.integers(0, 70), min_size=1, max_size=14),
       cap=st.one_of(st.none(), st.integers(1, 150)), tail=st.integers(1, 40), k=st.integers(1, 7))
def test_queries_equal_brute_force_over_the_live_rows(seed, batches, cap, tail, k) -> None:
    rng = np.random.default_rng(seed)
    d = 24
    store = DescriptorStore(d, cap, tail_size=tail, leaf_size=8)
    all_rows, all_ids = np.zeros((0, d), np.float32), np.zeros(0, np.int64)
    for m in batches:
        x = _rows(rng, m, d)
        ids = rng.integers(0, 1000, m)
        store.add(x, ids)
        all_rows, all_ids = np.concatenate([all_rows, x]), np.concatenate([all_ids, ids])
        live = slice(max(0, len(all_ids) - cap) if cap else 0, None)
        queries = np.concatenate([_rows(rng, 3, d), all_rows[rng.integers(0, len(all_rows), 2)]]) \
            if len(all_rows) else _rows(rng, 3, d)
        _check(store, all_rows[live], all_ids[live], queries, k)
        sizes = store.runs
        assert all(a >= 2 * b for a, b in zip(sizes[:-2], sizes[1:-1], strict=True))  # halving towards the tail
        assert sizes[-1] < tail


def test_indexing_cost_is_amortised() -> None:
    """Each row is indexed O(log n) times (not once per addition, as rebuilding per frame does)."""
    rng = np.random.default_rng(3)
    store = DescriptorStore(16, tail_size=32, leaf_size=16)
    for _ in range(400):
        store.add(_rows(rng, 16, 16), np.arange(16))
    n = len(store)
    assert n == 6400
    assert store.indexed_rows <= n * (np.log2(n / 32) + 1)
    assert len(store.runs) <= np.log2(n / 32) + 2


def test_eviction_keeps_the_newest_rows_and_rebuilds_a_half_gone_run() -> None:
    rng = np.random.default_rng(4)
    store = DescriptorStore(12, max_stored=100, tail_size=10, leaf_size=8)
    x = _rows(rng, 400, 12)
    for i in range(0, 400, 7):
        store.add(x[i:i + 7], np.arange(i, min(i + 7, 400)))
        assert len(store) == min(i + 7, 100)
    np.testing.assert_array_equal(store.ids, np.arange(300, 400))
    _check(store, x[300:], np.arange(300, 400), x[rng.integers(0, 400, 20)], 6)
    assert sum(store.runs) == 100  # evicted rows are not counted in any run
    store.add(x[:250], np.arange(250))  # a batch larger than the cap: only its newest rows stay
    np.testing.assert_array_equal(store.ids, np.arange(150, 250))
    _check(store, x[150:250], np.arange(150, 250), x[:5], 3)


def test_buffer_growth_and_compaction_keep_the_rows() -> None:
    rng = np.random.default_rng(5)
    store = DescriptorStore(8, max_stored=1500, tail_size=64)
    x = _rows(rng, 5000, 8)
    for i in range(0, 5000, 250):
        store.add(x[i:i + 250], np.arange(i, i + 250))
    _check(store, x[3500:], np.arange(3500, 5000), x[rng.integers(0, 5000, 10)], 4)
    store.clear()
    assert len(store) == 0 and store.query_rows(x[:2], 2)[0].tolist() == [[-1, -1], [-1, -1]]


def test_same_results_as_an_index_over_the_live_rows_on_vfh_like_data() -> None:
    rng = np.random.default_rng(6)
    base = rng.gamma(0.5, 1.0, (30, 308))
    x = (base[rng.integers(0, 30, 3000)] * rng.gamma(20.0, 1 / 20.0, (3000, 308))).astype(np.float32)
    store = DescriptorStore(308, max_stored=2000)
    for i in range(0, 3000, 16):
        store.add(x[i:i + 16], np.arange(i, min(i + 16, 3000)))
    q = (base[rng.integers(0, 30, 50)] * rng.gamma(20.0, 1 / 20.0, (50, 308))).astype(np.float32)
    want = VFHIndex(x[1000:], np.arange(1000, 3000)).query(q, 6)
    got = store.query(q, 6)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_min_row_leaves_rows_out_of_an_index() -> None:
    rng = np.random.default_rng(7)
    x = _rows(rng, 300, 20)
    q = np.concatenate([_rows(rng, 5, 20), x[:5]])  # copies of rows that are left out
    index = VFHIndex(x, np.arange(300), leaf_size=16)
    for lo in (0, 1, 37, 150, 299, 300, 1000):
        rows, dist = index.query_rows(q, 5, min_row=lo)
        ref_rows, ref_dist = brute_force_query(x[lo:], q, 5)
        np.testing.assert_array_equal(rows, np.where(ref_rows >= 0, ref_rows + lo, -1))
        np.testing.assert_array_equal(dist, ref_dist)
    with pytest.raises(ValueError, match="min_row"):
        index.query_rows(q, 5, min_row=-1)


@pytest.mark.parametrize(("call", "match"), [
    (lambda s: s.add(np.zeros((2, 5)), np.arange(2)), "columns"),
    (lambda s: s.add(np.zeros((2, 4)), np.arange(3)), "ids"),
    (lambda s: s.add(np.zeros((2, 4)), np.array([0, -1])), "ids"),
    (lambda s: s.add(np.full((1, 4), np.nan), np.arange(1)), "finite"),
    (lambda s: s.query_rows(np.zeros((1, 4)), 0), "k"),
    (lambda s: DescriptorStore(4, max_stored=0), "max_stored"),
    (lambda s: DescriptorStore(4, tail_size=1.5), "tail_size"),
])
def test_bad_input_is_rejected_and_leaves_the_store_as_it_was(call, match) -> None:
    store = DescriptorStore(4)
    store.add(np.ones((3, 4)), np.arange(3))
    with pytest.raises(ValueError, match=match):
        call(store)
    np.testing.assert_array_equal(store.ids, np.arange(3))
    assert len(store) == 3
