"""A synthetic data set in the spirit of TANGLED-100 (paper, Section VII.A), with exact truth.

TANGLED-100 itself is not available, so `generate` draws look-alikes with `tangle_viz.scenes.draw`:
70 % of the images are 640x480 and 30 % 1280x720; wires, plied ropes and hoses 6-30 px thick,
several strands of different colours along smooth random curves (some with a loop that
crosses itself), random over/under at every crossing, indoor or outdoor light (brightness,
colour cast, lighting gradient, shadow hardness), flat, gradient or procedurally textured
backgrounds (wood grain, cloth weave, floor or paving tiles, concrete, asphalt, grass), sensor
noise and, for about half of the images, JPEG artefacts. About 12 % of the images have no
crossing at all. The same seed gives byte-identical files.

Files written to the output folder:

- ``imgNNNN.png`` or ``imgNNNN.jpg`` (JPEG where its artefacts are part of the image), BGR.
- ``imgNNNN_label.png``: uint8 instance labels in the mBEST convention: 0 background, else the
  id of the strand visible at that pixel (so the lower strand has a gap at each crossing).
- ``imgNNNN.json``: the ground truth::

    {
      "image": "img0000.png", "label": "img0000_label.png",
      "width": 640, "height": 480,
      "scene": {"light": "indoor"|"outdoor", "background": "wood"|"cloth"|..., "noise_sigma": 2.1,
                "jpeg_quality": 71 or null},
      "strands": [{"id": 1, "color": "#rrggbb" (base colour, before lighting),
                   "kind": "wire"|"rope"|"hose", "thickness": 14.0 (px, diameter),
                   "points": [[x, y], ...] (centre line, px, about every 4 px; may leave the frame)}],
      "crossings": [{"x": .., "y": .., "over": strand id on top, "under": strand id below,
                     "over_angle_deg": .., "under_angle_deg": .., "self": true if over == under}]
    }

  Angles are the strands' directions at the crossing in image coordinates, degrees in
  [0, 180): 0 along +x (right), 90 along +y (down). At a self-crossing (a loop) over and under
  are the same strand and over_angle_deg is the direction of the branch on top. Only crossings
  inside the frame are listed; scenes with a crossing at the very border are redrawn, so every
  listed crossing is visible. Scenes where strands touch or overlap other than at a crossing
  (one lying along another, a hairpin, an end resting on a strand) are redrawn too.
- ``dataset.json``: the index: generator, seed, n and one entry per image (image, truth, label,
  width, height, number of crossings).

``tangle-viz synth OUT --n N --seed S`` (`tangle_viz.commands.synth`) is the command.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import cv2
import numpy as np

from tangle_viz.scenes import draw

SMALL, LARGE = (640, 480), (1280, 720)
LARGE_SHARE = 0.30  # paper: 70 of 100 images at 640x480, 30 at 1280x720
NO_CROSSING_SHARE = 0.12
JPEG_SHARE = 0.55
PIECE_LEN = 48.0  # px, render's default piece length

KINDS = ("wire", "rope", "hose")
THICKNESS = {"wire": (6.0, 12.0), "rope": (9.0, 24.0), "hose": (14.0, 30.0)}  # px at 640x480
PALETTE = {  # RGB hex: common colours of each kind of strand
    "wire": ["#c8201e", "#1e50c8", "#202020", "#e8e8e8", "#e8c81e", "#1e9640", "#e8701e", "#6e4020", "#8a8a8a"],
    "rope": ["#c8b48c", "#e6e1d2", "#b42828", "#283c8c", "#3c7840", "#dcb432", "#dc6e28", "#2d2d2d", "#8c5a8c"],
    "hose": ["#2d9637", "#e6c31e", "#eb6e19", "#235ab4", "#282828", "#c3281e", "#8c8c8c", "#50b4c8"],
}
BACKGROUND_SETS = ("classic", "photo")  # `synth --backgrounds`: procedural floors, or photographs and prints
INDOOR_BACKGROUNDS = ("flat", "gradient", "wood", "cloth", "tiles")
OUTDOOR_BACKGROUNDS = ("concrete", "asphalt", "grass", "wood", "tiles")


@dataclass
class Planned:
    """One strand before rendering."""

    kind: str
    width: float
    rgb: tuple[int, int, int]
    points: np.ndarray


# --- data set ---------------------------------------------------------------------------------


def plan_images(n: int, seed: int) -> list[tuple[tuple[int, int], bool]]:
    """(size, has_crossings) for every image: exact shares, positions shuffled by the seed."""
    n_large = int(round(LARGE_SHARE * n))
    n_plain = int(round(NO_CROSSING_SHARE * n))
    rng = np.random.default_rng([seed, 0x5EED])
    large = np.zeros(n, bool)
    large[rng.permutation(n)[:n_large]] = True
    plain = np.zeros(n, bool)
    plain[rng.permutation(n)[:n_plain]] = True
    return [(LARGE if large[i] else SMALL, not plain[i]) for i in range(n)]


def generate(out_dir, n: int = 100, seed: int = 0, progress=None, backgrounds: str = "classic") -> list[dict]:
    """Write `n` images with ground truth and a ``dataset.json`` index to `out_dir`.

    `backgrounds`: "classic" (the procedural floors above) or "photo" (photographs, prints and
    distractors: `tangle_viz.scenes.backgrounds`, needs scikit-image).

    Returns the index entries. Every file is written to a temporary name and renamed when
    complete, the index last, so an interrupted run never leaves a half-written file.
    """
    if n < 1:
        raise ValueError("n must be at least 1")
    os.makedirs(out_dir, exist_ok=True)
    index_path = os.path.join(out_dir, "dataset.json")
    if os.path.exists(index_path):
        os.remove(index_path)  # an old index must not describe files being replaced
    entries = []
    for i, (size, crossing) in enumerate(plan_images(n, seed)):
        image, label, truth = make_image(np.random.default_rng([seed, i]), size, crossing, backgrounds=backgrounds)
        stem = f"img{i:04d}"
        q = truth["scene"]["jpeg_quality"]
        name = stem + (".jpg" if q is not None else ".png")
        truth = {"image": name, "label": stem + "_label.png", **truth}
        if q is not None:
            ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, q])
        else:
            ok, data = cv2.imencode(".png", image)
        ok2, label_data = cv2.imencode(".png", label)
        if not (ok and ok2):
            raise RuntimeError(f"could not encode {name}")
        _write_atomic(os.path.join(out_dir, name), data.tobytes())
        _write_atomic(os.path.join(out_dir, truth["label"]), label_data.tobytes())
        _write_atomic(os.path.join(out_dir, stem + ".json"), _json_bytes(truth))
        entries.append(
            {
                "image": name,
                "truth": stem + ".json",
                "label": truth["label"],
                "width": size[0],
                "height": size[1],
                "crossings": len(truth["crossings"]),
            }
        )
        if progress:
            progress(i, entries[-1])
    index = {"generator": "tangle_viz.synth", "version": 1, "seed": seed, "n": n, "images": entries}
    if backgrounds != "classic":  # the classic index stays byte for byte what it was
        index["backgrounds"] = backgrounds
    _write_atomic(index_path, _json_bytes(index))
    return entries


def _json_bytes(obj) -> bytes:
    return (json.dumps(obj, indent=1, sort_keys=True) + "\n").encode()


def _write_atomic(path: str, data: bytes) -> None:
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


# --- one image --------------------------------------------------------------------------------


def crossing_truth(c) -> dict:
    """A drawn crossing (`draw.Crossing`, strands numbered from 0) as the truth file lists it."""
    return {
        "x": round(c.x, 2),
        "y": round(c.y, 2),
        "over": c.over + 1,
        "under": c.under + 1,
        "over_angle_deg": round(c.over_angle_deg, 2),
        "under_angle_deg": round(c.under_angle_deg, 2),
        "self": c.over == c.under,
    }


def make_image(
    rng: np.random.Generator, size=SMALL, crossings: bool = True, max_tries: int = 200, backgrounds: str = "classic"
):
    """One synthetic photo: (BGR uint8 image, uint8 label image, truth dict without file names).

    `backgrounds` "photo": a photograph or a print with distractors on it instead of the
    procedural floors (`tangle_viz.scenes.backgrounds`)."""
    w, h = size
    outdoor = bool(rng.random() < 0.45)
    detail = None
    if backgrounds == "photo":
        from tangle_viz.scenes import backgrounds as photo_bg

        bg_kind = photo_bg.pick_kind(rng)
        background, detail = photo_bg.make(rng, bg_kind, size)
        wire_rgbs = [tuple(int(c[j : j + 2], 16) for j in (1, 3, 5)) for c in PALETTE["wire"] + PALETTE["hose"]]
        background, detail["distractors"] = photo_bg.distractors(rng, background, size, wire_rgbs)
    elif backgrounds == "classic":
        bg_kind = str(rng.choice(OUTDOOR_BACKGROUNDS if outdoor else INDOOR_BACKGROUNDS))
        background = make_background(rng, bg_kind, size)
    else:
        raise ValueError(f"unknown backgrounds {backgrounds!r}: choose from {', '.join(BACKGROUND_SETS)}")
    bg_mean = background.reshape(-1, 3).mean(axis=0)[::-1]  # RGB
    shadow = _shadow_params(rng, outdoor, w)

    for _ in range(max_tries):
        planned = _plan_strands(rng, size, crossings, bg_mean)
        if not planned:
            continue
        strands = [_to_draw_strand(rng, p) for p in planned]
        order = _plan_order(rng, planned, size, shadow)
        if order is None:
            continue
        scene = draw.render(strands, size, background, order=order, **shadow)
        kept = _visible_crossings(scene.crossings, planned, size)
        if kept is None or bool(kept) != crossings:
            continue
        if any(scene.owner[int(round(c.y)), int(round(c.x))] != c.over for c in kept):
            continue  # the strand on top must cover the crossing; redraw if it does not
        break
    else:
        raise RuntimeError("could not draw a valid scene")

    image, scene_info = _photograph(rng, scene.image, outdoor, size)
    label = (scene.owner + 1).astype(np.uint8)
    truth = {
        "width": w,
        "height": h,
        "scene": {
            "light": "outdoor" if outdoor else "indoor",
            "background": bg_kind,
            **scene_info,
            **({"background_detail": detail} if detail is not None else {}),
        },
        "strands": [
            {
                "id": k + 1,
                "color": "#{:02x}{:02x}{:02x}".format(*p.rgb),
                "kind": p.kind,
                "thickness": round(p.width, 2),
                "points": [[round(float(x), 1), round(float(y), 1)] for x, y in draw.resample(p.points, 4.0)],
            }
            for k, p in enumerate(planned)
        ],
        "crossings": [crossing_truth(c) for c in kept],
    }
    return image, label, truth


def _shadow_params(rng, outdoor: bool, w: int) -> dict:
    """Sunlight casts hard, long shadows; indoor lamps soft, short ones."""
    scale = w / 640.0
    ang = rng.uniform(0, 2 * math.pi)
    dist = (rng.uniform(4, 9) if outdoor else rng.uniform(2, 5)) * scale
    return {
        "shadow_offset": (round(dist * math.cos(ang), 2), round(dist * math.sin(ang), 2)),
        "shadow_sigma": round((rng.uniform(1.5, 3.0) if outdoor else rng.uniform(3.0, 5.0)) * scale, 2),
        "shadow_strength": round(rng.uniform(0.5, 0.7) if outdoor else rng.uniform(0.3, 0.55), 3),
    }


def _to_draw_strand(rng, p: Planned) -> draw.Strand:
    bgr = tuple(int(v) for v in p.rgb[::-1])
    if p.kind == "rope":
        return draw.Strand(
            p.points,
            p.width,
            bgr,
            p.kind,
            texture="plied",
            gloss=float(rng.uniform(0, 0.12)),
            plies=int(rng.choice([3, 3, 4])),
            ply_pitch=float(rng.uniform(2.0, 3.2) * p.width),
        )
    gloss = rng.uniform(0.7, 1.2) if p.kind == "wire" else rng.uniform(1.0, 1.6)
    return draw.Strand(p.points, p.width, bgr, p.kind, gloss=float(gloss))


# --- strands ----------------------------------------------------------------------------------


def _plan_strands(rng, size, crossings: bool, bg_rgb, tries_per_strand: int = 25) -> list[Planned]:
    """Strands added one at a time; a strand is redrawn until the scene stays a clean test
    image (see `_clean_crossings`), and left out if it never does."""
    w, h = size
    main_kind = str(rng.choice(KINDS))
    k = int(rng.choice([1, 2, 2, 3, 3, 3, 4, 4])) if crossings else int(rng.choice([1, 2, 3]))
    scale = 1.0 if w <= 640 else float(rng.uniform(1.0, 1.35))
    used: list[np.ndarray] = []
    out: list[Planned] = []
    vertical = bool(rng.random() < 0.5)  # band direction of the strands that must not cross
    for i in range(k):
        kind = main_kind if rng.random() < 0.75 else str(rng.choice(KINDS))
        lo, hi = THICKNESS[kind]
        width = float(np.clip(rng.uniform(lo, hi) * scale, 6.0, 30.0))
        rgb = _pick_colour(rng, kind, used, bg_rgb)
        loop = rng.random() < (0.9 if k == 1 else 0.3)
        for _ in range(tries_per_strand):
            if crossings:
                pts = _random_curve(rng, size, width, loop)
            else:
                pts = _banded_curve(rng, size, i, k, vertical)
            trial = out + [Planned(kind, width, rgb, pts)]
            if crossings and _clean_crossings(trial, size):
                break
            if not crossings and not _scene_hits(trial)[1] and _apart(trial):
                break
        else:
            continue
        out = trial
        used.append(np.asarray(rgb, float))
    return out


def _scene_hits(planned):
    """Render's pieces of these strands and where their centre lines cross (deduplicated as
    render does)."""
    pcs = draw.pieces([draw.Strand(p.points, p.width) for p in planned], PIECE_LEN)
    hits = []
    for i, j, x, y, ai, aj in draw.piece_hits(pcs):
        if all(math.hypot(x - hx, y - hy) > 3 for _, _, hx, hy, _, _ in hits):
            hits.append((i, j, x, y, ai, aj))
    return pcs, hits


def _clean_crossings(planned, size) -> bool:
    """False for scenes that would make poor test images: crossings half out of the frame,
    too flat, on top of each other, or at a strand's end."""
    pcs, hits = _scene_hits(planned)
    w, h = size
    for a, (i, j, x, y, ai, aj) in enumerate(hits):
        wi, wj = planned[pcs[i][0]].width, planned[pcs[j][0]].width
        m = 1.5 * max(wi, wj)
        if not (m <= x < w - m and m <= y < h - m):
            if -m <= x < w + m and -m <= y < h + m:
                return False  # on the border: half a crossing
            continue  # outside the frame: nobody sees it
        diff = abs(ai - aj) % 180.0
        if min(diff, 180.0 - diff) < 25.0:
            return False  # nearly parallel: a long smear rather than a crossing
        for _, _, x2, y2, _, _ in hits[a + 1 :]:
            if math.hypot(x - x2, y - y2) < 0.75 * (wi + wj) + 12:
                return False  # crossings on top of each other
        for si in (pcs[i][0], pcs[j][0]):
            ends = planned[si].points[[0, -1]]
            if np.hypot(*(ends - [x, y]).T).min() < 2.0 * max(wi, wj) + 10:
                return False  # a strand ending at a crossing
    return _contacts_only_at_crossings(planned, pcs, hits, size)


