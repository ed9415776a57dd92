"""The `strands` method: crossings from the wires' skeleton, over/under from combined cues.

1. wire mask (`strands.mask`): Otsu on the colour difference to the background (estimated by
   a wide median), narrowed to the colours of `--color` when given, or an external mask;
2. skeleton and its graph (`strands.skeleton`): thinning, junction clusters, branches, spurs
   pruned, and the gaps a top tube's dark rim cuts into the tube below bridged; without a
   given mask, that skeleton's branches are first judged as wires (`strands.wires`: regions
   wider than a wire dropped before thinning, each branch's P(wire)), and what is no wire
   leaves the mask and the skeleton, which is then pruned afresh;
3. crossing candidates (`strands.junctions`): 4-way junctions and pairs of 3-way junctions
   joined by a short bridge, their four arms paired into two strands by direction continuity;
   at the other 3-way junctions, crossings in a band two wires share (`strands.bands`) and
   crossings whose wire below is lost on one side (`strands.tees`);
4. cues (`strands.cues`): colour, core shading, axis profile, T-junction edges, shadow and
   Parmar's nearest-patch rule, each a signed score;
5. a logistic combination (`strands.combine`) gives P(A on top); the tangle reports the more
   likely strand on top with that probability as its confidence;
6. every strand traced through its crossings (`strands.tracing`), its knot diagram and a plan
   (`strands.knots`).

An image whose shorter side is under `WORKING_MIN_PX` goes through these steps enlarged to it
(`working_size`); what it finds is mapped back to the image's pixels (`to_image_px`).

Trace events (see `detector.trace`): input, strand_mask, wires, skeleton, junctions, cues (one per
candidate), strands (`strands.tracing`, `strands.knots`), tangles. `detect(..., timings={})` adds
the seconds spent per stage (STAGES).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from detector.common.convert import as_bgr8
from detector.common.preprocess import external_mask
from detector.common.small_arrays import median
from detector.common.timing import Clock
from detector.result import Result, Tangle
from detector.strands.bands import shared_bands
from detector.strands.combine import cue_weights, features, probability
from detector.strands.crossing import crossing_confidence, crossing_features, scene
from detector.strands.cues import Images, all_cues, frame, parmar_binaries, parmar_box
from detector.strands.junctions import candidates
from detector.strands.mask import strand_mask
from detector.strands.pixels import lazy_lab
from detector.strands.skeleton import bridge_gaps, build_graph, distance_to_background, prune_spurs, thin
from detector.strands.tees import beside_rejected, tees
from detector.strands.tracing import knot_diagram, label_tangles, printed_lines, trace_strands
from detector.strands.wires import drop_wide_regions, trace_maps, wire_mask, wire_warnings
from detector.workspace import DEFAULT

# Two tangles closer than this many tube widths are one crossing found twice (`one_per_crossing`)
ONE_CROSSING_WIDTHS = 0.5
# Images whose shorter side is under this many px get a warning. Every third mBEST photograph
# (278 crossings), shrunk and enlarged again (`WORKING_MIN_PX`): at 100x134 px 278 found, the
# strand on top the full size's on 272; at 80x107 278 / 254; at 67x90 277 / 224 (issue 16, round 15)
SMALL_IMAGE_PX = 100
# The method finds the tangles of an image whose shorter side is under this many px in the image
# enlarged to it (bicubic, `working_size`), and maps them back: a skeleton and the cues' samples
# need a wire several px wide. Every third mBEST photograph shrunk to a third and a quarter of its
# size: the strand on top the full size's on 246 and 200 of 278 crossings as they were, 278 and 278
# enlarged; the development sets at half size (320x240): classic F1 93.5 -> 95.3%, photo 91.6 ->
# 94.3% (95.0% at full size). 480 px is also where the mask's pixel knobs are set (`mask.pixel_scale`)
WORKING_MIN_PX = 480
# at most: mBEST photographs at 67x90 px, enlarged 7.1 times, kept the strand on top on 224 of 278
WORKING_MAX_FACTOR, WORKING_MAX_MEGAPIXELS, WORKING_MAX_SIDE_PX = 8.0, 4.0, 8192

NAME = "strands"
STAGES = ("mask", "skeleton", "wires", "junctions", "edge maps", "cues", "tracing")


@dataclass
class WireGraph:
    """What `wire_graph` found: the wire mask's stage, the skeleton graph, the crossing candidates,
    each pixel's distance to background, the median tube width, P(wire) on the skeleton (None
    with an external mask), the warnings so far, the shared bands and T-junctions judged and the
    junctions not taken as candidates (`strands.junctions.candidates`)."""

    strand_mask: object
    graph: object
    candidates: list
    radius_map: np.ndarray
    width: float
    prob_map: np.ndarray | None
    warnings: list
    bands: list = ()  # `strands.bands.SharedBand`: the 3-way junctions whose widest arm holds two wires
    tees: list = ()  # `strands.tees.Tee`: the 3-way junctions where the wire below is lost on one side
    rejected: list = ()  # dicts x, y, why

    @property
    def probability(self) -> np.ndarray | None:
        """P(wire) as the tracing reads it: `prob_map`, else the mask stage's (None with an
        external mask)."""
        return self.prob_map if self.prob_map is not None else self.strand_mask.probability


def detect(image, params, trace=None, mask=None, *, timings: dict | None = None, workspace=None) -> Result:
    """Find the tangles; with `timings` (a dict), also add the seconds spent in each stage to it.
    `workspace` (`detector.Workspace`): how to compute (compiled kernels or numpy, kept buffers).
    An image whose shorter side is under `WORKING_MIN_PX` is found at `working_size` and its
    tangles, strands and plan mapped back to the image's own pixels."""
    ws = workspace or DEFAULT
    clock = Clock(timings)
    img = as_bgr8(image, params.max_megapixels)
    h, w = img.shape[:2]
    if trace is not None:
        trace("input", image=img)
    warnings = []
    if mask is None and min(h, w) < SMALL_IMAGE_PX:
        warnings.append(
            f"the image is only {w}x{h} px: at this size thin wires are lost and the strand on top is often"
            " wrong; give a larger image"
        )
    size = working_size(img.shape)
    if size == (w, h):
        r = _detect(img, params, trace, mask, clock, ws)
        return replace(r, warnings=tuple(warnings) + r.warnings)
    if mask is not None:  # checked against the image the caller gave
        mask = enlarge_mask(external_mask(mask, img.shape), size)
    img = cv2.resize(img, size, interpolation=cv2.INTER_CUBIC)
    params = _at_working_size(params, 0.5 * (size[0] / w + size[1] / h))
    clock.lap("mask")
    held = None
    if trace is not None:
        trace("working_size", width=size[0], height=size[1])
        held = _Held(trace)
    r = _detect(img, params, held, mask, clock, ws)
    out = to_image_px(r, w, h, warnings)
    if trace is not None:
        gaps = held.strands.get("gaps", ())
        sx, sy = w / size[0], h / size[1]
        gaps = [(*scaled_px(x0, y0, sx, sy), *scaled_px(x1, y1, sx, sy)) for x0, y0, x1, y1 in gaps]
        dropped = strands_to_px(held.strands.get("dropped", ()), sx, sy)
        lines = [{**d, **dict(zip("xy", scaled_px(d["x"], d["y"], sx, sy)))} for d in held.strands.get("lines", ())]
        kw = dict(gaps=gaps, dropped=dropped, lines=lines)
        trace("strands", strands=out.strands, groups=out.groups, tangles=out.tangles, **kw)
        trace("tangles", tangles=out.tangles)
    return out


