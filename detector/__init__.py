"""tangle-viz's detector: two methods, pure functions on numpy arrays.

    from detector import detect, Params
    result = detect(bgr_image, Params(colors=("red",)))

It never imports rerun; pass `trace=` (see `detector.trace`) to see every intermediate result.
"""

from __future__ import annotations

from dataclasses import replace

from detector import paper, strands
from detector.params import Params
from detector.result import Result, Tangle
from detector.strands.tracing import for_tangles
from detector.workspace import Workspace

METHODS = {paper.NAME: paper.detect, strands.NAME: strands.detect}
DEFAULT_METHOD = strands.NAME  # beats `paper` on every data set we have (README: Results)


def detect(
    image,
    params: Params | None = None,
    trace=None,
    *,
    method: str | None = None,
    mask=None,
    workspace: Workspace | None = None,
) -> Result:
    """Find the tangles in `image` (BGR uint8; grayscale, BGRA and 16-bit are converted).

    `mask` (HxW, non-zero = wire) replaces the colour filter. `workspace` chooses how to compute
    (compiled kernels or numpy, scratch arrays kept between images): see `detector.workspace`.
    Raises ValueError on bad input.
    """
    name = method or DEFAULT_METHOD
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}: choose from {', '.join(METHODS)}")
    params = params or Params()
    result = METHODS[name](image, params, trace=trace, mask=mask, workspace=workspace)
    if name == paper.NAME:  # the strands' tracing, with the paper's tangles attached to it
        # untraced: the paper's recording ends with its tangles, and does not draw the strands
        tangles, traced, groups = for_tangles(image, params, result.tangles, mask, workspace)
        result = replace(result, tangles=tangles, strands=traced, groups=groups)
    return result


__all__ = ["detect", "Params", "Result", "Tangle", "Workspace", "METHODS", "DEFAULT_METHOD"]
