"""Process-wide memory setting for the processes tangle-viz runs the detector in.

glibc's malloc gives freed memory at the top of its heap back to the system once more than a
few MB are free there; the detector allocates and frees several MB of image-sized arrays per
image, so every image then faults those pages in again, fresh (about 1,500 page faults per
640x480 image with `strands`: 2-3 ms of a 25 ms run, measured with getrusage). Keeping
`HEADROOM_MB` mapped above the top (mallopt M_TOP_PAD) stops that. It changes the whole
process, so the command line sets it for its own processes (and its workers); the `detector`
library leaves a caller's process as it is. TANGLE_VIZ_KEEP_FREED_MEMORY=0 turns it off.

With it, the detector also keeps its cues' image-sized arrays for the next image of the same
size (`workspace()`: a `detector.Workspace(keep_buffers=True)` for this process), so that a
process's peak memory is reached with its first image of a size instead of creeping up over the
run. TANGLE_VIZ_NO_NATIVE=1 makes that workspace run the numpy code instead of the compiled
kernels (the bench compares the two).
"""

from __future__ import annotations

import ctypes
import os
import sys

HEADROOM_MB = 64
_M_TOP_PAD = -2  # glibc's malloc.h
_applied = False


def keep_freed_memory(headroom_mb: int = HEADROOM_MB) -> bool:
    """Keep `headroom_mb` of freed memory mapped at the heap's top; True if it is in effect.
    Does nothing off glibc (no mallopt) or when switched off."""
    global _applied
    if _applied:
        return True
    if os.environ.get("TANGLE_VIZ_KEEP_FREED_MEMORY", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt  # this process's C library
    except (OSError, AttributeError):  # not glibc
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    _applied = bool(mallopt(_M_TOP_PAD, headroom_mb << 20))
    return _applied


def in_effect() -> bool:
    return _applied


_workspace = None


def workspace():
    """The `detector.Workspace` this process's detector calls use: the compiled kernels unless
    TANGLE_VIZ_NO_NATIVE=1, and the cues' arrays kept between images where freed memory is kept
    (`keep_freed_memory`; TANGLE_VIZ_KEEP_BUFFERS=0 turns just this off)."""
    global _workspace
    if _workspace is None:
        from detector import Workspace

        native = os.environ.get("TANGLE_VIZ_NO_NATIVE", "") in ("", "0")
        keep = _applied and os.environ.get("TANGLE_VIZ_KEEP_BUFFERS", "1") != "0"
        _workspace = Workspace(native=native, keep_buffers=keep)
    return _workspace
