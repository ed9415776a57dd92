"""The `strands` method, step 6: how likely a crossing candidate is a real crossing.

`crossing_confidence` is P(real crossing) of a candidate from a logistic model on what the
skeleton and the wire mask say about it:

- `arm_wire`: the lowest P(wire) (`detector.strands.wires`) of its four arms' branches: a
  crossing of two wires has four arms of wire;
- `arm_width_ratio`: how much the two arms of one strand differ in width (|log| of the ratio,
  the worse of the two strands): a wire keeps its width through a crossing;
- `strand_width_ratio`: |log| of the two strands' width ratio against the image's median
  tube width (a far wider "strand" is a region's skeleton);
- `bend`: how far the straighter pairing bends (degrees): a wire runs on nearly straight;
- `angle`: the crossing angle (degrees, 0..90);
- `top_margin`: |P(A on top) - 0.5| x 2 from the over/under cues: the cues agree on a real
  crossing of two tubes, and are split on a fake junction.

CROSSING_MODEL was fitted by `python tools/fit_crossings.py` (see there) on synthetic scenes
kept apart from the measured sets: 2829 candidates of 940 scenes of the wire network's training
seeds, with round 11's network (held-out third: ROC AUC 0.921). The default
`min_crossing_confidence`, 0.25, was chosen on the development sets (issue 16, round 10; round 11:
0.25 and 0.4 the same there). The existing `confidence` is unchanged: the probability that the
strand named on top is on top.
"""

from __future__ import annotations

import math

import numpy as np

# (feature, clip low, clip high, weight)
CROSSING_INTERCEPT = -1.8436
CROSSING_MODEL = (
    ("arm_wire", 0.0, 1.0, 2.4835),
    ("arm_width_ratio", 0.0, 2.0, -1.1953),
    ("strand_width_ratio", 0.0, 2.0, -2.2230),
    ("bend", 0.0, 90.0, -0.0232),
    ("angle", 0.0, 90.0, 0.0117),
    ("top_margin", 0.0, 1.0, 3.4787),
)


def crossing_features(cand, prob_map, width: float, p_top: float) -> dict:
    """The measurements of one `strands.junctions.Candidate`; `prob_map`: the wire mask's P(wire)
    map (None: all 1), `width`: the image's median tube width, `p_top`: P(A on top)."""
    if prob_map is not None:
        arm_p = []
        for a in cand.arms:
            pts = np.asarray(a.points).round().astype(int)
            vals = prob_map[pts[:, 1].clip(0, prob_map.shape[0] - 1), pts[:, 0].clip(0, prob_map.shape[1] - 1)]
            arm_p.append(float(np.median(vals)) if len(vals) else 0.0)
        arm_wire = min(arm_p) if arm_p else 0.0
    else:
        arm_wire = 1.0
    ratios = []
    for s in cand.strands:
        ra, rb = (max(cand.arms[i].radius, 0.5) for i in s.arms)
        ratios.append(abs(math.log(ra / rb)))
    rs = [max(s.radius, 0.5) for s in cand.strands]
    half = max(width / 2.0, 0.5)
    return {
        "arm_wire": arm_wire,
        "arm_width_ratio": max(ratios),
        "strand_width_ratio": max(abs(math.log(r / half)) for r in rs),
        "bend": float(max(cand.bend_deg)),
        "angle": float(cand.angle_deg),
        "top_margin": abs(2.0 * p_top - 1.0),
    }


def feature_vector(feats: dict, model=CROSSING_MODEL) -> np.ndarray:
    return np.array([min(max(float(feats[n]), lo), hi) for n, lo, hi, _ in model])


def crossing_confidence(feats: dict, model=CROSSING_MODEL, intercept=None) -> float:
    """P(real crossing) from `crossing_features`."""
    b = CROSSING_INTERCEPT if intercept is None else intercept
    z = b + float(np.dot(feature_vector(feats, model), [m[3] for m in model]))
    return 1.0 / (1.0 + math.exp(-z)) if z >= -50 else 0.0
