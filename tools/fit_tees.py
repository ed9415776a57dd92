"""Fit `detector.strands.tees`' P(real crossing) trees (developer tool; needs the `train` extra).

Data: every T-junction of the `strands` method (`strands.tees`: a 3-way junction no candidate
used) that passes its geometric tests (the arms that run on bend at most `strands_max_bend_deg`,
the stem meets them at `strands_min_angle_deg` or more, no crossing candidate within
`tees.APART` tube widths), on the images of `tangle-viz synth` folders (FOLDER or FOLDER:START to
skip the first images). The method runs with no T-junction kept, so its tangles are those of the
candidates and shared bands alone (none left out for a printed line, `strands_thin_strand_confidence`
0, as when the trees were fitted). A T-junction is *real* when a true crossing lies within the
evaluation's match radius (`tangle_viz.evaluation.metrics`, 20 px at 640x480) and none of those
tangles matched it; *false* otherwise (no true crossing there, or one already found: reporting it
would be a false tangle). The model: scikit-learn's histogram gradient boosting on
`tees.FEATURES` (log loss, the fixed settings of `fit_crossings.MODEL`: 200 trees of depth 4;
the measurements of `tees.MONOTONE` held monotone, no early stopping, random_state 0; on the
training scenes, scored by image in three folds, ROC AUC 0.883 against 0.872 with 150 trees of
depth 3). Fitted on two thirds of the images and scored on the held-out third (ROC AUC, and how
many real and false T-junctions a threshold keeps), then refitted on all and written as JSON
(`--out`, by default `detector/strands/tee_trees.json`) in `strands.crossing`'s format, each
tree's walk checked against scikit-learn's probabilities (`fit_crossings.write_trees`). It also
prints how often the wire that runs on is the one on top at the real T-junctions, and fits
`tees.TOP` there (a logistic model on `mid_margin`: is the crossing's middle the colour of the
wire that runs on, or the stem's?).

The committed trees and `tees.TOP` (issue 16, round 18; refitted in round 23, with round 22's wire
network and the refitted crossing trees) came from the scenes `tools/fit_crossings.py` uses (the wire
network's training seeds, the scenes it was not trained on; never the measured sets; 4686
T-junctions, 922 real; held-out third ROC AUC 0.855):

    python tools/fit_tees.py /tmp/train_photo:400 /tmp/train_photo23 /tmp/train_classic:60 /tmp/train_classic25

Since round 25 the shared bands under `min_crossing_confidence` are not reported, so more of
these T-junctions count as real: the same command now collects 4765 (960 real; held-out ROC AUC
0.859) and gives other trees and TOP = (0.1619, 1.8986). Refitted so, the development sets moved
from 836 found / 31 false / 61 missed to 837 / 33 / 60 (docs/evaluation.md): round 23's trees
were kept. After round 34 (the candidates and the mask changed again) it collects 5244 (1050
real; held-out ROC AUC 0.854) and gives TOP = (0.1619, 1.8079); refitted so, the development sets
moved from 848 / 24 / 49 to 843 / 26 / 54, and round 23's trees stay.
"""

from __future__ import annotations

import json
import os
import sys
from multiprocessing import Pool

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from fit_crossings import arguments, boosted, held_out, images, write_trees  # noqa: E402
from fit_wires import auc  # noqa: E402

import detector  # noqa: E402
from detector.strands import tees  # noqa: E402
from detector.strands.method import working_px, working_size  # noqa: E402
from detector.trace import Recorder  # noqa: E402
from tangle_viz.evaluation import metrics  # noqa: E402

# the walk of no tree: log-odds -100, so that no T-junction is kept while collecting
_NONE = {
    "feature": np.full((1, 1), -1),
    "threshold": np.zeros((1, 1)),
    "left": np.zeros((1, 1), np.int64),
    "right": np.zeros((1, 1), np.int64),
    "value": np.zeros((1, 1)),
    "baseline": -100.0,
    "depth": 0,
}


