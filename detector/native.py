"""The C versions of a few pixel loops (`detector/_native.c`) and of Section VI's fits and
decisions (`detector/_native_curves.c`), one module, used when it was built.

`lib` is the compiled module, or None: not built (no C compiler at install time; the build is
optional), older than its source (`stale`: a rebuild failed; reinstall to see why) or switched
off with the environment variable TANGLE_VIZ_NO_NATIVE=1. Each caller
keeps its numpy/OpenCV code, which gives the same results bit for bit and runs when `lib` is
None; the tests run both and compare. What is in C, and why:

- `strands_skeleton.zhang_suen` and `remove_staircases`: pixel-by-pixel loops, a few dozen
  numpy calls per subiteration in Python;
- `otsu.thresholded_edge_maps`: the four compass correlations, the eight maps' histograms and
  their thresholding in two passes over the image row by row, instead of eight maps and eight
  binaries of the image's size streamed through memory one step at a time;
- `patches.component_bound`: the rows of the eight summed-area tables of 2x2 quad codes that
  the windows' corners read, in one pass per edge image skipping its empty quads eight at a
  time, instead of five whole-image OpenCV steps per image;
- `strands_mask.foreground_score`: each distinct colour converted to Lab once (a photo has a
  few thousand in 300,000 pixels) and the colour distance in one pass instead of a dozen; the
  background estimate's quarter-size image (`quarter`: OpenCV's INTER_AREA resize goes
  through a table of offsets per pixel, 0.4 ms on a 640x480 image, this 0.09 ms);
- `batch_fit._fit_many` and `batch_decide.decide_batch`: a patch's fit and a window's decision
  cost about as much as their arithmetic, where numpy spends microseconds per call on arrays
  of a few dozen values (the `paper` method's windows, the `strands` Parmar cue's sixteen).
  Same arithmetic in the same order, numpy's pairwise sums included; the rare patches whose
  fit numpy's rank analysis decides, and batches where np.linspace would change its formula,
  are handed back to numpy.
"""

from __future__ import annotations

import os

lib = None
stale = False  # built from an older _native.c than the one beside it (an editable install)
if os.environ.get("TANGLE_VIZ_NO_NATIVE", "") in ("", "0"):
    try:
        from detector import _native as lib
    except ImportError:  # not built: the numpy code runs
        lib = None
    if lib is not None:
        # the build is optional, so a failed rebuild leaves the old module in place: use it
        # only if it is newer than its source
        here = os.path.dirname(__file__)
        sources = [os.path.join(here, name) for name in ("_native.c", "_native_curves.c", "_native.h")]
        if any(os.path.exists(s) and os.path.getmtime(s) > os.path.getmtime(lib.__file__) for s in sources):
            lib, stale = None, True