def _contacts_only_at_crossings(planned, pcs, hits, size, newest_only: bool = True) -> bool:
    """False if two strands (or two stretches of one) touch or overlap anywhere but close to
    one of their crossings: a strand lying along another, a hairpin, an end resting on a
    strand. Those look like crossings (or hide one) without being one.

    With `newest_only`, only contacts of the last strand are checked (the others were
    checked when they were added).
    """
    w, h = size
    step = 3.0
    pts = [draw.resample(p.points, step) for p in planned]
    last = len(planned) - 1
    for a in range(len(planned)):
        for b in range(a, len(planned)):
            if newest_only and b != last:
                continue
            wa, wb = planned[a].width, planned[b].width
            touch = (wa + wb) / 2 + 3.0
            pa, pb = pts[a], pts[b]
            lo = np.maximum(pa.min(0), pb.min(0)) - touch
            hi = np.minimum(pa.max(0), pb.max(0)) + touch
            if (lo > hi).any():
                continue
            d = np.hypot(pa[:, None, 0] - pb[None, :, 0], pa[:, None, 1] - pb[None, :, 1])
            close = d < touch
            if a == b:  # a strand is always close to itself just along its length
                ia = np.arange(len(pa))
                close &= np.abs(ia[:, None] - ia[None, :]) * step > 2.5 * wa + 10
            ii, jj = np.nonzero(close)
            if not len(ii):
                continue
            inside = (pa[ii, 0] >= 0) & (pa[ii, 0] < w) & (pa[ii, 1] >= 0) & (pa[ii, 1] < h)
            ii, jj = ii[inside], jj[inside]
            if not len(ii):
                continue
            near = np.zeros(len(ii), bool)
            for i, j, x, y, ai, aj in hits:
                if {pcs[i][0], pcs[j][0]} != {a, b}:
                    continue
                diff = abs(ai - aj) % 180.0
                sin = max(math.sin(math.radians(min(diff, 180.0 - diff))), 0.2)
                # near a crossing at angle theta the centre lines are closer than `touch`
                # within touch / sin(theta) of it
                reach = 1.3 * touch / sin + 2.0
                near |= (np.hypot(pa[ii, 0] - x, pa[ii, 1] - y) <= reach) & (
                    np.hypot(pb[jj, 0] - x, pb[jj, 1] - y) <= reach
                )
            if not near.all():
                return False
    return True


