"""Parmar's method (`--method paper`), Sections III to VI of the paper.

The stages, one module each: `detector.common` (colour filter, blur, compass masks, Otsu), then
`window` (V.A), `contour` and `patches` (V.B), `fit`, `intersect` and `decide` (VI: the
definitions, one curve and one window at a time), `batch_fit` and `batch_decide` (VI: the same
arithmetic for all windows at once, the fast path `method` runs), `merge` (best of the passes).
"""

from detector.paper.method import NAME, decide_windows, detect

__all__ = ["NAME", "detect", "decide_windows"]
