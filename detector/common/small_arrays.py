"""numpy's answers for small arrays, bit for bit, without its per-call overhead.

The `strands` method's cues and junctions take dozens of medians and sample ramps of a few
dozen values per crossing, where np.median (about 20 us a call: checks and a partition) and
np.linspace (about 7 us) cost far more than their arithmetic.

- `median`: sorting and taking the middle gives np.median's number (for an even count, the
  two middle values' mean in the array's own precision, as np.median computes it); arrays
  with a NaN, integer arrays and empty ones are left to np.median (its NaN, its float result,
  its warning).
- `linspace`: np.linspace's own formula, start + i * ((stop - start) / (num - 1)) with the
  last value stop, in float64; a zero step (np.linspace then divides first) is left to it.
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


def linspace(start: float, stop: float, num: int) -> np.ndarray:
    """np.linspace(start, stop, num) of two real numbers (float64)."""
    if num < 2:
        return np.linspace(start, stop, num)
    step = (float(stop) - float(start)) / (num - 1)
    if step == 0:
        return np.linspace(start, stop, num)
    y = np.arange(num, dtype=np.float64)
    y *= step
    y += start
    y[-1] = stop
    return y
