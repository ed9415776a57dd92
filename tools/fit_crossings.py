"""Fit `detector.strands.crossing`'s P(real crossing) trees (developer tool; needs the `train` extra).

Data: every crossing candidate of the `strands` method (with `min_crossing_confidence` 0: none
dropped) on the images of `tangle-viz synth` folders (FOLDER or FOLDER:START to skip the first
images); a candidate is *real* when the evaluation's one-to-one matching
(`tangle_viz.evaluation.metrics.match`, 20 px at 640x480 scaled by the diagonal) pairs it with a
true crossing, *false* when no true crossing is within twice that radius (a second candidate of a
matched crossing is left out: `one_per_crossing` keeps one of the two). The model: scikit-learn's
histogram gradient boosting on `crossing.FEATURES` (log loss, the fixed settings of `MODEL`, ten
measurements held monotone (`MONOTONE`), no early stopping, random_state 0: the same data give
the same trees). Fitted on two thirds of the images and scored on the held-out third (ROC AUC,
and how many real and false candidates a threshold keeps, beside the logistic model on the first
six features used before), then refitted on all and written as JSON (`--out`, by default
`detector/strands/crossing_trees.json`), each tree's walk checked against scikit-learn's own
probabilities.

The committed trees (issue 16, round 17; refitted in round 23, with round 22's wire network) came
from scenes of the wire network's training seeds, the scenes it was not trained on
(`tools/train_wire_net.py` uses the first 400 of seed 3 and the first 60 of seed 5), never the
measured sets (16236 candidates, 1079 false; held-out third ROC AUC 0.974):

    tangle-viz synth /tmp/train_photo --n 1600 --seed 3 --backgrounds photo
    tangle-viz synth /tmp/train_photo23 --n 3000 --seed 23 --backgrounds photo
    tangle-viz synth /tmp/train_classic --n 500 --seed 5
    tangle-viz synth /tmp/train_classic25 --n 600 --seed 25
    python tools/fit_crossings.py /tmp/train_photo:400 /tmp/train_photo23 /tmp/train_classic:60 /tmp/train_classic25

Since then the candidates have changed (issue 16, rounds 28-34: pairs by colour, touching wires
and off-mask meetings rejected, 5-way junctions, deeper shadows out of the mask): the same command
now collects 16046 candidates (894 false; held-out third ROC AUC 0.9687) and gives other trees.
Refitted so, the development sets moved from 848 found / 24 false / 49 missed to 848 / 31 / 48
(docs/evaluation.md, round 34): round 23's trees were kept.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from multiprocessing import Pool

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from fit_wires import auc  # noqa: E402

import detector  # noqa: E402
from detector.strands import crossing, method  # noqa: E402
from detector.strands.method import working_px, working_size  # noqa: E402
from detector.trace import Recorder  # noqa: E402
from tangle_viz.evaluation import metrics  # noqa: E402

MODEL = dict(max_iter=200, learning_rate=0.05, max_depth=4, min_samples_leaf=30, l2_regularization=1.0)
# What a real crossing has more of (+1) or less of (-1), whatever the others: the trees are held to
# it (scikit-learn's monotonic_cst), so that a measurement the training scenes did not pair with the
# rest (an arm of no wire, a strand bent back on itself) cannot raise P(real crossing)
MONOTONE = {
    "arm_wire": 1,
    "arm_width_ratio": -1,
    "strand_width_ratio": -1,
    "bend": -1,
    "top_margin": 1,
    "colour_within": -1,
    **{f"arm_net_{k}": 1 for k in range(4)},
}
OLD = (-1.8436, (2.4835, -1.1953, -2.2230, -0.0232, 0.0117, 3.4787))  # round 11's logistic model


def _start():
    """A worker's start: where crossing.FEATURES changed since the committed trees were fitted,
    candidates are scored 0.5 while collecting (their features do not depend on it)."""
    try:
        crossing.trees()
    except ValueError:
        method.crossing_confidence = lambda feats: 0.5


def candidates(job):
    """(features, labels) of one image's candidates: 1 real, 0 false, -1 a second candidate."""
    folder, e = job
    img = cv2.imread(os.path.join(folder, e["image"]))
    truth = json.load(open(os.path.join(folder, e["truth"])))["crossings"]
    rec = Recorder()
    detector.detect(img, detector.Params().with_updates(min_crossing_confidence=0.0), trace=rec)
    cues = rec.of("cues")
    w, h = working_size(img.shape)  # the trace's pixels: the truths are taken there
    pts = [(c["candidate"].x, c["candidate"].y) for c in cues]
    at = np.array([working_px(t["x"], t["y"], img.shape) for t in truth]).reshape(-1, 2)
    r = metrics.match_radius_px(w, h)
    matched = {m.tangle for m in metrics.match([tuple(p) for p in at], pts, r)}
    X, y = [], []
    for j, (x, yy) in enumerate(pts):
        X.append(crossing.feature_vector(cues[j]["crossing_features"]))
        near = len(at) and np.hypot(at[:, 0] - x, at[:, 1] - yy).min() < 2 * r
        y.append(1 if j in matched else (-1 if near else 0))
    return X, y


