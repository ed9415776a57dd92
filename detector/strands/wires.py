"""The `strands` method, step 1b: keep the parts of the wire mask that look like wires.

Otsu's threshold on the colour difference to the background (`strands.mask`) passes whatever
stands out from a plain floor: on a busy one (a print of coloured squares, paint splatter,
leaves, brick grout) it passes whole regions of background, whose skeletons meet in fake
junctions. A wire is more than "different from the floor": it is a band of nearly constant
width (a tube seen from above), shaded as a cylinder (its axis, facing the camera, is brighter
than its flanks: body shading and the highlight), long compared with its width. Printed
patches, blotches, grout and leaves are flat-coloured; blobs are short and wide.

So the mask is judged piece by piece, on its skeleton:

1. **regions** far wider than any wire (the distance transform exceeds `strands_max_wire_width_px`
   / 2 over an area larger than a crossing's) are dropped whole: "wider than a wire";
2. each **branch** of the skeleton (a piece of centre line between junctions or ends) gets
   - its *tube contrast*: the median, along the branch, of the luminance on the axis minus the
     mean of the luminance at 0.6 radius to either side (a shaded tube: tens of grey levels;
     a flat print or a blotch: about 0; grout, darker in its middle: below 0);
   - its *width spread*: the interquartile range of the radius along the branch over its median
     (a wire: small; the skeleton of a blotch: large);
   - its *elongation*: length over width;
   and is dropped ("flat: no tube shading", "width varies", "short and wide: a blob") when
   these say it is no wire. Branches are judged by their own pixels only, so a wire passing a
   blotch keeps the stretches that are wire.
3. the mask pixels whose nearest skeleton pixel is on a dropped branch are removed.

Everything dropped is returned with its reason for the trace (event `wires`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import cv2
import numpy as np

from detector.strands.skeleton import build_graph, distance_to_background, thin
from detector.workspace import DEFAULT


@dataclass(frozen=True)
class BranchVerdict:
    """One skeleton branch of the raw mask, and whether it was kept."""

    path: np.ndarray  # (L, 2) int (x, y)
    kept: bool
    why: str  # "" when kept
    tube_contrast: float  # grey levels: axis minus flanks (median along the branch)
    width_px: float  # median width along the branch
    width_spread: float  # interquartile range of the width over its median
    length_px: float
    features: dict = field(default_factory=dict)  # every measurement `wire_probability` weighs
    probability: float = 1.0  # P(wire), `wire_probability`


@dataclass(frozen=True)
class WireMask:
    mask: np.ndarray  # bool HxW: what is kept
    raw: np.ndarray  # bool HxW: the mask judged
    tube: np.ndarray  # float32 HxW: tube contrast painted on the raw mask (nearest branch's), for the trace
    regions: list = field(default_factory=list)  # dicts x, y, w, h, area, why: regions dropped whole
    branches: list = field(default_factory=list)  # BranchVerdict per branch
    kept_fraction: float = 1.0  # share of the raw mask kept
    blob_fraction: float = 0.0  # share of the raw mask dropped as regions or blobs (not wire-shaped)
    probability: np.ndarray | None = None  # float32 HxW: P(wire) of the nearest branch, on the raw mask

    @property
    def rejected(self) -> list:
        return [b for b in self.branches if not b.kept]


# --- P(wire) of a branch: a logistic model on its measurements ---------------------------------
# WIRE_MODEL: (feature, transform, clip low, clip high, weight); fitted by `python tools/fit_wires.py`
# (see there: the data, the seed and the held-out scores). The reasons name the measurement that
# pulled a dropped branch down the most.
WIRE_INTERCEPT = -1.9104
WIRE_MODEL = (
    ("ridge_mean", "lin", -30.0, 80.0, 0.0466),
    ("ridge_max", "lin", -30.0, 60.0, -0.0361),
    ("tube_contrast", "lin", -30.0, 60.0, 0.0414),
    ("shading_ratio", "lin", -1.0, 2.0, 1.0925),
    ("depth", "lin", 0.0, 120.0, 0.0078),
    ("paired_edges", "lin", 0.0, 2.0, 0.3743),
    ("width_spread", "lin", 0.0, 2.0, -2.5474),
    ("elongation", "log", 0.1, 100.0, 0.7502),
    ("length", "log", 2.0, 2000.0, 0.0149),
    ("centre_std", "lin", 0.0, 2.0, -0.3306),
    ("free_ends", "lin", 0.0, 2.0, -0.6984),
)
REASONS = {
    "ridge_mean": "flat: no tube shading across it",
    "ridge_max": "flat: no tube shading across it",
    "tube_contrast": "flat: no tube shading",
    "shading_ratio": "flat: no tube shading",
    "depth": "hardly stands out from its surroundings",
    "paired_edges": "no pair of edges along it",
    "width_spread": "its width varies",
    "elongation": "short for its width",
    "length": "short",
    "centre_std": "its axis is blotchy",
    "free_ends": "loose ends",
}


def feature_vector(feats: dict, model=WIRE_MODEL) -> np.ndarray:
    """The transformed, clipped measurements the model weighs, in `model`'s order."""
    out = []
    for name, how, lo, hi, _ in model:
        v = min(max(float(feats[name]), lo), hi)
        out.append(np.log(v) if how == "log" else v)
    return np.array(out)


