"""The `strands` method, step 6: how likely a crossing candidate is a real crossing.

`crossing_confidence` is P(real crossing) of a candidate from gradient-boosted decision trees
(Friedman, "Greedy function approximation: a gradient boosting machine", Annals of Statistics,
2001) on what the skeleton, the wire mask, the image's colours and the over/under cues say about
it (`crossing_features`, FEATURES):

- the candidate's own arms: the lowest P(wire) (`detector.strands.wires`) of its four arms'
  branches (`arm_wire`: a crossing of two wires has four arms of wire); the wire network's
  P(wire) along each arm (`arm_net_*`, lowest first; the mask's 0 / 1 where the network's mask
  is not the one used); each arm's length in tube widths (`arm_len_*`); how much the two arms
  of one strand differ in width (`arm_width_ratio`, |log| of the ratio, the worse strand: a
  wire keeps its width through a crossing) and in colour (`colour_within`, the larger Lab
  distance), and how close in colour the two strands come (`colour_between`: a wire's printed
  shadow or a line drawn in its colour crosses it with the same colour);
- its shape: `strand_width_ratio` (|log| of the two strands' widths against the image's median:
  a far wider "strand" is a region's skeleton), `bend` (how far the straighter pairing bends,
  degrees), `angle` (the crossing angle, 0..90), `bridge` (the bridge between two 3-way
  junctions, in tube widths);
- the over/under cues (`strands.cues`): each cue's score signed towards the strand named on top
  (`cue_*`, the Parmar cue left out: it is asked only on request), and `top_margin`, |P(A on
  top) - 0.5| x 2: the cues agree on a real crossing of two tubes, and are split on a fake
  junction;
- its surroundings: P(wire) within a tube width (`centre_net`), the mask's share and the mean
  P(wire) within five (`local_mask`, `local_net`: a crossing in the middle of a busy print), the
  other candidates there (`neighbours`);
- the image's: the mask's share of it (`mask_cover`), how cleanly Otsu's threshold split it
  (`separability`), whether the network made the mask (`net`) and how much of Otsu's mask it saw
  as wire (`agreement`; 1 where it was not asked, Otsu's mask looking like wires), the median
  tube width per 800 px of diagonal (`width`).

The trees, in `crossing_trees.json` beside this file, were fitted by `python
tools/fit_crossings.py` (see there: the scenes, the seed, the held-out score) on synthetic scenes
kept apart from the measured sets; a logistic model on the first six features was used before
(issue 16, rounds 10-16) and is beaten on every development set (docs/evaluation.md, round 17).
The existing `confidence` is unchanged: the probability that the strand named on top is on top.
"""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass

import numpy as np

from detector.common.small_arrays import median
from detector.strands.combine import features as clipped_cues
from detector.strands.pixels import at_all

TREES_PATH = os.path.join(os.path.dirname(__file__), "crossing_trees.json")
CUES = ("colour", "core_shading", "axis_profile", "edges", "shadow")  # the cues weighed (not "parmar")
FEATURES = (
    ("arm_wire", "arm_width_ratio", "strand_width_ratio", "bend", "angle", "top_margin")
    + tuple(f"arm_net_{k}" for k in range(4))
    + tuple(f"arm_len_{k}" for k in range(4))
    + ("colour_within", "colour_between", "bridge", "centre_net", "local_mask", "local_net", "neighbours")
    + tuple(f"cue_{c}" for c in CUES)
    + ("mask_cover", "separability", "net", "agreement", "width")
)
LOCAL_WIDTHS = 5.0  # the surroundings' half side, in tube widths


@dataclass
class Scene:
    """What every candidate of one image shares: the wire network's P(wire) (float32 HxW; the
    mask where the network's mask is not the one used) and the mask (bool HxW); the cues'
    images (`strands.cues.Images`: Lab); every candidate's position (N, 2); the image's own
    features."""

    net: np.ndarray
    mask: np.ndarray
    images: object
    points: np.ndarray
    image: dict


def scene(strand_mask, images, cands, width: float) -> Scene:
    """The `Scene` of one image from its `strands.mask.StrandMask`, the cues' images and its candidates."""
    sm = strand_mask
    h, w = sm.mask.shape
    image = {
        "mask_cover": np.count_nonzero(sm.mask) / sm.mask.size,
        "separability": float(sm.separability or 0.0),
        "net": 1.0 if sm.source == "net" else 0.0,
        "agreement": 1.0 if sm.agreement is None else float(sm.agreement),  # not asked: Otsu's mask looked clean
        "width": width / math.hypot(w, h) * 800.0,
    }
    net = sm.probability if sm.source == "net" else sm.mask  # asked but not followed: the mask
    points = np.array([(c.x, c.y) for c in cands], float).reshape(-1, 2)
    return Scene(net, sm.mask, images, points, image)


def _float32(a: np.ndarray) -> np.ndarray:
    return a.astype(np.float32) if a.dtype == bool else a  # a mask's pixels as 0.0 / 1.0


def _along(a: np.ndarray, pts) -> np.ndarray:
    return _float32(at_all(a, pts)[0])


def _median_along(a: np.ndarray, arm) -> float:
    return float(median(_along(a, arm.points))) if len(arm.points) else 0.0