def _pick_colour(rng, kind, used, bg_rgb) -> tuple[int, int, int]:
    """A palette colour, jittered, that stands out from the background and the other strands."""
    choices = list(rng.permutation(PALETTE[kind]))
    best, best_sep = None, -1.0
    for hexcode in choices:
        base = np.array([int(hexcode[j : j + 2], 16) for j in (1, 3, 5)], float)
        c = np.clip(base + rng.uniform(-14, 14, 3), 0, 255)
        sep = min([np.linalg.norm(c - bg_rgb)] + [np.linalg.norm(c - u) * 1.5 for u in used])
        if sep > 75:
            return tuple(int(v) for v in c.round())
        if sep > best_sep:
            best, best_sep = c, sep
    return tuple(int(v) for v in best.round())


def _random_curve(rng, size, width: float, loop: bool) -> np.ndarray:
    """A smooth strand: a spline through a random walk of control points, maybe with a loop."""
    w, h = size
    diag = math.hypot(w, h)
    centre = np.array([w / 2, h / 2])
    if rng.random() < 0.5:  # enters from outside the frame
        side = rng.integers(4)
        t = rng.uniform(0.1, 0.9)
        start = [
            np.array([t * w, -20.0]),
            np.array([w + 20.0, t * h]),
            np.array([t * w, h + 20.0]),
            np.array([-20.0, t * h]),
        ][side]
    else:
        start = np.array([rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.9) * h])
    heading = math.atan2(*(centre - start)[::-1]) + rng.normal(0, 0.6)
    n_ctrl = int(rng.integers(3, 7))
    pts = [start]
    for _ in range(n_ctrl):
        step = rng.uniform(0.15, 0.32) * diag
        heading += rng.normal(0, 0.8)
        nxt = pts[-1] + step * np.array([math.cos(heading), math.sin(heading)])
        if not (-0.05 * w < nxt[0] < 1.05 * w and -0.05 * h < nxt[1] < 1.05 * h):
            # turn back towards the middle rather than wander off
            heading = math.atan2(*(centre - pts[-1])[::-1]) + rng.normal(0, 0.5)
            nxt = pts[-1] + step * np.array([math.cos(heading), math.sin(heading)])
        pts.append(nxt)
    ctrl = np.array(pts)
    if loop:
        ctrl = _insert_loop(rng, ctrl, width, size)
    return _catmull_rom(ctrl)


