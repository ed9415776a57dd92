"""One tangle per crossing.

Overlapping windows and the eight passes see the same crossing many times, and each pass
sees other boundaries of the two tubes, so their intersections lie around the true crossing
(at the corners of the rhombus the four boundaries make). Decisions are grouped by single
linkage: two decisions closer than `merge_radius_px` belong to the same tangle, and so does
everything linked to them through such neighbours. A tangle's position is the
confidence-weighted mean of its decisions' intersections; its over/under decision, angles,
pass and confidence are those of its most confident decision (ties: the earliest in raster
order). Groups seen by fewer than `min_passes` of the eight passes are dropped: a real
crossing shows in several passes, a chance meeting of two edge fragments rarely does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .result import Tangle


@dataclass(frozen=True)
class Vote:
    x: float
    y: float
    confidence: float
    over_angle_deg: float
    under_angle_deg: float
    pass_name: str
    window: int


def _groups(xy: np.ndarray, radius: float) -> list[list[int]]:
    parent = list(range(len(xy)))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if len(xy):
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        for i, j in zip(*np.nonzero(np.triu(d <= radius, 1))):
            parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in range(len(xy)):
        groups.setdefault(root(i), []).append(i)
    return list(groups.values())


def merge(votes: list[Vote], radius: float, min_passes: int = 1, order=()) -> tuple[Tangle, ...]:
    """Merge window decisions (in raster order) into tangles, sorted top to bottom."""
    rank = {d: i for i, d in enumerate(order)}
    xy = np.array([(v.x, v.y) for v in votes], float).reshape(-1, 2)
    out = []
    for g in _groups(xy, radius):
        members = [votes[i] for i in g]
        passes = tuple(sorted({v.pass_name for v in members}, key=lambda d: rank.get(d, 0)))
        if len(passes) < min_passes:
            continue
        w = np.array([max(v.confidence, 1e-6) for v in members])
        x, y = (xy[g] * w[:, None]).sum(0) / w.sum()
        b = members[int(np.argmax([v.confidence for v in members]))]
        out.append(Tangle(float(x), float(y), b.confidence, b.over_angle_deg, b.under_angle_deg, b.pass_name,
                          b.window, passes, len(members)))
    out.sort(key=lambda t: (t.y, t.x))
    return tuple(out)
