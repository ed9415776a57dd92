"""The median of a small float array: np.median's value, bit for bit, without its overhead.

np.median spends about 20 us a call on checks and a partition: the `strands` method takes
dozens of medians of a few dozen samples per crossing. Sorting and taking the middle gives
the same number (for an even count, the two middle values' mean in the array's own
precision, as np.median computes it); arrays with a NaN, integer arrays and empty ones are
left to np.median (its NaN, its float result, its warning).
"""

from __future__ import annotations

import numpy as np


def median(values: np.ndarray, axis: int | None = None):
    """np.median(values, axis) of a float array, for axis None (all values) or 0."""
    if axis not in (None, 0):
        raise ValueError("axis must be None or 0")
    a = np.asarray(values)
    if axis is None:
        a = a.ravel()
    n = len(a) if a.ndim else 0
    if a.dtype.kind != "f" or n == 0:
        return np.median(a, axis=axis)
    s = np.sort(a, axis=0)
    last = s[-1]
    if (last != last).any():  # NaN: a sort puts it last
        return np.median(a, axis=axis)
    hi = s[n // 2]
    return hi if n % 2 else (s[n // 2 - 1] + hi) / 2
