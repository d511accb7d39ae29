"""Tests of perception.matching: exactness against brute force, edge cases, validation, speed ratio."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from perception.matching import DEFAULT_THRESHOLD, VFHIndex, brute_force_query, chi_square


def _naive_chi2(a: np.ndarray, b: np.ndarray) -> float:
    """Independent scalar reference: FLANN's ChiSquareDistance, summed in bin order in float64."""
    total = 0.0
    for x, y in zip(a.astype(np.float64), b.astype(np.float64), strict=True):
        if x + y > 0:
            total += (x - y) ** 2 / (x + y)
    return total


def _clustered(rng: np.random.Generator, n: int, d: int = 308, clusters: int = 20) -> np.ndarray:
    centres = rng.gamma(0.7, 1.0, (clusters, d))
    obj = rng.integers(0, clusters, n)
    x = centres[obj] * rng.gamma(30.0, 1.0 / 30.0, (n, d))
    x[rng.random((n, d)) < 0.2] = 0.0  # empty bins
    return (100.0 * x / np.maximum(x.sum(axis=1, keepdims=True), 1e-9)).astype(np.float32)


_COMPONENTS = ((0, 45), (45, 90), (90, 135), (135, 180), (180, 308))  # VFH's f1, f2, f3, f4, viewpoint


def _vfh_like_base(rng: np.random.Generator, m: int = 36) -> np.ndarray:
    """Peaky 308-bin histograms whose five components each sum to 100, like the frame's segment VFHs."""
    base = np.zeros((m, 308))
    for a, b in _COMPONENTS:
        centre = rng.uniform(a, b, (m, 1))
        width = rng.uniform(1.5, 8.0, (m, 1))
        bins = np.arange(a, b)[None, :]
        h = np.exp(-0.5 * ((bins - centre) / width) ** 2) + rng.gamma(0.3, 0.02, (m, b - a))
        base[:, a:b] = 100.0 * h / h.sum(axis=1, keepdims=True)
    return base


