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

from detector.strands.net import working_pixel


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
    raw: np.ndarray  # bool HxW: the Otsu mask
    skeleton: np.ndarray  # bool HxW: the judged skeleton less its dropped branches and dead junctions
    regions: list = field(default_factory=list)  # dicts x, y, w, h, area, why: regions dropped whole
    branches: list = field(default_factory=list)  # BranchVerdict per branch of `graph`
    kept_fraction: float = 1.0  # share of the raw mask kept
    blob_fraction: float = 0.0  # share of the raw mask dropped as regions or blobs (not wire-shaped)
    probability: np.ndarray | None = None  # float32 HxW: P(wire) on the judged skeleton (1 at junctions)
    graph: object = None  # the judged skeleton's `skeleton.Graph`

    @property
    def rejected(self) -> list:
        return [b for b in self.branches if not b.kept]


# --- P(wire) of a branch: a logistic model on its measurements ---------------------------------
# WIRE_MODEL: (feature, transform, clip low, clip high, weight); fitted by `python tools/fit_wires.py`
# (see there: the data, the seed and the held-out scores). The reasons name the measurement that
# pulled a dropped branch down the most.
WIRE_INTERCEPT = -1.9209
WIRE_MODEL = (
    ("ridge_mean", "lin", -30.0, 80.0, 0.0469),
    ("ridge_max", "lin", -30.0, 60.0, -0.0364),
    ("tube_contrast", "lin", -30.0, 60.0, 0.0416),
    ("shading_ratio", "lin", -1.0, 2.0, 1.0862),
    ("depth", "lin", 0.0, 120.0, 0.0078),
    ("paired_edges", "lin", 0.0, 2.0, 0.3981),
    ("width_spread", "lin", 0.0, 2.0, -2.5388),
    ("elongation", "log", 0.1, 100.0, 0.7482),
    ("length", "log", 2.0, 2000.0, 0.0156),
    ("centre_std", "lin", 0.0, 2.0, -0.3349),
    ("free_ends", "lin", 0.0, 2.0, -0.6992),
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
    """The transformed, clipped measurements the model weighs, in `model`'s order (the last
    axis; each measurement a number or an array over branches)."""
    out = []
    for name, how, lo, hi, _ in model:
        v = np.clip(np.asarray(feats[name], np.float64), lo, hi)
        out.append(np.log(v) if how == "log" else v)
    return np.stack(out, axis=-1)


def wire_probabilities(feats: dict, model=WIRE_MODEL, intercept=None) -> tuple[np.ndarray, list[str]]:
    """P(wire) of each branch from its measurements (`feats`: arrays over branches), and what
    counted most against each."""
    b = WIRE_INTERCEPT if intercept is None else intercept
    terms = feature_vector(feats, model) * np.array([m[4] for m in model])
    z = np.maximum(b + terms.sum(axis=-1), -50.0)
    p = np.where(z > -50.0, 1.0 / (1.0 + np.exp(-z)), 0.0)
    return p, [REASONS[model[int(i)][0]] for i in np.atleast_1d(np.argmin(terms, axis=-1))]


def wire_probability(feats: dict, model=WIRE_MODEL, intercept=None) -> tuple[float, str]:
    """P(wire) of one branch from its measurements, and what counted most against it."""
    p, why = wire_probabilities(feats, model, intercept)
    return float(p), why[0]


def luminance(image: np.ndarray) -> np.ndarray:
    """float32 grey levels, lightly smoothed (JPEG blocks, sensor noise); smoothed in uint8,
    several times faster than in float and off by half a grey level at most."""
    return cv2.GaussianBlur(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), (0, 0), 1.0).astype(np.float32)


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a float32 image at float positions (clamped at the border), in
    x's shape; the positions laid out as rows of 1024 (remap's maps have under 32767 rows)."""
    n = x.size
    cols = min(max(n, 1), 1024)
    rows = -(-n // cols)
    mx, my = (np.zeros(rows * cols, np.float32) for _ in range(2))
    mx[:n], my[:n] = x.ravel(), y.ravel()
    out = cv2.remap(
        img, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return out.ravel()[:n].reshape(x.shape)


def drop_wide_regions(mask: np.ndarray, dist: np.ndarray, params):
    """Remove the regions whose inscribed discs are wider than a wire (`strands_max_wire_width_px`)
    over more than a crossing's area; `dist`: the mask's `distance_to_background`. Returns (mask,
    regions dropped): the same mask when none is."""
    h, w = mask.shape
    # the width limit grows with the image, but never below its 640x480 value: a small image is
    # not one whose wires are thinner (a 16 px tube on a 200x160 crop is still a wire)
    max_radius = 0.5 * params.strands_max_wire_width_px * max(float(np.hypot(w, h)) / 800.0, 1.0)
    if params.strands_min_wire_probability <= 0:
        return mask, []
    core = (dist > max_radius).view(np.uint8)
    if not core.any():
        return mask, []
    n, lab, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=8)
    big = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= 2.0 * max_radius * max_radius) + 1
    if not len(big):
        return mask, []
    sel = np.zeros(n, np.uint8)
    sel[big] = 1
    seeds = sel[lab]
    # the region: every mask pixel within reach of the wide core (the discs that made it)
    r = int(np.ceil(max_radius)) + 1
    grown = cv2.dilate(seeds, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    out = mask & ~grown.view(bool)
    regions = []
    for k in big:
        x, y, bw, bh, a = (int(v) for v in stats[k])
        why = f"wider than a wire: inscribed discs over {2 * max_radius:.0f} px across"
        regions.append({"x": x, "y": y, "w": bw, "h": bh, "area": a, "why": why})
    return out, regions


def wire_mask(image, raw, mask, graph, dist, params, regions=(), gray=None, net=None) -> WireMask:
    """Judge the skeleton `graph` (`skeleton.build_graph`'s of `mask`, the raw Otsu mask `raw` less
    its wide `regions`) branch by branch (see the module's doc); `dist`: `mask`'s distance to
    background; `gray`: the image's `luminance`, if made already; `net`: the wire network's P(wire)
    (`strands.net`), where it was asked. The kept mask drops the pixels
    whose nearest skeleton pixel is on a dropped branch (or at a junction none of whose branches
    was kept); `WireMask.skeleton` is the skeleton less those."""
    h, w = raw.shape
    raw_count = int(np.count_nonzero(raw))
    skel = graph.skeleton
    if raw_count == 0 or params.strands_min_wire_probability <= 0:
        return WireMask(raw, raw, skel, list(regions), [], 1.0, 0.0, None)
    region_px = raw_count - int(np.count_nonzero(mask))
    scale = float(np.hypot(w, h)) / 800.0  # the knobs are set at 640x480
    g = luminance(image) if gray is None else gray
    verdicts, blob_px = _judge(graph, dist, g, params, scale, net)
    # P(wire) on the skeleton: each branch's on its pixels, 1 on the junctions (judged by their
    # branches), 0 off the skeleton
    prob = np.zeros((h, w), np.float32)
    prob[skel] = 1.0
    drop = np.zeros((h, w), bool)
    for b, v in zip(graph.branches, verdicts):
        prob[b.path[:, 1], b.path[:, 0]] = v.probability
        if not v.kept:
            drop[b.path[:, 1], b.path[:, 0]] = True
    dead = _dead_junctions(graph, verdicts)
    if dead is not None and dead.any():
        drop |= dead[graph.cluster_labels]
    out, kept_skel = mask, skel
    if drop.any():
        reach = 2 * int(np.ceil(params.strands_max_wire_width_px * max(scale, 1.0)))
        out = mask & ~_nearest_on(skel, drop, mask, reach)
        kept_skel = skel & ~drop
    return WireMask(
        out,
        raw,
        kept_skel,
        list(regions),
        verdicts,
        np.count_nonzero(out) / raw_count,
        (region_px + blob_px) / raw_count,
        prob,
        graph,
    )


def _nearest_on(skel: np.ndarray, flag: np.ndarray, mask: np.ndarray, margin: int) -> np.ndarray:
    """The mask pixels whose nearest skeleton pixel is flagged, looked for within `margin` px of
    the flagged pixels (a mask pixel is seldom farther than a wire's width from the skeleton)."""
    h, w = skel.shape
    x, y, bw, bh = cv2.boundingRect(flag.view(np.uint8))
    x0, y0, x1, y1 = max(x - margin, 0), max(y - margin, 0), min(x + bw + margin, w), min(y + bh + margin, h)
    out = np.zeros((h, w), bool)
    out[y0:y1, x0:x1] = nearest_values(skel[y0:y1, x0:x1], flag[y0:y1, x0:x1], mask[y0:y1, x0:x1])
    return out


def nearest_values(skel: np.ndarray, values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Each mask pixel's value of `values` at its nearest skeleton pixel (0 off the mask)."""
    sy, sx = np.nonzero(skel)
    lut = np.zeros(len(sy) + 1, values.dtype)  # labels number the skeleton's pixels in raster order, from 1
    lut[1:] = values[sy, sx]
    _, nearest = cv2.distanceTransformWithLabels(
        np.ascontiguousarray(~skel).view(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
    )
    return np.where(mask, lut[nearest], lut.dtype.type(0))


def trace_maps(wm: WireMask) -> tuple[np.ndarray, np.ndarray]:
    """For the recording: the tube contrast and P(wire) of each raw-mask pixel's nearest branch
    (float32 HxW, 0 off the mask)."""
    if wm.graph is None or not wm.branches:
        z = np.zeros(wm.raw.shape, np.float32)
        return z, (wm.probability if wm.probability is not None else z)
    tube = np.zeros(wm.raw.shape, np.float32)
    for b, v in zip(wm.graph.branches, wm.branches):
        tube[b.path[:, 1], b.path[:, 0]] = v.tube_contrast
    skel = wm.graph.skeleton
    return nearest_values(skel, tube, wm.raw), nearest_values(skel, wm.probability, wm.raw)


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


def segment_quantiles(values: np.ndarray, seg: np.ndarray, n_seg: int, qs) -> list[np.ndarray]:
    """Per segment (`seg`: each value's segment, 0..n_seg-1, none empty), the q-quantiles of the
    values for each q of `qs`, by np.percentile's linear rule (q = 0.5: np.median): one sort for
    all segments rather than a call per segment."""
    v = values[np.lexsort((values, seg))]
    count = np.bincount(seg, minlength=n_seg)
    first = np.cumsum(count) - count
    out = []
    for q in qs:
        pos = first + q * (count - 1)
        lo = np.floor(pos).astype(np.int64)
        hi = np.minimum(lo + 1, first + count - 1)
        out.append(v[lo] + (pos - lo) * (v[hi] - v[lo]))
    return out


def _judge(graph, dist, gray, params, scale, net=None):
    """Verdicts of every branch (measured over all their pixels at once), and the pixel count
    dropped as blobs. With `net` (P(wire) of the wire network), a branch the network sees as wire
    (its median, within a working pixel of the branch, at least `strands_net_keep`) is kept
    whatever its shape says: a thin wire whose mask holds its shadow too looks flat."""
    branches = graph.branches
    if not branches:
        return [], 0
    nb = len(branches)
    lengths = np.fromiter((len(b.path) for b in branches), np.int64, nb)
    pts = np.concatenate([b.path for b in branches]).astype(np.int64)
    owner = np.repeat(np.arange(nb), lengths)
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
    # the luminance across the branch, all samples in one call, at signed distances along the
    # normal: the axis, 0.6 radius to either side, just inside (r - 1) and outside (r + 2) each
    # boundary, and 7 samples over the inner 3/4
    off = 0.6 * np.maximum(r, 1.0)
    rin, rout = np.maximum(r - 1.0, 0.0), r + 2.0
    t = np.stack([0 * r, off, -off, rin, -rin, rout, -rout] + [f * r for f in np.linspace(-0.75, 0.75, 7)])
    x, y = pts[:, 0].astype(np.float32), pts[:, 1].astype(np.float32)
    at = _sample(gray, x + t * nx, y + t * ny).reshape(t.shape)
    centre, side_p, side_n, in_p, in_n, out_p, out_n = at[:7]
    contrast = centre - 0.5 * (side_p + side_n)
    # paired edges: inside minus outside just across each boundary, the same sign on both
    # sides for a band (brighter or darker than what lies around it)
    e_pos, e_neg = in_p - out_p, in_n - out_n
    paired = np.where(np.sign(e_pos) == np.sign(e_neg), np.minimum(np.abs(e_pos), np.abs(e_neg)), 0.0)
    # the ridge across the band: the brightest inner sample against the rims (the mask edges):
    # finds the tube's axis also where the mask holds the tube and its shadow, and the
    # skeleton runs between them
    inner = at[7:].max(axis=0)
    ridge_mean = inner - 0.5 * (in_p + in_n)
    ridge_max = inner - np.maximum(in_p, in_n)
    depth = np.abs(centre - 0.5 * (out_p + out_n))
    # the ends of a branch run into junctions or round tube ends: judge its middle
    (r_all,) = segment_quantiles(r, owner, nb, [0.5])
    trim = np.where(lengths > 8, np.minimum(lengths // 4, np.ceil(r_all).astype(np.int64)), 0)
    pos = idx - start[owner]
    mid = (pos >= trim[owner]) & (pos < (lengths - trim)[owner])
    om = owner[mid]
    tc, dep, rmed, ridge_m, ridge_x, pair_m = (
        segment_quantiles(v[mid], om, nb, [0.5])[0] for v in (contrast, depth, r, ridge_mean, ridge_max, paired)
    )
    q1, q3 = segment_quantiles(r[mid], om, nb, [0.25, 0.75])
    n_mid = np.bincount(om, minlength=nb)
    q1, q3 = np.where(n_mid >= 4, q1, rmed), np.where(n_mid >= 4, q3, rmed)
    c = centre[mid].astype(np.float64)
    c_mean = np.bincount(om, c, nb) / n_mid
    c_std = np.sqrt(np.maximum(np.bincount(om, c * c, nb) / n_mid - c_mean * c_mean, 0.0))
    starts = np.fromiter((b.start for b in branches), np.int64, nb)
    ends = np.fromiter((b.end for b in branches), np.int64, nb)
    free = (starts < 0).astype(np.int64) + (ends < 0)
    width = 2.0 * rmed
    dep4 = np.maximum(dep, 4.0)
    feats = {
        "ridge_mean": ridge_m,
        "ridge_max": ridge_x,
        "tube_contrast": tc,
        "shading_ratio": tc / dep4,
        "depth": dep,
        "paired_edges": pair_m / dep4,
        "width_spread": (q3 - q1) / np.maximum(rmed, 1.0),
        "elongation": lengths / np.maximum(width, 1.0),
        "length": lengths / scale,
        "centre_std": c_std / dep4,
        "free_ends": free,
    }
    p, weakest = wire_probabilities(feats)
    rescued = np.zeros(nb, bool)
    if net is not None:
        feats["wire_network"] = segment_quantiles(_grown(net)[pts[:, 1], pts[:, 0]], owner, nb, [0.5])[0]
        rescued = feats["wire_network"] >= params.strands_net_keep
        p = np.where(rescued, np.maximum(p, feats["wire_network"]), p)
    min_p = params.strands_min_wire_probability
    verdicts = []
    blob_px = 0
    names = list(feats)
    rows = np.round(np.stack([np.asarray(feats[k], np.float64) for k in names], axis=1), 4).tolist()
    for bi, b in enumerate(branches):
        f = dict(zip(names, rows[bi]))
        pb = float(p[bi])
        if pb >= min_p or rescued[bi]:
            why = ""
        elif free[bi] == 2 and f["elongation"] < 2.0:
            why = f"short and wide: a blob ({f['elongation']:.1f} widths long); P(wire) {pb:.2f}"
            blob_px += int(np.pi * rmed[bi] ** 2 + lengths[bi] * width[bi])
        else:
            why = f"{weakest[bi]}; P(wire) {pb:.2f}"
        verdicts.append(
            BranchVerdict(
                b.path,
                not why,
                why,
                round(float(tc[bi]), 2),
                round(float(width[bi]), 2),
                round(f["width_spread"], 3),
                float(lengths[bi]),
                f,
                round(pb, 4),
            )
        )
    verdicts = _keep_bridges(branches, verdicts, params)
    return verdicts, blob_px


def _grown(prob: np.ndarray) -> np.ndarray:
    """P(wire) at its largest within one working pixel of the network (`net.working_pixel`): the
    skeleton of a mask that holds a shadow runs beside the wire's axis."""
    r = working_pixel(prob.shape)
    return cv2.dilate(prob, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))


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