def working_size(shape) -> tuple[int, int]:
    """(width, height) the method finds the tangles at in an image of `shape` (h, w, ...): its own,
    or enlarged to a shorter side of `WORKING_MIN_PX`, but no more than `WORKING_MAX_FACTOR` times
    (a 3x3 image took a second at 480x480), to `WORKING_MAX_MEGAPIXELS` and `WORKING_MAX_SIDE_PX`
    (a long strip: 30x6000 px would have been 96000x480)."""
    h, w = shape[:2]
    f = min(
        WORKING_MIN_PX / min(h, w),
        WORKING_MAX_FACTOR,
        math.sqrt(WORKING_MAX_MEGAPIXELS * 1e6 / (h * w)),
        WORKING_MAX_SIDE_PX / max(h, w),
    )
    return (w, h) if f <= 1 else (round(w * f), round(h * f))


def working_px(x, y, shape) -> tuple[float, float]:
    """A point (x, y) of an image of `shape` (h, w, ...) in the pixels of its `working_size`, where
    the trace's events are (the inverse of `to_image_px`'s mapping; as it is at the image's own size)."""
    (ww, wh), (h, w) = working_size(shape), shape[:2]
    return scaled_px(x, y, ww / w, wh / h)


def enlarge_mask(mask: np.ndarray, size) -> np.ndarray:
    """A bool mask enlarged to `size` (w, h) with its staircase smoothed away: interpolated, blurred
    by one of its own pixels, and thresholded at half. Every sixth mBEST photograph shrunk to half
    its size with its label as the mask (136 crossings found at full size): found again 121,
    the strand on top the same on 119, enlarged without the blur (its skeleton's spurs and
    kinks); 135 and 132 with it; 132 and 129 not enlarged. At a quarter: 135 / 131 against
    134 / 115 (issue 16, round 15)."""
    big = cv2.resize(mask.view(np.uint8) * np.uint8(255), size, interpolation=cv2.INTER_LINEAR)
    cv2.GaussianBlur(big, (0, 0), size[0] / mask.shape[1], dst=big)
    return big > 127


