"""Section V: the edge patches a window captures, each with its traced contour.

`window_patches` does it for one window. `find_patches` does it for many windows of many
passes together, which is what the fast `paper` implementation uses: the windows' crops are
stacked into one tall image, a blank row between any two, so that one border-following call
finds the patches of every window at once, exactly as if each crop had been traced on its own
(a blank row keeps 8-connected components of neighbouring crops apart, and the border of a
component depends only on its own pixels); pixel counts follow from the borders (`_pixels`).
`component_bound` tells, also without labelling, which windows cannot hold two patches.

Patches of a window are in the order the paper's raster search meets them: by their first
pixel in raster order, which is also where their contour starts (Fig. 7, step 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from detector.common.contour import enclosed_pixels, find_contours
from detector.paper.fit import Patch, make_patch
from detector.workspace import DEFAULT

# crops traced per call: bounds the memory a cluttered image needs (its borders, as arrays)
_CHUNK_WINDOWS = 256


# 2x2 pixel quads (a b / c d) coded a + 2b + 4c + 8d; _QUAD_EULER holds 2 + n1 - n3 - 2 nd for
# each code (one set pixel, three set, a diagonal pair), the quad's share of 4x the Euler number
# of 8-connected pixels (Gray, 1971), offset by 2 so that it fits a uint8.
def _quad_euler_table() -> np.ndarray:
    table = np.zeros(256, np.uint8)
    for code in range(16):
        a, b, c, d = ((code >> k) & 1 for k in range(4))
        n = a + b + c + d
        table[code] = 2 + (n == 1) - (n == 3) - 2 * (n == 2 and a == d)
    return table


_QUAD_EULER = _quad_euler_table()


def components(binary_crop: np.ndarray, min_pixels: int):
    """8-connected components of a window's binary edges with at least `min_pixels` pixels:
    (labels, [(label, area, (x, y, w, h)), ...]) in raster order of their first pixel."""
    crop = np.ascontiguousarray(binary_crop).view(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(crop, connectivity=8)
    seen, first = np.unique(labels.ravel(), return_index=True)
    order = [int(c) for c, _ in sorted(zip(seen.tolist(), first.tolist()), key=lambda cf: cf[1]) if c]
    keep = [(c, int(stats[c, 4]), tuple(int(v) for v in stats[c, :4])) for c in order if stats[c, 4] >= min_pixels]
    return labels, keep


def window_patches(binary: np.ndarray, box, params) -> list[Patch]:
    """The patches captured in `box` of the pass's binary image, with contours in image px."""
    x0, y0, x1, y1 = box
    crop = binary[y0:y1, x0:x1]
    labels, comps = components(crop, params.min_patch_pixels)
    out = []
    for label, area, (bx, by, bw, bh) in comps:
        comp = labels[by : by + bh, bx : bx + bw] == label
        contour = find_contours(comp) + (x0 + bx, y0 + by)
        if border_fraction(contour, box) > params.max_border_fraction:
            continue
        out.append(make_patch(contour, area, params))
    return out


def border_fraction(contour: np.ndarray, box) -> float:
    """Share of the contour's points lying on the window's border.

    A patch that is mostly border is a sliver the window cut off an edge outside it: its
    mid-points follow the window's side, not the strand."""
    x0, y0, x1, y1 = box
    on = (contour[:, 0] == x0) | (contour[:, 0] == x1 - 1) | (contour[:, 1] == y0) | (contour[:, 1] == y1 - 1)
    return float(on.mean())


@dataclass
class FoundPatches:
    """The patches of many windows. Row k is one patch of window `cand[k]` (an index into the
    candidate list given to `find_patches`); rows are grouped by candidate, in raster order of
    their first pixel within it. Contour k is points[start[k]:start[k] + length[k]] (image px,
    int32, starting at the first pixel, as `contour.trace_boundary` gives it)."""

    cand: np.ndarray
    area: np.ndarray | None  # pixels; None when find_patches was not asked for them
    start: np.ndarray
    length: np.ndarray
    points: np.ndarray
    kept: np.ndarray  # False: mostly on the window's border (see border_fraction), not a patch
    whole: np.ndarray  # True: off the window's border, so a whole component of the pass's image

    def contour(self, k: int) -> np.ndarray:
        return self.points[self.start[k] : self.start[k] + self.length[k]]


