"""The `strands` method, step 5: the cues combined into P(strand A is on top).

A logistic model without intercept (swapping A and B flips every cue's sign, so the model
must be odd): P(A on top) = 1 / (1 + exp(-sum_k w_k * clip(score_k))). Clipping keeps one
wild cue (a crossing at the border, a highlight) from deciding alone.

WEIGHTS were fitted with `python -m fit_strands --scenes 400 --seed 7` (see there):
915 crossings of synthetic scenes drawn with `tangle_viz.scenes.draw` (plain backgrounds, tubes often
all of one colour) and `tangle_viz.scenes.synth` (textured backgrounds, ropes; run with the true wire
mask), cue scores with the default parameters. Each cue's weight is its own one-cue logistic
fit, and all are scaled by one common factor fitted on their sum. On the held-out third of the
scenes: 97.7 % right; confidence 0.5-0.8: 71 % right, 0.8-0.95: 94 %, 0.95-0.99: 98 %,
above 0.99: 100 %. (A joint fit of all weights at once reached 98.4 % but leaves colour, which
the training scenes rarely need, near zero.)
"""

from __future__ import annotations

import math

from detector.strands.cues import CUE_NAMES

# the range each cue's score is clipped to before weighting
CLIP = {"colour": 1.5, "core_shading": 4.0, "axis_profile": 1.0, "edges": 3.0, "shadow": 1.0, "parmar": 1.0}

WEIGHTS = {
    "colour": 1.019,
    "core_shading": 0.785,
    "axis_profile": 3.556,
    "edges": 0.904,
    "shadow": 3.930,
    "parmar": 1.374,
}


def cue_weights(params) -> dict[str, float]:
    """WEIGHTS as `params` asks: the Parmar cue's times `strands_parmar_weight` (0 by default:
    the cue is not asked; the other five decided every strand on top of the development sets
    and of mbest as the six did, docs/evaluation.md, issue 16 round 14)."""
    return dict(WEIGHTS, parmar=WEIGHTS["parmar"] * params.strands_parmar_weight)


def features(scores: dict[str, float]) -> dict[str, float]:
    """The clipped cue scores the model weighs."""
    return {k: max(-CLIP[k], min(CLIP[k], float(scores.get(k, 0.0)))) for k in CUE_NAMES}


def probability(scores: dict[str, float], weights=None) -> float:
    """P(strand A is on top) from raw cue scores."""
    w = WEIGHTS if weights is None else weights
    z = sum(w[k] * v for k, v in features(scores).items())
    if z >= 0:
        return 1.0 / (1.0 + math.exp(-z))
    e = math.exp(z)
    return e / (1.0 + e)
