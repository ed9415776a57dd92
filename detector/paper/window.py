"""Section V.A: the sliding window, moved over the image in raster-scan order."""

from __future__ import annotations

import math


def starts(size: int, win: int, stride: int) -> list[int]:
    if size <= win:
        return [0]
    starts = list(range(0, size - win + 1, stride))
    if starts[-1] != size - win:  # the last window touches the border
        starts.append(size - win)
    return starts


def window_boxes(width: int, height: int, win_w: int, win_h: int, stride: int) -> list[tuple[int, int, int, int]]:
    """Window boxes (x0, y0, x1, y1), left to right along each scan row, rows top to bottom.

    Windows overlap when `stride` is smaller than the window; a window never leaves the
    image (the last one of a row or column is moved back to the border, and an image smaller
    than the window gets one window clipped to it).
    """
    return [
        (x, y, min(x + win_w, width), min(y + win_h, height))
        for y in starts(height, win_h, stride)
        for x in starts(width, win_w, stride)
    ]


def diagonal(box) -> float:
    """d_w, the length of the window's diagonal (Section V.A)."""
    x0, y0, x1, y1 = box
    return math.hypot(x1 - x0, y1 - y0)
