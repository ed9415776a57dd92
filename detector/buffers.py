"""Image-sized scratch arrays kept for the next image of the same size (opt-in).

The `strands` cues sample image-sized float32 arrays of which each image computes only the
tiles near its crossings (`strands_cues.Images`). Allocated afresh per image they come from
the heap, where the pages any earlier image touched are still resident: over a run a process's
peak memory creeps up toward the arrays' whole size (22 MB at 1280x720) as crossings fall in
new places, one image at a time. Kept instead (`TANGLE_VIZ_KEEP_BUFFERS=1`, which the command
line sets for its processes, `tangle_viz.memory`), they are touched in full once, with the first
image of a size, and the peak is reached there. A caller's own process is left alone: without
the variable every call allocates, as before.

Arrays are lent, not shared: while their owner lives, another asks and gets new ones; they go
back when it is collected. At most `_SIZES` image sizes are kept per thread.
"""

from __future__ import annotations

import os
import threading
import weakref

import numpy as np

_SIZES = 2
_kept = threading.local()


def lend(owner, shapes: dict[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
    """float32 arrays of `shapes` (uninitialised) for `owner`; kept ones go back to the pool
    when `owner` is collected."""
    if os.environ.get("TANGLE_VIZ_KEEP_BUFFERS", "") != "1":
        return {name: np.empty(shape, np.float32) for name, shape in shapes.items()}
    pool = getattr(_kept, "pool", None)
    if pool is None:
        pool = _kept.pool = {}
    key = tuple(sorted(shapes.items()))
    arrays = pool.pop(key, None)
    if arrays is None:
        arrays = {name: np.empty(shape, np.float32) for name, shape in shapes.items()}
        for a in arrays.values():
            a.fill(0.0)  # every page touched now, once: no creep later
    weakref.finalize(owner, _give_back, pool, key, arrays)
    return arrays


def _give_back(pool: dict, key, arrays) -> None:
    pool.pop(key, None)
    pool[key] = arrays  # the most recent last
    while len(pool) > _SIZES:
        pool.pop(next(iter(pool)))