def _insert_loop(rng, ctrl, width, size) -> np.ndarray:
    """Replace an inner control point by an alpha-shaped loop that crosses itself."""
    k = int(rng.integers(1, len(ctrl) - 1))
    d = ctrl[k + 1] - ctrl[k - 1]
    d /= np.linalg.norm(d) + 1e-9
    nrm = np.array([-d[1], d[0]]) * (1 if rng.random() < 0.5 else -1)
    radius = max(3.0 * width, rng.uniform(0.06, 0.12) * size[0], 30.0)
    along, up = rng.uniform(0.8, 1.25), rng.uniform(0.8, 1.25)
    # local frame (along the strand, to one side): in through X, round the top, out through X
    local = [(-2.0, -0.9), (1.2, 1.2), (0.0, 2.3), (-1.2, 1.2), (2.0, -0.9)]
    loop = [ctrl[k] + radius * (along * a * d + up * b * nrm) for a, b in local]
    return np.vstack([ctrl[:k], loop, ctrl[k + 1 :]])


def _banded_curve(rng, size, i: int, k: int, vertical: bool) -> np.ndarray:
    """A strand kept inside band i of k across the image, so that strands do not cross."""
    w, h = size
    long_len, short_len = (h, w) if vertical else (w, h)
    lo, hi = short_len * i / k, short_len * (i + 1) / k
    pad = 0.22 * (hi - lo)
    n_ctrl = int(rng.integers(3, 6))
    t = np.linspace(rng.uniform(-0.05, 0.15), rng.uniform(0.85, 1.05), n_ctrl) * long_len
    c = rng.uniform(lo + pad, hi - pad, n_ctrl)
    ctrl = np.stack([c, t], 1) if vertical else np.stack([t, c], 1)
    return _catmull_rom(ctrl)


