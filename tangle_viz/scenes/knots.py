"""Drawn knots and links with exact truth: which strand passes each crossing, over or under.

A scene is a set of space curves (x, y, z): drawn from above, the piece that is higher (larger z)
at a crossing is painted later, so it lies on top (`draw.render`'s `order`). So a trefoil is the
trefoil knot's space curve, a figure-eight the figure-eight knot's; a loop whose z never lets it
catch comes apart. `truth` gives each strand's Gauss code (crossings numbered as `draw.render`
lists them) and the verdict `detector.strands.knots` should reach.
"""

from __future__ import annotations

import math

import numpy as np

from tangle_viz.scenes import draw, synth

W, H = 640, 480


def _order(pieces, heights) -> list[int]:
    """Paint order of the pieces: at every crossing the higher piece after the lower one (Kahn's
    algorithm, pieces in their own order where free); None when the constraints form a cycle."""
    n = len(pieces)
    after = [set() for _ in range(n)]
    need = [0] * n
    for i, j, x, y, _, _ in draw.piece_hits(pieces):
        zi, zj = heights(i, x, y), heights(j, x, y)
        lo, hi = (i, j) if zi < zj else (j, i)
        if hi not in after[lo]:
            after[lo].add(hi)
            need[hi] += 1
    ready = sorted(k for k in range(n) if need[k] == 0)
    out = []
    while ready:
        k = ready.pop(0)
        out.append(k)
        for m in sorted(after[k]):
            need[m] -= 1
            if need[m] == 0:
                ready.append(m)
        ready.sort()
    return out if len(out) == n else None


def render_space_curves(
    curves, closed=None, widths=None, colors=None, size=(W, H), background=(30, 30, 30)
) -> draw.Scene:
    """Paint (N, 3) space curves (x, y px, z any unit) seen from above: higher on top. A closed
    curve's last point joins its first."""
    curves = [np.vstack([c, c[:1]]) if closed and closed[k] else np.asarray(c, float) for k, c in enumerate(curves)]
    palette = ((40, 40, 210), (200, 120, 30), (40, 190, 210), (60, 170, 60))
    strands = [
        draw.Strand(
            np.asarray(c, float)[:, :2],
            (widths or [15.0] * len(curves))[k],
            (colors or palette)[k % 4],
            f"s{k}",
        )
        for k, c in enumerate(curves)
    ]
    arcs = [_arc(c) for c in curves]
    for piece_len in (48.0, 24.0, 12.0):
        pieces = draw.pieces(strands, piece_len)
        starts = _piece_starts(strands, pieces)

        def heights(i, x, y, pieces=pieces, starts=starts):
            si, _, pts = pieces[i]
            j = int(np.argmin(np.hypot(pts[:, 0] - x, pts[:, 1] - y)))
            arc = starts[i] + float(np.hypot(*np.diff(pts[: j + 1], axis=0).T).sum()) if j else starts[i]
            return float(np.interp(arc, arcs[si], np.asarray(curves[si], float)[:, 2]))

        order = _order(pieces, heights)
        if order is not None:
            return draw.render(strands, size, background, order=order, piece_len=piece_len)
    raise ValueError("the crossings' heights cannot be painted in one order")


def _arc(c) -> np.ndarray:
    c = np.asarray(c, float)
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(c[:, :2], axis=0).T))])


def _piece_starts(strands, pieces) -> list[float]:
    """Arc length along its strand where each piece begins (`draw.pieces` cuts the strand's
    resampled centre line, which keeps its arc length)."""
    out, run, last = [], 0.0, None
    for si, _, pts in pieces:
        if si != last:
            run, last = 0.0, si
        out.append(run)
        run += float(np.hypot(*np.diff(pts, axis=0).T).sum())
    return out


def _tails(curve: np.ndarray, cut: float, tail_px: float) -> np.ndarray:
    """An open strand from a closed space curve: the stretch of `cut` (fraction of its points)
    around its point farthest from the centre removed, a straight tail on each side running on
    outward from the centre."""
    n = len(curve)
    centre = curve[:, :2].mean(axis=0)
    far = int(np.argmax(np.hypot(*(curve[:, :2] - centre).T)))
    half = int(cut * n / 2)
    idx = [(far + half + k) % n for k in range(n - 2 * half)]
    body = curve[idx]
    out = []
    for end in (body[0], body[-1]):
        d = end[:2] - centre
        d /= np.linalg.norm(d)
        pts = [end[:2] + d * t for t in np.linspace(0, tail_px, 20)[1:]]
        out.append(np.array([[p[0], p[1], end[2]] for p in pts]))
    return np.vstack([out[0][::-1], body, out[1]])


