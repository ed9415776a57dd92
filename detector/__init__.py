"""tangle-viz's detector: two methods, pure functions on numpy arrays.

    from detector import detect, Params
    result = detect(bgr_image, Params(colors="red"))       # as cv2.imread gives it: BGR
    result = detect(rgb_image, channel_order="rgb")         # PIL, imageio, matplotlib: RGB

It never imports rerun; pass `trace=` (see `detector.trace`) to see every intermediate result.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from detector import paper, strands
from detector.params import Params
from detector.result import Result, Tangle
from detector.strands.tracing import for_tangles
from detector.workspace import Workspace

METHODS = {paper.NAME: paper.detect, strands.NAME: strands.detect}
DEFAULT_METHOD = strands.NAME  # beats `paper` on every data set we have (README: Results)
CHANNEL_ORDERS = ("bgr", "rgb")


def detect(
    image,
    params: Params | None = None,
    trace=None,
    *,
    method: str | None = None,
    mask=None,
    workspace: Workspace | None = None,
    channel_order: str = "bgr",
) -> Result:
    """Find the tangles in `image`.

    `image` is BGR (OpenCV's order, what `cv2.imread` returns) unless `channel_order="rgb"`
    says it is RGB (PIL, imageio, matplotlib); BGRA / RGBA, grayscale and 16-bit are converted.
    The colours of `Params.colors` are matched in the right order either way; a wrong order
    swaps red and blue. `mask` (HxW, non-zero = wire) replaces the colour filter. `workspace`
    chooses how to compute (compiled kernels or numpy, scratch arrays kept between images): see
    `detector.workspace`. The result carries the parameters used and the time taken.
    Raises ValueError on bad input.
    """
    name = method or DEFAULT_METHOD
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}: choose from {', '.join(METHODS)}")
    order = channel_order.lower() if isinstance(channel_order, str) else channel_order
    if order not in CHANNEL_ORDERS:
        raise ValueError(f"channel_order must be 'bgr' or 'rgb', got {channel_order!r}")
    if order == "rgb" and isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] in (3, 4):
        image = np.ascontiguousarray(image[..., [2, 1, 0, 3][: image.shape[2]]])  # RGB(A) -> BGR(A)
    params = params if params is not None else Params()
    if not isinstance(params, Params):
        raise ValueError(f"params must be a detector.Params, got {type(params).__name__}")
    t0 = time.perf_counter()
    result = METHODS[name](image, params, trace=trace, mask=mask, workspace=workspace)
    if name == paper.NAME:  # the strands' tracing, with the paper's tangles attached to it
        # untraced: the paper's recording ends with its tangles, and does not draw the strands
        tangles, traced, groups = for_tangles(image, params, result.tangles, mask, workspace)
        result = dataclasses.replace(result, tangles=tangles, strands=traced, groups=groups)
    elapsed = (time.perf_counter() - t0) * 1000
    return dataclasses.replace(result, params=params, elapsed_ms=elapsed)


__all__ = ["detect", "Params", "Result", "Tangle", "Workspace", "METHODS", "DEFAULT_METHOD", "CHANNEL_ORDERS"]
