"""The `paper` method: Parmar's pipeline, Sections III to VI, end to end, made fast.

The steps and their results are those of `paper_oracle` (every window cropped,
labelled, traced, fitted and decided on its own); this implementation gets the same tangles
with far less work, by doing each step for all windows of all eight passes at once:

1. four correlations give the eight edge maps (opposite masks are negatives, `compass`);
   Otsu's histograms count only each map's nonzero pixels, and the eight thresholds are found
   in one vectorised pass (`otsu.otsu_binaries`); without a trace, and where the C code was
   built, the maps are not even stored: histograms and binaries come from the correlations row
   by row (`otsu.thresholded_edge_maps`);
2. one border-following call per pass finds the components of its whole binary image; those
   too small to be a patch anywhere are erased (`patches.pass_components`);
3. without looking at any window on its own, a window is dropped when it cannot hold two
   components (Euler number plus holes, from summed-area tables: `patches.component_bound`),
   certainly holds more than `max_patches_per_window` patches (components lying inside it),
   or the wire filter passed nearly all of it (`filled_windows`, also a summed-area table);
4. the remaining windows' crops are traced together, one call for all (`patches.find_patches`);
5. windows with fewer than two patches that can be fitted, or more than
   `max_patches_per_window`, are dropped (and, with a trace, those passed whole by the
   filter); a patch that several overlapping windows capture whole is fitted once; all fits
   are done together (`batch_fit`);
6. all windows' decisions are made together (`batch_decide`), and merged as before.

With a trace, the same computation runs (step 3 keeps every window that can hold one patch)
and its results are reported window by window in the order `detector.trace` documents, so
tracing changes nothing. `detect(..., timings={})` adds the seconds spent per stage.
"""

from __future__ import annotations

from dataclasses import fields

import cv2
import numpy as np

from detector.common.compass import DIRECTIONS, MASKS, edge_maps
from detector.common.convert import as_bgr8
from detector.common.otsu import edge_histograms, otsu_binaries, thresholded_edge_maps
from detector.common.preprocess import prepare
from detector.common.timing import Clock
from detector.paper.batch_decide import Decisions, decide_batch
from detector.paper.batch_fit import fit_batch
from detector.paper.merge import Vote, merge
from detector.paper.patches import component_bound, count_inside, find_patches, pass_components
from detector.paper.window import starts, window_boxes
from detector.result import Result
from detector.workspace import DEFAULT

NAME = "paper"


def coverage_warnings(wire_mask, params, mask=None) -> tuple[str, ...]:
    """A warning when the wire filter (colours or a given mask) let most of the image through:
    the edge maps then trace the background, and the result is not to be trusted."""
    coverage = float(wire_mask.mean())
    if coverage > 0.5 and (params.colors or mask is not None):
        return (f"the wire filter passed {coverage:.0%} of the image",)
    return ()


def filled_windows(wire_mask, boxes: np.ndarray, params, mask=None) -> np.ndarray:
    """(windows,) bool: windows the wire filter passed more than `max_window_wire_fraction`
    of, which are not decided.

    Section III's filter is there to leave the wire of interest on a black background, so
    that the edge patches (Section V) are the wire's outline. Where the filter passes (nearly)
    a whole window, the window shows no wire against a background: its edges are whatever the
    filter let through (a floor of the wire's colour, its grain) or the inside of a wire wider
    than the window. The paper does not say; such windows are skipped. Without a filter (no
    colours, no mask) every window is "passed whole" and the rule is off."""
    if not (params.colors or mask is not None) or params.max_window_wire_fraction >= 1:
        return np.zeros(len(boxes), bool)
    passed = window_edge_counts(np.ascontiguousarray(wire_mask, np.uint8)[None], boxes)[0]
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return passed > params.max_window_wire_fraction * area


def filled_warnings(filled: np.ndarray) -> tuple[str, ...]:
    """Says how many windows `filled_windows` skipped, when it skipped any."""
    n = int(filled.sum())
    return (f"{n} of {len(filled)} windows skipped: the wire filter passed them whole",) if n else ()


