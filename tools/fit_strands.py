"""Fit the weights of the `strands` method's cue combination (`detector.strands.combine`).

    .venv/bin/python -m fit_strands [--scenes 240] [--seed 7]

Draws synthetic scenes with exact over/under truth and fits the model to the cues the method
computes on them:

- *plain* scenes (half): one to three shaded tubes along random smooth curves on a dark or
  mid-grey plain background, often all of one colour (so that the colour cue cannot decide),
  painted in a random order (`tangle_viz.scenes.draw`), with blur, sensor noise and JPEG; the method
  runs as on a photograph (Otsu wire mask);
- *synth* scenes (half): `tangle_viz.scenes.synth.make_image` (textured backgrounds, ropes, hoses,
  indoor and outdoor light); the method runs with the true wire mask, so that the fit sees
  the over/under cues and not the segmentation.

Every candidate the method finds within 8 px of a true crossing is one sample: the clipped
cue scores (`strands.combine.features`) and whether strand A is on top. The model is odd (no
intercept: swapping A and B flips every score), fitted by Newton's method on the L2-penalised
log-likelihood. Prints the weights (to paste into `WEIGHTS`), the training accuracy, and
accuracy and calibration on a held-out third of the scenes.
"""

from __future__ import annotations

import argparse
import math
import sys

import cv2
import numpy as np

import detector
from detector.strands.combine import CLIP
from detector.strands.cues import CUE_NAMES
from detector.trace import Recorder
from tangle_viz.scenes import draw, synth

PASTELS = [
    (120, 110, 215),
    (130, 200, 200),
    (170, 215, 150),
    (200, 200, 230),
    (110, 150, 200),
    (150, 120, 200),
    (90, 180, 230),
    (205, 170, 140),
]  # BGR, mBEST-like tube colours


def smooth_curve(rng, size, length_px: float) -> np.ndarray:
    """A random smooth centre line: control points of a random walk, smoothed and resampled."""
    w, h = size
    n = 9
    start = rng.uniform([0.15 * w, 0.15 * h], [0.85 * w, 0.85 * h])
    heading = rng.uniform(0, 2 * math.pi)
    pts = [start]
    step = length_px / (n - 1)
    for _ in range(n - 1):
        heading += rng.normal(0, 1.0)
        to_centre = np.array([w / 2, h / 2]) - pts[-1]
        if abs(to_centre[0]) > 0.3 * w or abs(to_centre[1]) > 0.3 * h:  # turn back towards the middle
            want = math.atan2(to_centre[1], to_centre[0])
            heading += 0.6 * math.atan2(math.sin(want - heading), math.cos(want - heading))
        pts.append(pts[-1] + step * np.array([math.cos(heading), math.sin(heading)]))
    pts = np.array(pts)
    t = np.linspace(0, n - 1, 200)
    fine = np.stack([np.interp(t, np.arange(n), pts[:, k]) for k in (0, 1)], axis=1)
    k = np.ones(25) / 25.0
    fine = np.stack([np.convolve(np.pad(fine[:, j], 12, mode="edge"), k, mode="valid") for j in (0, 1)], axis=1)
    return draw.resample(fine, 2.0)


def plain_scene(rng, size=(640, 480)):
    """(image, crossings) of a plain-background scene."""
    n = int(rng.choice([1, 2, 2, 3, 3]))
    one_colour = rng.random() < 0.6
    base = PASTELS[int(rng.integers(len(PASTELS)))]
    strands = []
    for _ in range(n):
        col = base if one_colour else PASTELS[int(rng.integers(len(PASTELS)))]
        col = tuple(int(np.clip(c * rng.uniform(0.85, 1.1), 0, 255)) for c in col)
        width = float(rng.uniform(8, 24))
        strands.append(
            draw.Strand(smooth_curve(rng, size, rng.uniform(500, 1100)), width, col, gloss=float(rng.uniform(0.3, 1.4)))
        )
    n_pieces = len(draw.pieces(strands))
    order = list(rng.permutation(n_pieces))
    bg = (rng.uniform(5, 30),) * 3 if rng.random() < 0.7 else tuple(rng.uniform(40, 90, 3))
    scene = draw.render(
        strands,
        size,
        bg,
        order=order,
        shadow_strength=float(rng.uniform(0.1, 0.6)),
        shadow_offset=tuple(rng.uniform(-4, 4, 2)),
        shadow_sigma=float(rng.uniform(1.5, 4)),
    )
    img = scene.image.astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.3, 1.2)))
    img += rng.normal(0, rng.uniform(1, 5), img.shape)
    img = np.clip(img, 0, 255).astype(np.uint8)
    ok, enc = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(70, 96))])
    img = cv2.imdecode(enc, cv2.IMREAD_COLOR)
    crossings = [(c.x, c.y, c.over_angle_deg, c.under_angle_deg) for c in scene.crossings]
    return img, None, crossings


def synth_scene(rng):
    image, label, truth = synth.make_image(rng, synth.SMALL, True)
    crossings = [(c["x"], c["y"], c["over_angle_deg"], c["under_angle_deg"]) for c in truth["crossings"]]
    return image, label > 0, crossings


