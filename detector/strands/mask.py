"""The `strands` method, step 1: which pixels belong to a wire.

Without colour hints the background is taken to be plain or finely textured, varying only
slowly (the mBEST photographs: tubes on black; a floor, a table): it is estimated by a wide
median filter, a pixel's *foreground score* is its colour difference to that estimate, and
Otsu's threshold on the score splits wire from background; where that mask does not look like
wires (a busy floor), the wire network's (`strands.net`) replaces it. With `--color` the colour filter of
Section III (`detector.common.color.color_mask`) keeps the wires of interest among those pixels; an
external mask wins over both.
The clean-up closes thin dark lines (a tube's rim drawn across the tube below it), opens away
parts narrower than a wire (grout lines, wood grain), fills small holes (highlights, a rope's
grooves) and drops specks.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from detector.common.color import color_mask, lab_table
from detector.common.contour import enclosed_pixels
from detector.common.otsu import histogram, otsu_threshold_from_histogram, separability
from detector.common.preprocess import external_mask
from detector.strands.net import wire_probability, working_pixel, working_scale
from detector.workspace import DEFAULT

# Where Otsu's split is poor (under `strands_otsu_separability`) the network's mask replaces Otsu's
# whatever its size (a checkerboard print breaking thin wires into dashes: photo development F1
# 91.9 -> 92.3%, held-out synthetic 94.8 -> 95.0%, issue 16 round 10). Otherwise it may replace
# Otsu's, for disagreeing with it, only where Otsu's mask covers more than this share of the image:
# on a busy floor it passes whole regions (10-50% of the photo-background images), while wires on a
# plain floor cover less (the mBEST photographs: about 6%): there Otsu's mask is exact, and wires
# the network does not know (a flat-coloured stroke: P(wire) near 0) keep it. Below it the network
# is asked only where Otsu's split is not clean (`CLEAN_SPLIT`), and only to add the wires Otsu's
# mask misses (low contrast to the floor); the mBEST photographs split cleanly, and where their
# Otsu mask is small the network costs nothing
BUSY_COVERAGE = 0.08
# Otsu's threshold splitting the score at least this cleanly (`otsu.separability`) is wires on a
# plain floor, whatever the network says: where the network disagreed (agreement under
# `strands_net_agreement`), the synthetic scenes' floors split at most 0.90 (212 images with Otsu's
# mask over 8%: issue 16, round 8), the mBEST photographs at least 0.91, where the network is
# unsure of wide matte tubes (S3 img43: agreement 0.66, split 0.92)
CLEAN_SPLIT = 0.91
# The network's mask has holes where it sees floor: most often the gap between wires that cross
# close together (three wires' triangle), which filling would turn into a blob with no crossing;
# there only holes under this share of `strands_max_hole_px` are filled (a speck of doubt inside
# a wire). Photo development set F1 86.6% filling up to 300 px, 88.4% up to 150 (issue 16, round 9)
NET_HOLE_SHARE = 0.5
# An external mask is taken as it is, but for its holes under this share of `strands_max_hole_px`:
# instance labels leave a seam of a few unlabelled pixels where one tube hides another, which
# skeletonises into small rings at the crossing. The mBEST photographs with their own labels as
# the mask: S2 317 found / 17 false / 21 missed, S3 385 / 21 / 19 as taken, 338 / 1 / 0 and
# 404 / 0 / 0 (as with no mask) filling up to 18 or 30 px; at 9 px S3 keeps 2 false. Synthetic
# labels have no seams: photo seed 2 324 / 6 / 4 -> 324 / 5 / 4, photo seed 1 235 / 4 / 3 ->
# 234 / 4 / 4 (issue 16, round 25)
MASK_HOLE_SHARE = 0.1
# Where the network was asked and Otsu's mask is kept, Otsu's pixels darker than the background
# estimate by more than SHADOW_DARKER (OpenCV's 8-bit Lab lightness, 0-255) with its colour (a and b
# within SHADOW_CHROMA together) where P(wire) is under SHADOW_P are a wire's shadow, which Otsu's
# threshold passes (a dark difference to the floor) and which joins the wire's band to the floor
# beside it: they leave the mask. Classic development F1 93.7 -> 94.3%, held-out 92.7 -> 94.8%
# (eight false tangles fewer); photo sets and mBEST unchanged (issue 16, round 9). A deep shadow
# greys the floor's colour as it darkens it (a and b 5-16 from a wood floor's, 47-110 darker): 24,
# not 8, finds the four crossings such shadows hid on the classic development set (round 34)
SHADOW_DARKER, SHADOW_CHROMA, SHADOW_P = 8, 24, 0.1
# The mask's pixel knobs (`strands_close_px`, `strands_min_width_px`, `strands_max_hole_px`,
# `strands_min_area_px`) were set on images whose shorter side is at least this (the synthetic
# scenes, 640x480 and up; the mBEST photographs, 672x896); on smaller images they are scaled down
# with the image, areas with its square (`pixel_scale`). Unscaled, the 5 px opening erased wires
# 4 px wide: at half size, classic development F1 84.3% (93.5% scaled, 94.7% at full size), photo
# 90.5% (91.6%, 95.0%); the mBEST photographs at a third of their size kept 57 of their 278
# crossings (277 scaled) (issue 16, round 14)
PIXEL_KNOBS_AT_PX = 480


def pixel_scale(shape) -> float:
    """The factor the mask's pixel knobs are scaled by on an image of `shape` (h, w): its shorter
    side over `PIXEL_KNOBS_AT_PX`, at most 1."""
    return min(1.0, min(shape[:2]) / PIXEL_KNOBS_AT_PX)


@dataclass(frozen=True)
class StrandMask:
    mask: np.ndarray  # bool HxW: wire pixels
    score: np.ndarray | None  # uint8 HxW foreground score (None with an external mask)
    threshold: float  # Otsu's threshold on the score (nan with an external mask)
    source: str  # "net", "otsu", "color" or "mask"
    color_coverage: float | None = None  # share of the image the colour filter alone passed
    colored: np.ndarray | None = None  # bool HxW: what the colour filter alone passed (with --color)
    probability: np.ndarray | None = None  # float32 HxW: P(wire) from the network (strands_wire_mask "net")
    agreement: float | None = None  # share of Otsu's mask near the network's wires (strands_wire_mask "net")
    added: np.ndarray | None = None  # bool HxW: the network's wires joined to Otsu's mask (`missing_wires`)
    separability: float | None = None  # how cleanly Otsu's threshold splits the score (`otsu.separability`)
    shadow: np.ndarray | None = None  # bool HxW: Otsu's pixels dropped as a wire's shadow (`shadows`)


def background(image: np.ndarray) -> np.ndarray:
    """The image without its wires, in OpenCV's 8-bit Lab: a median over windows 40 % of the
    image's shorter side (far wider than a wire, so that wires stay a minority in every window,
    even at a crossing), computed at quarter resolution, converted there, and scaled back up."""
    h, w = image.shape[:2]
    f = 0.25 if min(h, w) >= 64 else 1.0
    small = quarter(image) if f < 1 else image
    k = max(3, int(min(small.shape[:2]) * 0.4) | 1)
    bg = cv2.cvtColor(cv2.medianBlur(small, min(k, 255)), cv2.COLOR_BGR2LAB)
    return cv2.resize(bg, (w, h), interpolation=cv2.INTER_LINEAR) if f < 1 else bg


def quarter(image: np.ndarray) -> np.ndarray:
    """The image at a quarter of its size (OpenCV's INTER_AREA: each pixel the mean of a 4x4 block)."""
    return cv2.resize(image, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)


def foreground_score(image: np.ndarray, lab=None, ws=DEFAULT, floor=None) -> np.ndarray:
    """uint8 colour difference to the estimated background (Lab, lightness weighted 0.7, x2).
    In C where it was built (`detector.workspace`), from each image's distinct colours converted
    once (`color.lab_table`; `lab`: the image's, if made already), else plane by plane: numpy
    is slow at sums over an axis of three. `floor`: the image's `background`, if made already."""
    bg = background(image) if floor is None else floor
    if ws.lib is not None:
        ia, la = lab if lab is not None else lab_table(image, ws)
        score = np.empty(image.shape[:2], np.float32)
        n = score.size
        ws.lib.foreground_distance_indexed(ia, la, len(la), np.zeros(0, np.uint16), bg.reshape(n, 3), n, n, score)
    else:
        score = _distance_numpy(cv2.cvtColor(image, cv2.COLOR_BGR2LAB), bg)
    out = cv2.GaussianBlur(score, (0, 0), 1.0)
    return np.clip(out, 0, 255, out=out).astype(np.uint8)


def _distance_numpy(lab: np.ndarray, lab_bg: np.ndarray) -> np.ndarray:
    """float32 2 |(0.7 dL, da, db)| of two uint8 Lab images, rounded as the C code rounds it."""
    d = [cv2.subtract(p, q, dtype=cv2.CV_32F) for p, q in zip(cv2.split(lab), cv2.split(lab_bg))]
    d[0] *= 0.7
    score = np.multiply(d[0], d[0], out=d[0])
    score += np.multiply(d[1], d[1], out=d[1])
    score += np.multiply(d[2], d[2], out=d[2])
    np.sqrt(score, out=score)
    score *= 2.0
    return score


def strand_mask(image: np.ndarray, params, mask=None, ws=DEFAULT) -> StrandMask:
    """The wire mask of `image` (BGR uint8), cleaned up."""
    if mask is not None:
        s = pixel_scale(image.shape)
        holes = int(params.strands_max_hole_px * s * s * MASK_HOLE_SHARE)
        return StrandMask(clean(external_mask(mask, image.shape), 0, 0, 0, holes), None, float("nan"), "mask")
    lab = lab_table(image, ws)  # for the score and the colour filter (None without the C code)
    floor = background(image)
    score = foreground_score(image, lab, ws, floor)
    hist = histogram(score)
    t = float(otsu_threshold_from_histogram(hist))
    split = separability(hist, int(t))
    raw, source, coverage, colored, prob = score >= t, "otsu", None, None, None
    agreement = added = shadow = None
    otsu_px = np.count_nonzero(raw)
    large = otsu_px > BUSY_COVERAGE * raw.size
    s = pixel_scale(image.shape)
    min_area_px = round(params.strands_min_area_px * s * s)
    # asked where the rule below could replace Otsu's mask (a split under `strands_otsu_separability`,
    # whatever its size) or where it could add to it (a large mask, or a split under CLEAN_SPLIT)
    poor = split < max(CLEAN_SPLIT, params.strands_otsu_separability)
    if params.strands_wire_mask == "net" and not params.colors and (large or poor):
        # Otsu's mask where it is wires (a plain floor: exact there, and the network is unsure on
        # wires unlike its training scenes, the mBEST tubes: P 0.2-0.5); the network's where
        # Otsu's threshold splits the colour difference poorly (a busy floor), or where much of
        # a large Otsu mask is far from anything the network takes for wire
        prob = wire_probability(image, ws)
        near = _near(prob >= params.strands_net_support, image.shape)
        agreement = np.count_nonzero(raw & near) / max(otsu_px, 1)
        if split < params.strands_otsu_separability or (
            large and agreement < params.strands_net_agreement and split < CLEAN_SPLIT
        ):
            raw, source = prob >= params.strands_net_threshold, "net"
        else:  # Otsu's mask, with the wires it misses that the network sees (low contrast to the floor)
            added = missing_wires(prob >= params.strands_net_threshold, raw, min_area_px)
            shadow = raw & shadows(image, prob, floor)
            raw = (raw & ~shadow) | added
    if params.colors:
        # the wires of interest: their colour, where the image stands out from its background
        # (so that a floor of the same hue does not pass); a wire's highlight, too pale for
        # the colour test, is filled in by the clean-up
        colored = color_mask(image, params.colors, params, lab, ws)
        raw, source, coverage = raw & colored, "color", np.count_nonzero(colored) / colored.size
    cleaned = clean(
        raw,
        round(params.strands_close_px * s),
        0 if source == "net" else round(params.strands_min_width_px * s),  # the network tells grain from thin wires
        min_area_px,
        int(params.strands_max_hole_px * s * s * (NET_HOLE_SHARE if source == "net" else 1.0)),
    )
    return StrandMask(cleaned, score, t, source, coverage, colored, prob, agreement, added, split, shadow)


def missing_wires(net: np.ndarray, otsu: np.ndarray, min_area_px: int) -> np.ndarray:
    """The network's wires that Otsu's mask misses, grown back within `net` (bool HxW) by three
    working pixels so that they meet the wires they cross or continue: the pieces of `net` more
    than two working pixels from `otsu` with at least `min_area_px` pixels (a wire of its own:
    issue 16, round 6, a pale rope on a woven floor), and the pieces of `net` outside `otsu`, at
    least a working pixel and one more thick, that come within a working pixel of it with a
    quarter of that (where Otsu's mask breaks a faint thin wire into dashes: round 9). The
    network's rim along one of Otsu's wires, up to a working pixel wide, is neither."""
    r = working_pixel(net.shape)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (4 * r + 1, 4 * r + 1))
    far = net.view(np.uint8) & ~cv2.dilate(otsu.view(np.uint8), k) & 1
    thick = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (r + 1, r + 1))
    outside = cv2.morphologyEx(net.view(np.uint8) & ~otsu.view(np.uint8) & 1, cv2.MORPH_OPEN, thick)
    touch = cv2.dilate(otsu.view(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    seeds = _pieces(far, min_area_px) | _pieces(outside, min_area_px // 4, touch)
    if not seeds.any():
        return np.zeros_like(otsu)
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (6 * r + 1, 6 * r + 1))
    return cv2.dilate(seeds, grow).view(bool) & net


def shadows(image: np.ndarray, probability: np.ndarray, floor=None) -> np.ndarray:
    """bool HxW: where `image` (BGR uint8) is darker than its background estimate (`floor`, Lab,
    made here if not given) in the same colour (`SHADOW_DARKER`, `SHADOW_CHROMA`) and the network's
    P(wire) is under `SHADOW_P`."""
    lab = cv2.cvtColor(image, cv2.COLOR_BGR2LAB)
    floor = background(image) if floor is None else floor
    d = [cv2.subtract(p, q, dtype=cv2.CV_16S) for p, q in zip(cv2.split(lab), cv2.split(floor))]
    chroma = np.abs(d[1]) + np.abs(d[2])
    return (d[0] < -SHADOW_DARKER) & (chroma < SHADOW_CHROMA) & (probability < SHADOW_P)


def _pieces(m: np.ndarray, min_area_px: int, touch: np.ndarray | None = None) -> np.ndarray:
    """uint8 0/1: the 8-connected pieces of `m` (uint8 0/1) with at least `min_area_px` pixels
    (and, with `touch`, a pixel where it is set)."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_area_px
    if touch is not None:
        keep &= np.bincount(lab[touch.view(bool)], minlength=n) > 0
    keep[0] = False
    return keep.view(np.uint8)[lab]


def _near(support: np.ndarray, shape) -> np.ndarray:
    """`support` grown by 3 pixels of the network's working size (`net.working_scale`)."""
    r = max(1, round(3 / working_scale(shape)))
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.dilate(support.view(np.uint8), k).view(bool)


def clean(raw: np.ndarray, close_px: int, min_width_px: int, min_area_px: int, max_hole_px: int) -> np.ndarray:
    """Close gaps narrower than 2 `close_px` + 1, open away parts narrower than `min_width_px`,
    drop components below `min_area_px` (8-connected), then fill holes (4-connected background
    not reaching the image's edge) smaller than `max_hole_px`."""
    m = raw.view(np.uint8).copy() if raw.dtype == bool else (raw > 0).astype(np.uint8)  # cleaned in place below
    if close_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1, 2 * close_px + 1))
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k)
    if min_width_px > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (min_width_px,) * 2))
    out = _clean_by_borders(m.copy(), min_area_px, max_hole_px)
    return out if out is not None else _clean_by_labels(m, min_area_px, max_hole_px)