def find_patches(
    binaries: np.ndarray, boxes: np.ndarray, cand_pass: np.ndarray, cand_window: np.ndarray, params, areas: bool = True
) -> FoundPatches:
    """The components of at least `min_patch_pixels` pixels of every candidate window
    (binaries[cand_pass[c]] cropped to boxes[cand_window[c]]), traced and border-tested.

    `binaries` is (passes, H, W) uint8 0/1. The boxes of a raster scan (window_boxes) all
    have one size; boxes of different sizes are traced in tiles of the largest, each crop in
    its tile's top-left corner with blank pixels beside it. Without `areas`, the patches'
    pixel counts are not made (`area` is None): only the filter needs them, and `_large`
    settles most patches by their border's length alone."""
    chunks = [(a, min(a + _CHUNK_WINDOWS, len(cand_pass))) for a in range(0, len(cand_pass), _CHUNK_WINDOWS)]
    traced = [_trace_chunk(binaries, boxes, cand_pass[a:b], cand_window[a:b]) for a, b in chunks]
    contours = [c for t in traced for c in t[0]]
    if not contours:
        z = np.zeros(0, np.int64)
        return FoundPatches(
            z, z if areas else None, z, z, np.zeros((0, 2), np.int32), np.zeros(0, bool), np.zeros(0, bool)
        )
    # the borders of all chunks in one array, made image coordinates chunk by chunk; rows
    # point into it (the borders that are no patch stay, unused: moving the others costs more)
    points = np.concatenate(contours).reshape(-1, 2)
    length = np.fromiter(map(len, contours), np.int64, len(contours))
    head = (np.cumsum(length) - length).astype(np.int64)
    parts, k = [], 0
    for (a, b), (chunk_contours, parent, tile_size) in zip(chunks, traced):
        c = slice(k, k + len(chunk_contours))
        k += len(chunk_contours)
        if len(chunk_contours):
            parts.append(
                _chunk_patches(points, head[c], length[c], parent, boxes, cand_window[a:b], tile_size, params, a, areas)
            )
    cand, area, start, lengths, kept, whole = (
        np.concatenate([p[i] for p in parts]) if areas or i != 1 else None for i in range(6)
    )
    return FoundPatches(cand, area, start, lengths, points, kept, whole)


