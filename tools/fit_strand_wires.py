"""Fit the traced strands' wire_confidence, P(a strand is a wire) (`detector.strands.tracing`; developer tool).

Data: every traced strand of each image of `tangle-viz synth` folders (with their `_label.png`
files), none dropped (`strands_min_strand_confidence` 0) and no tangle left out for a printed
line (`strands_thin_strand_confidence` 0, as when the weights were fitted); a strand is a *wire* when at least half
its points lie within 2 px of a drawn wire's label, *not a wire* when at most a fifth do (mixed
ones are left out). The model: a logistic regression on `tracing.strand_features`
(`fit_wires.fit_logistic`, a small L2 penalty, each strand weighted alike), fitted on two thirds of
the images and scored on the held-out third, then refitted on all and printed as
`STRAND_INTERCEPT` / `STRAND_MODEL` to paste into `detector/strands/tracing.py`.

The committed weights (issue 16, round 27) came from scenes the wire network was never trained
on and that no measured set holds:

    tangle-viz synth /tmp/fit71 --n 300 --seed 71 --backgrounds photo
    tangle-viz synth /tmp/fit73 --n 120 --seed 73
    python tools/fit_strand_wires.py /tmp/fit71 /tmp/fit73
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

from fit_wires import auc, fit_logistic  # noqa: E402

import detector  # noqa: E402
from detector.strands.method import working_size  # noqa: E402
from detector.strands.tracing import STRAND_FEATURES  # noqa: E402
from detector.trace import Recorder  # noqa: E402


def strands_of(job) -> list[tuple[list[float], int, bool]]:
    """(features, wire 1/0, crosses something) of every traced strand of one image."""
    folder, e = job
    cv2.setNumThreads(1)
    img = cv2.imread(os.path.join(folder, e["image"]), cv2.IMREAD_COLOR)
    label = cv2.imread(os.path.join(folder, e["label"]), cv2.IMREAD_UNCHANGED)
    label = cv2.resize(label, working_size(img.shape), interpolation=cv2.INTER_NEAREST)  # the trace's pixels
    near = cv2.dilate((label > 0).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    h, w = near.shape
    rec = Recorder()
    detector.detect(
        img,
        detector.Params().with_updates(strands_min_strand_confidence=0.0, strands_thin_strand_confidence=0.0),
        trace=rec,
    )
    ev = rec.of("strands")
    out = []
    for s in ev[0]["strands"] if ev else ():
        if not s.features:
            continue
        q = s.points.round().astype(int)
        on = near[q[:, 1].clip(0, h - 1), q[:, 0].clip(0, w - 1)].mean()
        if 0.2 < on < 0.5:
            continue
        out.append(([s.features[k] for k in STRAND_FEATURES], int(on >= 0.5), bool(s.crossings)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--limit", type=int, default=1000, help="images per folder")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="split of the images into fit and held-out")
    args = ap.parse_args(argv)
    jobs = []
    for folder in args.folders:
        with open(os.path.join(folder, "dataset.json")) as f:
            jobs += [(folder, e) for e in json.load(f)["images"][: args.limit]]
    with Pool(args.jobs) as pool:
        per_image = pool.map(strands_of, jobs, chunksize=4)
    X = np.array([f for rows in per_image for f, _, _ in rows], float).reshape(-1, len(STRAND_FEATURES))
    y = np.array([v for rows in per_image for _, v, _ in rows], float)
    crossed = np.array([c for rows in per_image for _, _, c in rows], bool)
    ids = np.array([k for k, rows in enumerate(per_image) for _ in rows])
    w = np.ones(len(y))
    held = np.random.default_rng(args.seed).permutation(len(jobs))[: len(jobs) // 3]
    test = np.isin(ids, held)
    b0, coef = fit_logistic(X[~test], y[~test], w[~test])
    p = 1 / (1 + np.exp(-(b0 + X[test] @ coef)))
    yt, free = y[test], ~crossed[test]
    drop = free & (p < 0.5)
    print(
        f"{len(y)} strands ({int(y.sum())} wires), {len(jobs)} images; held-out third: AUC {auc(p, yt, w[test]):.3f}; "
        f"of its {int(free.sum())} strands that cross nothing, {int((free & (yt == 0)).sum())} not wires: "
        f"below 0.5 {int((drop & (yt == 0)).sum())} of those and {int((drop & (yt == 1)).sum())} wires"
    )
    for k, name in enumerate(STRAND_FEATURES):
        print(f"  {name:12s} alone: AUC {auc(X[:, k], y, w):.3f}")
    b0, coef = fit_logistic(X, y, w)
    print(f"\nSTRAND_INTERCEPT = {b0:.4f}\nSTRAND_MODEL = ({', '.join(f'{c:.4f}' for c in coef)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