def _start():
    """A worker's start: no T-junction is kept (the tangles are the candidates' and bands')."""
    tees.trees = lambda path=tees.TREES_PATH: _NONE


def _fold(a: float, b: float) -> float:
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def junctions(job):
    """(features, labels, the wire that runs on is on top: 1 / 0, -1 unknown) of one image."""
    folder, e = job
    img = cv2.imread(os.path.join(folder, e["image"]))
    truth = json.load(open(os.path.join(folder, e["truth"])))["crossings"]
    rec = Recorder()
    r = detector.detect(img, detector.Params().with_updates(strands_thin_strand_confidence=0.0), trace=rec)
    w, h = working_size(img.shape)  # the trace's pixels: the truths are taken there
    at = np.array([working_px(t["x"], t["y"], img.shape) for t in truth]).reshape(-1, 2)
    found = np.array([working_px(t.x, t.y, img.shape) for t in r.tangles]).reshape(-1, 2)
    radius = metrics.match_radius_px(w, h)
    matched = {m.truth for m in metrics.match([tuple(p) for p in at], [tuple(p) for p in found], radius)}
    X, y, top = [], [], []
    for t in rec.of("junctions")[0]["tees"]:
        if not t.judged:  # failed a geometric test: the trees never see it
            continue
        d = np.hypot(at[:, 0] - t.x, at[:, 1] - t.y) if len(at) else np.array([np.inf])
        k = int(np.argmin(d))
        real = bool(d[k] < radius) and k not in matched
        X.append([t.features[n] for n in tees.FEATURES])
        y.append(int(real))
        over, under = (truth[k].get("over_angle_deg"), truth[k].get("under_angle_deg")) if real else (None, None)
        known = over is not None and under is not None
        top.append(int(_fold(t.runs_on_deg, over) < _fold(t.runs_on_deg, under)) if known else -1)
    return X, y, top


def collect(specs, jobs):
    work = images(specs)
    X, y, top, ids = [], [], [], []
    with Pool(jobs, initializer=_start) as pool:
        for k, (xs, ys, ts) in enumerate(pool.imap(junctions, work, chunksize=4)):
            X += xs
            y += ys
            top += ts
            ids += [k] * len(ys)
    X = np.array(X, float).reshape(-1, len(tees.FEATURES))
    return X, np.array(y), np.array(top), np.array(ids), len(work)


def main(argv=None) -> int:
    from sklearn.linear_model import LogisticRegression

    args = arguments(__doc__, tees.TREES_PATH).parse_args(argv)
    X, y, top, ids, n_images = collect(args.folders, args.jobs)
    if args.save:
        np.savez(args.save, X=X, y=y, top=top, ids=ids, features=np.array(tees.FEATURES))

    def fit(X, y):
        return boosted(X, y, tees.FEATURES, tees.MONOTONE)

    test = held_out(ids, args.seed)
    p = fit(X[~test], y[~test]).predict_proba(X[test])[:, 1]
    yt = y[test]
    print(
        f"{len(y)} T-junctions ({int(y.sum())} real) of {n_images} images; held-out third: "
        f"ROC AUC {auc(p, yt, np.ones(len(yt))):.4f}"
    )
    for t in (0.25, 0.4, 0.5):
        k = p >= t
        print(f"  P >= {t}: {int(yt[k].sum())} real kept of {int(yt.sum())}, {int((yt[k] == 0).sum())} false")
    write_trees(fit(X, y), X, tees.FEATURES, args.out)
    known = (y == 1) & (top >= 0)
    margin = X[known, list(tees.FEATURES).index("mid_margin")]
    on_top = LogisticRegression(C=1e4).fit(margin[:, None], top[known])
    a, b = float(on_top.intercept_[0]), float(on_top.coef_[0, 0])
    said = (a + b * margin >= 0) == (top[known] == 1)
    print(
        f"the wire that runs on is on top at {int(top[known].sum())} of {int(known.sum())} real T-junctions; "
        f"by mid_margin: TOP = ({a:.4f}, {b:.4f}), right at {int(said.sum())}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
