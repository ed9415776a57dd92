"""Section VI's decision for many windows at once: `decide.decide` as array operations.

`decide.py` (with `intersect.py`) defines the decision; this module computes the same thing
for every window of an image together:

- every fitted patch is sampled over every window region it is asked about, as
  `intersect.sample` does (96 points; 192 for the on-curve test);
- pairs of straight fits (degree 1, one direction everywhere) that are closer to parallel
  than `min_crossing_angle_deg` are dropped: decide's angle test rejects all their hits;
- the polylines of every other pair are intersected with `intersect.intersect`'s formula, but only
  for segment pairs that can meet: a segment of the second curve is tested against the few
  segments of the first whose stretch along the first curve's axis and across it overlaps
  its own, after whole blocks of its segments were tested by their bounding boxes (a
  conservative cut, widened by a margin far above rounding, so no hit is lost);
- the on-curve test computes only the samples that lie within the tolerance of the
  intersection along the curve's axis (the others are farther for certain);
- the nearest intersection to the window centre, the d_j, the on-curve test and the
  over/under choice follow with grouped reductions in the order `decide` uses, so ties are
  broken the same way.

In C where it was built (`detector.workspace`, `_decide_native`): `decide.decide` window by
window with this module's arithmetic (and its cuts, in the form of bounding boxes of eight
segments), the same bits.

The per-window answers agree with `decide.decide` to rounding (checked by
tests/detector/paper/test_fast_matches_reference.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from detector.paper.batch_fit import FitBatch, _derivative, _horner
from detector.paper.decide import Decision
from detector.workspace import DEFAULT

_SAMPLES = 96  # intersect.sample's default
_ON_CURVE_SAMPLES = 192  # intersect.distance_to_curve's


@dataclass
class Decisions:
    """One row per window asked about; `valid` where decide() gives a Decision."""

    valid: np.ndarray
    x: np.ndarray
    y: np.ndarray
    over: np.ndarray  # rank of the patch on top within its window
    under: np.ndarray
    d_w: np.ndarray
    confidence: np.ndarray
    over_angle: np.ndarray
    under_angle: np.ndarray
    distances: np.ndarray  # per entry (see decide_batch): d_j, inf for patches without a curve

    def decision(self, w: int, entry_rows: np.ndarray) -> Decision:
        return Decision(
            float(self.x[w]),
            float(self.y[w]),
            int(self.over[w]),
            int(self.under[w]),
            tuple(float(v) for v in self.distances[entry_rows]),
            float(self.d_w[w]),
            float(self.confidence[w]),
            float(self.over_angle[w]),
            float(self.under_angle[w]),
        )


def _regions(boxes: np.ndarray, margin: float) -> np.ndarray:
    """intersect.expand for every box (float)."""
    b = boxes.astype(float)
    mx = margin * (b[:, 2] - b[:, 0])
    my = margin * (b[:, 3] - b[:, 1])
    return np.stack([b[:, 0] - mx, b[:, 1] - my, b[:, 2] + mx, b[:, 3] + my], axis=1)


def _sample(fb: FitBatch, patch: np.ndarray, region: np.ndarray, n: int):
    """intersect.sample(curve of `patch[k]`, `region[k]`, n) for every k: (u, x, y), the
    points' coordinates as two (k, n) arrays (numpy is slow on a trailing axis of 2)."""
    o, a, nrm = fb.origin[patch], fb.axis[patch], fb.normal[patch]
    cx = region[:, [0, 2, 0, 2]]
    cy = region[:, [1, 1, 3, 3]]
    us = (cx - o[:, :1]) * a[:, :1] + (cy - o[:, 1:]) * a[:, 1:]
    u = np.linspace(us.min(axis=1), us.max(axis=1), n, axis=1)
    v = _horner_by_degree(fb.coeffs[patch], fb.degree[patch], u / fb.scale[patch][:, None])
    x = o[:, 0, None] + u * a[:, 0, None] + v * nrm[:, 0, None]
    y = o[:, 1, None] + u * a[:, 1, None] + v * nrm[:, 1, None]
    return u, x, y