def _at_working_size(params, f: float):
    """`params` for the image enlarged `f` times: the widest wire (`strands_max_wire_width_px`, never
    below its 640x480 value) is as wide in the caller's pixels as it would be without enlarging
    (a 16 px tube on a 200x160 image is still a wire), the other knobs in px are the mask's, set
    for this size (`mask.pixel_scale`)."""
    hi = type(params).__dataclass_fields__["strands_max_wire_width_px"].metadata["hi"]
    return params.with_updates(strands_max_wire_width_px=min(hi, params.strands_max_wire_width_px * f))


class _Held:
    """The trace of a run at the working size: passes its events on, but keeps `strands` (mapped
    back to the image's pixels by `detect` before they are sent) and drops `input` and `tangles`."""

    def __init__(self, trace):
        self.trace, self.strands = trace, {}

    def __call__(self, event, **data):
        if event == "strands":
            self.strands = data
        elif event not in ("input", "tangles"):
            self.trace(event, **data)


def scaled_px(x, y, sx, sy) -> tuple[float, float]:
    """A point (x, y) of an image in the pixels of that image scaled `sx`, `sy` times (both in
    pixel-centre coordinates: the scaled image's pixel edges are the image's times `sx`, `sy`).
    From the working size to the image's own pixels: `sx`, `sy` under 1."""
    return (x + 0.5) * sx - 0.5, (y + 0.5) * sy - 0.5


def strands_to_px(strands, sx: float, sy: float) -> tuple:
    """Traced strands in the pixels of the image scaled `sx`, `sy` times: points, lengths and
    crossings' arc lengths."""
    k = 0.5 * (sx + sy)  # lengths (the two differ by the rounding of the working size only)
    return tuple(
        replace(
            s,
            points=np.stack(scaled_px(s.points[:, 0], s.points[:, 1], sx, sy), axis=1),
            length_px=s.length_px * k,
            crossings=tuple((t, o, a * k) for t, o, a in s.crossings),
        )
        for s in strands
    )


def to_image_px(r: Result, w: int, h: int, warnings=()) -> Result:
    """`r`, found at the working size, in the pixels of the caller's `w` x `h` image: the tangles'
    positions, the strands' points, lengths and crossings, the plan's ends and pulls."""
    sx, sy = w / r.width, h / r.height
    k = 0.5 * (sx + sy)  # lengths (the two differ by the rounding of the working size only)
    tangles = tuple(replace(t, **dict(zip("xy", scaled_px(t.x, t.y, sx, sy)))) for t in r.tangles)
    strands = strands_to_px(r.strands, sx, sy)
    groups = tuple(
        replace(
            g,
            plan=tuple(
                replace(m, at=scaled_px(*m.at, sx, sy), to=scaled_px(*m.to, sx, sy), pull_px=m.pull_px * k)
                for m in g.plan
            ),
        )
        for g in r.groups
    )
    return replace(
        r, width=w, height=h, tangles=tangles, warnings=tuple(warnings) + r.warnings, strands=strands, groups=groups
    )


