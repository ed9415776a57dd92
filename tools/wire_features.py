"""Measure how well each wire-mask branch feature tells wire from background (developer tool).

For every skeleton branch of the raw (Otsu) wire mask of each image of a labelled data set
(a `tangle-viz synth` folder: its `_label.png` files), the branch is *wire* when at least 80 %
of its pixels lie on a strand's label and *background* when at most 20 % do; the rest are
mixed and left out. Prints, per feature, the ROC AUC of wire against background (weighted by
branch length: a long branch holds more mask) and the share of each class that a threshold
keeps, so that `detector.params`' wire-mask thresholds are set on measurements.

    python tools/wire_features.py /tmp/pdev --limit 40 [--threshold strands_min_tube_contrast=4]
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
from detector.strands.method import working_size  # noqa: E402
from detector.trace import Recorder  # noqa: E402


def branch_rows(folder: str, limit: int, params):
    index = json.load(open(os.path.join(folder, "dataset.json")))
    rows = []
    for e in index["images"][:limit]:
        img = cv2.imread(os.path.join(folder, e["image"]))
        label = cv2.imread(os.path.join(folder, e["label"]), cv2.IMREAD_UNCHANGED)
        label = cv2.resize(label, working_size(img.shape), interpolation=cv2.INTER_NEAREST)  # the trace's pixels
        truth = label > 0
        # a pixel near a strand counts as on it: the mask's rim is a pixel or two off the label's
        near = cv2.dilate(truth.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        rec = Recorder()
        detector.detect(img, params, trace=rec)
        judged = rec.of("wires")  # none where the network's mask was used: its branches are not judged
        for v in judged[0]["branches"] if judged else ():
            on = near[v.path[:, 1], v.path[:, 0]].mean()
            cls = 1 if on >= 0.8 else 0 if on <= 0.2 else None
            if cls is None:
                continue
            rows.append(
                {
                    "wire": cls,
                    "length": v.length_px,
                    "tube_contrast": v.tube_contrast,
                    "width_px": v.width_px,
                    "width_spread": v.width_spread,
                    "elongation": v.length_px / max(v.width_px, 1.0),
                    **v.features,
                }
            )
    return rows


def weighted_auc(x, y, w) -> float:
    order = np.argsort(x, kind="stable")
    x, y, w = x[order], y[order], w[order]
    pos, neg = w * (y == 1), w * (y == 0)
    cneg = np.cumsum(neg) - neg  # negatives strictly below (ties handled roughly)
    return float((pos * (cneg + 0.5 * neg)).sum() / max(pos.sum() * neg.sum(), 1e-9))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("folder")
    ap.add_argument("--limit", type=int, default=40)
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE parameters")
    args = ap.parse_args(argv)
    updates = {k: float(v) for k, v in (s.split("=", 1) for s in args.set)}
    params = detector.Params().with_updates(strands_min_wire_probability=1e-9, **updates)  # judge, keep all

    rows = branch_rows(args.folder, args.limit, params)
    y = np.array([r["wire"] for r in rows])
    w = np.array([r["length"] for r in rows])
    print(
        f"{len(rows)} branches: {int(y.sum())} wire ({w[y == 1].sum():.0f} px), "
        f"{int((1 - y).sum())} background ({w[y == 0].sum():.0f} px)"
    )
    for k in rows[0]:
        if k in ("wire",):
            continue
        x = np.array([r[k] for r in rows], float)
        auc = weighted_auc(x, y, w)
        qs = {c: np.percentile(x[y == c], [10, 50, 90]).round(2).tolist() for c in (1, 0) if (y == c).any()}
        print(f"{k:15s} AUC {auc:.3f}  wire p10/50/90 {qs.get(1)}  background {qs.get(0)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