def _horner_by_degree(coeffs: np.ndarray, degree: np.ndarray, x: np.ndarray) -> np.ndarray:
    """_horner(coeffs, x), skipping the zero padding of each row beyond its degree: Horner's
    first step c_m + x * 0 is then the padded scheme's, so every value keeps its bits."""
    present = np.unique(degree)
    if len(present) == 1:
        return _horner(coeffs[:, : int(present[0]) + 1], x)
    out = np.empty(x.shape)
    for m in present:
        at = np.flatnonzero(degree == m)
        out[at] = _horner(coeffs[at, : int(m) + 1], x[at])
    return out


def _on_curve(
    fb: FitBatch, patch: np.ndarray, region: np.ndarray, x: np.ndarray, y: np.ndarray, tol: float
) -> np.ndarray:
    """intersect.distance_to_curve(curve of patch[k], (x[k], y[k]), region[k]) <= tol, for every k.

    A sample's distance to the point is at least their distance along the curve's axis, so
    only the few samples whose u lies within `tol` of the point's (plus a margin far above
    the rounding of either side) are computed, with `_sample`'s arithmetic; the rest are
    farther than `tol` for certain. (Computing a few more changes nothing: any sample within
    `tol` makes the minimum so.)"""
    n = _ON_CURVE_SAMPLES
    o, a, nrm, c, scale = fb.origin[patch], fb.axis[patch], fb.normal[patch], fb.coeffs[patch], fb.scale[patch]
    cx = region[:, [0, 2, 0, 2]]
    cy = region[:, [1, 1, 3, 3]]
    us = (cx - o[:, :1]) * a[:, :1] + (cy - o[:, 1:]) * a[:, 1:]
    u = np.linspace(us.min(axis=1), us.max(axis=1), n, axis=1)
    up = (x - o[:, 0]) * a[:, 0] + (y - o[:, 1]) * a[:, 1]
    # a bound on |v| over the samples, for the margin (sum of |c_j| |s|^j, generously rounded up)
    u_abs = np.maximum(np.abs(u[:, 0]), np.abs(u[:, -1]))
    s_abs = 2 * u_abs / scale + 1
    v_abs = np.abs(c[:, -1])
    for j in range(c.shape[1] - 2, -1, -1):
        v_abs = v_abs * s_abs + np.abs(c[:, j])
    size = 1 + np.abs(o).sum(axis=1) + np.abs(x) + np.abs(y) + u_abs + 2 * v_abs
    reach = tol + 1e-6 * size
    # the samples' u are evenly spaced: their indices within reach, two more on either side
    step = (u[:, -1] - u[:, 0]) / (n - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        k_lo = np.floor((up - reach - u[:, 0]) / step) - 2
        k_hi = np.floor((up + reach - u[:, 0]) / step) + 2
    spaced = np.isfinite(reach) & (step > 1e-9 * (1 + u_abs)) & np.isfinite(k_lo) & np.isfinite(k_hi)
    k_lo = np.where(spaced, np.clip(k_lo, 0, n), 0).astype(np.int64)  # not spaced: every sample
    k_hi = np.where(spaced, np.clip(k_hi, -1, n - 1), n - 1).astype(np.int64)
    span = np.maximum(k_hi - k_lo + 1, 0)
    r = np.repeat(np.arange(len(patch)), span)
    k = np.repeat(k_lo - (np.cumsum(span) - span), span) + np.arange(int(span.sum()))
    uk = u[r, k]
    v = _horner(c[r], (uk / scale[r])[:, None])[:, 0]
    qx = o[r, 0] + uk * a[r, 0] + v * nrm[r, 0]
    qy = o[r, 1] + uk * a[r, 1] + v * nrm[r, 1]
    close = np.hypot(qx - x[r], qy - y[r]) <= tol
    return np.bincount(r[close], minlength=len(patch)) > 0


def _angles(fb: FitBatch, patch: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """intersect.angle_at(curve of patch[k], (x[k], y[k])) for every k, degrees in [0, 180)."""
    o, a, nrm = fb.origin[patch], fb.axis[patch], fb.normal[patch]
    u = (x - o[:, 0]) * a[:, 0] + (y - o[:, 1]) * a[:, 1]
    scale = fb.scale[patch]
    slope = _horner(_derivative(fb.coeffs[patch]), (u / scale)[:, None])[:, 0] / scale
    dx = a[:, 0] + slope * nrm[:, 0]
    dy = a[:, 1] + slope * nrm[:, 1]
    ang = np.degrees(_atan2(dy, dx).astype(float)) % 180.0
    return np.where(ang < 180.0, ang, 0.0)


# the C library's atan2, as fit.Curve.angle_deg and the C decisions use it: numpy's arctan2
# may take its own SIMD version (AVX-512 machines), whose last bits can differ
_atan2 = np.frompyfunc(math.atan2, 2, 1)


def _crossing_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.abs(a - b) % 180.0
    return np.minimum(d, 180.0 - d)


def _group_first(group: np.ndarray, *keys) -> np.ndarray:
    """Row index of the first row of each group after sorting by `keys` (first key first)."""
    order = np.lexsort(tuple(reversed(keys)) + (group,))
    g = group[order]
    first = np.ones(len(g), bool)
    first[1:] = g[1:] != g[:-1]
    return order[first]


def decide_batch(
    fb: FitBatch, boxes: np.ndarray, ent_window: np.ndarray, ent_patch: np.ndarray, params, image_size, ws=DEFAULT
) -> Decisions:
    """decide.decide for windows `boxes` (n, 4); entries (ent_window, ent_patch) list each
    window's patches in the window's order (rows grouped by window, ascending)."""
    nw = len(boxes)
    ne = len(ent_window)
    W, H = image_size
    out = Decisions(
        np.zeros(nw, bool),
        np.zeros(nw),
        np.zeros(nw),
        np.zeros(nw, np.int64),
        np.zeros(nw, np.int64),
        np.hypot(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]).astype(float),
        np.zeros(nw),
        np.zeros(nw),
        np.zeros(nw),
        np.full(ne, np.inf),
    )
    if ne == 0 or (
        ws.lib is not None and _decide_native(ws.lib, fb, boxes, ent_window, ent_patch, params, image_size, out)
    ):
        return out
    rank = np.arange(ne) - np.searchsorted(ent_window, ent_window)  # position within the window
    region = _regions(boxes, params.intersection_margin)
    # --- slots: one fitted patch in one window --------------------------------------------------
    slot = np.flatnonzero(fb.fitted[ent_patch])
    s_win, s_patch = ent_window[slot], ent_patch[slot]
    # --- pairs (a, b), a before b in the window, in decide's loop order --------------------------
    counts = np.bincount(s_win, minlength=nw)
    first_slot = (np.cumsum(counts) - counts).astype(np.int64)
    pa, pb = [], []
    for k in np.unique(counts[counts >= 2]):
        wins = np.flatnonzero(counts == k)
        ia, ib = np.triu_indices(int(k), 1)
        pa.append((first_slot[wins][:, None] + ia[None]).ravel())
        pb.append((first_slot[wins][:, None] + ib[None]).ravel())
    if not pa:
        return out
    pa, pb = np.concatenate(pa), np.concatenate(pb)
    order = np.lexsort((pb, pa))  # pairs of one window by (a, b); windows in slot order
    pa, pb = pa[order], pb[order]
    # a straight fit (degree 1) has one direction everywhere: two that meet at less than
    # min_crossing_angle_deg fail decide's angle test at every intersection, so skip them
    straight = fb.degree[s_patch] == 1
    if straight.any():
        direction = np.zeros(len(s_patch))
        at = np.flatnonzero(straight)
        direction[at] = _angles(fb, s_patch[at], fb.origin[s_patch[at], 0], fb.origin[s_patch[at], 1])
        parallel = (
            straight[pa]
            & straight[pb]
            & (_crossing_angle(direction[pa], direction[pb]) < params.min_crossing_angle_deg)
        )
        pa, pb = pa[~parallel], pb[~parallel]
        if not len(pa):
            return out
    # sample the curves of the slots some pair still needs
    needed = np.unique(np.concatenate([pa, pb]))
    row = np.empty(len(s_patch), np.int64)
    row[needed] = np.arange(len(needed))
    u_s, xs, ys = _sample(fb, s_patch[needed], region[s_win[needed]], _SAMPLES)
    hits = _pair_hits(fb, s_patch[needed], u_s, xs, ys, row[pa], row[pb], region[s_win[pa]])
    pair_id, hx, hy, hit_order = hits
    win = s_win[pa[pair_id]]
    ok = (hx >= 0) & (hx < W) & (hy >= 0) & (hy < H)
    pair_id, hx, hy, hit_order, win = pair_id[ok], hx[ok], hy[ok], hit_order[ok], win[ok]
    ang_a = _angles(fb, s_patch[pa[pair_id]], hx, hy)
    ang_b = _angles(fb, s_patch[pb[pair_id]], hx, hy)
    ok = _crossing_angle(ang_a, ang_b) >= params.min_crossing_angle_deg
    pair_id, hx, hy, hit_order, win = pair_id[ok], hx[ok], hy[ok], hit_order[ok], win[ok]
    if not len(win):
        return out
    b = boxes[win].astype(float)
    key = np.hypot(hx - (b[:, 0] + b[:, 2]) / 2, hy - (b[:, 1] + b[:, 3]) / 2)
    best = _group_first(win, key, hit_order)
    bw, bx, by = win[best], hx[best], hy[best]
    # --- d_j, on-curve test, over and under --------------------------------------------------------
    px = np.full(nw, np.nan)
    py = np.full(nw, np.nan)
    px[bw], py[bw] = bx, by
    has = ~np.isnan(px[ent_window])
    e = np.flatnonzero(has)
    dist = np.full(ne, np.inf)
    fitted_e = fb.fitted[ent_patch[e]]
    ef = e[fitted_e]
    dist[ef] = np.hypot(fb.mean[ent_patch[ef], 0] - px[ent_window[ef]], fb.mean[ent_patch[ef], 1] - py[ent_window[ef]])
    out.distances = dist
    through = ef[
        _on_curve(
            fb,
            ent_patch[ef],
            region[ent_window[ef]],
            px[ent_window[ef]],
            py[ent_window[ef]],
            params.on_curve_tolerance_px,
        )
    ]
    if not len(through):
        return out
    tw = ent_window[through]
    over_rows = through[_group_first(tw, dist[through], rank[through])]
    ow = ent_window[over_rows]
    a_over = np.full(nw, np.nan)
    a_over[ow] = _angles(fb, ent_patch[over_rows], px[ow], py[ow])
    is_over = np.zeros(ne, bool)
    is_over[over_rows] = True
    others = through[~is_over[through]]
    if not len(others):
        return out
    otw = ent_window[others]
    a_oth = _angles(fb, ent_patch[others], px[otw], py[otw])
    cross = _crossing_angle(a_over[otw], a_oth)
    pick = _group_first(otw, -cross, rank[others])  # max angle, then the lowest index
    under_rows, uw, a_under = others[pick], otw[pick], a_oth[pick]
    good = _crossing_angle(a_over[uw], a_under) >= params.min_crossing_angle_deg
    uw, under_rows, a_under = uw[good], under_rows[good], a_under[good]
    over_of = np.full(nw, -1)
    over_of[ow] = over_rows
    orows = over_of[uw]
    out.valid[uw] = True
    out.x[uw], out.y[uw] = px[uw], py[uw]
    out.over[uw], out.under[uw] = rank[orows], rank[under_rows]
    out.over_angle[uw], out.under_angle[uw] = a_over[uw], a_under
    d_w = out.d_w[uw]
    out.confidence[uw] = np.clip((d_w - dist[orows]) / d_w, 0.0, 1.0)
    return out


def _decide_native(lib, fb: FitBatch, boxes, ent_window, ent_patch, params, image_size, out: Decisions) -> bool:
    """decide_batch in C (`detector.workspace`), window by window, into `out` (as made by
    decide_batch): the same bits. False, with `out` untouched, where a curve's stretch over
    its region has zero length (np.linspace then changes its formula for the whole batch)."""
    c = np.ascontiguousarray
    f8 = lambda a: c(a, np.float64)  # noqa: E731
    valid = np.zeros(len(boxes), np.uint8)
    done = lib.decide_windows(
        f8(fb.origin),
        f8(fb.axis),
        f8(fb.normal),
        f8(fb.coeffs),
        fb.coeffs.shape[1],
        c(fb.degree, np.int64),
        f8(fb.scale),
        f8(fb.mean),
        c(fb.fitted, np.uint8),
        len(fb.fitted),
        c(boxes, np.int64),
        f8(out.d_w),
        len(boxes),
        c(ent_window, np.int64),
        c(ent_patch, np.int64),
        len(ent_window),
        float(params.intersection_margin),
        float(params.min_crossing_angle_deg),
        float(params.on_curve_tolerance_px),
        float(image_size[0]),
        float(image_size[1]),
        valid,
        out.x,
        out.y,
        out.over,
        out.under,
        out.confidence,
        out.over_angle,
        out.under_angle,
        out.distances,
    )
    if done:
        out.valid = valid.view(bool)
    return bool(done)


_PAIR_CHUNK = 2048  # pairs handled together: keeps the (pairs x blocks) arrays in cache
_BLOCK = 8  # segments of the second polyline that the cut first tests as one box


def _pair_hits(fb, s_patch, u_s, xs, ys, pa, pb, region):
    """intersect.intersect for every pair (slot pa[k], slot pb[k]) over region[k], the slots'
    polylines being (xs, ys): the hits as (pair index, x, y, order), order sorting them as
    decide meets them."""
    # polylines whose bounding boxes are apart cannot meet
    fr = _Frames(fb, s_patch, u_s, xs, ys)
    margin = 1e-6 * (1.0 + np.maximum(np.abs(fr.x_lo), np.abs(fr.y_lo)) + np.maximum(np.abs(fr.x_hi), np.abs(fr.y_hi)))
    gap = margin[pa] + margin[pb]
    near = np.flatnonzero(
        (fr.x_lo[pa] <= fr.x_hi[pb] + gap)
        & (fr.x_lo[pb] <= fr.x_hi[pa] + gap)
        & (fr.y_lo[pa] <= fr.y_hi[pb] + gap)
        & (fr.y_lo[pb] <= fr.y_hi[pa] + gap)
    )
    parts = []
    for a in range(0, len(near), _PAIR_CHUNK):
        k = near[a : a + _PAIR_CHUNK]
        cp, x, y, order = _pair_hits_chunk(fr, u_s, xs, ys, pa[k], pb[k], region[k])
        parts.append((k[cp], x, y, k[cp] * (_SAMPLES - 1) ** 2 + order))
    if not parts:
        return (np.zeros(0, np.int64),) + (np.zeros(0),) * 2 + (np.zeros(0, np.int64),)
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(4))


