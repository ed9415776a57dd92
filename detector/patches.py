"""Section V: the edge patches a window captures, each with its traced contour."""

from __future__ import annotations

import cv2
import numpy as np

from .contour import find_contours
from .fit import Patch, make_patch


def components(binary_crop: np.ndarray, min_pixels: int):
    """8-connected components of a window's binary edges with at least `min_pixels` pixels:
    (labels, [(label, area, (x, y, w, h)), ...]) in raster order of their first pixel."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary_crop.view(np.uint8), connectivity=8)
    keep = [(l, int(stats[l, 4]), tuple(int(v) for v in stats[l, :4])) for l in range(1, n)
            if stats[l, 4] >= min_pixels]
    return labels, keep


def window_patches(binary: np.ndarray, box, params) -> list[Patch]:
    """The patches captured in `box` of the pass's binary image, with contours in image px."""
    x0, y0, x1, y1 = box
    crop = binary[y0:y1, x0:x1]
    labels, comps = components(crop, params.min_patch_pixels)
    out = []
    for label, area, (bx, by, bw, bh) in comps:
        comp = labels[by:by + bh, bx:bx + bw] == label
        contour = find_contours(comp) + (x0 + bx, y0 + by)
        if border_fraction(contour, box) > params.max_border_fraction:
            continue
        out.append(make_patch(contour, area, params))
    return out


def border_fraction(contour: np.ndarray, box) -> float:
    """Share of the contour's points lying on the window's border.

    A patch that is mostly border is a sliver the window cut off an edge outside it: its
    mid-points follow the window's side, not the strand."""
    x0, y0, x1, y1 = box
    on = (contour[:, 0] == x0) | (contour[:, 0] == x1 - 1) | (contour[:, 1] == y0) | (contour[:, 1] == y1 - 1)
    return float(on.mean())
