"""The `strands` method, step 7: every strand followed along its whole length, through its crossings.

The skeleton graph (`strands.skeleton.Graph`) cuts each wire into branches at every junction.
A branch end is a *port* `(branch, 0)` (its first pixel) or `(branch, 1)` (its last). Ports are
linked, and a strand is a maximal chain of branches joined by links:

- at a crossing candidate (`strands.junctions.Candidate`), the arm pairing the junction code
  made by direction continuity links the two arms of each strand; the bridge between two 3-way
  junctions belongs to the crossing and to no strand. Candidates that were not reported (below
  `min_crossing_confidence`) are passed through the same way but leave no crossing;
- at a crossing reported at a 3-way junction (`strands.tees.Tee`: the wire below lost on one
  side; `strands.bands.SharedBand`: two wires merged into one band), the two arms that run on
  through it are linked through its crossing, and the strand of the third arm (the T's stem, the
  band's other wire) has the crossing at its end (or, where a gap join below carries it on past
  the wire on top, on that gap);
- at any other junction (a rejected crossing or T), the branch ends are paired greedily by
  direction continuity, straightest first, while they bend less than `strands_max_bend_deg`;
  the rest are strand ends;
- a strand end that faces another across a short gap (the part of a lower tube an upper one
  hides, when the skeleton did not bridge it) is joined to it: at most `GAP_WIDTHS` tube widths
  apart, each end heading within `GAP_MAX_DEG` of the other.

Following the links from a branch both ways gives an open strand (two ends) or, when it comes
back to where it began, a closed loop. Strands shorter than `MIN_WIDTHS` tube widths that
cross nothing are dropped (specks).

Each strand's `wire_confidence` is P(it is a wire), from the mean P(wire) along it (the wire
network's or the wire stage's), its length and the mask's width along it, against the tube width
(`strand_features`, `STRAND_MODEL`). A strand that crosses nothing is not reported below
`strands_min_strand_confidence`: on busy floors the mask keeps printed lines and edges of the
floor's pattern, short and unsure, which a robot would take for wires (issue 16, round 27). With an
external mask no P(wire) is known: its strands are taken as wires (confidence 1). Pure functions
of the graph, the candidates and the maps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from detector.common.small_arrays import median
from detector.strands import knots
from detector.strands.junctions import branch_ends, make_arms

STEP_PX = 5.0  # spacing of a strand's points in the JSON
GAP_WIDTHS = 4.0  # strand ends at most this many tube widths apart may be joined across a gap
GAP_MAX_DEG = 35.0  # ... when each heads within this angle of the other
MIN_WIDTHS = 3.0  # shorter strands with no crossing are dropped
# a strand whose mask is narrower than this many tube widths (its median) and whose wire_confidence
# is below `strands_thin_strand_confidence` is a printed line: its tangles are not reported
# (`printed_lines`; issue 16 round 29: 0.6 or 0.8 with 0.3, 0.5 lost real thin wires' crossings)
THIN_WIDTHS = 0.8
# P(a traced strand is a wire) = 1 / (1 + exp(-(intercept + model . strand_features))): a logistic
# model fitted by `python tools/fit_strand_wires.py` (its docstring: the scenes)
STRAND_FEATURES = ("p_wire", "log_widths", "width_ratio", "width_spread")
STRAND_INTERCEPT = -14.4991
STRAND_MODEL = (10.0161, 1.5376, 3.9309, -2.7612)


@dataclass(frozen=True, eq=False)
class Strand:
    """One traced strand. `crossings`: (tangle index, on top there, arc length px from the first
    end), in order along the strand; a strand crossing itself lists that tangle twice."""

    id: int
    points: np.ndarray  # (N, 2) float (x, y), about every STEP_PX px, from the first end
    length_px: float
    closed: bool
    crossings: tuple[tuple[int, bool, float], ...] = ()
    wire_confidence: float = 1.0  # P(it is a wire): `strand_features`, `STRAND_MODEL`
    features: dict = field(default_factory=dict)  # its `strand_features` (none with an external mask)

    def __eq__(self, other) -> bool:  # the points are an array: compared as one
        if not isinstance(other, Strand):
            return NotImplemented
        return (self.id, self.length_px, self.closed, self.crossings, self.wire_confidence) == (
            other.id,
            other.length_px,
            other.closed,
            other.crossings,
            other.wire_confidence,
        ) and np.array_equal(self.points, other.points)

    __hash__ = None

    @property
    def ends(self) -> tuple:
        return () if self.closed else (tuple(self.points[0].tolist()), tuple(self.points[-1].tolist()))

    def to_json(self) -> dict:
        return {
            "id": self.id,
            "points": [[round(float(x), 1), round(float(y), 1)] for x, y in self.points],
            "length_px": round(self.length_px, 1),
            "ends": [[round(float(x), 1), round(float(y), 1)] for x, y in self.ends],
            "crossings": [{"tangle": t, "over": bool(o)} for t, o, _ in self.crossings],
            "wire_confidence": round(float(self.wire_confidence), 4),
        }


@dataclass(frozen=True)
class Tracing:
    strands: tuple[Strand, ...]
    slots: dict  # candidate index or a 3-way junction's key -> (strand id of its strand 0, of its strand 1)
    gaps: tuple[tuple[float, float, float, float], ...] = ()  # (x0, y0, x1, y1) gaps jumped
    dropped: tuple[Strand, ...] = ()  # strands crossing nothing, below strands_min_strand_confidence (id -1)


def strand_features(points: np.ndarray, length: float, prob: np.ndarray, radius_map: np.ndarray, width: float) -> dict:
    """The measurements `STRAND_MODEL` weighs, of a strand's `points` (N, 2) float (x, y) on its
    skeleton, `length` px long: the mean P(wire) at them (`prob`; each point's largest within a
    pixel, as the wire stage's P is on its own skeleton only), the log of its length in tube widths,
    and the mask's width along it (twice `radius_map`) as its median against the tube width and
    its spread (standard deviation over median)."""
    h, w = prob.shape
    q = points.round().astype(int)
    xi, yi = q[:, 0].clip(0, w - 1), q[:, 1].clip(0, h - 1)
    wide = 2.0 * radius_map[yi, xi].astype(float)
    mid = float(median(wide))
    d = np.array([-1, 0, 1])
    near = prob[(yi[:, None, None] + d[:, None]).clip(0, h - 1), (xi[:, None, None] + d).clip(0, w - 1)]  # N x 3 x 3
    return {
        "p_wire": float(near.max(axis=(1, 2)).mean()),
        "log_widths": math.log(max(length, 1.0) / max(width, 1.0)),
        "width_ratio": min(mid / max(width, 1.0), 3.0),
        "width_spread": min(float(wide.std()) / max(mid, 1.0), 2.0),
    }


def printed_lines(strands, params) -> set[int]:
    """The ids of the traced `strands` that are thin lines, not wires: narrower than `THIN_WIDTHS`
    tube widths and less likely a wire than `strands_thin_strand_confidence` (on busy floors, a
    printed line the mask kept, crossing a wire). None with an external mask (no P(wire))."""
    lo = params.strands_thin_strand_confidence
    return {s.id for s in strands if s.features and s.features["width_ratio"] < THIN_WIDTHS and s.wire_confidence < lo}


def wire_confidence(features: dict, intercept: float | None = None, model=None) -> float:
    """P(a strand is a wire) from its `strand_features`."""
    intercept = STRAND_INTERCEPT if intercept is None else intercept
    model = STRAND_MODEL if model is None else model
    z = intercept + sum(m * features[k] for m, k in zip(model, STRAND_FEATURES))
    return 1.0 / (1.0 + math.exp(-z)) if z > -50 else 0.0


def _port_heading(graph, port, width: float):
    """(position, heading) of a branch end: where it is and the direction a strand moves in when it
    leaves the branch there."""
    bi, e = port
    path = graph.branches[bi].path
    path = path[::-1] if e == 1 else path  # path[0] is this end
    k = min(len(path) - 1, max(2, int(round(1.5 * width))))
    d = (path[0] - path[k]).astype(float)
    n = math.hypot(*d)
    return path[0].astype(float), (d / n if n > 0 else np.array([1.0, 0.0]))


def _pair_greedy(dirs: list[np.ndarray], max_bend_deg: float) -> list[tuple[int, int]]:
    """Pairs of outward directions that run on most nearly straight, straightest first."""
    options = []
    for i in range(len(dirs)):
        for j in range(i + 1, len(dirs)):
            bend = math.degrees(math.acos(min(1.0, max(-1.0, -float(dirs[i] @ dirs[j])))))
            if bend <= max_bend_deg:
                options.append((bend, i, j))
    used, pairs = set(), []
    for _, i, j in sorted(options):
        if i not in used and j not in used:
            used.update((i, j))
            pairs.append((i, j))
    return pairs


def links(graph, cands, kept: dict, radius_map, width: float, params, threes=None):
    """The links between ports: {port: (port, crossings)}, crossings = the (key, strand 0/1) of
    the reported crossings passed on the way from one port to the other (key: a candidate index,
    or a key of `threes`: the crossings at 3-way junctions, each with its `cluster` and `ports`);
    the bridge branches (inside crossings); and the ports where a strand ends at a crossing:
    {port: (key, 1)}."""
    link: dict = {}
    inside: set[int] = set()
    in_cand: set[int] = set()
    ends: dict = {}

    def join(p, q, xs=()):
        link[p] = (q, xs)
        link[q] = (p, xs[::-1])

    three_at = {threes[key].cluster: key for key in kept if threes and key in threes}

    between: dict = {}  # (cluster, cluster) -> branches joining them
    for bi, br in enumerate(graph.branches):
        if br.start >= 0 and br.end >= 0 and br.start != br.end:
            between.setdefault((min(br.start, br.end), max(br.start, br.end)), []).append(bi)
    for ci, cand in enumerate(cands):
        in_cand.update(cand.clusters)
        arm_branches = {a.branch for a in cand.arms}
        if len(cand.clusters) == 2:
            a, b = sorted(cand.clusters)
            for bi in between.get((a, b), []):
                if bi not in arm_branches:
                    inside.add(bi)
                    break
        for s in (0, 1):
            i, j = cand.strands[s].arms
            pi = (cand.arms[i].branch, int(cand.arms[i].from_end))
            pj = (cand.arms[j].branch, int(cand.arms[j].from_end))
            join(pi, pj, ((ci, s),) if ci in kept else ())
    d0, d1 = params.strands_arm_from_widths * width, params.strands_arm_to_widths * width
    for c, at in enumerate(branch_ends(graph)):
        ports = [(bi, int(from_end)) for bi, from_end in at if bi not in inside]
        if c in in_cand or not ports:
            continue
        if c in three_at:
            key = three_at[c]
            a, b, end = ((bi, int(from_end)) for bi, from_end in threes[key].ports)
            join(a, b, ((key, 0),))
            ends[end] = (key, 1)
            continue
        centre = graph.cluster_centres[c]
        arms = make_arms(graph, [(bi, bool(e)) for bi, e in ports], centre, radius_map, d0, d1, d1)
        for i, j in _pair_greedy([a.direction for a in arms], params.strands_max_bend_deg):
            join(ports[i], ports[j])
    return link, inside, ends


def _gap_joins(graph, link, inside, width: float, ends: dict):
    """Join strand ends that face each other across a short gap (a crossing at such an end, of
    `ends`, moves onto the gap); returns the gaps jumped."""
    free = []
    for bi, br in enumerate(graph.branches):
        if bi in inside or br.length < 3:
            continue
        for e in (0, 1):
            if (bi, e) not in link:
                pos, head = _port_heading(graph, (bi, e), width)
                free.append(((bi, e), pos, head))
    reach = GAP_WIDTHS * max(width, 2.0)
    cos_max = math.cos(math.radians(GAP_MAX_DEG))
    options = []
    if len(free) >= 2:  # many pairs at once: a cluttered skeleton has thousands of ends
        xy = np.array([f[1] for f in free])
        hd = np.array([f[2] for f in free])
        branch = np.array([f[0][0] for f in free])
        for lo in range(0, len(free), 256):
            a_idx = np.arange(lo, min(lo + 256, len(free)))
            d = xy[None, :, :] - xy[a_idx, None, :]  # d[a, b] = xy[b] - xy[a]
            n = np.hypot(d[..., 0], d[..., 1])
            near = (n <= reach) & (n > 0) & (np.arange(len(free))[None, :] > a_idx[:, None])
            ia, ib = np.nonzero(near)
            if not len(ia):
                continue
            u = d[ia, ib] / n[ia, ib, None]
            ca = np.einsum("ik,ik->i", hd[a_idx[ia]], u)  # a heads towards b
            cb = -np.einsum("ik,ik->i", hd[ib], u)  # b heads towards a
            ok = (ca >= cos_max) & (cb >= cos_max) & (branch[a_idx[ia]] != branch[ib])
            for k in np.flatnonzero(ok):
                a, b = int(a_idx[ia[k]]), int(ib[k])
                options.append((float(n[ia[k], ib[k]] * (3.0 - ca[k] - cb[k])), a, b))
    used, gaps = set(), []
    for _, a, b in sorted(options):
        if a in used or b in used:
            continue
        used.update((a, b))
        pa, pb = free[a][0], free[b][0]
        xs = tuple(x for x in (ends.pop(pa, None), ends.pop(pb, None)) if x is not None)
        link[pa] = (pb, xs)
        link[pb] = (pa, xs[::-1])
        gaps.append((*free[a][1].tolist(), *free[b][1].tolist()))
    return gaps


def _walk(link, first_port, stop_branch, ends=None):
    """Items from `first_port` on: ('x', crossing) and ('b', branch, forward); and whether it
    came back to `stop_branch` (a loop). A walk that stops at a port of `ends` has that crossing last."""
    items = []
    cur = first_port
    seen = {stop_branch}
    while cur in link:
        (nb, ne), xs = link[cur]
        items.extend(("x", x) for x in xs)
        if nb == stop_branch:
            return items, True
        if nb in seen:  # should not happen: links are one per port
            return items, False
        seen.add(nb)
        items.append(("b", nb, ne == 0))
        cur = (nb, 1 - ne)
    if ends and cur in ends:
        items.append(("x", ends[cur]))
    return items, False


def _resample(pts: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    seg = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(math.ceil(s[-1] / step)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])], axis=1), s


def trace_strands(graph, cands, kept: dict, radius_map, width: float, params, threes=None, prob=None) -> Tracing:
    """Strands of a skeleton graph. `cands`: every crossing candidate; `threes`: the crossings
    found at 3-way junctions (`strands.tees.Tee`, `strands.bands.SharedBand`) by key; `kept`:
    candidate index or key -> (tangle index, strand on top 0/1) for the reported ones; `prob`:
    P(wire) (HxW float), or None (an external mask: every strand taken as a wire)."""
    link, inside, ends = links(graph, cands, kept, radius_map, width, params, threes)
    gaps = _gap_joins(graph, link, inside, width, ends)
    where = {ci: (c.x, c.y) for ci, c in enumerate(cands)}
    where.update({key: (t.x, t.y) for key, t in (threes or {}).items()})
    used: set[int] = set()
    raw = []
    for bi in range(len(graph.branches)):
        if bi in used or bi in inside:
            continue
        fwd, closed = _walk(link, (bi, 1), bi, ends)
        items = [("b", bi, True)] + fwd
        if not closed:
            back, _ = _walk(link, (bi, 0), bi, ends)
            items = [(it[0], it[1], not it[2]) if it[0] == "b" else it for it in reversed(back)] + items
        for it in items:
            if it[0] == "b":
                used.add(it[1])
        raw.append((items, closed))
    strands, slots, dropped = [], {}, []
    for items, closed in raw:
        pts, marks = [], []  # marks: (crossing, index into pts)
        for it in items:
            if it[0] == "b":
                p = graph.branches[it[1]].path
                pts.extend((p if it[2] else p[::-1]).astype(float).tolist())
            else:
                marks.append((it[1], len(pts)))
                pts.append(list(where[it[1][0]]))
        if closed and pts:
            pts.append(pts[0])
        arr = np.asarray(pts, float).reshape(-1, 2)
        if len(arr) < 2:
            continue
        flip = not closed and (arr[-1, 0], arr[-1, 1]) < (arr[0, 0], arr[0, 1])
        if flip:  # the first end is the one further left (then up): the same strand, the same way
            arr = arr[::-1]
            marks = [(x, len(arr) - 1 - k) for x, k in reversed(marks)]
        points, s = _resample(arr, STEP_PX)
        length = float(s[-1])
        if not marks and length < MIN_WIDTHS * width:
            continue
        pc, f = 1.0, {}
        if prob is not None:
            f = strand_features(points, length, prob, radius_map, width)
            pc = wire_confidence(f)
        if not marks and pc < params.strands_min_strand_confidence:
            dropped.append(Strand(-1, points, length, closed, (), pc, f))
            continue
        sid = len(strands)
        crossings = []
        for (ci, slot), k in marks:
            ti, over = kept[ci]
            crossings.append((ti, slot == over, float(s[k])))
            slots.setdefault(ci, [None, None])[slot] = sid
        strands.append(Strand(sid, points, length, closed, tuple(crossings), pc, f))
    return Tracing(tuple(strands), {k: tuple(v) for k, v in slots.items()}, tuple(gaps), tuple(dropped))


def label_tangles(tangles, tracing: Tracing, kept: dict) -> tuple:
    """The tangles with `over_strand` and `under_strand` set from the tracing."""
    by_tangle = {ti: (ci, over) for ci, (ti, over) in kept.items()}
    out = []
    for ti, t in enumerate(tangles):
        if ti in by_tangle and by_tangle[ti][0] in tracing.slots:
            ci, over = by_tangle[ti]
            ids = tracing.slots[ci]
            out.append(replace(t, over_strand=ids[over], under_strand=ids[1 - over]))
        else:
            out.append(t)
    return tuple(out)


def nearest_candidates(tangles, cands, radius: float) -> dict:
    """For tangles found another way (`--method paper`): candidate index -> (tangle index, strand
    on top 0/1). Each tangle goes to the nearest candidate within `radius` px not yet taken (tangles
    in order of distance); the strand on top is the candidate's strand whose direction at the
    crossing is nearer the tangle's `over_angle_deg`."""
    options = []
    for ti, t in enumerate(tangles):
        for ci, c in enumerate(cands):
            d = math.hypot(t.x - c.x, t.y - c.y)
            if d <= radius:
                options.append((d, ti, ci))
    kept, taken = {}, set()
    for _, ti, ci in sorted(options):
        if ti in taken or ci in kept:
            continue
        taken.add(ti)
        c, t = cands[ci], tangles[ti]
        diffs = []
        for s in (0, 1):
            d = abs(c.strands[s].angle_deg(c.u[s]) - t.over_angle_deg) % 180.0
            diffs.append(min(d, 180.0 - d))
        kept[ci] = (ti, 0 if diffs[0] <= diffs[1] else 1)
    return kept


def analyse(strands, tangles=()) -> tuple:
    """The knot analysis (`strands.knots`) of traced strands, with each group's plan; the tangles'
    confidences say which crossings are doubtful."""
    codes = {s.id: [(t, o) for t, o, _ in s.crossings] for s in strands}
    closed = {s.id: s.closed for s in strands}
    by_id = {s.id: s for s in strands}

    def position(sid, arc):
        st = by_id[sid]
        seg = np.hypot(*np.diff(st.points, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)]) * (st.length_px / max(float(seg.sum()), 1e-9))
        return (float(np.interp(arc, s, st.points[:, 0])), float(np.interp(arc, s, st.points[:, 1])))

    groups = []
    confidence = {i: float(t.confidence) for i, t in enumerate(tangles)}
    for g in knots.analyse(codes, closed, confidence):
        if g.verdict == "unknown":  # too many crossings to reduce (`knots.KNOT_MAX_CROSSINGS`): no plan either
            groups.append(g)
            continue
        entries = {sid: list(by_id[sid].crossings) for sid in g.strands}
        lengths = {sid: by_id[sid].length_px for sid in g.strands}
        groups.append(replace(g, plan=tuple(knots.plan(entries, closed, position, lengths))))
    return tuple(groups)