def trefoil_curve(scale=62.0, centre=(W / 2, H / 2 + 20), n=600, flip_at: float | None = None) -> np.ndarray:
    """The trefoil knot: (sin t + 2 sin 2t, cos t - 2 cos 2t, -sin 3t). `flip_at`: the parameter t
    of one pass through a crossing (0.272 is one), whose height is turned round (to -1.5 z, past
    the other pass's) within 0.25 of it: that crossing changes, the trefoil becomes an unknot."""
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    x, y, z = np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t), -np.sin(3 * t)
    if flip_at is not None:
        z = np.where(np.abs(((t - flip_at) + math.pi) % (2 * math.pi) - math.pi) < 0.25, -1.5 * z, z)
    return np.stack([centre[0] + scale * x, centre[1] + scale * y, z], axis=1)


def figure_eight_curve(scale=70.0, centre=(W / 2, H / 2), n=800) -> np.ndarray:
    """The figure-eight knot: ((2 + cos 2t) cos 3t, (2 + cos 2t) sin 3t, sin 4t)."""
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    r = 2 + np.cos(2 * t)
    return np.stack([centre[0] + scale * r * np.cos(3 * t), centre[1] + scale * r * np.sin(3 * t), np.sin(4 * t)], 1)


def ring(centre, radius, n=300, z=None) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    zz = np.zeros(n) if z is None else z(a)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), zz], axis=1)


def alpha_curve(n=400) -> np.ndarray:
    """An open strand with one curl (it crosses itself once, the later part on top): comes apart."""
    t = np.linspace(-1.4, 1.4, n)
    return np.stack([110 * (t**2 - 1) + 230, 140 * t * (t**2 - 1) + 240, t], axis=1)


def line3(p0, p1, z, n=120) -> np.ndarray:
    t = np.linspace(0, 1, n)[:, None]
    p = np.asarray(p0, float) * (1 - t) + np.asarray(p1, float) * t
    return np.hstack([p, np.full((n, 1), float(z))])


# name -> (curves, closed per curve, verdict, knot)
def catalogue() -> dict:
    return {
        "trefoil": ([trefoil_curve()], [True], "knotted", "trefoil"),
        "overhand": ([_tails(trefoil_curve(), 0.12, 90.0)], [False], "knotted", "trefoil"),
        "fake_trefoil": ([trefoil_curve(flip_at=0.272)], [True], "unknotted", None),
        "figure_eight": ([figure_eight_curve()], [True], "knotted", "figure-eight"),
        "curl": ([alpha_curve()], [False], "unknotted", None),
        "rings_linked": (
            [ring((260, 240), 100, z=lambda a: np.sin(a)), ring((380, 240), 100, z=lambda a: 0 * a)],
            [True, True],
            "knotted",
            "linked",
        ),
        "rings_apart": (
            [ring((260, 240), 100, z=lambda a: 1 + 0 * a), ring((380, 240), 100, z=lambda a: 0 * a)],
            [True, True],
            "unknotted",
            None,
        ),
        "ring_and_line": (
            [ring((320, 240), 110), line3((60, 195), (580, 285), 1.0)],
            [True, False],
            "unknotted",
            None,
        ),
        "lines_crossing": (
            [line3((80, 80), (560, 400), 0.0), line3((80, 400), (560, 80), 1.0)],
            [False, False],
            "unknotted",
            None,
        ),
    }


def scene(name: str) -> tuple[draw.Scene, dict]:
    """A catalogue scene and its truth: {"closed", "verdict", "knot"} (crossings: the scene's)."""
    curves, closed, verdict, knot = catalogue()[name]
    sc = render_space_curves(curves, closed)
    return sc, {"closed": closed, "verdict": verdict, "knot": knot, "name": name}


def passes(curves, closed, crossings, near_px: float = 4.0) -> list[list[tuple[int, int, float, float]]]:
    """For each crossing (x, y), its two passes: (curve, point index, height, arc length px), the
    higher first. A pass is the run of a curve's points within `near_px` of the crossing."""
    out = []
    for c in crossings:
        found = []
        for k, curve in enumerate(curves):
            cv = np.asarray(curve, float)
            d = np.hypot(cv[:, 0] - c.x, cv[:, 1] - c.y)
            idx = np.flatnonzero(d < near_px)
            if not len(idx):
                continue
            runs = np.split(idx, np.flatnonzero(np.diff(idx) > 3) + 1)
            if closed[k] and len(runs) > 1 and runs[0][0] == 0 and runs[-1][-1] == len(cv) - 1:
                runs = [np.concatenate([runs[-1], runs[0]])] + runs[1:-1]
            arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(cv[:, :2], axis=0).T))])
            for r in runs:
                i = int(r[np.argmin(d[r])])
                found.append((k, i, float(cv[i, 2]), float(arc[i])))
        found.sort(key=lambda p: -p[2])
        if len(found) >= 2 and found[0][2] == found[1][2]:
            raise ValueError(f"crossing at ({c.x:.0f}, {c.y:.0f}): both passes at the same height")
        out.append(found[:2])
    return out


def truth_codes(curves, closed, crossings) -> dict:
    """Each curve's Gauss code [(crossing index, over)], in order along it (a closed curve from its
    first point)."""
    seqs: dict[int, list] = {k: [] for k in range(len(curves))}
    for ci, ps in enumerate(passes(curves, closed, crossings)):
        for rank, (k, i, _, _) in enumerate(ps):
            seqs[k].append((i, ci, rank == 0))
    return {k: [(c, o) for _, c, o in sorted(v)] for k, v in seqs.items()}


