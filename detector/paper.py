"""The `paper` method: Parmar's pipeline, Sections III to VI, end to end."""

from __future__ import annotations

import numpy as np

from .compass import DIRECTIONS, MASKS, edge_maps
from .convert import as_bgr8
from .decide import decide
from .merge import Vote, merge
from .otsu import threshold
from .patches import components, window_patches
from .preprocess import prepare
from .result import Result
from .window import window_boxes

NAME = "paper"


def detect(image, params, trace=None, mask=None) -> Result:
    img = as_bgr8(image, params.max_megapixels)
    h, w = img.shape[:2]
    if trace is not None:
        trace("input", image=img)
    prep = prepare(img, params, mask, trace)
    warnings = []
    coverage = float(prep.mask.mean())
    if coverage > 0.5 and (params.colors or mask is not None):
        warnings.append(f"the wire filter passed {coverage:.0%} of the image")
    boxes = window_boxes(w, h, params.window_width, params.window_height, params.window_stride)
    maps = edge_maps(prep.blurred)
    votes = []
    for pi, direction in enumerate(DIRECTIONS):
        t, binary = threshold(maps[direction])
        if trace is not None:
            trace("pass_begin", pass_index=pi, direction=direction, mask=MASKS[direction])
            trace("edges", pass_index=pi, direction=direction, edge_map=maps[direction], threshold=float(t),
                  binary=binary)
        # a summed-area table tells cheaply which windows hold too few edge pixels for two patches
        sat = np.pad(binary, ((1, 0), (1, 0))).cumsum(0, dtype=np.int32).cumsum(1, dtype=np.int32)
        for wi, box in enumerate(boxes):
            x0, y0, x1, y1 = box
            edge_px = sat[y1, x1] - sat[y0, x1] - sat[y1, x0] + sat[y0, x0]
            if edge_px < 2 * params.min_patch_pixels:
                if trace is not None:
                    trace("window", pass_index=pi, direction=direction, window_index=wi, box=box, n_patches=0)
                continue
            if trace is None:
                _, comps = components(binary[y0:y1, x0:x1], params.min_patch_pixels)
                if len(comps) < 2:  # the same test window_patches' result gets below
                    continue
            patches = window_patches(binary, box, params)
            if trace is not None:
                trace("window", pass_index=pi, direction=direction, window_index=wi, box=box,
                      n_patches=len(patches))
                if patches:
                    trace("patches", pass_index=pi, window_index=wi, patches=patches)
            if not 2 <= len(patches) <= params.max_patches_per_window:
                continue
            dec = decide(patches, box, params, (w, h))
            if dec is None:
                continue
            if trace is not None:
                trace("crossing", pass_index=pi, window_index=wi, decision=dec)
            if dec.confidence >= params.min_confidence:
                votes.append(Vote(dec.x, dec.y, dec.confidence, dec.over_angle_deg, dec.under_angle_deg,
                                  direction, wi))
    tangles = merge(votes, params.merge_radius_px, params.min_passes, DIRECTIONS)
    if trace is not None:
        trace("tangles", tangles=tangles)
    return Result(w, h, NAME, tangles, tuple(warnings))