def _catmull_rom(ctrl, step: float = 2.0) -> np.ndarray:
    """Centripetal Catmull-Rom spline through the control points, sampled about every `step` px."""
    p = np.asarray(ctrl, float)
    p = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    out = []
    for i in range(1, len(p) - 2):
        p0, p1, p2, p3 = p[i - 1], p[i], p[i + 1], p[i + 2]
        t0 = 0.0
        t1 = t0 + max(np.linalg.norm(p1 - p0) ** 0.5, 1e-3)
        t2 = t1 + max(np.linalg.norm(p2 - p1) ** 0.5, 1e-3)
        t3 = t2 + max(np.linalg.norm(p3 - p2) ** 0.5, 1e-3)
        n = max(2, int(np.linalg.norm(p2 - p1) / step * 1.5) + 2)
        t = np.linspace(t1, t2, n, endpoint=False)[:, None]
        a1 = (t1 - t) / (t1 - t0) * p0 + (t - t0) / (t1 - t0) * p1
        a2 = (t2 - t) / (t2 - t1) * p1 + (t - t1) / (t2 - t1) * p2
        a3 = (t3 - t) / (t3 - t2) * p2 + (t - t2) / (t3 - t2) * p3
        b1 = (t2 - t) / (t2 - t0) * a1 + (t - t0) / (t2 - t0) * a2
        b2 = (t3 - t) / (t3 - t1) * a2 + (t - t1) / (t3 - t1) * a3
        out.append((t2 - t) / (t2 - t1) * b1 + (t - t1) / (t2 - t1) * b2)
    out.append(p[-2][None])
    return draw.resample(np.vstack(out), step)


