"""Calibrate the crossing_confidence of shared-band crossings (`detector.strands.bands`; developer tool).

Every kept shared band of each image of `tangle-viz synth` folders is a real crossing when a true
crossing lies within the evaluation's matching radius (20 px at 640x480, scaled by the diagonal).
Their share of real crossings, with one real and one false added (Laplace's rule: a handful of
bands moves it little), is printed for the images where the wire network was not asked (a plain
floor) and for those where it was (a busy floor).

The committed values (`BAND_CROSSING_CONFIDENCE` where the network was not asked,
`BAND_CROSSING_CONFIDENCE_BUSY` where it was) came from scenes of the wire network's training
seeds, more of them than it was trained on (never the measured sets):

    tangle-viz synth /tmp/train_photo --n 640 --seed 3 --backgrounds photo
    tangle-viz synth /tmp/train_classic --n 300 --seed 5
    python tools/fit_bands.py /tmp/train_photo /tmp/train_classic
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
from detector.strands.method import working_px, working_size  # noqa: E402
from detector.trace import Recorder  # noqa: E402
from tangle_viz.evaluation.metrics import match_radius_px  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", help="tangle-viz synth folders")
    args = ap.parse_args()
    counts = {True: [0, 0], False: [0, 0]}  # network asked: [real, kept]
    for folder in args.folders:
        with open(os.path.join(folder, "dataset.json")) as f:
            entries = json.load(f)["images"]
        for e in entries:
            img = cv2.imread(os.path.join(folder, e["image"]), cv2.IMREAD_COLOR)
            with open(os.path.join(folder, e["truth"])) as f:
                truth = json.load(f)["crossings"]
            rec = Recorder()
            detector.detect(img, trace=rec)
            asked = rec.of("strand_mask")[0]["probability"] is not None
            radius = match_radius_px(*working_size(img.shape))  # the trace's pixels: the truths are taken there
            at = [working_px(c["x"], c["y"], img.shape) for c in truth]
            for b in rec.of("junctions")[0]["bands"]:
                if b.kept:
                    real = any(np.hypot(x - b.x, y - b.y) <= radius for x, y in at)
                    counts[asked][0] += int(real)
                    counts[asked][1] += 1
    for asked, (real, kept) in counts.items():
        name = "BAND_CROSSING_CONFIDENCE" + ("_BUSY" if asked else "")
        where = "the network asked" if asked else "the network not asked"
        print(f"{name} = {(real + 1) / (kept + 2):.2f}  # {where}: {real} of {kept} kept bands real")
    return 0


if __name__ == "__main__":
    sys.exit(main())