class _Frames:
    """What the cut of `_pair_hits_chunk` needs of every slot, computed once per slot rather
    than once per pair: its frame, its polyline's offsets across its own axis (`v`, with
    their range), the size of its coordinates, its bounding box, and the bounding boxes of
    its polyline's blocks of `_BLOCK` segments (centre and half extent)."""

    def __init__(self, fb, s_patch, u_s, xs, ys):
        n = xs.shape[1]
        self.o, self.ax, self.nrm = fb.origin[s_patch], fb.axis[s_patch], fb.normal[s_patch]
        self.v = (xs - self.o[:, 0, None]) * self.nrm[:, 0, None] + (ys - self.o[:, 1, None]) * self.nrm[:, 1, None]
        self.v_lo, self.v_hi = self.v.min(axis=1), self.v.max(axis=1)
        self.size = np.maximum(np.abs(u_s).max(axis=1), np.maximum(-self.v_lo, self.v_hi))
        # block b holds segments b*_BLOCK .. (b+1)*_BLOCK - 1, i.e. the points up to (b+1)*_BLOCK
        nb = -(-(n - 1) // _BLOCK)
        pad = nb * _BLOCK + 1 - n
        boxes = []
        for c in (xs, ys):
            padded = np.concatenate([c, np.repeat(c[:, -1:], pad, axis=1)], axis=1)
            body = padded[:, :-1].reshape(len(c), nb, _BLOCK)
            ends = padded[:, _BLOCK::_BLOCK]
            lo = np.minimum(body.min(axis=2), ends)
            hi = np.maximum(body.max(axis=2), ends)
            boxes.append(((lo + hi) / 2, (hi - lo) / 2, lo.min(axis=1), hi.max(axis=1)))
        (self.bx_mid, self.bx_half, self.x_lo, self.x_hi), (self.by_mid, self.by_half, self.y_lo, self.y_hi) = boxes


def _pair_hits_chunk(fr: _Frames, u_s, xs, ys, pa, pb, region):
    """_pair_hits for one chunk; `order` sorts hits within a pair as intersect finds them.

    The cut works in A's frame (A's polyline has exactly A's sample u along its axis, and
    `fr.v` across it): a segment of B can only meet A where its stretch along A's axis
    overlaps A's and its stretch across overlaps A's range of v. Blocks of B's segments are
    tested first, by their bounding boxes; the segments of the blocks left, then each against
    the few segments of A whose u overlaps its own. Every test is widened by `eps`, far above
    the rounding of these coordinates and far below a segment, so no hit is lost; the hits
    themselves are computed with intersect.intersect's arithmetic."""
    n = _SAMPLES
    ox, oy = fr.o[pa, 0], fr.o[pa, 1]
    ax, ay, nx, ny = fr.ax[pa, 0], fr.ax[pa, 1], fr.nrm[pa, 0], fr.nrm[pa, 1]
    u_first, u_last = u_s[pa, 0], u_s[pa, -1]
    v_lo, v_hi = fr.v_lo[pa], fr.v_hi[pa]
    # B's coordinates in A's frame are at most its bounding box's distance from A's origin
    reach = np.maximum(np.abs(fr.x_lo[pb] - ox), np.abs(fr.x_hi[pb] - ox)) + np.maximum(
        np.abs(fr.y_lo[pb] - oy), np.abs(fr.y_hi[pb] - oy)
    )
    eps = 1e-6 * (1.0 + np.maximum(fr.size[pa], reach))
    # blocks of B: their boxes' stretch along and across A's axis
    rx, ry = fr.bx_mid[pb] - ox[:, None], fr.by_mid[pb] - oy[:, None]  # (P, blocks)
    hx, hy = fr.bx_half[pb], fr.by_half[pb]
    e2 = 2 * eps[:, None]
    t_mid = rx * ax[:, None] + ry * ay[:, None]
    t_half = hx * np.abs(ax)[:, None] + hy * np.abs(ay)[:, None] + e2
    n_mid = rx * nx[:, None] + ry * ny[:, None]
    n_half = hx * np.abs(nx)[:, None] + hy * np.abs(ny)[:, None] + e2
    keep = (
        (n_mid + n_half >= v_lo[:, None])
        & (n_mid - n_half <= v_hi[:, None])
        & (t_mid + t_half >= u_first[:, None])
        & (t_mid - t_half <= u_last[:, None])
    )
    kp, kb = np.nonzero(keep)
    if not len(kp):
        return (np.zeros(0, np.int64),) + (np.zeros(0),) * 2 + (np.zeros(0, np.int64),)
    # the segments of the blocks kept, each in A's frame
    j_all = kb[:, None] * _BLOCK + np.arange(_BLOCK + 1)[None]  # (K, _BLOCK + 1) point indices
    np.minimum(j_all, n - 1, out=j_all)
    sbk = pb[kp][:, None]
    rbx, rby = xs[sbk, j_all] - ox[kp, None], ys[sbk, j_all] - oy[kp, None]
    tB = rbx * ax[kp, None] + rby * ay[kp, None]
    nB = rbx * nx[kp, None] + rby * ny[kp, None]
    ek = eps[kp, None]
    t_lo = np.minimum(tB[:, :-1], tB[:, 1:]) - ek
    t_hi = np.maximum(tB[:, :-1], tB[:, 1:]) + ek
    n_lo = np.minimum(nB[:, :-1], nB[:, 1:]) - ek
    n_hi = np.maximum(nB[:, :-1], nB[:, 1:]) + ek
    seg_keep = (
        (n_hi >= v_lo[kp, None])
        & (n_lo <= v_hi[kp, None])
        & (t_hi >= u_first[kp, None])
        & (t_lo <= u_last[kp, None])
        & (j_all[:, :-1] < j_all[:, 1:])
    )
    kk, jj = np.nonzero(seg_keep)
    if not len(kk):
        return (np.zeros(0, np.int64),) + (np.zeros(0),) * 2 + (np.zeros(0, np.int64),)
    p_idx, j = kp[kk], j_all[kk, jj]
    t_lo, t_hi, n_lo, n_hi = t_lo[kk, jj], t_hi[kk, jj], n_lo[kk, jj], n_hi[kk, jj]
    u0 = u_first[p_idx]
    du = (u_last[p_idx] - u0) / (n - 1)
    du = np.where(du > 0, du, 1.0)
    i_lo = np.clip(np.floor((t_lo - u0) / du) - 1, 0, n - 2).astype(np.int64)
    i_hi = np.clip(np.floor((t_hi - u0) / du) + 1, 0, n - 2).astype(np.int64)
    span = i_hi - i_lo + 1
    seg = np.repeat(np.arange(len(p_idx)), span)
    cp, cj = p_idx[seg], j[seg]
    ci = i_lo[seg] + (np.arange(int(span.sum())) - np.repeat(np.cumsum(span) - span, span))
    # A's segment i must overlap B's segment across A's axis as well
    sa = pa[cp]
    va0, va1 = fr.v[sa, ci], fr.v[sa, ci + 1]
    ec = eps[cp]
    near = (np.maximum(va0, va1) + ec >= n_lo[seg]) & (np.minimum(va0, va1) - ec <= n_hi[seg])
    cp, ci, cj, sa = cp[near], ci[near], cj[near], sa[near]
    # intersect.intersect's arithmetic, element for element
    sb = pb[cp]
    px, py = xs[sa, ci], ys[sa, ci]
    rx, ry = xs[sa, ci + 1] - px, ys[sa, ci + 1] - py
    qx, qy = xs[sb, cj], ys[sb, cj]
    sx, sy = xs[sb, cj + 1] - qx, ys[sb, cj + 1] - qy
    denom = rx * sy - ry * sx
    qpx, qpy = qx - px, qy - py
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qpx * sy - qpy * sx) / denom
        w = (qpx * ry - qpy * rx) / denom
    hit = (denom != 0) & (t >= 0) & (t < 1) & (w >= 0) & (w < 1)
    cp, ci, cj, t = cp[hit], ci[hit], cj[hit], t[hit]
    hx, hy = px[hit] + t * rx[hit], py[hit] + t * ry[hit]
    rg = region[cp]
    inside = (rg[:, 0] <= hx) & (hx <= rg[:, 2]) & (rg[:, 1] <= hy) & (hy <= rg[:, 3])
    return cp[inside], hx[inside], hy[inside], ci[inside] * (n - 1) + cj[inside]  # intersect's (i, j) order
