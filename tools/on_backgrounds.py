"""Lay the real wires of an instance-label set on busy backgrounds (developer tool).

    python tools/on_backgrounds.py ../shared/data/mbest OUT [--seed 0] [--every 1]
    tangle-viz eval OUT/S2 --jobs 2

The mBEST photographs are tubes on plain black: every one of them is easy to cut out, none says
how the method does where it matters most (issue 16: a user's own floor). Each photograph's
wires (its label image, non-zero = wire; grown by one pixel and softened, so that the tubes'
dark rims come along) are laid on a floor of `tangle-viz synth --backgrounds photo`
(`tangle_viz.scenes.backgrounds`: a crop of a bundled photograph, a print, with blobs and printed
lines on it), and on six of ten floors they cast a soft shadow. The wires, their shading and
their crossings are real; the label image is written beside the new photograph unchanged, so
`eval` derives the same truths as for the original. Writes OUT/SET/images/NAME.jpg (JPEG quality
92), OUT/SET/labels/NAME.png and OUT/SET/floors.json (each floor: what it is) for every
SET/images/NAME under DIR. The same seed gives the same
files. Needs scikit-image (`pip install -e '.[photos]'`). The data stay outside the project: write
OUT to a scratch folder. Issue 16, round 21 (docs/evaluation.md).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
from collections import Counter

import cv2
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from tangle_viz.scenes import backgrounds  # noqa: E402


def composite(rng, img: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, dict]:
    """The wires of `img` (BGR uint8, wires where `labels` > 0 on a dark floor) on a new floor."""
    h, w = labels.shape
    kind = backgrounds.pick_kind(rng)
    floor, info = backgrounds.make(rng, kind, (w, h))
    wire = (labels > 0).astype(np.uint8)
    rgbs = [tuple(int(v) for v in img[labels == i].mean(0)[::-1]) for i in np.unique(labels) if i]
    floor, info["distractors"] = backgrounds.distractors(rng, floor, (w, h), rgbs)
    if rng.random() < 0.6:  # the wires' own shadow, offset away from a light
        angle = rng.uniform(0, 2 * np.pi)
        reach = rng.uniform(2, 8)
        move = np.float32([[1, 0, reach * np.cos(angle)], [0, 1, reach * np.sin(angle)]])
        shade = cv2.warpAffine(wire.astype(np.float32), move, (w, h))
        shade = cv2.GaussianBlur(shade, (0, 0), rng.uniform(2, 6))
        depth = rng.uniform(0.3, 0.6)
        floor = floor * (1 - depth * shade)[..., None]
        info["wire_shadow"] = {"px": round(float(reach), 1), "depth": round(float(depth), 2)}
    alpha = cv2.GaussianBlur(cv2.dilate(wire, np.ones((3, 3), np.uint8)).astype(np.float32), (0, 0), 0.7)
    out = img.astype(np.float32) * alpha[..., None] + floor * (1 - alpha[..., None])
    info["kind"] = kind
    return np.clip(out, 0, 255).round().astype(np.uint8), info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", help="a folder of instance-label sets, e.g. ../shared/data/mbest")
    ap.add_argument("out", help="where the new sets go (a scratch folder)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every", type=int, default=1, help="every Nth photograph of each set")
    args = ap.parse_args(argv)
    if not backgrounds.available():
        print("on_backgrounds: needs scikit-image: pip install -e '.[photos]'", file=sys.stderr)
        return 2
    sets = sorted(d for d in glob.glob(os.path.join(args.folder, "*")) if os.path.isdir(os.path.join(d, "images")))
    if not sets:
        print(f"on_backgrounds: no SET/images under {args.folder}", file=sys.stderr)
        return 2
    for k, d in enumerate(sets):
        name = os.path.basename(d)
        os.makedirs(os.path.join(args.out, name, "images"), exist_ok=True)
        os.makedirs(os.path.join(args.out, name, "labels"), exist_ok=True)
        files = sorted(glob.glob(os.path.join(d, "images", "*")))[:: args.every]
        floors = {}
        for i, f in enumerate(files):
            stem = os.path.splitext(os.path.basename(f))[0]
            labels = cv2.imread(os.path.join(d, "labels", stem + ".png"), cv2.IMREAD_UNCHANGED)
            img = cv2.imread(f, cv2.IMREAD_COLOR)
            if labels is None or img is None:
                continue
            labels = labels if labels.ndim == 2 else labels[..., 0]
            rng = np.random.default_rng([args.seed, k, i])
            out, info = composite(rng, img, labels)
            floors[stem] = info
            cv2.imwrite(os.path.join(args.out, name, "images", stem + ".jpg"), out, [cv2.IMWRITE_JPEG_QUALITY, 92])
            cv2.imwrite(os.path.join(args.out, name, "labels", stem + ".png"), labels)
        with open(os.path.join(args.out, name, "floors.json"), "w") as fh:
            json.dump(floors, fh, indent=1, default=float)
        kinds = Counter(info["kind"] for info in floors.values())
        print(f"{name}: {len(files)} photographs, floors {dict(sorted(kinds.items()))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