# --- over/under ---------------------------------------------------------------------------------


def _plan_order(rng, planned, size, shadow) -> list[int] | None:
    """A painting order of render's pieces with a random strand on top at every crossing.

    All pieces of the upper strand near a crossing are painted after all pieces of the lower
    one there, so the whole crossing looks the same way round. None if that is impossible
    (a loop too small to tell its branches apart, or choices no order can satisfy).
    """
    pcs, hits = _scene_hits(planned)
    w, h = size
    spread = math.hypot(*shadow["shadow_offset"]) + 3 * shadow["shadow_sigma"]
    preds: dict[int, set[int]] = {k: set() for k in range(len(pcs))}
    for i, j, x, y, _, _ in hits:
        if not (-50 < x < w + 50 and -50 < y < h + 50):
            continue  # far outside the frame: nobody sees it
        reach = (planned[pcs[i][0]].width + planned[pcs[j][0]].width) / 2 + spread + 2
        run_i = _run_near(pcs, i, x, y, reach)
        run_j = _run_near(pcs, j, x, y, reach)
        if run_i & run_j:
            return None
        top, bottom = (run_i, run_j) if rng.random() < 0.5 else (run_j, run_i)
        for t in top:
            preds[t] |= bottom
    return _random_topological_order(rng, preds)


def _run_near(pcs, idx, x, y, reach) -> set[int]:
    """The piece `idx` and its neighbours along the strand that come within `reach` of (x, y)."""
    si = pcs[idx][0]
    run = {idx}
    for step in (-1, 1):
        k = idx + step
        while 0 <= k < len(pcs) and pcs[k][0] == si:
            if np.hypot(*(pcs[k][2] - [x, y]).T).min() > reach:
                break
            run.add(k)
            k += step
    return run


def _random_topological_order(rng, preds) -> list[int] | None:
    """Kahn's algorithm picking at random among the ready pieces; None if the rules clash."""
    remaining = {k: set(v) for k, v in preds.items()}
    order = []
    while remaining:
        ready = sorted(k for k, v in remaining.items() if not v)
        if not ready:
            return None  # cycle: over/under choices that no painting order can satisfy
        pick = ready[int(rng.integers(len(ready)))]
        order.append(pick)
        del remaining[pick]
        for v in remaining.values():
            v.discard(pick)
    return order


def _apart(planned) -> bool:
    """No two strands come closer than touching distance (for the images without crossings)."""
    for a in range(len(planned)):
        for b in range(a + 1, len(planned)):
            pa, pb = planned[a].points[::3], planned[b].points[::3]
            d = np.hypot(*(pa[:, None, :] - pb[None, :, :]).transpose(2, 0, 1)).min()
            if d < (planned[a].width + planned[b].width) / 2 + 12:
                return False
    return True


def _visible_crossings(found, planned, size):
    """Crossings inside the frame; None when one sits on the border (half visible)."""
    w, h = size
    kept = []
    for c in found:
        m = 1.5 * max(planned[c.over].width, planned[c.under].width)
        if m <= c.x < w - m and m <= c.y < h - m:
            kept.append(c)
        elif -m <= c.x < w + m and -m <= c.y < h + m:
            return None
    return kept


# --- light and camera -------------------------------------------------------------------------


def _photograph(rng, image, outdoor: bool, size):
    """Lighting (brightness, colour cast, gradient), defocus, sensor noise, JPEG choice."""
    w, h = size
    img = image.astype(np.float32)
    gain = rng.uniform(0.9, 1.25) if outdoor else rng.uniform(0.6, 1.05)
    if outdoor:
        cast = np.array([rng.uniform(0.95, 1.12), 1.0, rng.uniform(0.92, 1.05)])  # B G R: daylight/shade
    else:
        cast = np.array([rng.uniform(0.75, 0.95), rng.uniform(0.92, 1.0), rng.uniform(1.0, 1.12)])  # tungsten
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    if rng.random() < 0.5:  # light falling off across the scene
        ang = rng.uniform(0, 2 * math.pi)
        proj = ((xx - w / 2) * math.cos(ang) + (yy - h / 2) * math.sin(ang)) / math.hypot(w, h)
        field = 1.0 + rng.uniform(0.2, 0.9) * proj
    else:  # a lamp or a vignette: bright spot, darker away from it
        cx, cy = rng.uniform(0.2, 0.8) * w, rng.uniform(0.2, 0.8) * h
        rr = ((xx - cx) ** 2 + (yy - cy) ** 2) / (w * w + h * h)
        field = 1.0 - rng.uniform(0.2, 0.9) * rr
    img *= (gain * field)[..., None] * cast.astype(np.float32)
    if rng.random() < 0.5:
        img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.5, 1.1)))
    sigma = float(rng.uniform(1.0, 3.5) if outdoor else rng.uniform(1.5, 6.0))
    noise = rng.standard_normal((h, w, 3), dtype=np.float32)
    img += noise * (sigma * (0.6 + 0.4 * np.sqrt(np.clip(img, 0, 255) / 128.0)))
    out = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    quality = int(rng.integers(35, 93)) if rng.random() < JPEG_SHARE else None
    return out, {"noise_sigma": round(sigma, 2), "jpeg_quality": quality}


