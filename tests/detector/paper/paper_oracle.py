"""The `paper` method done the straightforward way: Sections III to VI window by window.

Every window is cropped, labelled, each patch traced with the paper's own contour algorithm
(`contour.trace_boundary`, Fig. 7), fitted (`fit.make_patch`), decided (`decide.decide`) and
the decisions merged, with no shortcut of any kind: no window is skipped before it is
labelled and no result is shared between windows or passes. It is slow on purpose. It is the
yardstick for the fast implementation in `detector.paper.method`: the two must find the same
tangles (tests/detector/paper/test_fast_matches_reference.py), and `tangle-viz bench` times both.

It is not registered in `detector.METHODS`; call `paper_oracle.detect` directly.
"""

from __future__ import annotations

import cv2
import numpy as np

from detector.common.compass import DIRECTIONS, MASKS, edge_map
from detector.common.contour import trace_boundary
from detector.common.convert import as_bgr8
from detector.common.otsu import threshold
from detector.common.preprocess import prepare
from detector.paper.decide import decide
from detector.paper.fit import make_patch
from detector.paper.merge import Vote, merge
from detector.paper.method import coverage_warnings, filled_warnings
from detector.paper.patches import border_fraction
from detector.paper.window import window_boxes
from detector.result import Result

NAME = "paper"  # the method it implements; only the implementation differs


def detect(image, params, trace=None, mask=None) -> Result:
    """Same arguments, events and result as `detector.paper.method.detect`."""
    img = as_bgr8(image, params.max_megapixels)
    h, w = img.shape[:2]
    if trace is not None:
        trace("input", image=img)
    prep = prepare(img, params, mask, trace)
    boxes = window_boxes(w, h, params.window_width, params.window_height, params.window_stride)
    filled = np.array([window_filled(prep.mask, box, params, mask) for box in boxes], bool)
    warnings = coverage_warnings(prep.mask, params, mask) + filled_warnings(filled)
    votes = []
    for pi, direction in enumerate(DIRECTIONS):
        edges = edge_map(prep.blurred, direction)  # one mask at a time (Section IV)
        t, binary = threshold(edges)
        if trace is not None:
            trace("pass_begin", pass_index=pi, direction=direction, mask=MASKS[direction])
            trace("edges", pass_index=pi, direction=direction, edge_map=edges, threshold=float(t), binary=binary)
        for wi, box in enumerate(boxes):
            patches = patches_in_window(binary, box, params)
            if trace is not None:
                trace("window", pass_index=pi, direction=direction, window_index=wi, box=box, n_patches=len(patches))
                if patches:
                    trace("patches", pass_index=pi, window_index=wi, patches=patches)
            if not 2 <= len(patches) <= params.max_patches_per_window or filled[wi]:
                continue
            dec = decide(patches, box, params, (w, h))
            if dec is None:
                continue
            if trace is not None:
                trace("crossing", pass_index=pi, window_index=wi, decision=dec)
            if dec.confidence >= params.min_confidence:
                votes.append(Vote(dec.x, dec.y, dec.confidence, dec.over_angle_deg, dec.under_angle_deg, direction, wi))
    tangles = merge(votes, params.merge_radius_px, params.min_passes, DIRECTIONS)
    if trace is not None:
        trace("tangles", tangles=tangles)
    return Result(w, h, NAME, tangles, warnings)


def window_filled(wire_mask: np.ndarray, box, params, mask=None) -> bool:
    """Whether the wire filter (colours or a mask) passed more than `max_window_wire_fraction`
    of the window: it then shows no wire against a background, and is not decided."""
    if not (params.colors or mask is not None):
        return False
    x0, y0, x1, y1 = box
    return int(wire_mask[y0:y1, x0:x1].sum()) > params.max_window_wire_fraction * ((x1 - x0) * (y1 - y0))


def patches_in_window(binary: np.ndarray, box, params) -> list:
    """Section V: the patches the window `box` captures, in the order the paper's raster
    search meets them (by their first pixel), each traced, filtered and fitted."""
    x0, y0, x1, y1 = box
    crop = np.ascontiguousarray(binary[y0:y1, x0:x1])
    n, labels = cv2.connectedComponents(crop.view(np.uint8), connectivity=8)
    # the first pixel of every label in raster order, which is where the paper's search meets it
    labels_seen, firsts = np.unique(labels.ravel(), return_index=True)
    out = []
    for label, first in sorted(zip(labels_seen.tolist(), firsts.tolist()), key=lambda lf: lf[1]):
        if label == 0:
            continue  # background
        component = labels == label
        pixels = int(component.sum())
        if pixels < params.min_patch_pixels:
            continue
        start = (first % crop.shape[1], first // crop.shape[1])
        contour = trace_boundary(component, start) + (x0, y0)
        if border_fraction(contour, box) > params.max_border_fraction:
            continue
        out.append(make_patch(contour, pixels, params))
    return out
