"""Section VI: which strand passes over the other, and how confident that is.

In one window: every pair of fitted patches is intersected; pairs meeting at less than
`min_crossing_angle_deg` are one strand seen twice, not a crossing. The intersection nearest
the window centre is the tangle. d_j is the distance from patch j's mean of mid-points to it;
among the patches whose curve passes through the tangle (within `on_curve_tolerance_px`),
the one with the least d_j is the strand on top (the lower strand's edges stop short of the
crossing, the upper one's run through it). Confidence = (d_w - d_j) / d_w.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from detector.paper.fit import Patch
from detector.paper.intersect import angle_at, crossing_angle, dist, distance_to_curve, expand, intersect
from detector.paper.window import diagonal


@dataclass(frozen=True)
class Decision:
    x: float
    y: float
    over: int  # index of the patch on top
    under: int  # index of the patch below
    distances: tuple[float, ...]  # d_j for every patch in the window (inf: not fitted)
    d_w: float
    confidence: float
    over_angle_deg: float
    under_angle_deg: float


def decide(patches: list[Patch], box, params, image_size) -> Decision | None:
    """The window's tangle and its over/under decision, or None when there is no crossing.

    `image_size` is (width, height): a crossing outside the image is not one."""
    fitted = [i for i, p in enumerate(patches) if p.curve is not None]
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    best = None
    for a in range(len(fitted)):
        for b in range(a + 1, len(fitted)):
            i, j = fitted[a], fitted[b]
            ci, cj = patches[i].curve, patches[j].curve
            for pt in intersect(ci, cj, box, params.intersection_margin):
                if not (0 <= pt[0] < image_size[0] and 0 <= pt[1] < image_size[1]):
                    continue
                if crossing_angle(angle_at(ci, pt), angle_at(cj, pt)) < params.min_crossing_angle_deg:
                    continue
                key = dist(pt, (cx, cy))
                if best is None or key < best[0]:
                    best = (key, pt)
    if best is None:
        return None
    pt = best[1]
    d = tuple(dist(p.mean, pt) if p.curve is not None else float("inf") for p in patches)
    region = expand(box, params.intersection_margin)
    through = [i for i in fitted if distance_to_curve(patches[i].curve, pt, region) <= params.on_curve_tolerance_px]
    if len(through) < 2:  # a small on-curve tolerance can leave no strand on top and below
        return None
    over = min(through, key=lambda i: (d[i], i))
    a_over = angle_at(patches[over].curve, pt)
    others = [i for i in through if i != over]
    under = max(others, key=lambda i: (crossing_angle(a_over, angle_at(patches[i].curve, pt)), -i))
    a_under = angle_at(patches[under].curve, pt)
    if crossing_angle(a_over, a_under) < params.min_crossing_angle_deg:
        return None
    d_w = diagonal(box)
    conf = float(np.clip((d_w - d[over]) / d_w, 0.0, 1.0))
    return Decision(pt[0], pt[1], over, under, d, d_w, conf, a_over, a_under)
