"""The `strands` method, step 3b: crossings inside a shared band, where the junctions find none.

Two wires that cross at a shallow angle, or cross and then run on side by side, merge into one
band of the mask; where the floor between them is filled (shadows, the mask's closing), their
skeleton meets in a single 3-way junction: two arms, one wire each, and a third, wider one that
holds both. No pairing of four arms exists there (`strands.junctions`), yet it is a crossing
when the two wires swap sides: seen along the shared arm, the wire on its left is the one whose
own arm leaves on the right. When they keep their sides, the two wires only touch.

So, at every 3-way junction no candidate used, whose widest arm is at least `WIDE` tube widths
across (measured 1 to 2.5 widths from the junction): the colours a quarter of that arm's width
to either side of its centre line, against the colours along the two single arms. `swap`, the
cost of pairing them side for side less the cost of pairing them crosswise, over the distance
between the two single arms' colours (CIE L*a*b*), is in [-2, 2]; at least `strands_band_swap`
is a crossing, kept where its P(real crossing) reaches `min_crossing_confidence`. Two wires of
one colour cannot be told apart: under `MIN_CONTRAST` nothing is said. On top: the wire whose
colour the junction's middle has (the top wire hides the other there). Measured on the
development sets (docs/evaluation.md, issue 16 round 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from detector.strands.junctions import branch_ends
from detector.strands.pixels import inside, lazy_lab, mean_inside

WIDE = 1.3  # tube widths: the shared arm holds two wires
MIN_CONTRAST = 15.0  # L*a*b* distance between the two wires' colours
FROM_TO = (1.0, 2.5)  # tube widths from the junction: where each arm is sampled
# P(real crossing) of a kept band. Where the network was not asked (Otsu's mask looked like wires:
# a plain floor) 9 of 11 kept bands of round 8's scenes were real, (9 + 1) / (11 + 2) by Laplace's
# rule (`python tools/fit_bands.py`; with round 22's network no kept band of the training scenes
# lies there, and it could not be fitted again). Where it was (a busy floor), by the band's swap:
# 1 / (1 + exp(-(a + b swap))), fitted by `tools/fit_bands.py` on the 191 kept bands (132 real) of
# scenes the network never saw (never the measured sets): 0.29 at swap 0.3, 0.75 at 1, 0.98 at 2.
# It replaced one value for all, 0.69 (issue 16, round 25): with `min_crossing_confidence` 0.5
# the bands under swap 0.62 are not reported (on those scenes 20 real and 36 false)
BAND_CROSSING_CONFIDENCE = 0.77
BAND_BUSY = (-1.7465, 2.8330)


@dataclass(frozen=True)
class SharedBand:
    """A 3-way junction whose widest arm holds two wires, and whether they cross there."""

    x: float
    y: float
    swap: float  # > 0: the colours swap sides through the junction (a crossing)
    contrast: float  # L*a*b* distance between the two single arms' colours
    kept: bool
    why: str  # "" when kept
    over_angle_deg: float  # direction of the wire on top, [0, 180)
    under_angle_deg: float
    confidence: float  # P(the wire named on top is on top): the junction's colour against the two
    crossing_confidence: float  # P(a real crossing): by the floor, plain, or busy and then by its swap
    cluster: int = -1  # the junction cluster (`Graph.cluster_centres`)
    # (branch, from_end) of the single arm that runs on most nearly straight into the shared arm,
    # of the shared arm, and of the other single arm (`strands.tracing`: the strand through the
    # first two passes the crossing, the other ends there)
    ports: tuple = ()
    through_on_top: bool = True  # the wire of the first single arm is the one named on top


def shared_bands(image, graph, radius_map, width, used, params, prob=None, lab=None) -> list[SharedBand]:
    """Every 3-way junction of `graph` not among the clusters in `used` whose widest arm is
    `WIDE` tube widths across, judged; `image` BGR uint8, `width` the median tube width, `prob`
    the wire network's P(wire) where it was asked: there both halves of the shared arm must be
    wire to it (at least `strands_net_threshold`), not a wire beside a patch of the floor, and a
    kept band's P(real crossing) comes from its swap (`busy_confidence`); `lab`: a callable giving
    the image in float32 CIE L*a*b* (`pixels.lazy_lab`), when the caller has one."""
    if params.strands_band_swap > 2.0 or width <= 0:
        return []
    lo, hi = int(FROM_TO[0] * width), int(FROM_TO[1] * width) + 1
    lab = lazy_lab(image) if lab is None else lab
    out = []
    for c, at in enumerate(branch_ends(graph)):
        branches = [(graph.branches[bi], rev) for bi, rev in at]
        if c in used or len(at) != 3 or any(b.start == b.end for b, _ in branches):
            continue
        arms = []
        for (b, rev), (bi, _) in zip(branches, at):
            path = (b.path[::-1] if rev else b.path).astype(np.float32)
            if len(path) < lo + 3:
                break
            seg = path[lo:hi]
            wide = 2.0 * float(np.median(radius_map[seg[:, 1].astype(int), seg[:, 0].astype(int)]))
            d = seg[-1] - path[0]
            arms.append((wide, seg, d / max(float(np.hypot(*d)), 1e-6), (bi, bool(rev))))
        if len(arms) != 3:
            continue
        arms.sort(key=lambda a: -a[0])
        (ws, shared, ds, ps), (_, sa, da, pa), (_, sb, db, pb) = arms
        if ws < WIDE * width:
            continue
        img = lab()
        n = np.array([-ds[1], ds[0]], np.float32)  # the shared arm's left
        if float(np.dot(da, n)) < float(np.dot(db, n)):  # a: the single arm on that side
            sa, sb, da, db, pa, pb = sb, sa, db, da, pb, pa
        halves = shared + n * ws / 4, shared - n * ws / 4
        left, right = (mean_inside(img, half) for half in halves)
        ca, cb = mean_inside(img, sa), mean_inside(img, sb)
        contrast = float(np.linalg.norm(ca - cb))
        kept_sides = np.linalg.norm(left - ca) + np.linalg.norm(right - cb)
        crossed = np.linalg.norm(left - cb) + np.linalg.norm(right - ca)
        swap = float(kept_sides - crossed) / max(contrast, 1.0)
        x, y = (float(v) for v in graph.cluster_centres[c])
        grid = np.mgrid[-3:4, -3:4].reshape(2, -1).T[:, ::-1] * (width / 9.0)
        mid = mean_inside(img, grid + (x, y))
        to_a, to_b = float(np.linalg.norm(mid - ca)), float(np.linalg.norm(mid - cb))
        over, under = (da, db) if to_a <= to_b else (db, da)
        a_on = float(np.dot(da, ds)) <= float(np.dot(db, ds))  # a runs on into the shared arm
        net = None if prob is None else min(_median(prob, half) for half in halves)
        if contrast < MIN_CONTRAST:
            why = f"the two wires' colours are alike (L*a*b* distance {contrast:.0f} < {MIN_CONTRAST:g}): cannot tell"
        elif swap < params.strands_band_swap:
            why = f"the colours keep their sides through the junction (swap {swap:.2f}): the wires touch, not cross"
        elif net is not None and net < params.strands_net_threshold:
            why = f"half of the shared arm is no wire to the wire network (P {net:.2f}): a wire beside the floor"
        else:
            why = ""
        pc = BAND_CROSSING_CONFIDENCE if prob is None else busy_confidence(swap)
        if not why and pc < params.min_crossing_confidence:
            why = f"P(real crossing) = {pc:.2f} (swap {swap:.2f}): below min_crossing_confidence"
        out.append(
            SharedBand(
                x,
                y,
                round(swap, 3),
                round(contrast, 1),
                not why,
                why,
                _angle(over),
                _angle(under),
                0.5 + 0.5 * abs(to_b - to_a) / max(to_a + to_b, 1e-6),
                pc,
                c,
                (pa, ps, pb) if a_on else (pb, ps, pa),
                a_on == (to_a <= to_b),
            )
        )
    return out


def _median(img: np.ndarray, pts: np.ndarray) -> float:
    """The median of a one-channel image at the points inside it (0 where none is)."""
    v, _ = inside(img, pts)
    return float(np.median(v)) if len(v) else 0.0


def _angle(d: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(d[1], d[0])) % 180.0)


def busy_confidence(swap: float) -> float:
    """P(real crossing) of a kept band where the wire network was asked, from its swap (`BAND_BUSY`)."""
    a, b = BAND_BUSY
    return 1.0 / (1.0 + math.exp(-(a + b * swap)))
