"""Calibrate the crossing_confidence of shared-band crossings (`detector.strands.bands`; developer tool).

Every kept shared band of each image of `tangle-viz synth` folders is a real crossing when a true
crossing lies within the evaluation's matching radius (20 px at 640x480, scaled by the diagonal).
Where the wire network was asked (a busy floor), P(real) is fitted as a logistic function of the
band's `swap` (how far its colours swap sides through the junction; `fit_wires.fit_logistic`,
no penalty): `BAND_BUSY`. Where it was not (a plain floor), the share of real bands, with one
real and one false added (Laplace's rule: a handful of bands moves it little), is printed.

The committed `BAND_BUSY` (issue 16, round 25) came from scenes the wire network was never
trained on, those `tools/fit_crossings.py` documents (never the measured sets; 191 kept bands,
all where the network was asked, 132 real):

    python tools/fit_bands.py /tmp/train_photo23 /tmp/train_classic25

`BAND_CROSSING_CONFIDENCE` (the plain floor) came from round 8's scenes (seeds 3, 640 photo, and
5, 300 classic); with round 22's network no kept band of those lies where it was not asked.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from multiprocessing import Pool

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from fit_wires import fit_logistic  # noqa: E402

import detector  # noqa: E402
from detector.strands.method import working_px, working_size  # noqa: E402
from detector.trace import Recorder  # noqa: E402
from tangle_viz.evaluation.metrics import match_radius_px  # noqa: E402


def bands_of(job) -> list[tuple[bool, bool, float]]:
    """(network asked, real, swap) of every kept band of one image."""
    folder, e = job
    img = cv2.imread(os.path.join(folder, e["image"]), cv2.IMREAD_COLOR)
    with open(os.path.join(folder, e["truth"])) as f:
        truth = json.load(f)["crossings"]
    rec = Recorder()
    detector.detect(img, trace=rec)
    asked = rec.of("strand_mask")[0]["probability"] is not None
    radius = match_radius_px(*working_size(img.shape))  # the trace's pixels: the truths are taken there
    at = [working_px(c["x"], c["y"], img.shape) for c in truth]
    return [
        (asked, any(np.hypot(x - b.x, y - b.y) <= radius for x, y in at), b.swap)
        for b in rec.of("junctions")[0]["bands"]
        if b.kept
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", help="tangle-viz synth folders")
    ap.add_argument("--jobs", type=int, default=os.cpu_count(), help="processes (default: every core)")
    args = ap.parse_args()
    work = []
    for folder in args.folders:
        with open(os.path.join(folder, "dataset.json")) as f:
            work += [(folder, e) for e in json.load(f)["images"]]
    with Pool(args.jobs) as pool:
        found = [b for bands in pool.imap(bands_of, work, chunksize=4) for b in bands]
    plain = [real for asked, real, _ in found if not asked]
    if plain:
        real, kept = sum(plain), len(plain)
        share = (real + 1) / (kept + 2)
        print(f"BAND_CROSSING_CONFIDENCE = {share:.2f}  # the network not asked: {real} of {kept} real")
    else:
        print("BAND_CROSSING_CONFIDENCE: no kept band where the network was not asked")
    busy = np.array([(real, swap) for asked, real, swap in found if asked], float).reshape(-1, 2)
    if len(busy) < 2 or busy[:, 0].min() == busy[:, 0].max():
        print(f"BAND_BUSY: {len(busy)} kept bands where the network was asked: too few to fit")
        return 0
    a, (b,) = fit_logistic(busy[:, 1:], busy[:, 0], np.ones(len(busy)), l2=0.0)
    p = 1.0 / (1.0 + np.exp(-(a + b * busy[:, 1])))
    keep = p >= 0.5
    print(
        f"BAND_BUSY = ({a:.4f}, {b:.4f})  # the network asked: {len(busy)} kept bands, {int(busy[:, 0].sum())} real;"
        f" P >= 0.5 from swap {-a / b:.2f}: {int(busy[keep, 0].sum())} real and {int((1 - busy[keep, 0]).sum())}"
        " false kept"
    )
    print(f"  P at swap 0.3, 1.0, 2.0: {', '.join(f'{1 / (1 + math.exp(-(a + b * s))):.2f}' for s in (0.3, 1.0, 2.0))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