def wire_probability(feats: dict, model=WIRE_MODEL, intercept=None) -> tuple[float, str]:
    """P(wire) of a branch from its measurements, and what counted most against it."""
    b = WIRE_INTERCEPT if intercept is None else intercept
    x = feature_vector(feats, model)
    wts = np.array([m[4] for m in model])
    terms = wts * x
    z = float(b + terms.sum())
    p = 1.0 / (1.0 + np.exp(-z)) if z >= -50 else 0.0
    return float(p), REASONS[model[int(np.argmin(terms))][0]]


def luminance(image: np.ndarray) -> np.ndarray:
    """float32 grey levels, lightly smoothed (JPEG blocks, sensor noise)."""
    g = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    return cv2.GaussianBlur(g, (0, 0), 1.0)


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a float32 image at float positions (clamped at the border)."""
    mx = np.ascontiguousarray(x, np.float32).reshape(-1, 1)
    my = np.ascontiguousarray(y, np.float32).reshape(-1, 1)
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).ravel()


def _drop_wide_regions(mask: np.ndarray, max_radius: float, min_core_area: float):
    """Remove the regions whose inscribed discs are wider than a wire over more than a crossing's
    area. Returns (mask, regions dropped)."""
    dist = distance_to_background(mask)
    core = (dist > max_radius).view(np.uint8)
    if not core.any():
        return mask, [], dist
    n, lab, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=8)
    big = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= min_core_area) + 1
    if not len(big):
        return mask, [], dist
    sel = np.zeros(n, np.uint8)
    sel[big] = 1
    seeds = sel[lab]
    # the region: every mask pixel within reach of the wide core (the discs that made it)
    r = int(np.ceil(max_radius)) + 1
    grown = cv2.dilate(seeds, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    out = mask & ~grown.view(bool)
    regions = []
    for k in big:
        x, y, w, h, a = (int(v) for v in stats[k])
        regions.append(
            {
                "x": x,
                "y": y,
                "w": w,
                "h": h,
                "area": a,
                "why": f"wider than a wire: inscribed discs over {2 * max_radius:.0f} px across",
            }
        )
    return out, regions, None


def wire_mask(image: np.ndarray, raw: np.ndarray, params, gray: np.ndarray | None = None, ws=DEFAULT) -> WireMask:
    """Judge the raw wire mask `raw` (bool HxW) of `image` (BGR uint8) piece by piece (see the
    module's doc); `gray`: the image's `luminance`, if made already."""
    h, w = raw.shape
    scale = float(np.hypot(w, h)) / 800.0  # the knobs are set at 640x480
    raw_count = int(np.count_nonzero(raw))
    empty = np.zeros((h, w), np.float32)
    if raw_count == 0 or params.strands_min_wire_probability <= 0:
        return WireMask(raw, raw, empty, kept_fraction=1.0)
    max_radius = 0.5 * params.strands_max_wire_width_px * scale
    mask, regions, dist = _drop_wide_regions(raw, max_radius, 2.0 * max_radius * max_radius)
    if dist is None:
        dist = distance_to_background(mask)
    region_px = raw_count - int(np.count_nonzero(mask))
    skel = thin(mask, ws)
    graph = build_graph(skel)
    g = luminance(image) if gray is None else gray
    verdicts, pts, owner, blob_px = _judge(graph, dist, g, params, scale)
    tube = empty
    if not graph.branches:
        return WireMask(
            mask, raw, tube, regions, verdicts, int(np.count_nonzero(mask)) / raw_count, region_px / raw_count
        )
    # every mask pixel goes with its nearest skeleton pixel: a kept branch's, a dropped one's,
    # or a junction's (kept while any branch at it is kept)
    kept_b = np.array([v.kept for v in verdicts], bool)
    tc_b = np.array([v.tube_contrast for v in verdicts], np.float32)
    p_b = np.array([v.probability for v in verdicts], np.float32)
    bmap = np.full((h, w), -1, np.int64)
    bmap[pts[:, 1], pts[:, 0]] = owner
    sy, sx = np.nonzero(skel)
    sb = bmap[sy, sx]
    on_branch = sb >= 0
    drop_l = np.zeros(len(sx) + 1, bool)  # labels number the skeleton's pixels in raster order, from 1
    drop_l[1:][on_branch] = ~kept_b[sb[on_branch]]
    dead = _dead_junctions(graph, verdicts)
    if dead is not None:
        cl = graph.cluster_labels[sy, sx]
        drop_l[1:][~on_branch] = dead[cl[~on_branch]]
    contrast_l = np.zeros(len(sx) + 1, np.float32)
    contrast_l[1:][on_branch] = tc_b[sb[on_branch]]
    prob_l = np.ones(len(sx) + 1, np.float32)  # junction pixels: 1 (judged by their branches)
    prob_l[1:][on_branch] = p_b[sb[on_branch]]
    _, nearest = cv2.distanceTransformWithLabels((~skel).view(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL)
    out = mask & ~drop_l[nearest]
    tube = np.where(mask, contrast_l[nearest], 0.0).astype(np.float32)
    prob = np.where(mask, prob_l[nearest], 0.0).astype(np.float32)
    kept = int(np.count_nonzero(out))
    return WireMask(out, raw, tube, regions, verdicts, kept / raw_count, (region_px + blob_px) / raw_count, prob)


def _dead_junctions(graph, verdicts):
    """Per cluster label (0: none, c + 1: cluster c): whether no branch at it was kept."""
    n = len(graph.cluster_centres)
    if not n:
        return None
    alive = np.zeros(n + 1, bool)
    for b, v in zip(graph.branches, verdicts):
        if v.kept:
            for c in (b.start, b.end):
                if c >= 0:
                    alive[c + 1] = True
    alive[0] = True
    return ~alive


def _judge(graph, dist, gray, params, scale):
    """Verdicts of every branch (vectorised over all their pixels), with the skeleton pixels
    of the kept and dropped branches, and the pixel count dropped as blobs."""
    branches = graph.branches
    if not branches:
        return [], np.zeros((0, 2), np.int64), np.zeros(0, np.int64), 0
    lengths = np.fromiter((len(b.path) for b in branches), np.int64, len(branches))
    pts = np.concatenate([b.path for b in branches]).astype(np.int64)
    owner = np.repeat(np.arange(len(branches)), lengths)
    start = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    idx = np.arange(len(pts))
    k = 3
    lo = np.maximum(idx - k, start[owner])
    hi = np.minimum(idx + k, start[owner] + lengths[owner] - 1)
    d = (pts[hi] - pts[lo]).astype(np.float32)
    norm = np.hypot(d[:, 0], d[:, 1])
    norm[norm == 0] = 1.0
    nx, ny = -d[:, 1] / norm, d[:, 0] / norm
    r = dist[pts[:, 1], pts[:, 0]]
    off = 0.6 * np.maximum(r, 1.0)
    x, y = pts[:, 0].astype(np.float32), pts[:, 1].astype(np.float32)
    centre = _sample(gray, x, y)
    side = 0.5 * (_sample(gray, x + off * nx, y + off * ny) + _sample(gray, x - off * nx, y - off * ny))
    contrast = centre - side
    # paired edges: inside minus outside just across each boundary (r - 1 vs r + 2), the same
    # sign on both sides for a band (brighter or darker than what lies around it)
    rin, rout = np.maximum(r - 1.0, 0.0), r + 2.0
    e_pos = _sample(gray, x + rin * nx, y + rin * ny) - _sample(gray, x + rout * nx, y + rout * ny)
    e_neg = _sample(gray, x - rin * nx, y - rin * ny) - _sample(gray, x - rout * nx, y - rout * ny)
    paired = np.where(np.sign(e_pos) == np.sign(e_neg), np.minimum(np.abs(e_pos), np.abs(e_neg)), 0.0)
    # the ridge across the band: the brightest of 7 samples over its inner 3/4 against its rims
    # (the mask edges, r - 1 from the skeleton): finds the tube's axis also where the mask holds
    # the tube and its shadow, and the skeleton runs between them
    inner = np.max([_sample(gray, x + f * r * nx, y + f * r * ny) for f in np.linspace(-0.75, 0.75, 7)], axis=0)
    rim_p = _sample(gray, x + rin * nx, y + rin * ny)
    rim_n = _sample(gray, x - rin * nx, y - rin * ny)
    ridge_mean = inner - 0.5 * (rim_p + rim_n)
    ridge_max = inner - np.maximum(rim_p, rim_n)
    outside = 0.5 * (_sample(gray, x + rout * nx, y + rout * ny) + _sample(gray, x - rout * nx, y - rout * ny))
    depth = np.abs(centre - outside)
    min_p = params.strands_min_wire_probability
    verdicts = []
    blob_px = 0
    for bi, b in enumerate(branches):
        s, n = int(start[bi]), int(lengths[bi])
        rr = r[s : s + n]
        # the ends of a branch run into junctions or round tube ends: judge its middle
        trim = min(n // 4, int(np.ceil(np.median(rr)))) if n > 8 else 0
        sl = slice(s + trim, s + n - trim) if trim else slice(s, s + n)
        rm = r[sl]
        tc = float(np.median(contrast[sl]))
        dep = float(np.median(depth[sl]))
        rmed = float(np.median(rm))
        q1, q3 = np.percentile(rm, [25, 75]) if len(rm) >= 4 else (rmed, rmed)
        width = 2.0 * rmed
        free = (b.start < 0) + (b.end < 0)
        feats = {
            "ridge_mean": float(np.median(ridge_mean[sl])),
            "ridge_max": float(np.median(ridge_max[sl])),
            "tube_contrast": tc,
            "shading_ratio": tc / max(dep, 4.0),
            "depth": dep,
            "paired_edges": float(np.median(paired[sl])) / max(dep, 4.0),
            "width_spread": float((q3 - q1) / max(rmed, 1.0)),
            "elongation": n / max(width, 1.0),
            "length": n / scale,
            "centre_std": float(np.std(centre[sl])) / max(dep, 4.0),
            "free_ends": free,
        }
        p, why = wire_probability(feats)
        blob = free == 2 and feats["elongation"] < 2.0
        if p >= min_p:
            why = ""
        elif blob:
            why = f"short and wide: a blob ({feats['elongation']:.1f} widths long); P(wire) {p:.2f}"
            blob_px += int(np.pi * rmed * rmed + n * width)
        else:
            why = f"{why}; P(wire) {p:.2f}"
        verdicts.append(
            BranchVerdict(
                b.path,
                not why,
                why,
                round(tc, 2),
                round(width, 2),
                round(feats["width_spread"], 3),
                float(n),
                {k: round(float(v), 4) for k, v in feats.items()},
                round(p, 4),
            )
        )
    verdicts = _keep_bridges(branches, verdicts, params)
    return verdicts, pts, owner, blob_px


def _keep_bridges(branches, verdicts, params):
    """A short branch between two junctions is the skeleton's bridge through a crossing (or a
    bit of a junction): too short and wide for a wire of its own, it goes with its neighbours,
    kept while a kept branch meets it at both ends."""
    at = {}
    for bi, b in enumerate(branches):
        for c in (b.start, b.end):
            if c >= 0:
                at.setdefault(c, []).append(bi)
    out = list(verdicts)
    for bi, (b, v) in enumerate(zip(branches, verdicts)):
        if v.kept or b.start < 0 or b.end < 0 or b.start == b.end:
            continue
        if v.length_px > params.strands_bridge_widths * max(v.width_px, 1.0):
            continue
        ends_ok = [any(verdicts[o].kept for o in at[c] if o != bi) for c in (b.start, b.end)]
        if all(ends_ok):
            out[bi] = dataclasses.replace(v, kept=True, why="")
    return out


# the wire mask does not look like wires: what the warnings say, and when
MAX_BLOB_FRACTION = 0.4  # of the raw mask dropped as regions wider than a wire or as blobs
MIN_KEPT_FRACTION = 0.5  # of the raw mask kept as wire
MAX_RAW_COVERAGE = 0.2  # of the image: wires on a plain floor cover a few percent (mbest: 4-12 %)


def wire_warnings(wm: WireMask, raw_coverage: float, colour_given: bool = False) -> list[str]:
    """Warnings, in words a user acts on, when the mask does not look like wires."""
    out = []
    hint = "the background is busy: give --mask" if colour_given else "the background is busy: give --mask or --color"
    if wm.blob_fraction > MAX_BLOB_FRACTION:
        out.append(f"{wm.blob_fraction:.0%} of the wire mask is blobs or regions wider than a wire, not wires: {hint}")
    elif wm.kept_fraction < MIN_KEPT_FRACTION:
        out.append(f"only {wm.kept_fraction:.0%} of what stands out from the background looks like wire: {hint}")
    if MAX_RAW_COVERAGE < raw_coverage <= 0.5:  # above 0.5 the mask-coverage warning says it already
        out.append(
            f"what stands out from the background covers {raw_coverage:.0%} of the image, far more than "
            f"wires would: {hint}"
        )
    return out
