"""The `strands` method, step 3c: crossings where the wire below is lost on one side (a T).

Where the mask loses the wire below on one side of the wire on top (its colour close to the
floor's there, or the wire network unsure of it), the skeleton meets in a single 3-way junction:
the top wire's two arms run on nearly straight through it, and the third arm, the *stem*, is the
wire below on the side where it was kept. `strands.junctions` finds no four arms to pair there,
and `strands.bands` no shared arm unless the top wire is wide. On the photo development set (photo
seed 11) such junctions were most of the crossings missed with both wires in the picture
(docs/evaluation.md, rounds 12, 16 and 18). This is the T-junction of occlusion (the wire that runs
on through it is mostly the one in front), so:

- at every 3-way junction that no candidate used, the two arms that bend least are the wire on top
  (`through`), and the third is the stem; the crossing is where the stem's line meets the top
  wire's centre line;
- the stem's line is followed on beyond the wire on top (from half a tube width past its rim to
  `BEYOND` widths), where the lost wire would run, and measured against the stem, the floor beside
  both, and the wire on top (`FEATURES`);
- P(real crossing) comes from boosted trees like `strands.crossing`'s (`tee_trees.json`, fitted by
  `python tools/fit_tees.py` on synthetic scenes kept apart from the measured sets). It is kept
  from `strands_tee_confidence` up (and `min_crossing_confidence`);
- the strand on top: the wire that runs on, unless the crossing's middle has the stem's colour
  rather than its own (`mid_margin`, `TOP`). On the training scenes the wire that runs on was on
  top at only 70% of the real T-junctions (the wire on top can be lost on one side too, and then
  the one below seems to run on), the model is right at 79%;
- a T-junction within `APART` tube widths of a crossing candidate is that crossing seen again
  (a 3-way junction beside a 4-way one, or one end of a long bridge), and is not reported,
  unless no crossing is reported within `APART` widths of it: every candidate there judged less
  likely a crossing than `min_crossing_confidence` (`beside_rejected`). Then it is judged as the
  others are (on the development sets 2 more crossings found, none false; held out, 2 more).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace

import cv2
import numpy as np

from detector.strands import crossing
from detector.strands.junctions import branch_ends, fit_strand, make_arms
from detector.strands.pixels import at_all, inside, mean_inside

TREES_PATH = os.path.join(os.path.dirname(__file__), "tee_trees.json")
FEATURES = (
    "net",
    "bend",
    "angle",
    "stem_len",
    "through_len",
    "stem_through_ratio",
    "through_width",
    "through_width_ratio",
    "beyond_stem",
    "beyond_floor",
    "stem_floor",
    "beyond_through",
    "stem_through",
    "beyond_mask",
    "beyond_net",
    "stem_net",
    "swap",
    "through_net",
    "beyond_edge",
    "stem_edge",
    "edge_ratio",
    "local_mask",
    "mask_cover",
    "separability",
    "agreement",
    "width",
    "inside",
    "mid_margin",
)
# the measurements the trees are held monotone in (+1: the more, the likelier a real crossing):
# the lost wire's colour nearer the stem's, away from the floor's, more of it wire to the network
MONOTONE = {"beyond_stem": -1, "swap": 1, "beyond_net": 1, "beyond_mask": 1}
BEYOND = 3.0  # tube widths past the top wire's rim: how far the lost wire is sought
RIM = (0.6, 0.8, 1.0, 1.2, 1.4)  # radii from the centre line where a wire's rim is looked for
APART = 2.0  # tube widths: a T-junction this near a crossing candidate is that crossing
# P(the wire that runs on is on top) = 1 / (1 + exp(-(a + b mid_margin))): a logistic model fitted
# by tools/fit_tees.py on the real T-junctions of its scenes (right at 722 of 922, where naming
# the wire that runs on is right at 648)
TOP = (0.1889, 1.8558)


@dataclass(frozen=True)
class Tee:
    """A 3-way junction read as a crossing whose wire below is lost on one side."""

    x: float  # where the stem's line meets the top wire's centre line
    y: float
    kept: bool
    why: str  # "" when kept
    over_angle_deg: float  # the wire named on top, [0, 180)
    under_angle_deg: float
    confidence: float  # P(the wire named on top is on top)
    crossing_confidence: float  # P(a real crossing)
    sought: tuple  # ((x0, y0), (x1, y1)): the stretch beyond the wire on top where the lost wire was sought
    runs_on_deg: float  # the direction of the wire that runs on through the junction, [0, 180)
    features: dict
    cluster: int = -1  # the junction cluster (`Graph.cluster_centres`)
    ports: tuple = ()  # (branch, from_end) of the arms: the two of the wire that runs on, then the stem
    through_on_top: bool = True  # the wire named on top is the one that runs on (else the stem)
    judged: bool = True  # it passed the geometric tests (bend, angle, apart): P(real crossing) decided
    beside: bool = False  # failed only the test of lying apart from the crossing candidates


def trees(path: str = TREES_PATH) -> dict:
    """The boosted trees of `path` (`crossing.trees`' format) for `FEATURES`."""
    return crossing.trees(path, FEATURES)


def _dist(a, b) -> float:
    return float(np.linalg.norm(a - b))


def _rim_step(gx, gy, line, radius, n) -> float:
    """The weaker of the two rims' luminance steps across a line of points (`n`: its unit normal;
    `gx`, `gy`: the luminance gradient), each point's strongest within `RIM` radii of the line."""
    steps = []
    for side in (1.0, -1.0):
        best = np.zeros(len(line), np.float32)
        for k in RIM:
            q = line + side * k * radius * n
            vx, ok = at_all(gx, q)
            vy, _ = at_all(gy, q)
            best = np.maximum(best, np.abs(vx * n[0] + vy * n[1]) * ok)
        steps.append(float(best.mean()))
    return min(steps)


def _angle(d) -> float:
    return math.degrees(math.atan2(float(d[1]), float(d[0]))) % 180.0


def tees(lab, graph, radius_map, width, used, near, prob, sm, params) -> list[Tee]:
    """Every 3-way junction of `graph` not among the clusters in `used`, judged as a T (see the
    module's docstring). `lab`: a callable giving the image in float32 CIE L*a*b*; `near`: the
    crossing candidates' positions (N, 2); `prob`: P(wire) (the network's or the wire stage's)
    or None; `sm`: the mask stage's result (`strands.mask.StrandMask`)."""
    if width <= 0 or params.strands_tee_confidence > 1.0:
        return []
    ends_at = branch_ends(graph)
    todo = [
        c
        for c, at in enumerate(ends_at)
        if c not in used and len(at) == 3 and all(graph.branches[b].start != graph.branches[b].end for b, _ in at)
    ]
    if not todo:
        return []
    img = lab()
    wire = (radius_map > 0).astype(np.float32)
    dense = wire if sm.probability is None else sm.probability  # P(wire) everywhere: the network's, or the mask
    pm = dense if prob is None else prob  # ... and on the skeleton: the wire stage's where it judged
    h, w = wire.shape
    gx = cv2.Sobel(img[..., 0], cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img[..., 0], cv2.CV_32F, 0, 1, ksize=3)
    image = {
        "net": float(sm.source == "net"),
        "mask_cover": float(wire.mean()),
        "separability": float(sm.separability or 0.0),
        "agreement": float(sm.agreement) if sm.source == "net" else 1.0,
        "width": width * 800.0 / math.hypot(h, w),
    }
    d0, d1 = params.strands_arm_from_widths * width, params.strands_arm_to_widths * width
    d_fit = params.strands_fit_to_widths * width
    model = trees()
    near = np.asarray(near, float).reshape(-1, 2)
    out = []
    for c in todo:
        centre = graph.cluster_centres[c].astype(float)
        arms = make_arms(graph, ends_at[c], centre, radius_map, d0, d1, d_fit)
        dirs = [a.direction for a in arms]
        bend, i, j, k = min(
            (math.degrees(math.acos(max(-1.0, min(1.0, -float(dirs[a] @ dirs[b]))))), a, b, s)
            for a, b, s in ((0, 1, 2), (0, 2, 1), (1, 2, 0))
        )
        through = fit_strand(arms, (i, j), centre)
        s = dirs[k]
        p0 = through.point(0.0)
        angle = math.degrees(math.acos(min(1.0, abs(float(s @ through.axis)))))
        rt, rs = through.radius, arms[k].radius
        t = np.linspace(rt + 0.5 * width, rt + BEYOND * width, 12)
        beyond, stem = p0 - t[:, None] * s, p0 + t[:, None] * s
        n = np.array([-s[1], s[0]])
        off = rs + 0.75 * width
        c_beyond, c_stem = mean_inside(img, beyond), mean_inside(img, stem)
        floor_beyond = 0.5 * (mean_inside(img, beyond + off * n) + mean_inside(img, beyond - off * n))
        floor_stem = 0.5 * (mean_inside(img, stem + off * n) + mean_inside(img, stem - off * n))
        top_pts = np.vstack([arms[i].points, arms[j].points])
        c_top = mean_inside(img, top_pts)
        grid = np.mgrid[-2:3, -2:3].reshape(2, -1).T[:, ::-1] * (min(rt, rs) / 3.0)
        c_mid = mean_inside(img, grid + p0)  # what shows where the two cross: the top wire's colour

        b_mask, share = inside(wire, beyond)
        b_net, _ = inside(dense, beyond)
        r5, xi, yi = int(5 * width), int(p0[0]), int(p0[1])
        f = {
            "bend": bend,
            "angle": angle,
            "stem_len": graph.branches[arms[k].branch].length / width,
            "through_len": min(graph.branches[arms[i].branch].length, graph.branches[arms[j].branch].length) / width,
            "stem_through_ratio": rs / max(rt, 0.5),
            "through_width": 2.0 * rt / width,
            "through_width_ratio": abs(math.log(max(arms[i].radius, 0.5) / max(arms[j].radius, 0.5))),
            "beyond_stem": _dist(c_beyond, c_stem),
            "beyond_floor": _dist(c_beyond, floor_beyond),
            "stem_floor": _dist(c_stem, floor_stem),
            "beyond_through": _dist(c_beyond, c_top),
            "stem_through": _dist(c_stem, c_top),
            "beyond_mask": float(b_mask.mean()) if len(b_mask) else 0.0,
            "beyond_net": float(b_net.mean()) if len(b_net) else 0.0,
            "stem_net": float(inside(pm, arms[k].points)[0].mean()),
            "swap": (_dist(c_beyond, floor_beyond) - _dist(c_beyond, c_stem)) / max(_dist(c_stem, floor_stem), 1.0),
            "through_net": float(inside(pm, top_pts)[0].mean()),
            "beyond_edge": _rim_step(gx, gy, beyond, rs, n),
            "stem_edge": _rim_step(gx, gy, stem, rs, n),
            "local_mask": float(wire[max(0, yi - r5) : yi + r5 + 1, max(0, xi - r5) : xi + r5 + 1].mean()),
            "inside": share,
            **image,
        }
        f["edge_ratio"] = f["beyond_edge"] / max(f["stem_edge"], 1.0)
        # > 0: the middle has the colour of the wire that runs on, < 0: the stem's
        f["mid_margin"] = (_dist(c_mid, c_stem) - _dist(c_mid, c_top)) / max(_dist(c_stem, c_top), 1.0)
        z = crossing.tree_logit(model, np.array([f[name] for name in FEATURES]))
        pc = 1.0 / (1.0 + math.exp(-z)) if z >= -50 else 0.0
        x, y = float(p0[0]), float(p0[1])
        p_top = 1.0 / (1.0 + math.exp(-(TOP[0] + TOP[1] * f["mid_margin"])))
        runs_on, stem_deg = through.angle_deg(0.0), _angle(s)
        over, under = (runs_on, stem_deg) if p_top >= 0.5 else (stem_deg, runs_on)
        gap = float(np.hypot(*(near - (x, y)).T).min()) / width if len(near) else math.inf
        beside = False
        if bend > params.strands_max_bend_deg:  # the geometric tests: no P(real crossing) decides
            why = f"its straightest arms bend {bend:.0f} deg > {params.strands_max_bend_deg:g}: no wire runs on"
        elif angle < params.strands_min_angle_deg:
            why = f"the stem meets the wire that runs on at {angle:.0f} deg < {params.strands_min_angle_deg:g}"
        elif gap < APART:
            why = f"{gap:.1f} tube widths from a crossing candidate (< {APART:g}): that crossing again"
            beside = True
        else:
            why = ""
        judged = not why
        if judged and pc < params.strands_tee_confidence:
            why = f"P(real crossing) = {pc:.2f}: below strands_tee_confidence ({params.strands_tee_confidence:g})"
        elif judged and pc < params.min_crossing_confidence:
            why = f"P(real crossing) = {pc:.2f}: below min_crossing_confidence"
        out.append(
            Tee(
                x,
                y,
                not why,
                why,
                over,
                under,
                max(p_top, 1.0 - p_top),
                pc,
                (tuple(map(float, beyond[0])), tuple(map(float, beyond[-1]))),
                runs_on,
                f,
                c,
                tuple((arms[q].branch, bool(arms[q].from_end)) for q in (i, j, k)),
                p_top >= 0.5,
                judged,
                beside,
            )
        )
    return _one_each(out, APART * width)


def _one_each(found: list[Tee], min_px: float) -> list[Tee]:
    """`found` with a kept T-junction closer than `min_px` to a kept one more likely a crossing
    not kept: two 3-way junctions of one crossing."""
    kept: list[Tee] = []
    out = list(found)
    for k in sorted(range(len(found)), key=lambda k: -found[k].crossing_confidence):
        t = found[k]
        if not t.kept:
            continue
        if any(math.hypot(t.x - o.x, t.y - o.y) < min_px for o in kept):
            out[k] = replace(
                t, kept=False, why=f"within {APART:g} tube widths of a likelier T-junction: that crossing again"
            )
        else:
            kept.append(t)
    return out


def beside_rejected(found: list[Tee], kept_at, width: float, params) -> list[Tee]:
    """`found` with the T-junctions not judged only for lying beside a crossing candidate
    (`Tee.beside`) judged after all where no crossing is reported within `APART` tube widths of
    them (`kept_at`: the kept candidates', shared bands' and T-junctions' positions): the
    candidates beside such a T-junction were all judged no crossing, so it is not one of them seen
    again. Judged likeliest first, each kept one counting for the next."""
    lo = max(params.strands_tee_confidence, params.min_crossing_confidence)
    kept = [tuple(p) for p in kept_at]
    out = list(found)
    for k in sorted(range(len(found)), key=lambda k: -found[k].crossing_confidence):
        t = found[k]
        if not t.beside or any(math.hypot(t.x - x, t.y - y) < APART * width for x, y in kept):
            continue
        if t.crossing_confidence >= lo:
            out[k] = replace(t, kept=True, why="")
            kept.append((t.x, t.y))
        else:
            pc = t.crossing_confidence
            out[k] = replace(t, why=f"P(real crossing) = {pc:.2f}: below {lo:g}, and the candidates beside it too")
    return out
