"""Fit `detector.strands.crossing`'s P(real crossing) model (developer tool).

Data: every crossing candidate of the `strands` method (with `min_crossing_confidence` 0: none
dropped) on the images of `tangle-viz synth` folders; a candidate is *real* when the
evaluation's one-to-one matching (`tangle_viz.evaluation.metrics.match`, 20 px at 640x480 scaled by the
diagonal) pairs it with a true crossing. A logistic regression on
`crossing.feature_vector` is fitted on two thirds of the images and scored on the held-out
third (ROC AUC, and how many real and false candidates a threshold keeps), then refitted on
all and printed as `CROSSING_INTERCEPT` / `CROSSING_MODEL` to paste into
`detector/strands/crossing.py`. The committed weights (issue 16, round 11) came from the same
scenes as `tools/fit_bands.py`'s, of the wire network's training seeds (never the measured sets):

    tangle-viz synth /tmp/train_photo --n 640 --seed 3 --backgrounds photo
    tangle-viz synth /tmp/train_classic --n 300 --seed 5
    python tools/fit_crossings.py /tmp/train_photo /tmp/train_classic
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from fit_wires import auc, fit_logistic  # noqa: E402

import detector  # noqa: E402
from detector.strands import crossing  # noqa: E402
from detector.strands.method import working_px, working_size  # noqa: E402
from detector.trace import Recorder  # noqa: E402
from tangle_viz.evaluation import metrics  # noqa: E402


def collect(folders, limit):
    params = detector.Params().with_updates(min_crossing_confidence=0.0)
    X, y, ids = [], [], []
    k = 0
    for folder in folders:
        index = json.load(open(os.path.join(folder, "dataset.json")))
        for e in index["images"][:limit]:
            img = cv2.imread(os.path.join(folder, e["image"]))
            truth = json.load(open(os.path.join(folder, e["truth"])))["crossings"]
            rec = Recorder()
            detector.detect(img, params, trace=rec)
            cues = rec.of("cues")
            w, h = working_size(img.shape)  # the trace's pixels: the truths are taken there
            pts = [(c["candidate"].x, c["candidate"].y) for c in cues]
            at = [working_px(t["x"], t["y"], img.shape) for t in truth]
            matched = {m.tangle for m in metrics.match(at, pts, metrics.match_radius_px(w, h))}
            for j, c in enumerate(cues):
                X.append(crossing.feature_vector(c["crossing_features"]))
                y.append(1 if j in matched else 0)
                ids.append(k)
            k += 1
    return np.array(X), np.array(y), np.array(ids)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--limit", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    X, y, ids = collect(args.folders, args.limit)
    w = np.ones(len(y))
    held = np.random.default_rng(args.seed).permutation(ids.max() + 1)[: (ids.max() + 1) // 3]
    test = np.isin(ids, held)
    b0, coef = fit_logistic(X[~test], y[~test], w[~test])
    p = 1 / (1 + np.exp(-(b0 + X[test] @ coef)))
    yt = y[test]
    print(
        f"{len(y)} candidates ({int(y.sum())} real), {ids.max() + 1} images; "
        f"held-out third: AUC {auc(p, yt, np.ones(len(yt))):.3f}"
    )
    for t in (0.1, 0.2, 0.3, 0.5, 0.7):
        keep = p >= t
        print(
            f"  P >= {t}: keeps {keep[yt == 1].mean():.1%} of the real, {keep[yt == 0].mean():.1%} of the false "
            f"(precision {yt[keep].mean() if keep.any() else float('nan'):.1%})"
        )
    for i, (name, *_rest) in enumerate(crossing.CROSSING_MODEL):
        print(f"  {name:18s} alone: AUC {auc(X[:, i], y, np.ones(len(y))):.3f}")
    b0, coef = fit_logistic(X, y, w)
    print(f"\nCROSSING_INTERCEPT = {b0:.4f}\nCROSSING_MODEL = (")
    for (name, lo, hi, _), c in zip(crossing.CROSSING_MODEL, coef):
        print(f'    ("{name}", {lo!r}, {hi!r}, {c:.4f}),')
    print(")")
    return 0


if __name__ == "__main__":
    sys.exit(main())