def _detect(img, params, trace, mask, clock, ws) -> Result:
    """`detect` on a BGR uint8 image at the size it is found at."""
    h, w = img.shape[:2]
    g = wire_graph(img, params, mask, ws, trace, clock)
    sm, graph, cands, width, prob_map, warnings = g.strand_mask, g.graph, g.candidates, g.width, g.prob_map, g.warnings
    tangles, kept, cue_events = [], [], []  # kept: (candidate, strand on top) of each tangle
    if cands:
        frames = [frame(c) for c in cands]
        binaries = None
        if params.strands_parmar_weight > 0:  # the Parmar cue's edge maps, made in its windows only
            boxes = [parmar_box(f, params, w, h) for f in frames]
            binaries = parmar_binaries(img, params, mask, boxes, sm.colored, ws)
        images = Images(img, binaries, ws)
        sc = scene(sm, images, cands, width)
        clock.lap("edge maps")
        weights = cue_weights(params)
        for i, (cand, cues) in enumerate(zip(cands, all_cues(images, cands, params, frames))):
            scores = {k: c.score for k, c in cues.items()}
            p_a = probability(scores, weights)
            over = 0 if p_a >= 0.5 else 1
            xf = crossing_features(cand, prob_map, width, p_a, scores, sc)
            pc = crossing_confidence(xf)
            if trace is not None:  # emitted once the tangles are ordered, with the tangle each became
                cue_events.append(
                    dict(
                        index=i,
                        candidate=cand,
                        cues=cues,
                        features=features(scores),
                        weights=weights,
                        probability=p_a,
                        over=over,
                        crossing_features=xf,
                        crossing_confidence=pc,
                        kept=pc >= params.min_crossing_confidence,
                    )
                )
            if pc < params.min_crossing_confidence:
                continue
            angles = [cand.strands[k].angle_deg(cand.u[k]) for k in (0, 1)]
            tangles.append(_tangle(cand.x, cand.y, max(p_a, 1.0 - p_a), angles[over], angles[1 - over], pc))
            kept.append((i, over))
    # crossings at a 3-way junction, no cues: inside a band two wires share (`strands.bands`), or
    # where the wire below is lost on one side (`strands.tees`); traced with slot 0 the wire that
    # runs on through the junction, slot 1 the one that ends there (`strands.tracing.links`)
    threes = {("band", n): b for n, b in enumerate(g.bands) if b.kept}
    kept_at = [(cands[i].x, cands[i].y) for i, _ in kept] + [(b.x, b.y) for b in threes.values()]
    found = beside_rejected(g.tees, kept_at + [(t.x, t.y) for t in g.tees if t.kept], width, params)
    threes.update({("tee", n): t for n, t in enumerate(found) if t.kept})
    if trace is not None:
        trace(
            "junctions",
            clusters=graph.cluster_centres,
            degrees=[graph.degree(c) for c in range(len(graph.cluster_centres))],
            candidates=cands,
            rejected=g.rejected,
            bands=g.bands,
            tees=found,
        )
    for key, t in threes.items():  # kept: at least min_crossing_confidence already
        tangles.append(_tangle(t.x, t.y, t.confidence, t.over_angle_deg, t.under_angle_deg, t.crossing_confidence))
        kept.append((key, 0 if t.through_on_top else 1))
    one = one_per_crossing(tangles, ONE_CROSSING_WIDTHS * width)
    tangles, kept = [tangles[j] for j in one], [kept[j] for j in one]
    clock.lap("cues")
    tangles, overs, tracing, lines = _traced(g, tangles, kept, threes, params)
    off = {d["key"] for d in lines}
    for e in cue_events:
        trace("cues", **e, tangle=overs.get(e["index"], (None,))[0], line=e["index"] in off)
    tangles, strands, groups = knot_diagram(tracing, tangles, trace, [{k: d[k] for k in LINE_KEYS} for d in lines])
    clock.lap("tracing")
    if trace is not None:
        trace("tangles", tangles=tangles)
    return Result(w, h, NAME, tangles, tuple(warnings), strands=strands, groups=groups)


LINE_KEYS = ("x", "y", "wire_confidence", "width_ratio")  # of a tangle not reported for a printed line


