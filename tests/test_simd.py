"""The vectorised gather-sum equals the scalar loop bit for bit."""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest
from numba.core.errors import TypingError

from perception.segmentation.simd import row_sums10


@nb.njit(cache=False)
def _vector(rows, idx, k0, k1, init):
    return row_sums10(rows, idx, k0, k1, init)


@nb.njit(cache=False)
def _scalar(rows, idx, k0, k1, init):
    acc = np.array(init)
    for j in range(k0, k1):
        for c in range(10):
            acc[c] += rows[idx[j], c]
    return acc


@pytest.mark.parametrize("seed", range(4))
def test_row_sums_equal_the_scalar_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # magnitudes over many orders, so that a different summation order would show in the low bits
    rows = rng.standard_normal((500, 10)) * 10.0 ** rng.integers(-8, 9, (500, 10))
    rows[rng.integers(0, 500, 5), rng.integers(0, 10, 5)] = np.nan
    idx = rng.integers(0, 500, 4000).astype(np.uint32)
    init = tuple(float(x) for x in rng.standard_normal(10))
    for k0, k1 in ((0, 0), (7, 8), (3, 40), (100, 3999), (np.uint64(5), np.uint64(61))):
        got = np.array(_vector(rows, idx, k0, k1, init))
        want = _scalar(rows, idx, int(k0), int(k1), init)
        assert np.array_equal(got, want, equal_nan=True)  # exact equality of every non-NaN value
    assert np.array(_vector(rows, idx, 9, 9, init)).tolist() == list(init)  # an empty range gives init


def test_row_sums_reject_signed_indices_and_other_rows() -> None:
    init = (0.0,) * 10
    with pytest.raises(TypingError):
        _vector(np.zeros((3, 10)), np.zeros(2, np.int32), 0, 2, init)
    with pytest.raises(TypingError):
        _vector(np.zeros((3, 10), np.float32), np.zeros(2, np.uint32), 0, 2, init)
    with pytest.raises(TypingError):
        _vector(np.zeros((10, 3)).T, np.zeros(2, np.uint32), 0, 2, init)  # not C-contiguous