def _boxes(w: int, h: int, params) -> np.ndarray:
    """window.window_boxes as an (n, 4) array, built without a Python loop over the windows."""
    xs = np.array(starts(w, params.window_width, params.window_stride), np.int64)
    ys = np.array(starts(h, params.window_height, params.window_stride), np.int64)
    x0 = np.tile(xs, len(ys))
    y0 = np.repeat(ys, len(xs))
    return np.stack([x0, y0, np.minimum(x0 + params.window_width, w), np.minimum(y0 + params.window_height, h)], axis=1)


def window_edge_counts(binaries: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(passes, windows): edge pixels of every pass inside every window box."""
    out = np.empty((len(binaries), len(boxes)), np.int64)
    x0, y0, x1, y1 = boxes.T
    for pi, b in enumerate(binaries):
        sat = cv2.integral(b, sdepth=cv2.CV_32S)
        out[pi] = sat[y1, x1] - sat[y0, x1] - sat[y1, x0] + sat[y0, x0]
    return out


def detect(image, params, trace=None, mask=None, *, timings: dict | None = None, workspace=None) -> Result:
    """Find the tangles; with `timings` (a dict), also add the seconds spent in each stage to it.
    `workspace` (`detector.Workspace`): how to compute (compiled kernels or numpy, the same results)."""
    ws = workspace or DEFAULT
    clock = Clock(timings)
    img = as_bgr8(image, params.max_megapixels)
    h, w = img.shape[:2]
    if trace is not None:
        trace("input", image=img)
    prep = prepare(img, params, mask, trace, ws=ws)
    boxes = _boxes(w, h, params)
    filled = filled_windows(prep.mask, boxes, params, mask)
    warnings = coverage_warnings(prep.mask, params, mask) + filled_warnings(filled)
    clock.lap("preprocess")
    if trace is None and ws.lib is not None:  # C: the eight maps are never stored
        maps, hists = None, edge_histograms(prep.blurred, ws)
        clock.lap("compass")
        binaries, thresholds = thresholded_edge_maps(prep.blurred, hists=hists, ws=ws)
    else:
        maps = edge_maps(prep.blurred)
        clock.lap("compass")
        binaries, thresholds = otsu_binaries(maps)
    clock.lap("otsu")
    stages = _windows(binaries, boxes, filled, params, (w, h), trace is not None, clock, ws)
    voting = np.flatnonzero(stages.valid & (stages.confidence >= params.min_confidence))
    columns = (
        stages.x,
        stages.y,
        stages.confidence,
        stages.over_angle,
        stages.under_angle,
        stages.cand_pass,
        stages.cand_window,
    )
    votes = [
        Vote(x, y, conf, over, under, DIRECTIONS[pi], wi)  # tolist: Python numbers, all at once
        for x, y, conf, over, under, pi, wi in zip(*(col[voting].tolist() for col in columns))
    ]
    tangles = merge(votes, params.merge_radius_px, params.min_passes, DIRECTIONS)
    clock.lap("merge")
    if trace is not None:
        _report(
            trace,
            stages,
            maps,
            binaries,
            thresholds,
            window_boxes(w, h, params.window_width, params.window_height, params.window_stride),
        )
        trace("tangles", tangles=tangles)
        clock.lap("trace")
    return Result(w, h, NAME, tangles, warnings)


class WindowStages:
    """What `decide_windows` found, per candidate window c (pass cand_pass[c], window
    cand_window[c]): patches, fits and, where `valid`, the decision's x, y, confidence and
    angles."""


def _windows(binaries, boxes, filled, params, image_size, want_all: bool, clock, ws) -> WindowStages:
    clean = binaries.copy() if want_all else binaries  # the trace shows the binaries as thresholded
    comps = [pass_components(b, params.min_patch_pixels, in_place=True) for b in clean]  # specks erased
    if want_all:  # every window that can hold a patch, so that the trace sees them all
        counts = window_edge_counts(clean, boxes)
        cand_pass, cand_window = np.nonzero(counts >= params.min_patch_pixels)
    else:
        # windows that can hold two patches, and not more than max_patches_per_window for
        # certain: a component that lies inside a window, off its border, is one of its patches;
        # and not passed whole by the wire filter (those are not decided, so not traced either)
        maybe = component_bound(clean, boxes, [c.holes for c in comps], ws) >= 2
        whole = count_inside(boxes, [c.big for c in comps], margin=1)
        cand_pass, cand_window = np.nonzero(maybe & (whole <= params.max_patches_per_window) & ~filled)
    check_memory(len(cand_pass), params)
    return decide_windows(
        clean, boxes, cand_pass, cand_window, params, image_size, want_all, clock, undecided=filled[cand_window], ws=ws
    )


# Measured peak memory per candidate window (traced, fitted and decided together), per pixel of
# the window: 7 to 26 bytes on mBEST photos and their shrunk copies at strides 4 to 2, 64x64
# windows; about 60 at stride 1 (21.5 GB on 640x480). Rounded up: the estimate is a bound.
_BYTES_PER_WINDOW_PIXEL = 32


def memory_estimate_mb(n_candidates: int, params) -> float:
    """The memory the windows stage needs for `n_candidates` windows of the passes: it grows
    with their number, which grows as 1 / window_stride**2."""
    return n_candidates * params.window_width * params.window_height * _BYTES_PER_WINDOW_PIXEL / 2**20


def check_memory(n_candidates: int, params) -> None:
    """ValueError naming `max_memory_mb` when the windows would need more than it, before they are traced."""
    need = memory_estimate_mb(n_candidates, params)
    if need > params.max_memory_mb:
        raise ValueError(
            f"window_stride={params.window_stride} gives {n_candidates} windows to trace, about {need:.0f} MB, "
            f"above the limit of {params.max_memory_mb} MB (max_memory_mb): raise window_stride or max_memory_mb"
        )


def decide_windows(
    binaries,
    boxes,
    cand_pass,
    cand_window,
    params,
    image_size,
    want_all: bool = False,
    clock=None,
    undecided=None,
    ws=DEFAULT,
) -> WindowStages:
    """Sections V-VI for the candidate windows: the patches of binaries[cand_pass[c]] in
    boxes[cand_window[c]], their fits and the window's decision, as `window_patches` and
    `decide.decide` give them one window at a time. With `want_all`, every kept patch is
    fitted (for the trace), not only those of windows that get decided. Candidates where
    `undecided` (bool per candidate) is set get their patches but no decision."""
    clock = clock or Clock(None)
    st = WindowStages()
    st.cand_pass, st.cand_window = cand_pass, cand_window
    found = find_patches(binaries, boxes, st.cand_pass, st.cand_window, params, areas=want_all)  # a trace shows them
    nc = len(st.cand_pass)
    kept = np.flatnonzero(found.kept)
    k_cand = found.cand[kept]
    fittable = (found.length[kept] - 1) // 2 + 1 >= max(params.min_fit_points, 2)
    st.n_patches = np.bincount(k_cand, minlength=nc)
    n_fittable = np.bincount(k_cand[fittable], minlength=nc)
    to_decide = (st.n_patches >= 2) & (st.n_patches <= params.max_patches_per_window) & (n_fittable >= 2)
    if undecided is not None:
        to_decide &= ~undecided
    clock.lap("windows+patches")
    rows = kept if want_all else kept[to_decide[k_cand]]
    # a patch that overlapping windows capture whole has the same contour in each: fit it once
    fit_of, firsts = _same_contours(found, rows, st.cand_pass[found.cand[rows]], *image_size)
    fb = fit_batch(found.points, found.start[firsts], found.length[firsts], params, ws)
    fit_of_row = np.full(len(found.cand), -1, np.int64)
    fit_of_row[rows] = fit_of
    # decisions of the windows with two to max_patches_per_window patches, two of them fitted
    dec_rows = kept[to_decide[k_cand]]
    dec_cands, ent_window = np.unique(found.cand[dec_rows], return_inverse=True)
    dec = _decide_in_chunks(
        fb, boxes[st.cand_window[dec_cands]], ent_window.astype(np.int64), fit_of_row[dec_rows], params, image_size, ws
    )
    clock.lap("fit+decide")
    st.valid = np.zeros(nc, bool)
    st.valid[dec_cands] = dec.valid
    for name in ("x", "y", "confidence", "over_angle", "under_angle"):
        col = np.zeros(nc)
        col[dec_cands] = getattr(dec, name)
        setattr(st, name, col)
    st.found, st.fits, st.fit_of_row, st.kept_rows = found, fb, fit_of_row, kept
    st.dec, st.dec_cands, st.dec_rows, st.ent_window = dec, dec_cands, dec_rows, ent_window
    return st


_DECIDE_CHUNK = 512  # windows decided together: bounds the memory of the sampled curves


def _decide_in_chunks(fb, boxes, ent_window, ent_patch, params, image_size, ws):
    """decide_batch over groups of windows (each window's decision is its own), joined."""
    if len(boxes) <= _DECIDE_CHUNK:
        return decide_batch(fb, boxes, ent_window, ent_patch, params, image_size, ws)
    parts = []
    for a in range(0, len(boxes), _DECIDE_CHUNK):
        b = min(a + _DECIDE_CHUNK, len(boxes))
        lo, hi = np.searchsorted(ent_window, [a, b])
        parts.append(decide_batch(fb, boxes[a:b], ent_window[lo:hi] - a, ent_patch[lo:hi], params, image_size, ws))
    return Decisions(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Decisions)))


