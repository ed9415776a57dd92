"""Fit `detector.strands.wires`' P(wire) model of a skeleton branch (developer tool).

Data: every skeleton branch of the raw (Otsu) wire mask of each image of `tangle-viz synth`
folders (with their `_label.png` files); a branch is *wire* when at least 80 % of its pixels lie
within 2 px of a strand's label, *background* when at most 20 % do (mixed ones are left out).
The model: a logistic regression on `wires.feature_vector` (the measurements, transformed and
clipped), each branch weighted by its length (a long branch holds more of the mask), with a
small L2 penalty; fitted on two thirds of the images, scored on the held-out third, then
refitted on all and printed as `WIRE_INTERCEPT` / `WIRE_MODEL` to paste into
`detector/strands/wires.py`.

The committed weights came from:

    tangle-viz synth /tmp/train_photo --n 40 --seed 3 --backgrounds photo
    tangle-viz synth /tmp/train_classic --n 40 --seed 5
    python tools/fit_wires.py /tmp/train_photo /tmp/train_classic

(seeds kept apart from the measured sets: classic seed 0, photo seeds 1 (development) and 2
(the README's numbers)).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import detector  # noqa: E402
from detector.strands import wires  # noqa: E402
from detector.strands.method import working_size  # noqa: E402
from detector.trace import Recorder  # noqa: E402


def collect(folders, limit):
    """(X, y, weight, image id) of every labelled branch."""
    params = detector.Params().with_updates(strands_min_wire_probability=1e-12)  # judge every branch, drop none
    X, y, wt, img_id = [], [], [], []
    k = 0
    for folder in folders:
        index = json.load(open(os.path.join(folder, "dataset.json")))
        for e in index["images"][:limit]:
            img = cv2.imread(os.path.join(folder, e["image"]))
            label = cv2.imread(os.path.join(folder, e["label"]), cv2.IMREAD_UNCHANGED)
            label = cv2.resize(label, working_size(img.shape), interpolation=cv2.INTER_NEAREST)  # the trace's pixels
            near = cv2.dilate((label > 0).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
            rec = Recorder()
            detector.detect(img, params, trace=rec)
            judged = rec.of("wires")  # none where the network's mask was used: its branches are not judged
            for v in judged[0]["branches"] if judged else ():
                on = near[v.path[:, 1], v.path[:, 0]].mean()
                if 0.2 < on < 0.8:
                    continue
                X.append(wires.feature_vector(v.features))
                y.append(1 if on >= 0.8 else 0)
                wt.append(v.length_px)
                img_id.append(k)
            k += 1
    return np.array(X), np.array(y), np.array(wt, float), np.array(img_id)


def fit_logistic(X, y, w, l2=1e-3, iters=50):
    """Weighted logistic regression with intercept by Newton's method (IRLS)."""
    A = np.hstack([np.ones((len(X), 1)), X])
    mu, sd = A.mean(0), A.std(0)
    mu[0], sd[0] = 0.0, 1.0
    sd[sd == 0] = 1.0
    Z = (A - mu) / sd
    beta = np.zeros(A.shape[1])
    wn = w / w.mean()
    for _ in range(iters):
        p = 1 / (1 + np.exp(-np.clip(Z @ beta, -50, 50)))
        g = Z.T @ (wn * (p - y)) + l2 * len(y) * np.r_[0, beta[1:]]
        H = (Z * (wn * p * (1 - p))[:, None]).T @ Z + l2 * len(y) * np.diag(np.r_[0, np.ones(len(beta) - 1)])
        step = np.linalg.solve(H, g)
        beta -= step
        if np.abs(step).max() < 1e-8:
            break
    # back to the raw features' scale
    coef = beta[1:] / sd[1:]
    b0 = beta[0] - (coef * mu[1:]).sum()
    return b0, coef


def auc(score, y, w):
    order = np.argsort(score, kind="stable")
    y, w = y[order], w[order]
    pos, neg = w * (y == 1), w * (y == 0)
    below = np.cumsum(neg) - neg
    return float((pos * (below + 0.5 * neg)).sum() / max(pos.sum() * neg.sum(), 1e-12))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--limit", type=int, default=1000, help="images per folder")
    ap.add_argument("--seed", type=int, default=0, help="split of the images into fit and held-out")
    args = ap.parse_args(argv)
    X, y, w, ids = collect(args.folders, args.limit)
    rng = np.random.default_rng(args.seed)
    held = rng.permutation(ids.max() + 1)[: (ids.max() + 1) // 3]
    test = np.isin(ids, held)
    b0, coef = fit_logistic(X[~test], y[~test], w[~test])
    p = 1 / (1 + np.exp(-(b0 + X[test] @ coef)))
    keep = p >= 0.5
    wt, yt = w[test], y[test]
    print(
        f"{len(y)} branches ({int(y.sum())} wire), {ids.max() + 1} images; held-out third: "
        f"AUC {auc(p, yt, wt):.3f} (length-weighted); "
        f"at P >= 0.5 kept {wt[keep & (yt == 1)].sum() / wt[yt == 1].sum():.1%} "
        f"of the wire px and {wt[keep & (yt == 0)].sum() / max(wt[yt == 0].sum(), 1):.1%} of the background px"
    )
    for name in [m[0] for m in wires.WIRE_MODEL]:
        single = auc(X[:, [m[0] for m in wires.WIRE_MODEL].index(name)], y, w)
        print(f"  {name:14s} alone: AUC {single:.3f}")
    b0, coef = fit_logistic(X, y, w)
    print(f"\nWIRE_INTERCEPT = {b0:.4f}\nWIRE_MODEL = (")
    for (name, how, lo, hi, _), c in zip(wires.WIRE_MODEL, coef):
        print(f'    ("{name}", "{how}", {lo!r}, {hi!r}, {c:.4f}),')
    print(")")
    return 0


if __name__ == "__main__":
    sys.exit(main())