def _angle_diff(a, b):
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def samples(image, mask, crossings, params):
    """(features, A-on-top) for every candidate near a true crossing."""
    rec = Recorder()
    detector.detect(image, params, rec, method="strands", mask=mask)
    out = []
    for e in rec.of("cues"):
        c = e["candidate"]
        near = [t for t in crossings if math.hypot(t[0] - c.x, t[1] - c.y) < 8.0]
        if not near:
            continue
        _, _, over, under = near[0]
        a, b = (c.strands[k].angle_deg(c.u[k]) for k in (0, 1))
        a_top = _angle_diff(a, over) + _angle_diff(b, under) < _angle_diff(b, over) + _angle_diff(a, under)
        out.append(([e["features"][k] for k in CUE_NAMES], bool(a_top)))
    return out


def fit_odd_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1e-2, iterations: int = 50) -> np.ndarray:
    """Weights w >= 0 maximising sum log sigma(s_i w.x_i) - l2/2 |w|^2, s_i = +1 (A on top) or -1.

    Every cue is built so that a positive score means A on top; a negative weight would only
    mean that two cues overlap (core shading and axis profile both see the upper tube's
    surface), so a cue whose weight comes out negative is left out and the rest refitted."""
    s = np.where(y, 1.0, -1.0)
    z = x * s[:, None]
    active = np.ones(x.shape[1], bool)
    while True:
        za = z[:, active]
        w = np.zeros(za.shape[1])
        for _ in range(iterations):
            p = 1.0 / (1.0 + np.exp(-(za @ w)))
            grad = za.T @ (1.0 - p) - l2 * w
            hess = -(za * (p * (1.0 - p))[:, None]).T @ za - l2 * np.eye(len(w))
            step = np.linalg.solve(hess, -grad)
            w = w + step
            if np.abs(step).max() < 1e-8:
                break
        if (w >= 0).all():
            out = np.zeros(x.shape[1])
            out[active] = w
            return out
        active[np.nonzero(active)[0][np.argmin(w)]] = False


def probability(x, w):
    return 1.0 / (1.0 + np.exp(-(x @ w)))


def report(name, x, y, w):
    p = probability(x, w)
    conf = np.maximum(p, 1 - p)
    right = (p >= 0.5) == y
    print(f"{name}: {right.mean():.4f} right of {len(y)}")
    for lo, hi in ((0.5, 0.8), (0.8, 0.95), (0.95, 0.99), (0.99, 1.01)):
        sel = (conf >= lo) & (conf < hi)
        if sel.any():
            print(
                f"  confidence [{lo:.2f}, {min(hi, 1.0):.2f}): {sel.sum():4d} crossings, "
                f"mean confidence {conf[sel].mean():.3f}, right {right[sel].mean():.3f}"
            )


def fit_per_cue(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Each cue's weight from its own one-cue fit (how far it can be trusted alone), then one
    common factor fitted on their sum, which takes back the overconfidence of adding up cues
    that see the same thing. Unlike a joint fit this keeps a cue that is decisive but rarely
    needed on the training scenes (colour, where the other cues agree anyway) at its own
    reliability instead of wherever the joint likelihood is flat."""
    alone = np.array([fit_odd_logistic(x[:, [j]], y)[0] for j in range(x.shape[1])])
    scale = fit_odd_logistic((x @ alone)[:, None], y)[0]
    return alone * scale


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fit_strands", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=240)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--save-samples", metavar="FILE.npz", help="keep the cue scores for refits")
    ap.add_argument("--samples", metavar="FILE.npz", help="fit cue scores saved before instead of drawing scenes")
    args = ap.parse_args(argv)
    if args.samples:
        saved = np.load(args.samples)
        idx, x, y = saved["scene"], saved["x"], saved["y"]
    else:
        params = detector.Params().with_updates(strands_parmar_weight=1.0)  # all six cues scored
        data = []  # (scene index, features, a_top)
        for i in range(args.scenes):
            rng = np.random.default_rng([args.seed, i])
            image, mask, crossings = plain_scene(rng) if i % 2 == 0 else synth_scene(rng)
            for f, a in samples(image, mask, crossings, params):
                data.append((i, f, a))
            print(f"\rscene {i + 1}/{args.scenes}: {len(data)} crossings", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
        idx = np.array([d[0] for d in data])
        x = np.array([d[1] for d in data], float)
        y = np.array([d[2] for d in data], bool)
        if args.save_samples:
            np.savez(args.save_samples, scene=idx, x=x, y=y)
    train = idx % 3 != 2
    for name, fit in (("joint fit", fit_odd_logistic), ("per-cue fit", fit_per_cue)):
        w = fit(x[train], y[train])
        print(f"{name}: " + ", ".join(f"{k} {v:.3f}" for k, v in zip(CUE_NAMES, w)))
        report("  train", x[train], y[train], w)
        report("  held out", x[~train], y[~train], w)
    w_all = fit_per_cue(x, y)
    print("WEIGHTS = {" + ", ".join(f'"{k}": {v:.3f}' for k, v in zip(CUE_NAMES, w_all)) + "}")
    print(
        "per cue, sign agreement with the truth: "
        + ", ".join(f"{k} {np.mean((np.sign(x[:, j]) > 0) == y):.3f}" for j, k in enumerate(CUE_NAMES))
    )
    print("clip ranges:", CLIP)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