# --- backgrounds ------------------------------------------------------------------------------


def make_background(rng, kind: str, size) -> np.ndarray:
    """A procedural background, float32 BGR, values about 0..255."""
    w, h = size
    maker = {
        "flat": _bg_flat,
        "gradient": _bg_gradient,
        "wood": _bg_wood,
        "cloth": _bg_cloth,
        "tiles": _bg_tiles,
        "concrete": _bg_concrete,
        "asphalt": _bg_asphalt,
        "grass": _bg_grass,
    }[kind]
    return np.clip(maker(rng, w, h), 0, 255).astype(np.float32)


def _noise(rng, w, h, cell) -> np.ndarray:
    """Smooth value noise in [0, 1] with features about `cell` px across (or (along x, along y))."""
    cx, cy = (cell, cell) if np.isscalar(cell) else cell
    gw, gh = max(2, int(w / cx) + 2), max(2, int(h / cy) + 2)
    grid = rng.random((gh, gw)).astype(np.float32)
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def _fractal(rng, w, h, cells=(160, 40, 10, 3), weights=(0.45, 0.3, 0.17, 0.08)) -> np.ndarray:
    return sum(wt * _noise(rng, w, h, c) for c, wt in zip(cells, weights))


def _rgb(hexcode):
    return np.array([int(hexcode[j : j + 2], 16) for j in (5, 3, 1)], np.float32)  # to BGR


def _jitter(rng, bgr, amount=18.0):
    return np.clip(bgr + rng.uniform(-amount, amount, 3), 0, 255).astype(np.float32)


def _bg_flat(rng, w, h):
    c = _jitter(rng, _rgb(str(rng.choice(["#d8d4cc", "#30302e", "#8c8a86", "#e8e8e8", "#3c506e", "#6e5a46"]))))
    return np.broadcast_to(c, (h, w, 3)) * (0.97 + 0.06 * _noise(rng, w, h, 200))[..., None]


def _bg_gradient(rng, w, h):
    a = _jitter(rng, _rgb(str(rng.choice(["#e0e0e0", "#b4b4b4", "#d2c8b4", "#283246"]))))
    b = _jitter(rng, _rgb(str(rng.choice(["#505050", "#8c8c8c", "#6e6450", "#0a0a14"]))))
    ang = rng.uniform(0, 2 * math.pi)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    t = ((xx - w / 2) * math.cos(ang) + (yy - h / 2) * math.sin(ang)) / math.hypot(w, h) + 0.5
    t = np.clip(t, 0, 1)[..., None]
    return a * (1 - t) + b * t


def _bg_wood(rng, w, h):
    """Planks with grain lines along their length (wavy, unevenly spaced) and dark gaps."""
    vertical = rng.random() < 0.5
    W, H = (h, w) if vertical else (w, h)  # draw horizontal planks, turn afterwards
    base = _jitter(rng, _rgb(str(rng.choice(["#a0704a", "#c89664", "#78502d", "#d2b48c", "#5a3c28"]))), 12)
    plank = rng.uniform(50, 150) * W / 640
    offset = rng.uniform(0, plank)
    yy = np.mgrid[0:H, 0:W][0].astype(np.float32)
    # grain follows the plank: the warp changes slowly along it and faster across it
    warp = (_noise(rng, W, H, (rng.uniform(150, 400), rng.uniform(25, 60))) - 0.5) * rng.uniform(15, 40)
    period = rng.uniform(4, 10)
    idx = np.floor((yy + offset) / plank)
    phase = (yy + warp + idx * 37.0) / period
    phase = phase + 2.0 * _noise(rng, W, H, (400, period * 3))  # uneven ring spacing
    grain = (0.5 + 0.5 * np.sin(2 * math.pi * phase)) ** 4
    streaks = _noise(rng, W, H, (300, 1.5))  # fine fibres along the plank
    tint = 0.85 + 0.3 * rng.random(int(idx.max()) + 2).astype(np.float32)
    shade = (0.8 + 0.2 * grain) * (0.9 + 0.15 * streaks) * tint[idx.astype(int)]
    shade = np.where(np.mod(yy + offset, plank) < 2.0, shade * 0.45, shade)
    img = shade[..., None] * base
    return img.transpose(1, 0, 2) if vertical else img