def _box_mean(a: np.ndarray, x: float, y: float, r: float) -> float:
    h, w = a.shape
    x0, x1 = int(max(0, x - r)), int(min(w, x + r + 1))
    y0, y1 = int(max(0, y - r)), int(min(h, y + r + 1))
    return float(_float32(a[y0:y1, x0:x1]).mean()) if x1 > x0 and y1 > y0 else 0.0


def crossing_features(cand, prob_map, width: float, p_top: float, scores: dict, sc: Scene) -> dict:
    """The measurements of one `strands.junctions.Candidate` (FEATURES); `prob_map`: the wire
    stage's P(wire) map (None: all 1), `width`: the image's median tube width, `p_top`: P(A on
    top), `scores`: its cues' raw scores, `sc`: its image's `Scene`."""
    arms = cand.arms
    arm_wire = 1.0 if prob_map is None else min((_median_along(prob_map, a) for a in arms), default=0.0)
    ratios = []
    for s in cand.strands:
        ra, rb = (max(arms[i].radius, 0.5) for i in s.arms)
        ratios.append(abs(math.log(ra / rb)))
    rs = [max(s.radius, 0.5) for s in cand.strands]
    half = max(width / 2.0, 0.5)
    f = {
        "arm_wire": arm_wire,
        "arm_width_ratio": max(ratios),
        "strand_width_ratio": max(abs(math.log(r / half)) for r in rs),
        "bend": float(max(cand.bend_deg)),
        "angle": float(cand.angle_deg),
        "top_margin": abs(2.0 * p_top - 1.0),
    }
    wpx = max(width, 1.0)
    nets = sorted(_median_along(sc.net, a) for a in arms)
    lens = sorted(len(a.points) / wpx for a in arms)
    for k in range(4):
        f[f"arm_net_{k}"] = nets[k] if k < len(nets) else 0.0
        f[f"arm_len_{k}"] = lens[k] if k < len(lens) else 0.0
    lab = [sc.images.sample("lab", a.points).reshape(-1, 3).mean(0) if len(a.points) else np.zeros(3) for a in arms]
    s0, s1 = cand.strands
    f["colour_within"] = max(float(np.linalg.norm(lab[s.arms[0]] - lab[s.arms[1]])) for s in cand.strands)
    f["colour_between"] = min(float(np.linalg.norm(lab[i] - lab[k])) for i in s0.arms for k in s1.arms)
    f["bridge"] = cand.bridge_px / wpx
    r = LOCAL_WIDTHS * max(width, 2.0)
    f["centre_net"] = _box_mean(sc.net, cand.x, cand.y, max(2.0, width))
    f["local_mask"] = _box_mean(sc.mask, cand.x, cand.y, r)
    f["local_net"] = _box_mean(sc.net, cand.x, cand.y, r)
    d = np.hypot(sc.points[:, 0] - cand.x, sc.points[:, 1] - cand.y)
    f["neighbours"] = float(np.count_nonzero(d < r) - 1)
    sign = 1.0 if p_top >= 0.5 else -1.0
    cues = clipped_cues(scores)
    for c in CUES:
        f[f"cue_{c}"] = sign * cues[c]
    f.update(sc.image)
    return f


@functools.cache
def trees(path: str = TREES_PATH, features: tuple = FEATURES) -> dict:
    """The boosted trees of `path`, fitted on `features`, as arrays: "feature" (T, N) int (-1 at
    a leaf), "threshold", "left", "right", "value" (T, N), "baseline" (the log-odds before any
    tree), "depth"."""
    with open(path) as fh:
        m = json.load(fh)
    if tuple(m["features"]) != tuple(features):
        raise ValueError(f"{path} was fitted on other features than these: {', '.join(features)}")
    t, n = len(m["trees"]), max(len(tr["feature"]) for tr in m["trees"])
    out = {"baseline": float(m["baseline"]), "depth": int(m["depth"])}
    for key, dtype, fill in (("feature", np.int64, -1), ("left", np.int64, 0), ("right", np.int64, 0)):
        out[key] = np.full((t, n), fill, dtype)
    for key in ("threshold", "value"):
        out[key] = np.zeros((t, n))
    for i, tr in enumerate(m["trees"]):
        for key in ("feature", "threshold", "left", "right", "value"):
            out[key][i, : len(tr[key])] = tr[key]
    return out


def tree_logit(model: dict, x: np.ndarray) -> float:
    """The trees' summed log-odds at feature vector `x`: each tree walked from its root, left
    where x[feature] <= threshold, to a leaf."""
    node = np.zeros(len(model["feature"]), np.int64)
    rows = np.arange(len(node))
    for _ in range(model["depth"]):
        feat = model["feature"][rows, node]
        inner = feat >= 0
        if not inner.any():
            break
        left = x[feat.clip(0)] <= model["threshold"][rows, node]
        step = np.where(left, model["left"][rows, node], model["right"][rows, node])
        node = np.where(inner, step, node)
    return model["baseline"] + float(model["value"][rows, node].sum())


def feature_vector(feats: dict) -> np.ndarray:
    return np.array([float(feats[n]) for n in FEATURES])


def crossing_confidence(feats: dict, model: dict | None = None) -> float:
    """P(real crossing) from `crossing_features` (`model`: `trees()` unless given)."""
    z = tree_logit(trees() if model is None else model, feature_vector(feats))
    return 1.0 / (1.0 + math.exp(-z)) if z >= -50 else 0.0