def images(specs) -> list:
    """(folder, index entry) of every image of the `tangle-viz synth` folders, FOLDER or FOLDER:START."""
    work = []
    for spec in specs:
        folder, _, start = spec.partition(":")
        index = json.load(open(os.path.join(folder, "dataset.json")))["images"]
        work += [(folder, e) for e in index[int(start or 0) :]]
    return work


def collect(specs, jobs):
    work = images(specs)
    X, y, ids = [], [], []
    with Pool(jobs, initializer=_start) as pool:
        for k, (xs, ys) in enumerate(pool.imap(candidates, work, chunksize=4)):
            X += xs
            y += ys
            ids += [k] * len(ys)
    X, y, ids = np.array(X).reshape(-1, len(crossing.FEATURES)), np.array(y), np.array(ids)
    keep = y >= 0
    return X[keep], y[keep], ids[keep], len(work)


def export(model, features=crossing.FEATURES) -> dict:
    """The fitted trees, on `features`, as `crossing.trees` reads them."""
    out, depth = [], 0
    for (tree,) in model._predictors:
        nodes = tree.nodes
        leaf = nodes["is_leaf"].astype(bool)
        depth = max(depth, int(nodes["depth"].max()))
        out.append(
            {
                "feature": np.where(leaf, -1, nodes["feature_idx"]).tolist(),
                "threshold": [float(v) for v in nodes["num_threshold"]],
                "left": nodes["left"].tolist(),
                "right": nodes["right"].tolist(),
                "value": [float(v) for v in nodes["value"]],
            }
        )
    baseline = float(np.ravel(model._baseline_prediction)[0])
    return {"features": list(features), "baseline": baseline, "depth": depth, "trees": out}


def boosted(X, y, features, monotone):
    """scikit-learn's histogram gradient boosting with `MODEL`'s settings fitted to (X, y), the
    features of `monotone` ({name: +1 or -1}) held monotone."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    held = [monotone.get(f, 0) for f in features]
    model = HistGradientBoostingClassifier(**MODEL, monotonic_cst=held, early_stopping=False, random_state=0)
    return model.fit(X, y)


def arguments(doc: str, out: str) -> argparse.ArgumentParser:
    """The command line both fitting tools share: folders, --out (by default `out`), --jobs, --seed,
    --save."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", help="tangle-viz synth folders, FOLDER or FOLDER:START")
    ap.add_argument("--out", default=out)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="which third of the images is held out")
    ap.add_argument("--save", help="also write the collected measurements as .npz here")
    return ap


def held_out(ids: np.ndarray, seed: int) -> np.ndarray:
    """Which rows belong to the held-out third of the images (`ids`: each row's image)."""
    return np.isin(ids, np.random.default_rng(seed).permutation(ids.max() + 1)[: (ids.max() + 1) // 3])


def main(argv=None) -> int:
    args = arguments(__doc__, crossing.TREES_PATH).parse_args(argv)
    X, y, ids, n_images = collect(args.folders, args.jobs)
    if args.save:
        np.savez(args.save, X=X, y=y, ids=ids, features=np.array(crossing.FEATURES))

    def fit(X, y):
        return boosted(X, y, crossing.FEATURES, MONOTONE)

    test = held_out(ids, args.seed)
    p = fit(X[~test], y[~test]).predict_proba(X[test])[:, 1]
    old = 1 / (1 + np.exp(-(OLD[0] + X[test][:, :6] @ np.array(OLD[1]))))
    yt, ones = y[test], np.ones(int(test.sum()))
    print(
        f"{len(y)} candidates ({int(y.sum())} real) of {n_images} images; held-out third: "
        f"ROC AUC {auc(p, yt, ones):.4f} (the logistic model on the first six: {auc(old, yt, ones):.4f})"
    )
    for t in (0.1, 0.25, 0.4, 0.5):
        print(
            f"  P >= {t}: keeps {(p[yt == 1] >= t).mean():.1%} of the real, {(p[yt == 0] >= t).mean():.1%} of the "
            f"false (the logistic model: {(old[yt == 1] >= t).mean():.1%}, {(old[yt == 0] >= t).mean():.1%})"
        )
    write_trees(fit(X, y), X, crossing.FEATURES, args.out)
    return 0


def write_trees(model, X, features, out: str) -> None:
    """The fitted trees written to `out` as `crossing.trees` reads them, once their walk gives
    scikit-learn's own probabilities at every row of `X`."""
    trees = export(model, features)
    tmp = out + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(trees, fh, separators=(",", ":"))
    crossing.trees.cache_clear()
    walked = np.array([crossing.tree_logit(crossing.trees(tmp, tuple(features)), x) for x in X])
    gap = np.abs(1 / (1 + np.exp(-walked)) - model.predict_proba(X)[:, 1]).max()
    if gap > 1e-6:
        os.unlink(tmp)
        raise SystemExit(f"the exported trees differ from scikit-learn's by {gap:.2g}")
    os.replace(tmp, out)
    print(f"{len(trees['trees'])} trees of depth {trees['depth']} -> {out} (gap to scikit-learn {gap:.1g})")


if __name__ == "__main__":
    sys.exit(main())