def _bg_cloth(rng, w, h):
    """Plain weave: threads over and under each other in a checkerboard, plus soft folds."""
    base = _jitter(rng, _rgb(str(rng.choice(["#3c5a8c", "#8c8c8c", "#c8b496", "#8c2d2d", "#2d5a3c", "#dcdcd2"]))))
    p = rng.uniform(3.0, 7.0)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    over = (np.floor(xx / p) + np.floor(yy / p)) % 2 == 0
    warp_thread = np.sin(math.pi * np.mod(xx, p) / p) ** 0.7
    weft_thread = np.sin(math.pi * np.mod(yy, p) / p) ** 0.7
    weave = np.where(over, warp_thread, weft_thread)
    folds = 0.8 + 0.35 * _noise(rng, w, h, rng.uniform(80, 200))
    shade = (0.7 + 0.3 * weave) * folds
    img = shade[..., None] * base
    return cv2.GaussianBlur(img, (0, 0), 0.6)


def _bg_tiles(rng, w, h):
    """Square tiles with slightly different tones and grout lines."""
    tile = rng.uniform(50, 150) * w / 640
    grout = rng.uniform(2, 5)
    base = _jitter(rng, _rgb(str(rng.choice(["#d2d2cd", "#b4aa96", "#6e6e6e", "#a05a3c", "#e6e6eb", "#3c3c41"]))))
    grout_c = base * rng.uniform(0.45, 0.7) if rng.random() < 0.7 else np.minimum(base * 1.3 + 20, 255)
    ox, oy = rng.uniform(0, tile, 2)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    fx, fy = np.mod(xx + ox, tile), np.mod(yy + oy, tile)
    ix, iy = np.floor((xx + ox) / tile).astype(int), np.floor((yy + oy) / tile).astype(int)
    tones = 0.9 + 0.2 * rng.random((iy.max() + 1, ix.max() + 1)).astype(np.float32)
    marble = 0.92 + 0.16 * _fractal(rng, w, h, (60, 15, 4), (0.5, 0.3, 0.2))
    img = (tones[iy, ix] * marble)[..., None] * base
    in_grout = (fx < grout) | (fy < grout)
    img[in_grout] = grout_c
    return img


def _bg_concrete(rng, w, h):
    base = _jitter(rng, _rgb(str(rng.choice(["#a0a09b", "#8c8782", "#b4afa5"]))), 10)
    f = _fractal(rng, w, h)
    pits = (rng.random((h, w)) < 0.004).astype(np.float32)
    pits = cv2.GaussianBlur(pits, (0, 0), 0.8) * 3
    return (0.7 + 0.55 * f - 0.35 * pits)[..., None] * base


def _bg_asphalt(rng, w, h):
    base = _jitter(rng, _rgb(str(rng.choice(["#3c3c3c", "#505050", "#46413c"]))), 8)
    grit = rng.random((h, w)).astype(np.float32)
    grit = cv2.GaussianBlur(grit, (0, 0), 0.7)
    f = _fractal(rng, w, h, (200, 50), (0.6, 0.4))
    return (0.6 + 0.5 * f + 0.7 * (grit - 0.5))[..., None] * base


def _bg_grass(rng, w, h):
    """Blades: noise smeared along a common direction, over patches of lighter and darker green."""
    base = _jitter(rng, _rgb(str(rng.choice(["#467832", "#5a8c3c", "#3c6428", "#6e8c46"]))), 10)
    blades = rng.random((h, w)).astype(np.float32)
    length = int(rng.integers(7, 15))
    kernel = np.zeros((length, length), np.float32)
    kernel[:, length // 2] = 1.0 / length
    ang = rng.uniform(-25, 25)
    rot = cv2.getRotationMatrix2D((length / 2 - 0.5, length / 2 - 0.5), ang, 1.0)
    kernel = cv2.warpAffine(kernel, rot, (length, length))
    kernel /= kernel.sum()
    blades = cv2.filter2D(blades, -1, kernel)
    patches = _fractal(rng, w, h, (150, 40), (0.6, 0.4))
    shade = 0.55 + 1.4 * (blades - 0.5) + 0.5 * patches
    img = shade[..., None] * base
    img[..., 2] *= 0.9 + 0.25 * _noise(rng, w, h, 60)  # some dry, yellowish bits
    return img
