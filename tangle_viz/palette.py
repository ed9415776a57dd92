"""The colours every picture and recording uses, as RGB (rerun's order; `bgr()` for OpenCV)."""

from __future__ import annotations

CROSSHAIR = (255, 230, 0)  # yellow, as in the paper's Fig. 11
OVER = (0, 230, 120)  # strand on top: bold green
UNDER = (255, 80, 200)  # strand below: thin magenta
TRUTH = (0, 180, 255)  # ground truth in review recordings and pictures
MISSED = (255, 60, 60)  # review: a true crossing no tangle matched
FALSE = (255, 160, 0)  # review: a tangle matching no true crossing
WRONG_TOP = (190, 110, 255)  # review: matched, wrong strand on top
WARNING = (255, 200, 60)  # warnings written on a picture


def bgr(rgb) -> tuple[int, int, int]:
    """An RGB colour in OpenCV's channel order."""
    return tuple(int(v) for v in rgb[::-1])