def _same_contours(found, rows: np.ndarray, pass_of: np.ndarray, width: int, height: int):
    """Group patch rows that are the same patch: (group of each row, first row of each group).

    A patch off its window's border is a whole component of its pass's image (were it cut,
    it would touch the border), so two such rows of one pass with the same first pixel are the
    same component, with the same contour. Patches on the border are each their own group."""
    head = found.points[found.start[rows]].astype(np.int64)
    key = (pass_of * height + head[:, 1]) * width + head[:, 0]
    key = np.where(found.whole[rows], key, -1 - np.arange(len(rows)))  # border patches: unique keys
    _, first, group = np.unique(key, return_index=True, return_inverse=True)
    return group.astype(np.int64), rows[first]


def _report(trace, st: WindowStages, maps, binaries, thresholds, box_list) -> None:
    """Send the trace events of the eight passes, window by window, as `detector.trace` lists them."""
    n_windows = len(box_list)
    cand_index = np.full((len(DIRECTIONS), n_windows), -1, np.int64)
    cand_index[st.cand_pass, st.cand_window] = np.arange(len(st.cand_pass))
    found, fb = st.found, st.fits
    rows_of = {}
    for r in st.kept_rows.tolist():
        rows_of.setdefault(int(found.cand[r]), []).append(r)
    dec_of = {int(c): k for k, c in enumerate(st.dec_cands)}
    for pi, direction in enumerate(DIRECTIONS):
        trace("pass_begin", pass_index=pi, direction=direction, mask=MASKS[direction])
        trace(
            "edges",
            pass_index=pi,
            direction=direction,
            edge_map=maps[direction],
            threshold=float(thresholds[pi]),
            binary=binaries[pi].view(bool),
        )
        for wi, box in enumerate(box_list):
            c = int(cand_index[pi, wi])
            rows = rows_of.get(c, []) if c >= 0 else []
            trace("window", pass_index=pi, direction=direction, window_index=wi, box=box, n_patches=len(rows))
            if not rows:
                continue
            patches = [fb.patch(int(st.fit_of_row[r]), int(found.area[r]), found.contour(r).copy()) for r in rows]
            trace("patches", pass_index=pi, window_index=wi, patches=patches)
            if st.valid[c]:
                k = dec_of[c]
                entries = np.flatnonzero(st.ent_window == k)
                trace("crossing", pass_index=pi, window_index=wi, decision=st.dec.decision(k, entries))