def _perturbed_copies(base: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """As scripts/bench_perception.py: copies of random base rows, Gamma(20)/20 noise per bin, components
    re-summed to those of another random row."""
    out = base[rng.integers(0, base.shape[0], n)] * rng.gamma(20.0, 1.0 / 20.0, (n, base.shape[1]))
    src = base[rng.integers(0, base.shape[0], n)]
    for a, b in _COMPONENTS:
        out[:, a:b] *= src[:, a:b].sum(axis=1, keepdims=True) / out[:, a:b].sum(axis=1, keepdims=True)
    return out.astype(np.float32)


def _assert_exact(index: VFHIndex, stored: np.ndarray, queries: np.ndarray, k: int) -> None:
    rows, dist = index.query_rows(queries, k)
    ref_rows, ref_dist = brute_force_query(stored, queries, k)
    np.testing.assert_array_equal(rows, ref_rows)
    np.testing.assert_array_equal(dist, ref_dist)  # bit-identical: same summation order


def test_chi_square_matches_scalar_reference():
    rng = np.random.default_rng(0)
    a, b = _clustered(rng, 4, 30), _clustered(rng, 5, 30)
    a[0] = 0.0
    d = chi_square(a, b)
    for i in range(4):
        for j in range(5):
            assert d[i, j] == pytest.approx(_naive_chi2(a[i], b[j]), rel=1e-12, abs=1e-12)
    assert chi_square(a[:1], a[:1])[0, 0] == 0.0


@pytest.mark.parametrize("kind", ["uniform", "clustered"])
@pytest.mark.parametrize("k", [1, 6, 17])
def test_exact_against_brute_force(kind, k):
    rng = np.random.default_rng(1)
    n = 3000
    X = rng.uniform(0, 1, (n, 308)).astype(np.float32) if kind == "uniform" else _clustered(rng, n)
    Q = rng.uniform(0, 1, (40, 308)).astype(np.float32) if kind == "uniform" else _clustered(rng, 40)
    index = VFHIndex(X, np.arange(n), leaf_size=16)
    _assert_exact(index, X, Q, k)
    _assert_exact(index, X, X[:30], k)  # queries equal to stored rows: distance 0 first


@pytest.mark.parametrize("k", [1, 6])
def test_exact_on_perturbed_copies_of_vfh_like_rows(k):
    """The realistic case: many noisy copies of few segment descriptors (dense clusters, close distances)."""
    rng = np.random.default_rng(11)
    base = _vfh_like_base(rng)
    X = _perturbed_copies(base, 6000, rng)
    Q = np.concatenate([_perturbed_copies(base, 40, rng), X[:5], base[:3].astype(np.float32)])
    for leaf in (256, 16):
        index = VFHIndex(X, np.arange(X.shape[0]), leaf_size=leaf)
        _assert_exact(index, X, Q, k)
        assert index.last_full < 0.2 * X.shape[0] * Q.shape[0]  # the bounds prune: not a brute force


def test_exact_on_distinct_vfh_like_rows():
    """The harder case: every stored row a different segment's descriptor (no dense clusters to prune)."""
    rng = np.random.default_rng(13)
    X = _vfh_like_base(rng, 3000).astype(np.float32)
    fresh = _vfh_like_base(rng, 10).astype(np.float32)
    Q = np.concatenate([_perturbed_copies(X[:30].astype(np.float64), 30, rng), fresh])
    for k in (1, 6):
        _assert_exact(VFHIndex(X, np.arange(X.shape[0]), leaf_size=64), X, Q, k)


def test_answers_do_not_depend_on_query_order_or_batch():
    """Queries are answered grouped by their nearest super-group; each answer must still be its own."""
    rng = np.random.default_rng(14)
    base = _vfh_like_base(rng, 12)
    X = _perturbed_copies(base, 4000, rng)
    Q = np.concatenate([_perturbed_copies(base, 25, rng), X[:5], X[:5]])  # repeated queries too
    index = VFHIndex(X, np.arange(X.shape[0]), leaf_size=32)
    rows, dist = index.query_rows(Q, 6)
    perm = rng.permutation(Q.shape[0])
    rows_p, dist_p = index.query_rows(Q[perm], 6)
    np.testing.assert_array_equal(rows_p, rows[perm])
    np.testing.assert_array_equal(dist_p, dist[perm])
    for i in range(0, Q.shape[0], 7):
        one_rows, one_dist = index.query_rows(Q[i : i + 1], 6)
        np.testing.assert_array_equal(one_rows[0], rows[i])
        np.testing.assert_array_equal(one_dist[0], dist[i])
    ref_rows, ref_dist = brute_force_query(X, Q, 6)
    np.testing.assert_array_equal(rows, ref_rows)
    np.testing.assert_array_equal(dist, ref_dist)


def test_exact_with_extreme_magnitudes_and_tiny_values():
    """float32 partial sums must stay lower bounds near overflow (1e38) and with subnormal values."""
    rng = np.random.default_rng(12)
    X = _clustered(rng, 400, 70)
    X[:100] *= np.float32(3e36)  # sums of squares would overflow float32
    X[100:200] *= np.float32(1e-40)  # subnormal
    X[200:230] = np.float32(3.4e38)
    X[230:240] = np.float32(1e-45)
    X = X.astype(np.float32)
    Q = np.concatenate([X[::13], _clustered(rng, 10, 70), np.full((1, 70), 3.4e38, np.float32)])
    for leaf in (256, 8):
        _assert_exact(VFHIndex(X, np.arange(X.shape[0]), leaf_size=leaf), X, Q, 5)


def test_zero_dimensional_descriptors():
    index = VFHIndex(np.zeros((3, 0), np.float32), np.arange(3))
    rows, dist = index.query_rows(np.zeros((2, 0)), 2)
    np.testing.assert_array_equal(rows, [[0, 1], [0, 1]])
    np.testing.assert_array_equal(dist, 0.0)


def test_duplicates_ties_and_zeros_break_by_lower_row():
    rng = np.random.default_rng(2)
    base = _clustered(rng, 50, 40)
    X = np.concatenate([base, base, base[:10], np.zeros((5, 40), np.float32)])
    X = np.round(X)  # integer histograms: many exactly tied distances
    order = rng.permutation(X.shape[0])
    X = X[order]
    index = VFHIndex(X, np.arange(X.shape[0]), block_size=3, leaf_size=4)
    Q = np.concatenate([X[:20], np.zeros((2, 40), np.float32), np.round(_clustered(rng, 10, 40))])
    _assert_exact(index, X, Q, 8)
    rows, dist = index.query_rows(np.zeros((1, 40), np.float32), 5)
    zero_rows = np.flatnonzero(~X.any(axis=1))
    np.testing.assert_array_equal(rows[0], zero_rows[:5])
    np.testing.assert_array_equal(dist[0], 0.0)


def test_k_larger_than_stored_pads_and_empty_index():
    rng = np.random.default_rng(3)
    X = _clustered(rng, 4, 10)
    ids, dist = VFHIndex(X, np.array([10, 11, 12, 13])).query(X[:2], k=6)
    assert ids.shape == (2, 6)
    np.testing.assert_array_equal(ids[:, 4:], -1)
    np.testing.assert_array_equal(dist[:, 4:], np.inf)
    assert set(ids[0, :4]) == {10, 11, 12, 13} and ids[0, 0] == 10
    empty = VFHIndex(np.zeros((0, 10), np.float32), np.zeros(0, np.int64))
    ids, dist = empty.query(X, k=3)
    np.testing.assert_array_equal(ids, -1)
    np.testing.assert_array_equal(dist, np.inf)
    np.testing.assert_array_equal(empty.match(X), -1)
    ids, dist = VFHIndex(X, np.arange(4)).query(np.zeros((0, 10)), k=2)
    assert ids.shape == (0, 2) and dist.shape == (0, 2)


def test_ids_and_threshold():
    rng = np.random.default_rng(4)
    X = _clustered(rng, 200, 308)
    ids = rng.integers(0, 50, 200)
    index = VFHIndex(X, ids)
    got, dist = index.query(X[:5], k=1)
    np.testing.assert_array_equal(got[:, 0], ids[:5])
    Q = _clustered(rng, 30, 308)
    best, best_d = index.match(Q, return_distance=True)
    ref_rows, ref_d = brute_force_query(X, Q, 1)
    np.testing.assert_array_equal(best, np.where(ref_d[:, 0] <= DEFAULT_THRESHOLD, ids[ref_rows[:, 0]], -1))
    np.testing.assert_array_equal(best_d, ref_d[:, 0])
    cut = float(np.median(best_d))
    np.testing.assert_array_equal(index.match(Q, threshold=cut) >= 0, best_d <= cut)
    assert np.all(index.match(Q, threshold=0.0) == -1)


def _small() -> VFHIndex:
    return VFHIndex(np.zeros((2, 4)), np.arange(2))


@pytest.mark.parametrize(
    ("call", "word"),
    [
        (lambda: VFHIndex(np.zeros((3, 4)), np.arange(2)), "ids"),
        (lambda: VFHIndex(np.zeros((3, 4)), np.array([0, 1, -1])), "ids"),
        (lambda: VFHIndex(np.zeros((3, 4)), np.zeros(3)), "ids"),
        (lambda: VFHIndex(np.zeros(4), np.arange(1)), "descriptors"),
        (lambda: VFHIndex(np.full((2, 4), np.nan), np.arange(2)), "descriptors"),
        (lambda: VFHIndex(-np.ones((2, 4)), np.arange(2)), "descriptors"),
        (lambda: VFHIndex(np.array([["a"]]), np.arange(1)), "descriptors"),
        (lambda: VFHIndex(np.zeros((2, 4)), np.arange(2), block_size=0), "block_size"),
        (lambda: VFHIndex(np.zeros((2, 4)), np.arange(2)).query(np.zeros((1, 5))), "descriptors"),
        (lambda: VFHIndex(np.zeros((2, 4)), np.arange(2)).query(np.zeros((1, 4)), k=0), "k"),
        (lambda: VFHIndex(np.zeros((2, 4)), np.arange(2)).query(np.full((1, 4), np.inf)), "descriptors"),
        (lambda: _small().match(np.zeros((1, 4)), threshold=-1.0), "threshold"),
        (lambda: _small().match(np.zeros((1, 4)), threshold=np.nan), "threshold"),
    ],
)
def test_validation_names_the_argument(call, word):
    with pytest.raises(ValueError, match=word):
        call()


@settings(max_examples=300, deadline=None)
@given(
    v=hnp.arrays(np.float64, (3, 5), elements=st.floats(0, 1e3) | st.sampled_from([0.0, 1e-300, 1e-6])),
)
def test_property_sqrt_chi_square_triangle_inequality(v):
    """The search's metric bound relies on sqrt(chi2) being a metric on non-negative vectors."""
    d = np.sqrt(chi_square(v, v))
    assert d[0, 2] <= d[0, 1] + d[1, 2] + 1e-9 * (1 + d[0, 2])


@settings(max_examples=60, deadline=None)
@given(
    X=hnp.arrays(np.float32, st.tuples(st.integers(0, 40), st.just(9)),
                 elements=st.sampled_from([0.0, 1.0, 2.0, 0.5, 7.0, float(np.float32(1e-3)), 100.0])),  # float32-exact
    Q=hnp.arrays(np.float32, st.tuples(st.integers(0, 5), st.just(9)), elements=st.floats(0, 10, width=32)),
    k=st.integers(1, 50),
    leaf=st.integers(1, 8),
    block=st.integers(1, 9),
)
def test_property_exact_with_ties(X, Q, k, leaf, block):
    index = VFHIndex(X, np.arange(X.shape[0]), block_size=block, leaf_size=leaf)
    _assert_exact(index, X, np.concatenate([Q, X[:3]]), k)


def test_exact_on_20k_clustered():
    # Speed against brute force is measured by scripts/bench_perception.py, not asserted here.
    rng = np.random.default_rng(5)
    X = _clustered(rng, 20000, clusters=200)
    Q = _clustered(rng, 10, clusters=200)
    index = VFHIndex(X, np.arange(X.shape[0]))
    rows, dist = index.query_rows(Q, 6)
    ref, ref_dist = brute_force_query(X, Q, 6)
    np.testing.assert_array_equal(rows, ref)
    np.testing.assert_array_equal(dist, ref_dist)