def knot_diagram(tracing: Tracing, tangles, trace=None, lines=()):
    """(tangles, strands, groups) of a tracing and the tangles labelled with it
    (`label_tangles`): the knot analysis, and the `strands` trace event (`lines`: the tangles not
    reported for a printed line through them, `printed_lines`)."""
    groups = analyse(tracing.strands, tangles)
    if trace is not None:
        kw = {"gaps": tracing.gaps, "dropped": tracing.dropped, "lines": tuple(lines)}
        trace("strands", strands=tracing.strands, groups=groups, tangles=tangles, **kw)
    return tangles, tracing.strands, groups


def for_tangles(image, params, tangles, mask=None, ws=None, trace=None):
    """The tracing for tangles another method found (`--method paper`): the strands method's wire
    mask, skeleton and crossing candidates (no cues), each tangle attached to the nearest
    candidate (`nearest_candidates`, within max(merge_radius_px, 2 tube widths)). Returns
    (tangles, strands, groups); a tangle with no candidate near keeps over_strand None."""
    from detector.common.convert import as_bgr8
    from detector.strands.method import wire_graph  # here: the method imports this module
    from detector.workspace import DEFAULT

    img = as_bgr8(image, params.max_megapixels)
    g = wire_graph(img, params, mask, ws or DEFAULT)  # the strands method's steps up to its candidates
    kept = nearest_candidates(tangles, g.candidates, max(params.merge_radius_px, 2.0 * g.width))
    tracing = trace_strands(g.graph, g.candidates, kept, g.radius_map, g.width, params, prob=g.probability)
    return knot_diagram(tracing, label_tangles(tangles, tracing, kept), trace)