def _traced(g: WireGraph, tangles: list, kept: list, threes: dict, params):
    """The tangles ordered by position, the strands traced through them and named on them
    (`strands.tracing`); a tangle on a printed line (`tracing.printed_lines`) is taken out and the
    strands traced again without it. Returns (tangles, overs, tracing, lines): `overs`, candidate
    (or the key of `threes`) -> (tangle, strand on top); `lines`, a dict per tangle taken out: its
    x, y, key, and the line's wire_confidence and width_ratio (`LINE_KEYS`)."""
    lines = []
    while True:
        order = sorted(range(len(tangles)), key=lambda j: (tangles[j].y, tangles[j].x))
        tangles, kept = [tangles[j] for j in order], [kept[j] for j in order]
        overs = {key: (k, over) for k, (key, over) in enumerate(kept)}
        tracing = trace_strands(g.graph, g.candidates, overs, g.radius_map, g.width, params, threes, g.probability)
        named = label_tangles(tuple(tangles), tracing, overs)
        ids = printed_lines(tracing.strands, params)
        thin = {s.id: s for s in tracing.strands if s.id in ids}
        off = [k for k, t in enumerate(named) if t.over_strand in thin or t.under_strand in thin]
        if not off:
            return named, overs, tracing, lines
        for k in off:
            t = named[k]
            line = thin[t.over_strand if t.over_strand in thin else t.under_strand]
            lines.append(
                dict(
                    x=t.x,
                    y=t.y,
                    key=kept[k][0],
                    wire_confidence=line.wire_confidence,
                    width_ratio=line.features["width_ratio"],
                )
            )
        tangles = [t for k, t in enumerate(tangles) if k not in off]
        kept = [c for k, c in enumerate(kept) if k not in off]


def one_per_crossing(tangles, min_px: float) -> list[int]:
    """The indices (ascending) of `tangles` to keep: of two closer than `min_px`, one crossing
    found twice (two junction clusters of it, each a candidate, or a candidate and a shared band),
    the one with the higher crossing_confidence."""
    keep = []
    kept = np.empty((len(tangles), 2))  # the kept tangles' positions, in the order kept
    for j in sorted(range(len(tangles)), key=lambda j: -tangles[j].crossing_confidence):
        t = tangles[j]
        if not keep or np.hypot(*(kept[: len(keep)] - (t.x, t.y)).T).min() >= min_px:
            kept[len(keep)] = t.x, t.y
            keep.append(j)
    return sorted(keep)


def _tangle(x, y, confidence, over_angle_deg, under_angle_deg, crossing_confidence) -> Tangle:
    """A tangle of this method: no compass pass, window or votes of its own."""
    return Tangle(
        x, y, confidence, over_angle_deg, under_angle_deg, NAME, -1, (NAME,), 1, crossing_confidence=crossing_confidence
    )


