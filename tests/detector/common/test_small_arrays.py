"""detector.common.small_arrays: numpy's values, bit for bit, and their types."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from detector.common.small_arrays import linspace, median


def _same(a, b) -> bool:
    return (
        type(a) is type(b)
        and np.asarray(a).dtype == np.asarray(b).dtype
        and np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    )


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_matches_numpy_bit_for_bit(dtype):
    rng = np.random.default_rng(3)
    for i in range(3000):
        n = int(rng.integers(1, 50))
        x = (rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-3, 4)).astype(dtype)
        if i % 4 == 0:
            x = np.round(x)  # ties
        if i % 9 == 0:
            x[rng.integers(n), rng.integers(3)] = np.nan
        for axis in (None, 0):
            assert _same(median(x, axis=axis), np.median(x, axis=axis)), (i, axis)
        assert _same(median(x[:, 0]), np.median(x[:, 0]))  # 1-D, and a strided view


def test_integers_and_empty_arrays_are_numpys():
    x = np.array([1, 2, 3, 4], np.int64)
    assert _same(median(x), np.median(x)) and median(x) == 2.5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert np.isnan(median(np.zeros(0)))


def test_other_axes_are_refused():
    with pytest.raises(ValueError):
        median(np.zeros((3, 3)), axis=1)


def test_linspace_matches_numpy_bit_for_bit():
    rng = np.random.default_rng(4)
    for i in range(5000):
        start, stop = (float(v) for v in rng.normal(0, 10.0 ** rng.integers(-2, 4), 2))
        if i % 10 == 0:
            stop = -start
        if i % 97 == 0:
            stop = start  # a zero step: numpy's own
        num = int(rng.integers(0, 60))
        want, got = np.linspace(start, stop, num), linspace(start, stop, num)
        assert got.dtype == want.dtype and np.array_equal(got.view(np.uint64), want.view(np.uint64)), (start, stop, num)
    assert np.array_equal(linspace(5e-324, 1e-323, 3), np.linspace(5e-324, 1e-323, 3))  # denormal steps
