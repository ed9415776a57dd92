"""Busy backgrounds for `tangle-viz synth --backgrounds photo`: photographs, prints and distractors.

The classic set (`tangle_viz.scenes.synth`) draws plain or procedurally textured floors. Real users lay
their cables on anything: a desk with papers, a printed table cloth, a rug, a lawn. This module
makes such floors:

- ``photo``: a crop of one of the photographs bundled inside scikit-image's wheel (they load
  offline; see `PHOTOS`), scaled, flipped, sometimes tinted (the grey textures brick, grass and
  gravel always are);
- ``checker``: a printed colour checkerboard, squares 16-90 px, rotated;
- ``splatter``: paint drops and blotches of several colours on paper;
- ``stripes``: printed parallel bands of several widths and colours, rotated;
- ``foliage``: overlapping elongated leaves of several greens (the hardest: a leaf is an
  elongated band of nearly constant colour, like a short piece of wire);

plus a cast shadow across the floor (an off-frame object: a soft dark polygon), and
*distractors* painted on the floor that are not wires: blobs (solid, shaded ellipses of a
wire's size and colour) and printed lines (OpenCV's anti-aliased thickness 1-3: 1.3-5.4 px of
colour across, the widest as wide as the thinnest wires; straight or curved, some crossing).

scikit-image is an optional extra (``pip install 'tangle-viz[photos]'``); `available()` says
whether it is installed. Everything is drawn from the `rng` given, so a seed gives the same
files on every run (with the same scikit-image version, for the photographs).
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

KINDS = ("photo", "checker", "splatter", "stripes", "foliage")
KIND_WEIGHTS = (0.4, 0.15, 0.15, 0.15, 0.15)

# colour photographs and grey textures shipped inside scikit-image's wheel (no download):
# checked with scikit-image 0.26 (eagle, kidney, lily, skin and others need a download). Left out
# although they load: retina (its blood vessels cross like thin wires) and stereo_motorcycle (it
# shows real cables and spoked wheels): the truth would not list their crossings.
PHOTOS = (
    "astronaut",
    "coffee",
    "chelsea",
    "rocket",
    "hubble_deep_field",
    "immunohistochemistry",
    "cat",
    "brick",
    "grass",
    "gravel",
)
GREY = ("brick", "grass", "gravel")

PRINT_COLOURS = [
    "#d23c32",
    "#e6b428",
    "#2d64be",
    "#32a050",
    "#f0f0e6",
    "#1e1e1e",
    "#8c3c96",
    "#e67828",
    "#64c8dc",
    "#b4b4b4",
    "#f0a0b4",
    "#6e4628",
]
LEAF_GREENS = ["#2d5a1e", "#467832", "#5a8c3c", "#3c6428", "#6e8c46", "#82a050", "#283c14", "#96b45a"]


def available() -> bool:
    """Whether scikit-image (the photographs' source) is installed."""
    try:
        import skimage.data  # noqa: F401
    except ImportError:
        return False
    return True


@functools.cache
def load_photo(name: str) -> np.ndarray:
    """One bundled photograph as BGR uint8 (grey ones as three equal channels)."""
    import skimage.data

    img = getattr(skimage.data, name)()
    if isinstance(img, tuple):  # stereo_motorcycle: (left, right, disparity)
        img = img[0]
    img = np.asarray(img)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = np.ascontiguousarray(img[..., :3][..., ::-1])
    if img.dtype != np.uint8:
        img = (np.clip(img, 0, 1) * 255).astype(np.uint8)
    return img


def _rgb(hexcode: str) -> np.ndarray:
    return np.array([int(hexcode[j : j + 2], 16) for j in (5, 3, 1)], np.float32)  # BGR


def _noise(rng, w, h, cell) -> np.ndarray:
    gw, gh = max(2, int(w / cell) + 2), max(2, int(h / cell) + 2)
    return cv2.resize(rng.random((gh, gw)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def _box(cx, cy, reach, w, h):
    """The pixel box within `reach` of (cx, cy), cut to the image."""
    return (max(0, int(cx - reach)), max(0, int(cy - reach)), min(w, int(cx + reach) + 2), min(h, int(cy + reach) + 2))


def _paint(img, box, coverage, colour) -> None:
    """Blend `colour` into `img` inside `box` with `coverage` (0..1, the box's size), in place."""
    x0, y0, x1, y1 = box
    win = img[y0:y1, x0:x1]
    m = coverage[..., None]
    win[:] = win * (1 - m) + colour * m


def pick_kind(rng) -> str:
    return str(rng.choice(KINDS, p=KIND_WEIGHTS))


def make(rng, kind: str, size) -> tuple[np.ndarray, dict]:
    """A background of `kind` (one of KINDS): float32 BGR about 0..255, and what it is."""
    w, h = size
    maker = {"photo": _photo, "checker": _checker, "splatter": _splatter, "stripes": _stripes, "foliage": _foliage}[
        kind
    ]
    img, info = maker(rng, w, h)
    img, shadow = _cast_shadow(rng, img, w, h)
    info["cast_shadow"] = shadow
    return np.clip(img, 0, 255).astype(np.float32), info


def _photo(rng, w, h):
    name = str(rng.choice(PHOTOS))
    src = load_photo(name)
    sh, sw = src.shape[:2]
    # a crop of 35-100 % of the largest window of the image's aspect that fits, scaled to size
    fit = min(sw / w, sh / h)
    frac = rng.uniform(0.35, 1.0)
    cw, ch = max(8, int(w * fit * frac)), max(8, int(h * fit * frac))
    x0, y0 = int(rng.integers(0, sw - cw + 1)), int(rng.integers(0, sh - ch + 1))
    crop = src[y0 : y0 + ch, x0 : x0 + cw].astype(np.float32)
    if rng.random() < 0.5:
        crop = crop[:, ::-1]
    img = cv2.resize(np.ascontiguousarray(crop), (w, h), interpolation=cv2.INTER_LINEAR if frac < 1 else cv2.INTER_AREA)
    tint = None
    if name in GREY or rng.random() < 0.25:
        tint = _rgb(str(rng.choice(PRINT_COLOURS + LEAF_GREENS)))
        img = img * (0.35 + 0.65 * tint / 255.0) * 1.2
    return img, {"photo": name, "crop": [x0, y0, cw, ch], "tinted": tint is not None}


def _checker(rng, w, h):
    cell = rng.uniform(16, 90)
    cols = [_rgb(c) for c in rng.choice(PRINT_COLOURS, size=int(rng.integers(2, 6)), replace=False)]
    d = int(math.hypot(w, h)) + 4
    yy, xx = np.mgrid[0:d, 0:d]
    n = max(2, d // int(cell) + 2)
    table = rng.integers(len(cols), size=(n, n))
    if len(cols) == 2 or rng.random() < 0.5:  # a regular two-tone or alternating board
        table = np.add.outer(np.arange(n), np.arange(n)) % len(cols)
    idx = table[(yy / cell).astype(int), (xx / cell).astype(int)]
    big = np.stack(cols)[idx]
    rot = cv2.getRotationMatrix2D((d / 2, d / 2), float(rng.uniform(0, 90)), 1.0)
    rot[:, 2] += [w / 2 - d / 2, h / 2 - d / 2]
    img = cv2.warpAffine(big.astype(np.float32), rot, (w, h), flags=cv2.INTER_LINEAR)
    img *= (0.9 + 0.15 * _noise(rng, w, h, 200))[..., None]  # paper and print unevenness
    return img, {"cell_px": round(float(cell), 1), "colours": len(cols)}


def _splatter(rng, w, h):
    paper = _rgb(str(rng.choice(["#f0ebe1", "#e6e6e6", "#d2c8b4", "#282828"])))
    img = np.empty((h, w, 3), np.float32)
    img[:] = paper
    cols = [_rgb(c) for c in rng.choice(PRINT_COLOURS, size=int(rng.integers(2, 5)), replace=False)]
    n = int(rng.integers(25, 90))
    for _ in range(n):
        c = cols[int(rng.integers(len(cols)))]
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = float(np.exp(rng.uniform(np.log(3), np.log(60))))
        # a blotch: a disc with a ragged rim and a few satellite drops, drawn in its own box
        k = int(rng.integers(8, 16))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = r * rng.uniform(0.6, 1.3, k)
        poly = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1)
        drops = []
        for _ in range(int(rng.integers(0, 6))):
            a, dd = rng.uniform(0, 2 * np.pi), r * rng.uniform(1.2, 2.5)
            drops.append((cx + dd * math.cos(a), cy + dd * math.sin(a), max(1, int(r * rng.uniform(0.05, 0.25)))))
        reach = 2.6 * r + 4
        x0, y0, x1, y1 = _box(cx, cy, reach, w, h)
        if x1 <= x0 or y1 <= y0:
            continue
        blot = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillPoly(blot, [(poly - [x0, y0]).round().astype(np.int32)], 1, cv2.LINE_AA)
        for dx, dy, dr in drops:
            cv2.circle(blot, (int(dx - x0), int(dy - y0)), dr, 1, -1, cv2.LINE_AA)
        _paint(img, (x0, y0, x1, y1), cv2.GaussianBlur(blot.astype(np.float32), (0, 0), 0.8), c)
    return img, {"drops": n, "colours": len(cols)}


def _stripes(rng, w, h):
    cols = [_rgb(c) for c in rng.choice(PRINT_COLOURS, size=int(rng.integers(2, 5)), replace=False)]
    d = int(math.hypot(w, h)) + 4
    widths = rng.uniform(6, 60, 400)
    edges = np.cumsum(widths)
    band = np.searchsorted(edges, np.arange(d))
    colour_of = rng.integers(len(cols), size=len(widths) + 1)
    row = np.stack(cols)[colour_of[band]]  # (d, 3)
    big = np.broadcast_to(row[:, None, :], (d, d, 3)).astype(np.float32)
    rot = cv2.getRotationMatrix2D((d / 2, d / 2), float(rng.uniform(0, 180)), 1.0)
    rot[:, 2] += [w / 2 - d / 2, h / 2 - d / 2]
    img = cv2.warpAffine(np.ascontiguousarray(big), rot, (w, h), flags=cv2.INTER_LINEAR)
    img *= (0.88 + 0.18 * _noise(rng, w, h, 150))[..., None]
    return img, {"colours": len(cols)}


def _foliage(rng, w, h):
    base = _rgb(str(rng.choice(LEAF_GREENS))) * 0.6
    img = np.empty((h, w, 3), np.float32)
    img[:] = base
    img *= (0.7 + 0.5 * _noise(rng, w, h, 60))[..., None]
    n = int(rng.integers(150, 400) * w * h / (640 * 480))
    for _ in range(n):
        c = _rgb(str(rng.choice(LEAF_GREENS))) * rng.uniform(0.7, 1.2)
        cx, cy = rng.uniform(-20, w + 20), rng.uniform(-20, h + 20)
        length, width = rng.uniform(12, 55), rng.uniform(5, 22)
        ang = rng.uniform(0, 360)
        x0, y0, x1, y1 = _box(cx, cy, length / 2 + 2, w, h)
        if x1 <= x0 or y1 <= y0:
            continue
        leaf = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.ellipse(
            leaf, ((float(cx - x0), float(cy - y0)), (float(length), float(width)), float(ang)), 1, -1, cv2.LINE_AA
        )
        _paint(img, (x0, y0, x1, y1), leaf.astype(np.float32), c)
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    return img, {"leaves": n}


def _cast_shadow(rng, img, w, h):
    """Half of the floors get the soft shadow of an object outside the frame."""
    if rng.random() < 0.5:
        return img, None
    k = int(rng.integers(3, 7))
    side = int(rng.integers(4))
    pts = rng.uniform(0, 1, (k, 2)) * [w, h]
    # pull the polygon against one side so that it enters from outside the frame
    if side == 0:
        pts[:, 0] = pts[:, 0] * 0.5 - 0.2 * w
    elif side == 1:
        pts[:, 0] = w - pts[:, 0] * 0.5 + 0.2 * w
    elif side == 2:
        pts[:, 1] = pts[:, 1] * 0.5 - 0.2 * h
    else:
        pts[:, 1] = h - pts[:, 1] * 0.5 + 0.2 * h
    m = np.zeros((h, w), np.float32)
    hull = cv2.convexHull(pts.astype(np.float32)).round().astype(np.int32)
    cv2.fillPoly(m, [hull], 1.0)
    soft = float(rng.uniform(4, 25))
    m = cv2.GaussianBlur(m, (0, 0), soft)
    depth = float(rng.uniform(0.25, 0.6))
    return img * (1 - depth * m)[..., None], {"depth": round(depth, 3), "softness_px": round(soft, 1)}


# --- distractors: on the floor, under the wires, not wires ------------------------------------


def distractors(rng, img: np.ndarray, size, wire_rgbs=()) -> tuple[np.ndarray, dict]:
    """Paint blobs and printed thin lines on the floor `img` (float32 BGR, in place and returned).

    Blobs are solid shaded ellipses 14-90 px across, aspect up to 3, some in a wire's colour
    (`wire_rgbs`, RGB); lines are drawn 1-3 px thick (anti-aliased: 1.3, 3.4 and 5.4 px of colour
    across), straight or gently curved, dark or coloured.
    """
    w, h = size
    scale = w / 640.0
    n_blobs = int(rng.integers(0, 6))
    n_lines = int(rng.integers(0, 8))
    for _ in range(n_blobs):
        if len(wire_rgbs) and rng.random() < 0.4:
            c = np.asarray(wire_rgbs[int(rng.integers(len(wire_rgbs)))], np.float32)[::-1].copy()
        else:
            c = _rgb(str(rng.choice(PRINT_COLOURS)))
        cx, cy = rng.uniform(0.05, 0.95) * w, rng.uniform(0.05, 0.95) * h
        a = rng.uniform(7, 45) * scale
        b = a / rng.uniform(1.0, 3.0)
        ang = rng.uniform(0, math.pi)
        x0, y0, x1, y1 = _box(cx, cy, a + 2, w, h)
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        u = ((xx - cx) * math.cos(ang) + (yy - cy) * math.sin(ang)) / a
        v = (-(xx - cx) * math.sin(ang) + (yy - cy) * math.cos(ang)) / b
        r2 = u * u + v * v
        inside = np.clip((1.0 - r2) * min(a, b) * 0.5, 0, 1)  # anti-aliased rim
        z = np.sqrt(np.clip(1.0 - r2, 0, 1))
        win = img[y0:y1, x0:x1]
        shade = (0.45 + 0.55 * z)[..., None] * c
        m = inside[..., None]
        win[:] = win * (1 - m) + shade * m
    for _ in range(n_lines):
        thick = int(rng.integers(1, 4))
        c = (
            _rgb(str(rng.choice(["#141414", "#1e1e1e", "#3c3c3c"])))
            if rng.random() < 0.6
            else _rgb(str(rng.choice(PRINT_COLOURS)))
        )
        p0 = rng.uniform(0, 1, 2) * [w, h]
        ang = rng.uniform(0, math.pi)
        length = rng.uniform(0.3, 1.2) * math.hypot(w, h)
        bend = rng.normal(0, 0.3) * length
        t = np.linspace(-0.5, 0.5, 60)[:, None]
        d = np.array([math.cos(ang), math.sin(ang)])
        nrm = np.array([-d[1], d[0]])
        pts = p0 + t * length * d + (0.25 - t * t) * bend * nrm
        lo = np.floor(pts.min(0)).astype(int) - 3
        hi = np.ceil(pts.max(0)).astype(int) + 4
        x0, y0, x1, y1 = max(0, lo[0]), max(0, lo[1]), min(w, hi[0]), min(h, hi[1])
        if x1 <= x0 or y1 <= y0:
            continue
        layer = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.polylines(layer, [(pts - [x0, y0]).round().astype(np.int32)], False, 255, thick, cv2.LINE_AA)
        _paint(img, (x0, y0, x1, y1), layer.astype(np.float32) / 255.0, c)
    return img, {"blobs": n_blobs, "lines": n_lines}