def _clean_by_borders(m: np.ndarray, min_area_px: int, max_hole_px: int) -> np.ndarray | None:
    """`_clean_by_labels` from the traced borders alone, in place: one border-following call
    instead of two labellings of the whole image. A component's pixels and a hole's are
    counted from their borders (Pick's theorem, `contour.enclosed_pixels`); a small component is
    erased and a small hole filled by filling its border. None in the rare nestings where a
    filled border would also cover what must stay (a hole, or a wire, three levels down)."""
    contours, hierarchy = cv2.findContours(m, cv2.RETR_TREE, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return m.view(bool)
    parent = hierarchy[0][:, 3]
    n = len(contours)
    length = np.fromiter(map(len, contours), np.int64, n)
    head = (np.cumsum(length) - length).astype(np.int64)
    on_or_in, strictly_in = enclosed_pixels(np.concatenate(contours).reshape(-1, 2), head, length)
    depth = np.zeros(n, np.int64)  # even: a component's outer border; odd: a hole's border
    up = parent.copy()
    while (up >= 0).any():
        depth += up >= 0
        up = np.where(up >= 0, parent[np.maximum(up, 0)], -1)
    outer = depth % 2 == 0
    enclosed = np.where(outer, on_or_in, strictly_in)
    has_parent = parent >= 0
    # a component's pixels: what its outer border encloses less what its holes enclose
    holes_of = np.bincount(parent[has_parent & ~outer], weights=enclosed[has_parent & ~outer], minlength=n)
    erase = outer & (enclosed - holes_of.astype(np.int64) < min_area_px)
    # a hole's pixels: what its border encloses less the components kept inside it
    kept_inside = has_parent & outer & ~erase
    inside = np.bincount(parent[kept_inside], weights=enclosed[kept_inside], minlength=n).astype(np.int64)
    fill = ~outer & ~erase[np.maximum(parent, 0)] & (enclosed - inside < max_hole_px)
    # filling a border covers everything inside it: only safe with nothing two levels down
    grandparent = np.where(has_parent, parent[np.maximum(parent, 0)], -1)
    if (np.bincount(grandparent[grandparent >= 0], minlength=n)[erase | fill] > 0).any():
        return None
    for which, value in ((erase, 0), (fill, 1)):
        if which.any():
            cv2.drawContours(m, [contours[i] for i in np.flatnonzero(which)], -1, value, cv2.FILLED)
    return m.view(bool)


def _clean_by_labels(m: np.ndarray, min_area_px: int, max_hole_px: int) -> np.ndarray:
    """Drop small components and fill small holes by labelling the image: the general case."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area_px
    fg = keep[lab]
    # small holes (background enclosed by wire) are highlights, a rope's grooves or noise
    n, lab, stats, _ = cv2.connectedComponentsWithStats((~fg).view(np.uint8), connectivity=4)
    small = np.zeros(n, bool)
    small[1:] = stats[1:, cv2.CC_STAT_AREA] < max_hole_px
    border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    small[border] = False
    return fg | small[lab]
