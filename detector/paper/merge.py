"""One tangle per crossing.

Overlapping windows and the eight passes see the same crossing many times, and each pass
sees other boundaries of the two tubes, so their intersections lie around the true crossing
(at the corners of the rhombus the four boundaries make). Decisions are grouped by single
linkage: two decisions closer than `merge_radius_px` belong to the same tangle, and so does
everything linked to them through such neighbours. A tangle's position is the
confidence-weighted mean of its decisions' intersections.

Which strand is on top: the paper keeps the single most confident decision. With
overlapping windows a crossing gets dozens of decisions, and a short patch whose mean happens
to fall on the intersection can win with the wrong answer. So the decisions vote, each with
its confidence, for one of the two readings (this direction on top of that one, or the
reverse); the reported pass, window, angles and confidence are those of the most confident
decision of the winning reading (ties: the earliest in raster order).

Groups seen by fewer than `min_passes` of the eight passes are dropped: a real crossing
shows in several passes, a chance meeting of two edge fragments rarely does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from detector.result import Tangle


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
    """Single-linkage groups (connected components of "closer than `radius`"), each sorted,
    ordered by their first member. Neighbours are looked up in a grid of radius-sized cells,
    so a cluttered image with thousands of decisions costs no n x n matrix."""
    n = len(xy)
    if n == 0:
        return []
    i, j = _close_pairs(xy, radius)
    label = np.arange(n)
    while len(i):  # every point takes the smallest label among its neighbours, until none changes
        low = np.minimum(label[i], label[j])
        new = label.copy()
        np.minimum.at(new, i, low)
        np.minimum.at(new, j, low)
        new = new[new]  # jump to the label's own label
        if np.array_equal(new, label):
            break
        label = new
    order = np.argsort(label, kind="stable")
    cuts = np.flatnonzero(np.diff(label[order])) + 1
    return [g.tolist() for g in np.split(order, cuts)]


def _close_pairs(xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """All pairs i < j with hypot(xy[i] - xy[j]) <= radius."""
    cell = np.floor(xy / (radius if radius > 0 else 1.0)).astype(np.int64)
    cell -= cell.min(axis=0)
    span = int(cell[:, 1].max()) + 3
    key = cell[:, 0] * span + cell[:, 1] + 1
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    ii, jj = [], []
    for dx in (-1, 0, 1):  # the 3 x 3 cells around each point's cell
        lo = np.searchsorted(sorted_key, key + dx * span - 1, "left")
        hi = np.searchsorted(sorted_key, key + dx * span + 1, "right")
        cnt = hi - lo
        a = np.repeat(np.arange(len(xy)), cnt)
        b = order[np.repeat(lo, cnt) + np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
        keep = a < b
        ii.append(a[keep])
        jj.append(b[keep])
    i, j = np.concatenate(ii), np.concatenate(jj)
    d = np.hypot(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1])
    close = d <= radius
    return i[close], j[close]


def _angle_diff(a: float, b: float) -> float:
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


# _APART[f][k]: bins k and f (5 degrees each) are at least 20 degrees apart; made once, not per crossing
_APART = np.array([[_angle_diff(5 * k, 5 * f) >= 20 for k in range(36)] for f in range(36)])


def _strand_directions(members: list[Vote]) -> tuple[float, float]:
    """The two strand directions of a crossing: the two strongest peaks of a confidence-
    weighted histogram of every decision's over and under angles (5-degree bins, smoothed)."""
    angles = np.array([a for v in members for a in (v.over_angle_deg, v.under_angle_deg)]) % 180.0
    weights = np.repeat([v.confidence for v in members], 2)
    hist = np.bincount((angles // 5).astype(int) % 36, weights=weights, minlength=36)
    smooth = hist + 0.5 * (np.roll(hist, 1) + np.roll(hist, -1))
    first = int(np.argmax(smooth))
    second = int(np.argmax(np.where(_APART[first], smooth, -1)))
    return 5 * first + 2.5, 5 * second + 2.5


def _winner(members: list[Vote]) -> Vote:
    """The most confident decision of the reading (which direction is on top) with the most
    confidence behind it."""
    a, b = _strand_directions(members)
    a_on_top = [_angle_diff(v.over_angle_deg, a) < _angle_diff(v.over_angle_deg, b) for v in members]
    support_a = sum(v.confidence for v, t in zip(members, a_on_top) if t)
    support_b = sum(v.confidence for v, t in zip(members, a_on_top) if not t)
    side = support_a >= support_b
    top, other = (a, b) if side else (b, a)
    chosen = [v for v, t in zip(members, a_on_top) if t == side]
    # prefer decisions whose under strand is the crossing's other direction, not a stray fragment
    tidy = [v for v in chosen if _angle_diff(v.under_angle_deg, other) < _angle_diff(v.under_angle_deg, top)]
    return max(tidy or chosen, key=lambda v: v.confidence)  # max keeps the first of equals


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
        b = _winner(members)
        out.append(
            Tangle(
                float(x),
                float(y),
                b.confidence,
                b.over_angle_deg,
                b.under_angle_deg,
                b.pass_name,
                b.window,
                passes,
                len(members),
            )
        )
    out.sort(key=lambda t: (t.y, t.x))
    return tuple(out)