def _trace_chunk(binaries, boxes, cand_pass, cand_window):
    """The borders of the candidates' crops, traced in one call on a mosaic of tiles (see
    find_patches): (contours, parent of each, (tile width, crop height, tile pitch, the
    candidates' (w, h) or None when all crops fill their tiles))."""
    sizes = boxes[cand_window, 2:] - boxes[cand_window, :2]  # (w, h) of each candidate's box
    bw, bh = (int(v) for v in sizes.max(axis=0))
    th = bh + 1  # tile height: the crop and at least one blank row
    n = len(cand_pass)
    tiles = np.zeros((n, th, bw), np.uint8)
    uniform = bool((sizes == (bw, bh)).all())
    if uniform:
        view = np.lib.stride_tricks.sliding_window_view(binaries, (bh, bw), axis=(1, 2))
        tiles[:, :bh] = view[cand_pass, boxes[cand_window, 1], boxes[cand_window, 0]]
    else:
        for t, (pi, (x0, y0, x1, y1)) in enumerate(zip(cand_pass.tolist(), boxes[cand_window].tolist())):
            tiles[t, : y1 - y0, : x1 - x0] = binaries[pi, y0:y1, x0:x1]
    contours, hierarchy = cv2.findContours(tiles.reshape(n * th, bw), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    # outer borders have no parent; a hole's parent is its component's outer border
    parent = hierarchy[0][:, 3] if contours else np.zeros(0, np.int32)
    return contours, parent, (bw, bh, th, None if uniform else sizes)


def _chunk_patches(points, head, length, parent, boxes, cand_window, tile_size, params, first_cand, areas):
    """The patch rows of one chunk's borders points[head[i]:][:length[i]] (mosaic coordinates,
    turned into image coordinates in place): (cand, area, start, length, kept, whole)."""
    bw, bh, th, sizes = tile_size
    base = int(head[0])
    pts = points[base : int(head[-1] + length[-1])]
    local = head - base
    if areas:
        area = _pixels(pts, local, length, parent)
        outer = np.flatnonzero((parent < 0) & (area >= params.min_patch_pixels))
    else:
        outer = np.flatnonzero(_large(pts, local, length, parent, params.min_patch_pixels))
    x, y = pts[:, 0], pts[:, 1]
    tile = y[local] // th  # of every border
    sx, sy = x[local[outer]], y[local[outer]]  # a border starts at its first raster pixel
    outer = outer[np.argsort(sy.astype(np.int64) * bw + sx, kind="stable")]  # tile, then raster order
    # border test (border_fraction) for all borders at once, in tile coordinates: the crop's border is the window's
    y -= np.repeat((tile * th).astype(np.int32), length)
    pw, ph = (bw, bh) if sizes is None else (np.repeat(sizes[tile, k], length) for k in (0, 1))
    on_border = (x == 0) | (x == pw - 1) | (y == 0) | (y == ph - 1)
    frac = (np.add.reduceat(on_border.astype(np.float64), local) / length)[outer]
    # and then in image coordinates
    corner = boxes[cand_window[tile], :2].astype(np.int32)
    x += np.repeat(corner[:, 0], length)
    y += np.repeat(corner[:, 1], length)
    return (
        (tile[outer] + first_cand).astype(np.int64),
        area[outer] if areas else None,
        head[outer],
        length[outer],
        frac <= params.max_border_fraction,
        frac == 0,
    )


def _pixels(pts, head, length, parent) -> np.ndarray:
    """Pixel count of every component from its traced borders alone (Pick's theorem).

    A border traced through pixel centres is a closed lattice walk of L steps enclosing
    twice-area A2 (shoelace); the pixels inside or on it number A2/2 + L/2 + 1, even where
    the walk runs back along a one-pixel-wide line. A hole border encloses A2/2 - L/2 + 1
    pixels that are not the component's (the hole, and whatever lies in it). So an outer
    border's count minus those of its holes is the component's pixel count, with no labelling.
    Returns one count per border; only those of outer borders are meaningful."""
    inside, within = enclosed_pixels(pts, head, length)
    hole = parent >= 0
    lost = np.bincount(parent[hole], weights=within[hole], minlength=len(head)) if hole.any() else 0
    return (inside - np.asarray(lost, np.int64)).astype(np.int64)


def _large(pts, head, length, parent, min_pixels: int) -> np.ndarray:
    """(borders,) bool: outer borders of components of at least `min_pixels` pixels, as
    `_pixels` tells, but counting only where the border's length leaves a doubt.

    A border passes through a pixel once per gap between the foreground runs of its 8
    neighbours, so at most 4 times: a component whose outer border has 4 * min_pixels points
    or more has at least min_pixels pixels. Only the shorter outer borders (with their holes)
    are counted."""
    outer = parent < 0
    short = outer & (length < 4 * min_pixels)
    count = short.copy()
    count[~outer] = short[parent[~outer]]  # the holes of the borders counted
    count = np.flatnonzero(count)
    large = outer & ~short
    if not len(count):
        return large
    sub_len = length[count]
    sub_head = (np.cumsum(sub_len) - sub_len).astype(np.int64)
    src = np.repeat(head[count] - sub_head, sub_len) + np.arange(int(sub_len.sum()))
    sub_pts = np.ascontiguousarray(pts).view(np.int64)[src].view(np.int32).reshape(-1, 2)  # pairs as one int64
    where = np.full(len(length), -1, np.int64)
    where[count] = np.arange(len(count))
    sub_parent = np.where(outer[count], -1, where[parent[count]])
    large[count] = outer[count] & (_pixels(sub_pts, sub_head, sub_len, sub_parent) >= min_pixels)
    return large


@dataclass
class PassComponents:
    """The 8-connected components of one pass's whole binary image, from one border-following
    call: `binary` with the specks erased, and bounding boxes (x_lo, y_lo, x_hi, y_hi inclusive)."""

    binary: np.ndarray  # uint8 0/1: components smaller than min_patch_pixels erased (those without holes)
    big: np.ndarray  # (n, 4) components of at least min_patch_pixels pixels
    holes: np.ndarray  # (m, 4) borders of the holes of the components left


def pass_components(binary: np.ndarray, min_pixels: int, in_place: bool = False) -> PassComponents:
    """Label-free analysis of one pass (`_pixels` for the sizes, via `_large`).

    A window's patch is part of one component of the whole image, so a component smaller than
    `min_pixels` can never give one: erasing it changes no patch of any window and saves the
    work of tracing it in each. (A speck with a hole is kept: its hole may hold a large island.)
    With `in_place`, `binary` itself is erased."""
    contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    none = np.zeros((0, 4), np.int64)
    if not contours:
        return PassComponents(binary, none, none)
    parent = hierarchy[0][:, 3]
    length = np.fromiter(map(len, contours), np.int64, len(contours))
    head = (np.cumsum(length) - length).astype(np.int64)
    pts = np.concatenate(contours).reshape(-1, 2)
    large = _large(pts, head, length, parent, min_pixels)
    box = np.concatenate([np.minimum.reduceat(pts, head), np.maximum.reduceat(pts, head)], axis=1).astype(np.int64)
    outer = parent < 0
    has_hole = np.zeros(len(contours), bool)
    has_hole[parent[~outer]] = True
    erase = np.flatnonzero(outer & ~large & ~has_hole)
    if len(erase):
        binary = binary if in_place else binary.copy()
        specks = [contours[k] for k in erase]
        cv2.drawContours(binary, specks, -1, 0, thickness=cv2.FILLED)
        cv2.drawContours(binary, specks, -1, 0, thickness=1)  # a one-pixel-wide speck has no inside
    return PassComponents(binary, box[large], box[~outer])


def count_inside(boxes: np.ndarray, inner: list, margin: int = 0) -> np.ndarray:
    """(passes, windows): for every window box (all the same size, on window_boxes' grid),
    how many of pass p's boxes inner[p] ((n, 4): x_lo, y_lo, x_hi, y_hi inclusive) lie inside
    it, `margin` px off its sides. A box lies inside the windows of a rectangle of grid
    positions; the rectangles are added up with one summed-area table per pass."""
    xs = np.unique(boxes[:, 0])
    ys = np.unique(boxes[:, 1])
    bw, bh = int(boxes[0, 2] - boxes[0, 0]), int(boxes[0, 3] - boxes[0, 1])
    n_pass, nx, ny = len(inner), len(xs) + 1, len(ys) + 1
    sizes = [len(b) for b in inner]
    if not sum(sizes):
        return np.zeros((n_pass, len(boxes)), np.int64)
    b = np.concatenate([np.asarray(x, np.int64).reshape(-1, 4) for x in inner])
    p = np.repeat(np.arange(n_pass), sizes)
    # window x0 holds the box when x0 + margin <= x_lo and x_hi <= x0 + bw - 1 - margin
    c0 = np.searchsorted(xs, b[:, 2] - bw + 1 + margin, "left")
    c1 = np.searchsorted(xs, b[:, 0] - margin, "right")
    r0 = np.searchsorted(ys, b[:, 3] - bh + 1 + margin, "left")
    r1 = np.searchsorted(ys, b[:, 1] - margin, "right")
    ok = (c0 < c1) & (r0 < r1)
    p, c0, c1, r0, r1 = p[ok], c0[ok], c1[ok], r0[ok], r1[ok]
    base = p * (nx * ny)
    corners = np.concatenate([base + r0 * nx + c0, base + r0 * nx + c1, base + r1 * nx + c0, base + r1 * nx + c1])
    signs = np.repeat(np.array([1, -1, -1, 1], np.int64), len(p))
    grid = np.bincount(corners, weights=signs, minlength=n_pass * nx * ny).reshape(n_pass, ny, nx)
    grid = grid.cumsum(1).cumsum(2)
    return grid[:, np.searchsorted(ys, boxes[:, 1]), np.searchsorted(xs, boxes[:, 0])].astype(np.int64)


def _switches_before(lines: np.ndarray, at: np.ndarray) -> np.ndarray:
    """For 0/1 lines (..., n) and sorted positions `at` in [0, n): how often each line
    switches value between neighbours left of each position (pairs (i, i+1) with i+1 <= at)."""
    switch = np.zeros(lines.shape, np.uint8)
    np.not_equal(lines[..., 1:], lines[..., :-1], out=switch[..., 1:].view(bool))  # switch[j]: j-1 -> j
    starts = at if at[0] == 0 else np.concatenate([[0], at])
    seg = np.add.reduceat(switch, starts, axis=-1, dtype=np.int32)  # sums between consecutive starts
    before = np.cumsum(seg, axis=-1, dtype=np.int32) - seg  # ... up to each start, exclusive
    # switches left of position a = those at j <= a, i.e. before a plus the one at a itself
    before += switch[..., starts]
    return before[..., np.searchsorted(starts, at)]


def component_bound(binaries: np.ndarray, boxes: np.ndarray, holes: list, ws=DEFAULT) -> np.ndarray:
    """(passes, windows): at least the number of 8-connected components of every window's
    crop, without labelling any crop.

    A crop's components = its Euler number + its holes. The Euler number is a sum over the
    2x2 quads of the zero-padded crop (`_QUAD_EULER`): the quads inside the crop come from one
    summed-area table per pass, the quads on its frame only see the crop's border rows and
    columns (they count where the border switches between edge and background). A hole of a
    crop is a hole of the whole binary image that lies inside the crop, so the holes whose
    border lies in the box (`holes[p]`, see PassComponents) bound it.
    """
    n_pass, h, w = binaries.shape
    x0, y0, x1, y1 = (boxes[:, k] for k in range(4))
    bw, bh = int(x1[0] - x0[0]), int(y1[0] - y0[0])
    rows = np.unique(np.concatenate([y0, y1 - 1]))
    cols = np.unique(np.concatenate([x0, x1 - 1]))
    i0, i1 = np.searchsorted(rows, y0), np.searchsorted(rows, y1 - 1)
    # quads wholly inside: top-left corner in [x0, x1-2] x [y0, y1-2]
    inner = np.empty((n_pass, len(boxes)), np.int64)
    if ws.lib is not None and binaries.dtype == np.uint8 and binaries.flags.c_contiguous:
        # the tables' rows that the boxes' corners read, in one pass per image
        sat = np.empty((n_pass, len(rows), w), np.int32)
        ws.lib.quad_sum_rows(binaries, n_pass, h, w, _QUAD_EULER, np.ascontiguousarray(rows, np.int64), len(rows), sat)
        inner[:] = sat[:, i1, x1 - 1] - sat[:, i0, x1 - 1] - sat[:, i1, x0] + sat[:, i0, x0]
    else:
        for p in range(n_pass):
            b = binaries[p]
            pair = cv2.add(b[:, :-1], cv2.add(b[:, 1:], b[:, 1:]))  # a + 2b along each row
            pair4 = cv2.add(pair, pair)
            code = cv2.add(pair[:-1], cv2.add(pair4, pair4)[1:])  # + 4c + 8d from the row below
            sat = cv2.integral(cv2.LUT(code, _QUAD_EULER), sdepth=cv2.CV_32S)
            inner[p] = sat[y1 - 1, x1 - 1] - sat[y0, x1 - 1] - sat[y1 - 1, x0] + sat[y0, x0]
    inner -= 2 * (bw - 1) * (bh - 1)
    # frame quads: switches along the top and bottom rows (with the zero padding at both
    # ends) and along the left and right columns (between their own pixels only)
    frame = np.zeros((n_pass, len(boxes)), np.int64)
    # border rows: switches between x0 and x1 - 1, plus the padding's at both ends
    r = binaries[:, rows, :]
    r_sw = _switches_before(r, cols)  # [pass, row, k]: switches left of column cols[k]
    k0, k1 = np.searchsorted(cols, x0), np.searchsorted(cols, x1 - 1)
    for i in (i0, i1):
        frame += r_sw[:, i, k1] - r_sw[:, i, k0] + r[:, i, x0] + r[:, i, x1 - 1]
    # border columns (made rows: contiguous): switches between y0 and y1 - 1
    c_sw = _switches_before(np.ascontiguousarray(binaries[:, :, cols].transpose(0, 2, 1)), rows)
    for k in (k0, k1):
        frame += c_sw[:, k, i1] - c_sw[:, k, i0]
    euler = (inner + frame) // 4
    return euler + count_inside(boxes, holes)