def wire_graph(img, params, mask, ws, trace=None, clock=None) -> WireGraph:
    """Steps 1-3 on a BGR uint8 image: the wire mask (judged as wires unless `mask` is given),
    its skeleton graph with gaps bridged, and the crossing candidates. `--method paper` runs them
    too, to trace its tangles' strands (`strands.tracing.for_tangles`)."""
    clock = clock or Clock(None)
    sm = strand_mask(img, params, mask, ws)
    clock.lap("mask")
    if trace is not None:
        trace(
            "strand_mask",
            mask=sm.mask,
            score=sm.score,
            threshold=sm.threshold,
            source=sm.source,
            probability=sm.probability,
            agreement=sm.agreement,
            added=sm.added,
            separability=sm.separability,
            shadow=sm.shadow,
        )
    warnings = []
    if sm.color_coverage is not None and sm.color_coverage > 0.5:
        # the floor has the wires' colour: only its contrast to the floor tells a wire, and
        # texture can pass for one
        warnings.append(f"the colour filter passed {sm.color_coverage:.0%} of the image")
    if sm.source == "net":
        warnings.append(busy_warning(sm, params))
    coverage = np.count_nonzero(sm.mask) / sm.mask.size  # = mask.mean(), without a float per pixel
    if coverage > 0.5:
        warnings.append(f"the wire mask covers {coverage:.0%} of the image: is the background plain? try --color")
    raw = wire = sm.mask
    radius_map = distance_to_background(wire)
    # an external mask is taken as it is; the network's mask is judged by the network
    judged = sm.source in ("otsu", "color") and params.strands_min_wire_probability > 0
    regions = []
    if judged:
        wire, regions = drop_wide_regions(wire, radius_map, params)
        if regions:
            radius_map = distance_to_background(wire)
    skel, graph, width, whole = _skeleton(wire, radius_map, params, ws)
    clock.lap("skeleton")
    prob_map = None
    if judged:
        # the skeleton judged branch by branch as wire; what is dropped leaves the mask and the
        # skeleton, and the rest of the skeleton is pruned afresh
        wm = wire_mask(img, raw, wire, whole, radius_map, params, regions, net=sm.probability)
        prob_map = wm.probability
        said = wire_warnings(wm, coverage, sm.source == "color")
        warnings += said
        if trace is not None:
            tube_map, p_map = trace_maps(wm)
            trace(
                "wires",
                mask=wm.mask,
                raw=wm.raw,
                tube=tube_map,
                probability=p_map,
                regions=wm.regions,
                branches=wm.branches,
                kept_fraction=wm.kept_fraction,
                blob_fraction=wm.blob_fraction,
                warnings=said,
            )
        if wm.mask is not wire:
            wire = wm.mask
            radius_map = distance_to_background(wire)
            skel, graph, width, _ = _skeleton(wire, radius_map, params, ws, thin(wm.skeleton, ws))
        clock.lap("wires")
    wire, bridges = bridge_gaps(wire, graph, radius_map, params.strands_gap_widths * width)
    if bridges:  # the skeleton of the mended mask
        radius_map = distance_to_background(wire)
        skel, graph = prune_spurs(thin(wire, ws), params.strands_spur_widths * width, ws=ws)
    if trace is not None:
        trace(
            "skeleton",
            skeleton=skel,
            junctions=graph.junction_pixels,
            endpoints=graph.endpoints(),
            width=width,
            bridges=bridges,
        )
    clock.lap("skeleton")
    if prob_map is None and sm.source == "net":  # the network's own P(wire), where the branches were not judged
        prob_map = sm.probability
    elif prob_map is not None and bridges:  # the skeleton moved: a pixel's tolerance
        prob_map = cv2.dilate(prob_map, np.ones((3, 3), np.uint8))
    lab = lazy_lab(img)  # shared by the candidates, bands and T-junctions, made where one needs it
    cands, rejected = candidates(graph, radius_map, params, lab)
    used = {c for cand in cands for c in cand.clusters}
    bands = shared_bands(img, graph, radius_map, width, used, params, sm.probability, lab=lab)
    near = [(c.x, c.y) for c in cands] + [(b.x, b.y) for b in bands if b.kept]
    prob = prob_map if prob_map is not None else sm.probability
    found = tees(lab, graph, radius_map, width, used, near, prob, sm, params)
    clock.lap("junctions")
    return WireGraph(sm, graph, cands, radius_map, width, prob_map, warnings, bands, found, rejected)


def busy_warning(sm, params) -> str:
    """The warning where the network's mask replaced Otsu's (`strands.mask`), and why."""
    if sm.agreement < params.strands_net_agreement:
        why = f"only {sm.agreement:.0%} of what stands out from it looks like wire to the wire network"
    else:  # rounded down: 0.797 is not "0.80, below 0.80"
        shown = math.floor(sm.separability * 100) / 100
        why = (
            f"Otsu's threshold splits the wires from it poorly (separability {shown:.2f}, below "
            f"{params.strands_otsu_separability:.2f})"
        )
    return f"the background is busy: {why}; the network's mask is used: check it, or give --mask or --color"


def _skeleton(wire, radius_map, params, ws, skel=None):
    """The pruned skeleton of the mask `wire` (or the given thin `skel` of it), its graph, the
    median tube width on it, and the graph before pruning (the wire stage judges its branches:
    a spur is judged too, and its pixels leave the mask when it is no wire)."""
    skel = thin(wire, ws) if skel is None else skel
    on_skel = radius_map[skel]
    width = 2.0 * float(median(on_skel)) if on_skel.size else 0.0
    whole = build_graph(skel)
    skel, graph = prune_spurs(skel, params.strands_spur_widths * width, ws=ws, graph=whole)
    return skel, graph, width, whole
