"""How the detector computes, chosen by its caller: `Workspace`. The results are the same either way.

- `native`: use the compiled kernels (`detector._native`, built from the C files beside the
  Python they speed up) where they were built, else the numpy code they replace. Both give the
  same results bit for bit; the tests run both and compare.
- `keep_buffers`: keep the image-sized scratch arrays of the `strands` cues for the next image of
  the same size. Each image computes only the tiles near its crossings; allocated afresh per image
  the arrays come from the heap, where the pages any earlier image touched are still resident, so
  over a long run a process's peak memory creeps up toward their whole size (22 MB at 1280x720).
  Kept, they are touched in full once, with the first image of a size. A batch that runs many
  images in one process (the command line) wants it; a single call does not.

    ws = Workspace(keep_buffers=True)
    for image in images:
        detector.detect(image, params, workspace=ws)

A workspace is used by one thread at a time (give each thread its own). Arrays are lent, not
shared: while their owner lives, another asks and gets new ones; they go back when it is
collected. At most two image sizes are kept.
"""

from __future__ import annotations

import os
import threading
import weakref

import numpy as np


def _load():
    """The compiled module, or None: not built (no C compiler at install time; the build is
    optional), or older than its sources (`stale`: a rebuild failed; reinstall to see why)."""
    try:
        from detector import _native
    except ImportError:
        return None, False
    here = os.path.dirname(__file__)
    sources = [
        os.path.join(root, name) for root, _, names in os.walk(here) for name in names if name.endswith((".c", ".h"))
    ]
    built = os.path.getmtime(_native.__file__)
    if any(os.path.getmtime(s) > built for s in sources):
        return None, True  # a failed rebuild leaves the old module in place: not used
    return _native, False


COMPILED, STALE = _load()
_SIZES = 2


class Workspace:
    """See the module's docstring. `lib` is the compiled module this workspace calls, or None."""

    def __init__(self, native: bool = True, keep_buffers: bool = False):
        self.native = bool(native)
        self.keep_buffers = bool(keep_buffers)
        self.lib = COMPILED if self.native else None
        self._pool: dict = {}
        self._models = threading.local()  # a model's state is per thread (one OpenCV net runs one input at a time)

    def __repr__(self) -> str:
        return f"Workspace(native={self.native}, keep_buffers={self.keep_buffers})"

    def lend(self, owner, shapes: dict[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
        """float32 arrays of `shapes` (uninitialised) for `owner`; with `keep_buffers` they go
        back to this workspace when `owner` is collected."""
        if not self.keep_buffers:
            return {name: np.empty(shape, np.float32) for name, shape in shapes.items()}
        key = tuple(sorted(shapes.items()))
        arrays = self._pool.pop(key, None)
        if arrays is None:
            arrays = {name: np.empty(shape, np.float32) for name, shape in shapes.items()}
            for a in arrays.values():
                a.fill(0.0)  # every page touched now, once: no creep later
        weakref.finalize(owner, _give_back, self._pool, key, arrays)
        return arrays

    def model(self, path: str, load):
        """The model `load(path)` returns, loaded once per workspace and thread."""
        models = self._models.__dict__
        if path not in models:
            models[path] = load(path)
        return models[path]


def _give_back(pool: dict, key, arrays) -> None:
    pool.pop(key, None)
    pool[key] = arrays  # the most recent last
    while len(pool) > _SIZES:
        pool.pop(next(iter(pool)))


DEFAULT = Workspace()  # the compiled kernels where built, nothing kept: what a caller gets by default