# --- a data set of drawn knots (`tangle-viz synth OUT --knots`) ------------------------------------

PALETTE_BGR = ((40, 40, 210), (200, 120, 30), (40, 190, 210), (60, 170, 60), (170, 60, 170), (30, 140, 240))


def _transform(curves, rng, size):
    """The curves turned, scaled, mirrored and moved about the image centre, kept inside it."""
    w, h = size
    c = np.array([W / 2, H / 2])
    for _ in range(20):
        a = rng.uniform(0, 2 * math.pi)
        k = rng.uniform(0.8, 1.05)
        m = -1.0 if rng.random() < 0.5 else 1.0
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]) @ np.diag([m, 1.0]) * k
        shift = np.array([w / 2, h / 2]) + rng.uniform(-20, 20, 2)
        out = [np.hstack([(np.asarray(cv[:, :2]) - c) @ rot.T + shift, cv[:, 2:3]]) for cv in curves]
        pts = np.vstack([o[:, :2] for o in out])
        if pts.min() > 25 and pts[:, 0].max() < w - 25 and pts[:, 1].max() < h - 25:
            return out
    return [np.asarray(cv, float) for cv in curves]


def make_knot_image(rng, name: str, size=(W, H)):
    """One drawn knot scene of the catalogue, randomly placed and coloured: (image, label, truth)."""
    curves, closed, verdict, knot = catalogue()[name]
    curves = _transform(curves, rng, size)
    widths = [float(rng.uniform(12.0, 18.0))] * len(curves)
    colours = [PALETTE_BGR[int(i)] for i in rng.permutation(len(PALETTE_BGR))[: len(curves)]]
    grey = int(rng.integers(15, 60))
    background = np.full((size[1], size[0], 3), grey, np.float32)
    background += np.linspace(0, rng.uniform(-10, 10), size[0], dtype=np.float32)[None, :, None]
    sc = render_space_curves(curves, closed, widths, colours, size, np.clip(background, 0, 255))
    codes = truth_codes(curves, closed, sc.crossings)
    label = (sc.owner + 1).astype(np.uint8)
    truth = {
        "width": size[0],
        "height": size[1],
        "scene": {"kind": "knot", "knot_scene": name, "background": "flat", "jpeg_quality": None},
        "strands": [
            {
                "id": k + 1,
                "color": "#{:02x}{:02x}{:02x}".format(*colours[k][::-1]),
                "kind": "tube",
                "thickness": round(widths[k], 2),
                "closed": bool(closed[k]),
                "points": [[round(float(x), 1), round(float(y), 1)] for x, y in draw.resample(curves[k][:, :2], 4.0)],
            }
            for k in range(len(curves))
        ],
        "crossings": [synth.crossing_truth(c) for c in sc.crossings],
        "knot": {
            "verdict": verdict,
            "knot": knot,
            "gauss": {str(k + 1): " ".join(f"{'O' if o else 'U'}{ci}" for ci, o in code) for k, code in codes.items()},
        },
    }
    return sc.image, label, truth


def generate(out_dir, n: int, seed: int = 0) -> list[dict]:
    """`n` drawn knots (the catalogue's scenes in turn, each placed by the seed) in the layout of
    `tangle_viz.scenes.synth.generate`: imgNNNN.png, imgNNNN_label.png, imgNNNN.json (with a
    `knot` entry: verdict, knot, Gauss codes per strand) and dataset.json."""
    import json
    import os

    import cv2

    os.makedirs(out_dir, exist_ok=True)
    names = list(catalogue())
    entries = []
    for i in range(n):
        image, label, truth = make_knot_image(np.random.default_rng([seed, i, 17]), names[i % len(names)])
        stem = f"img{i:04d}"
        truth = {"image": stem + ".png", "label": stem + "_label.png", **truth}
        for path, data in (
            (stem + ".png", cv2.imencode(".png", image)[1].tobytes()),
            (truth["label"], cv2.imencode(".png", label)[1].tobytes()),
            (stem + ".json", (json.dumps(truth, indent=1, sort_keys=True) + "\n").encode()),
        ):
            with open(os.path.join(out_dir, path + ".tmp"), "wb") as f:
                f.write(data)
            os.replace(os.path.join(out_dir, path + ".tmp"), os.path.join(out_dir, path))
        entries.append(
            {
                "image": truth["image"],
                "truth": stem + ".json",
                "label": truth["label"],
                "width": truth["width"],
                "height": truth["height"],
                "crossings": len(truth["crossings"]),
            }
        )
    index = {"generator": "tangle_viz.synth", "version": 1, "seed": seed, "n": n, "knots": True, "images": entries}
    with open(os.path.join(out_dir, "dataset.json"), "w") as f:
        f.write(json.dumps(index, indent=1, sort_keys=True) + "\n")
    return entries
