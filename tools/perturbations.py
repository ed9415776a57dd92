"""How the default method's tangles hold up when the same photographs are changed (developer tool).

    python tools/perturbations.py ../shared/data/mbest [--every 3] [--sizes 0.15,0.12,0.1] [--labels-as-mask]

Every `--every`th photograph under DIR (`*/images/*`) is detected as it is, then shrunk, turned
grey, darkened, brightened, given noise, JPEG-compressed, defocused and turned a quarter; each
change's tangles are compared with the unchanged photograph's (positions mapped back, 15 px):
how many crossings are found again, how many with the same strand on top (over-strand angles
within 20 degrees), the tangles that are new, and the photographs that carry a warning. The
unchanged photographs are the reference, not the labels: this measures stability, not accuracy.
`--sizes`: shrink to these fractions only. `--labels-as-mask`: each photograph's label image
(`labels/NAME.png` beside `images/`, shrunk with it, nearest neighbour) is given as its `--mask`.
Issue 16 rounds 14 and 15 (docs/evaluation.md).
"""

from __future__ import annotations

import argparse
import glob
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
import detector  # noqa: E402
from tangle_viz.evaluation.metrics import angle_diff_deg  # noqa: E402


def _jpeg(img, quality):
    return cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])[1], cv2.IMREAD_COLOR)


def _shrink(f):
    return lambda img: (cv2.resize(img, None, fx=f, fy=f, interpolation=cv2.INTER_AREA), f, False)


def changes(rng, sizes=()):
    """name -> fn(image) -> (changed image, scale of its coordinates, turned a quarter?); with
    `sizes`, the shrinks to those fractions only."""
    if sizes:
        return {f"{f:g} of the size": _shrink(f) for f in sizes}
    same = lambda fn: lambda img: (fn(img), 1.0, False)  # noqa: E731
    return {
        "half size": _shrink(0.5),
        "a third of the size": _shrink(1 / 3),
        "a quarter of the size": _shrink(0.25),
        "grey": same(lambda im: cv2.cvtColor(cv2.cvtColor(im, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)),
        "dark (x0.35)": same(lambda im: (im.astype(np.float32) * 0.35).astype(np.uint8)),
        "bright (x1.8, clipped)": same(lambda im: np.clip(im.astype(np.float32) * 1.8, 0, 255).astype(np.uint8)),
        "noise (sigma 12)": same(lambda im: np.clip(im + rng.normal(0, 12, im.shape), 0, 255).astype(np.uint8)),
        "JPEG quality 20": same(lambda im: _jpeg(im, 20)),
        "defocus (sigma 2.5)": same(lambda im: cv2.GaussianBlur(im, (0, 0), 2.5)),
        "turned a quarter": lambda im: (cv2.rotate(im, cv2.ROTATE_90_CLOCKWISE), 1.0, True),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", help="a folder of image sets, e.g. ../shared/data/mbest")
    ap.add_argument("--every", type=int, default=3, help="every Nth photograph (default 3)")
    ap.add_argument(
        "--sizes", type=lambda t: [float(v) for v in t.split(",")], default=(), help="only shrink, to these"
    )
    ap.add_argument("--labels-as-mask", action="store_true", help="each photograph's label image as its --mask")
    args = ap.parse_args(argv)
    files = sorted(glob.glob(os.path.join(args.folder, "*", "images", "*")))[:: args.every]
    if not files:
        print(f"perturbations: no photographs under {args.folder}/*/images", file=sys.stderr)
        return 2
    params = detector.Params()

    def mask_for(f, shape):
        if not args.labels_as_mask:
            return None
        stem = os.path.splitext(os.path.basename(f))[0]
        label = cv2.imread(
            os.path.join(os.path.dirname(os.path.dirname(f)), "labels", stem + ".png"), cv2.IMREAD_UNCHANGED
        )
        return cv2.resize((label > 0).astype(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)

    base = {}
    for f in files:
        img = cv2.imread(f)
        base[f] = detector.detect(img, params, mask=mask_for(f, img.shape)).tangles
    total = sum(len(t) for t in base.values())
    print(f"{len(files)} photographs, {total} tangles unchanged\n")
    print("| change | found again | same strand on top | new tangles | photographs with a warning |")
    print("| --- | --- | --- | --- | --- |")
    for name, change in changes(np.random.default_rng(0), args.sizes).items():
        found = top = new = warned = 0
        for f in files:
            img = cv2.imread(f)
            h = img.shape[0]
            changed, s, turned = change(img)
            mask = mask_for(f, img.shape if turned else changed.shape)
            if turned and mask is not None:
                mask = cv2.rotate(mask, cv2.ROTATE_90_CLOCKWISE)
            result = detector.detect(changed, params, mask=mask)
            warned += bool(result.warnings)
            # back to the unchanged photograph's coordinates (a quarter turn clockwise: x' = h-1-y, y' = x)
            pts = [(t.x / s, t.y / s, t.over_angle_deg) for t in result.tangles]
            if turned:
                pts = [(y, h - 1 - x, (a - 90.0) % 180.0) for x, y, a in pts]
            for b in base[f]:
                near = [q for q in pts if np.hypot(q[0] - b.x, q[1] - b.y) < 15]
                found += bool(near)
                top += bool(near) and angle_diff_deg(near[0][2], b.over_angle_deg) < 20
            new += sum(not any(np.hypot(q[0] - b.x, q[1] - b.y) < 15 for b in base[f]) for q in pts)
        print(f"| {name} | {found} of {total} | {top} | {new} | {warned} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
