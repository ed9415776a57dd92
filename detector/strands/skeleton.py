"""The `strands` method, step 2: the wires' centre lines as a one-pixel skeleton and its graph.

Thinning is Zhang and Suen's two-subiteration algorithm (CACM 1984) done with a lookup
table over the 8-neighbourhood code, on lists of pixels (flat indices into the image with a
blank frame): each subiteration looks only at the pixels whose neighbourhood changed since
its table last looked (OpenCV's `ximgproc.thinning` is only in the contrib build). A last
sequential pass removes the staircase corners Zhang-Suen leaves, so that every pixel in the
middle of a line has exactly two neighbours and junctions are where three or more lines meet.

The graph: *junction clusters* (junction pixels with their skeleton neighbours, 8-connected)
and *branches* (the rest of the skeleton, 8-connected paths), each branch an ordered pixel
path with the cluster (or free end) at either end; one border-following call orders them all.
A cluster where only two branch ends meet is no junction (the fork's third line is a stub inside
the cluster): its two branches are joined into one through it (on a shallow crossing's bridge it
hid the crossing: photo development F1 88.1 -> 89.2%, issue 16 round 11).
Short spurs, the thinning's answer to a bump on a tube's outline, are pruned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from detector.workspace import DEFAULT

# Neighbour k of the 8-neighbourhood code, clockwise from north (Zhang-Suen's P2..P9): (dy, dx).
RING = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))


def _bits(code: int) -> list[int]:
    return [(code >> k) & 1 for k in range(8)]


def _components8(bits: list[int]) -> int:
    """8-connected groups among the set neighbours of a pixel (the pixel itself left out).

    Two neighbours touch when they are next to each other on the ring, or when both are
    edge neighbours (N, E, S, W) two places apart, i.e. diagonal to each other."""
    on = [k for k in range(8) if bits[k]]
    parent = {k: k for k in on}

    def root(k):
        while parent[k] != k:
            k = parent[k]
        return k

    for a in on:
        for b in on:
            if a < b:
                gap = min(b - a, 8 - (b - a))
                if gap == 1 or (gap == 2 and a % 2 == 0 and b % 2 == 0):
                    parent[root(a)] = root(b)
    return len({root(k) for k in on})


def _tables():
    zs1 = np.zeros(256, bool)
    zs2 = np.zeros(256, bool)
    comps = np.zeros(256, np.uint8)
    for code in range(256):
        p = _bits(code)  # p[0] = P2 (N), p[1] = P3 (NE), ... p[7] = P9 (NW)
        b = sum(p)
        a = sum(1 for k in range(8) if p[k] == 0 and p[(k + 1) % 8] == 1)
        n, e, s, w = p[0], p[2], p[4], p[6]
        ok = 2 <= b <= 6 and a == 1
        zs1[code] = ok and n * e * s == 0 and e * s * w == 0
        zs2[code] = ok and n * e * w == 0 and n * s * w == 0
        comps[code] = _components8(p)
    return zs1, zs2, comps


_ZS1, _ZS2, COMPONENTS = _tables()
POPCOUNT = np.array([bin(c).count("1") for c in range(256)], np.uint8)
_WEIGHTS = np.array([1 << k for k in range(8)], np.uint16)


def neighbour_code(img: np.ndarray) -> np.ndarray:
    """uint8 code of every pixel's 8 neighbours (bit k = RING[k] is set); outside counts as 0."""
    b = np.pad(img.astype(np.uint8), 1)
    h, w = img.shape
    code = np.zeros((h, w), np.uint8)
    for k, (dy, dx) in enumerate(RING):
        code |= b[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] << k
    return code


def zhang_suen(mask: np.ndarray, max_iterations: int = 1000, ws=DEFAULT) -> np.ndarray:
    """Thin a boolean mask to (mostly) one-pixel-wide lines: `zhang_suen_numpy`'s result, in C
    where it was built (`detector.workspace`)."""
    if ws.lib is None:
        return zhang_suen_numpy(mask, max_iterations)
    return _thin_bounding_box(
        mask, lambda img: ws.lib.zhang_suen(img, img.shape[0], img.shape[1], _ZS1_BYTES, _ZS2_BYTES, max_iterations)
    )


def zhang_suen_numpy(mask: np.ndarray, max_iterations: int = 1000) -> np.ndarray:
    """Thin a boolean mask to (mostly) one-pixel-wide lines.

    Each subiteration drops the pixels its table marks, all codes read before any pixel is
    dropped, as the algorithm's parallel rule demands. A pixel's fate depends on its
    neighbourhood alone, so a pixel a table has kept needs another look by that table only
    once a neighbour has gone: each table keeps a list of such pixels (at first every pixel
    with a background neighbour; an inner pixel, all eight neighbours set, never goes). The
    work per subiteration then follows what changed, not the image's size."""
    return _thin_bounding_box(mask, lambda img: _zhang_suen_in_place(img, max_iterations))


def _thin_bounding_box(mask: np.ndarray, thin_in_place) -> np.ndarray:
    """Run `thin_in_place` on the mask's bounding box with a blank frame (uint8 0/1: no bounds
    checks), and put the result back in an image of the mask's size."""
    out = np.zeros(mask.shape, bool)
    x0, y0, bw, bh = cv2.boundingRect(mask.view(np.uint8) if mask.dtype == bool else mask.astype(np.uint8))
    if bw == 0:
        return out
    img = framed(mask[y0 : y0 + bh, x0 : x0 + bw])
    thin_in_place(img)
    out[y0 : y0 + bh, x0 : x0 + bw] = img[1:-1, 1:-1].view(bool)
    return out


def framed(a: np.ndarray) -> np.ndarray:
    """uint8 0/1 copy of a 2-D boolean mask with a blank one-pixel frame around it."""
    out = np.zeros((a.shape[0] + 2, a.shape[1] + 2), np.uint8)
    out[1:-1, 1:-1] = a
    return out


def _zhang_suen_in_place(img: np.ndarray, max_iterations: int) -> None:
    """`zhang_suen_numpy` on a framed uint8 0/1 image, in place."""
    stride = img.shape[1]
    flat = img.reshape(-1)
    offsets = [dy * stride + dx for dy, dx in RING]
    ring = np.array(offsets)
    inner = cv2.erode(img, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    border = np.flatnonzero(img & ~inner)
    tables = (_ZS1, _ZS2)
    todo = [border, border.copy()]  # per table: the pixels to look at again
    listed = [np.zeros_like(flat), np.zeros_like(flat)]
    for t in (0, 1):
        listed[t][border] = 1
    slot = np.empty(flat.shape, np.int64)  # for dropping repeats without sorting
    for _ in range(max_iterations):
        changed = False
        for t in (0, 1):
            look = todo[t]
            listed[t][look] = 0
            todo[t] = look[:0]
            look = look[flat[look] != 0]
            drop = tables[t][codes_at(flat, look, offsets)]
            if not drop.any():
                continue
            gone = look[drop]
            flat[gone] = 0
            changed = True
            near = (gone[:, None] + ring[None, :]).ravel()
            near = near[flat[near] != 0]
            # each pixel once: a repeated pixel keeps the one place its writes left in `slot`
            order = np.arange(len(near))
            slot[near] = order
            near = near[slot[near] == order]
            for u in (0, 1):
                new = near[listed[u][near] == 0]
                listed[u][new] = 1
                todo[u] = np.concatenate([todo[u], new])
        if not changed:
            break


def remove_staircases(skel: np.ndarray, ws=DEFAULT) -> np.ndarray:
    """Drop pixels that only thicken a line: two edge neighbours set that touch each other
    (N and E, say) while the pixel's neighbours stay one 8-connected group without it.
    Sequential, in raster order, because dropping two such pixels at once can cut a line.
    In C where it was built (`detector.workspace`), else `remove_staircases_numpy`."""
    if ws.lib is None:
        return remove_staircases_numpy(skel)
    pad = framed(skel)
    ws.lib.remove_staircases(pad, pad.shape[0], pad.shape[1], _STAIR_BYTES)
    return pad[1:-1, 1:-1].astype(bool)


def remove_staircases_numpy(skel: np.ndarray) -> np.ndarray:
    """`remove_staircases` in numpy and Python: the candidates found at once, then one by one."""
    pad = framed(skel)
    stride = pad.shape[1]
    flat = pad.reshape(-1)
    offsets = [dy * stride + dx for dy, dx in RING]
    on = np.flatnonzero(flat)  # raster order
    code = codes_at(flat, on, offsets)
    cand = on[(COMPONENTS[code] == 1) & _IS_CORNER[code]]
    px = bytearray(flat.tobytes())  # plain bytes: the sequential loop reads them one by one
    for i in cand.tolist():
        c = 0
        for k in range(8):
            if px[i + offsets[k]]:
                c |= 1 << k
        if COMPONENTS[c] == 1 and _IS_CORNER[c]:
            px[i] = 0
    return np.frombuffer(px, np.uint8).reshape(pad.shape)[1:-1, 1:-1].astype(bool)


def codes_at(flat: np.ndarray, idx: np.ndarray, offsets) -> np.ndarray:
    """Neighbourhood codes (as `neighbour_code`) of the pixels at flat indices `idx` of a
    zero-framed uint8 0/1 image, `offsets` the flat offsets of RING."""
    code = np.zeros(len(idx), np.uint8)
    for k, off in enumerate(offsets):
        code |= flat[idx + off] << k
    return code


def _corner_table():
    t = np.zeros(256, bool)
    for code in range(256):
        p = _bits(code)
        n, e, s, w = p[0], p[2], p[4], p[6]
        t[code] = sum(p) >= 2 and bool((n and e) or (e and s) or (s and w) or (w and n))
    return t


_IS_CORNER = _corner_table()
# the tables as C reads them: one byte per code
_ZS1_BYTES, _ZS2_BYTES = _ZS1.astype(np.uint8).tobytes(), _ZS2.astype(np.uint8).tobytes()
_STAIR_BYTES = ((COMPONENTS == 1) & _IS_CORNER).astype(np.uint8).tobytes()


def distance_to_background(mask: np.ndarray) -> np.ndarray:
    """float32 distance of every pixel of a boolean mask to the nearest background pixel
    (OpenCV's 5x5 chamfer, DIST_L2), 0 off the mask: half the tube width on a centre line.

    Computed over the mask's bounding box and two pixels more, the rest being 0: a chamfer
    step moves at most two pixels, so every path to background beyond that margin crosses it,
    and the distances are those of the whole image."""
    out = np.zeros(mask.shape, np.float32)
    m = mask.view(np.uint8)
    x, y, bw, bh = cv2.boundingRect(m)
    if bw == 0:
        return out
    h, w = mask.shape
    x0, y0, x1, y1 = max(x - 2, 0), max(y - 2, 0), min(x + bw + 2, w), min(y + bh + 2, h)
    crop = np.ascontiguousarray(m[y0:y1, x0:x1])
    if (x0, y0, x1, y1) == (0, 0, w, h) and crop.all():
        # no background pixel at all (a mask of all ones): OpenCV's distances would be 3.4e38
        # ("none"), which overflow the medians taken of them; the image's edge is the background
        crop = cv2.copyMakeBorder(crop, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
        out[:] = cv2.distanceTransform(crop, cv2.DIST_L2, 5)[1:-1, 1:-1]
        return out
    out[y0:y1, x0:x1] = cv2.distanceTransform(crop, cv2.DIST_L2, 5)
    return out


def thin(mask: np.ndarray, ws=DEFAULT) -> np.ndarray:
    """One-pixel-wide skeleton of a boolean mask."""
    return remove_staircases(zhang_suen(mask, ws=ws), ws)


# --- graph ---------------------------------------------------------------------------------------


@dataclass(slots=True)  # thousands are made on a cluttered image
class Branch:
    """A skeleton path between two ends; an end is a junction cluster id or -1 (a free end)."""

    path: np.ndarray  # (L, 2) int (x, y), ordered from `start` to `end`
    start: int
    end: int

    @property
    def length(self) -> int:
        return len(self.path)


@dataclass
class Graph:
    skeleton: np.ndarray  # bool HxW
    junction_pixels: np.ndarray  # (J, 2) int (x, y): skeleton pixels with 3 or more skeleton neighbours
    cluster_labels: np.ndarray  # int32 HxW: 1.. = junction cluster id + 1, 0 elsewhere
    cluster_centres: np.ndarray  # (C, 2) float (x, y)
    branches: list[Branch]

    def degree(self, cluster: int) -> int:
        """Branch ends at a cluster (a loop from and back to it counts twice)."""
        return sum((b.start == cluster) + (b.end == cluster) for b in self.branches)

    def endpoints(self) -> np.ndarray:
        """(E, 2) float (x, y) of the free ends."""
        pts = [b.path[0] for b in self.branches if b.start < 0] + [b.path[-1] for b in self.branches if b.end < 0]
        return np.array(pts, float).reshape(-1, 2)


def build_graph(skel: np.ndarray) -> Graph:
    """Junction clusters and ordered branches of a one-pixel skeleton.

    Works on the skeleton's pixels (flat indices into the image with a blank frame) rather
    than on whole images: a skeleton is a small share of the image."""
    h, w = skel.shape
    stride = w + 2
    offsets = [dy * stride + dx for dy, dx in RING]
    img = framed(skel)
    flat = img.reshape(-1)
    on = set_pixels(img)
    junction = on[POPCOUNT[codes_at(flat, on, offsets)] >= 3]
    # a cluster is the junction pixels plus their skeleton neighbours: what is left between
    # two clusters then never touches a branch of the other side diagonally
    near = (junction[:, None] + np.array(offsets)[None, :]).ravel()
    region = np.union1d(junction, near[flat[near] != 0])
    rx, ry = region % stride - 1, region // stride - 1
    lab = cluster_labels(region, rx, ry, offsets, w)
    n_cl = int(lab.max(initial=0)) + 1
    cl = np.zeros((h, w), np.int32)
    cl[ry, rx] = lab
    count = np.bincount(lab, minlength=n_cl)[1:]
    centres = np.stack([np.bincount(lab, rx, n_cl)[1:] / count, np.bincount(lab, ry, n_cl)[1:] / count], axis=1)
    rest = flat.copy()
    rest[region] = 0
    paths, tips = _branch_paths(rest, on[rest[on] != 0], stride, offsets)
    starts, ends = (np.array(v, np.int64) for v in _branch_ends(cl, tips))
    # a cluster with a single branch is a blob at a line's end (what is left of a pruned
    # fork): that branch simply ends there (a cluttered image has thousands of branches: in
    # numpy, not branch by branch)
    degree = np.bincount(np.concatenate([starts[starts >= 0], ends[ends >= 0]]), minlength=max(n_cl - 1, 0))
    starts, ends = (
        np.where((v >= 0) & (degree[np.maximum(v, 0)] == 1), -1, v) if len(degree) else v for v in (starts, ends)
    )
    jp = np.stack([junction % stride - 1, junction // stride - 1], axis=1).astype(int).reshape(-1, 2)
    through = _pass_through(starts, ends, degree)
    starts, ends = starts.tolist(), ends.tolist()
    if through:
        return _dissolved(skel, cl, centres.reshape(-1, 2), jp, paths, starts, ends, through, lab, rx, ry)
    branches = [Branch(path, a, b) for path, a, b in zip(paths, starts, ends)]
    return Graph(skel, jp, cl, centres.reshape(-1, 2), branches)


def _pass_through(starts: np.ndarray, ends: np.ndarray, degree: np.ndarray) -> dict[int, list[tuple[int, int]]]:
    """The clusters where exactly two branch ends meet (`degree`: branch ends per cluster), of two
    branches: {cluster: [(branch, side), (branch, side)]} (side 0: the branch's start, 1: its end).
    Such a cluster is no junction but a fork whose third line is shorter than the cluster (the
    thinning's stub at a bump or at the corner of a crossing's band): the two branches are one line
    through it. Only the branches at such clusters are looked at, in Python."""
    if not len(degree) or not (degree == 2).any():
        return {}
    two = np.flatnonzero(degree == 2)
    at: dict[int, list[tuple[int, int]]] = {}
    for bi in np.flatnonzero(np.isin(starts, two) | np.isin(ends, two)).tolist():
        for side, c in enumerate((int(starts[bi]), int(ends[bi]))):
            if c >= 0 and degree[c] == 2:
                at.setdefault(c, []).append((bi, side))
    return {c: e for c, e in at.items() if e[0][0] != e[1][0]}  # not a loop from the cluster back to it


def _dissolved(skel, cl, centres, jp, paths, starts, ends, through, lab, rx, ry) -> Graph:
    """The graph with the pass-through clusters `through` (`_pass_through`) dissolved: the
    branches on either side of each joined into one, through the cluster's pixels by the
    shortest 8-connected step, the rest of its pixels (the stub) off the skeleton, and the
    other clusters numbered afresh."""
    pix: dict[int, set[tuple[int, int]]] = {c: set() for c in through}
    for k in np.flatnonzero(np.isin(lab, np.fromiter(through, np.int64) + 1)).tolist():
        pix[int(lab[k]) - 1].add((int(rx[k]), int(ry[k])))
    skel = skel.copy()
    done: set[int] = set()
    merged: dict[int, tuple[np.ndarray, int, int]] = {}  # first branch of a chain -> its path and ends
    gone: set[int] = set()

    def far(link):  # the end of a chain's branch (branch, forward) away from the chain's first branch
        return ends[link[0]] if link[1] else starts[link[0]]

    def near(link):
        return starts[link[0]] if link[1] else ends[link[0]]

    def beyond(tip, link, chain):
        """The other (branch, side) at pass-through cluster `tip` past `link`'s branch, marking
        `tip` done; None where `tip` is no such cluster, is done, or closes a ring of them."""
        if tip not in through or tip in done:
            return None
        done.add(tip)
        (x0, y0), (x1, y1) = through[tip]
        nxt = (x1, y1) if x0 == link[0] else (x0, y0)
        return None if any(nxt[0] == b for b, _ in chain) else nxt

    for c0 in through:
        if c0 in done:
            continue
        # the chain of branches through pass-through clusters, grown from c0 both ways; a
        # branch's `forward`: it runs from its start to its end along the chain
        done.add(c0)
        (b0, s0), (b1, s1) = through[c0]
        chain, joints = [(b0, s0 == 1), (b1, s1 == 0)], [c0]
        while (nxt := beyond(tip := far(chain[-1]), chain[-1], chain)) is not None:
            joints.append(tip)
            chain.append((nxt[0], nxt[1] == 0))  # its start at the joint
        while (nxt := beyond(tip := near(chain[0]), chain[0], chain)) is not None:
            joints.insert(0, tip)
            chain.insert(0, (nxt[0], nxt[1] == 1))  # its end at the joint
        parts = []
        for k, (bi, fwd) in enumerate(chain):
            path = paths[bi] if fwd else paths[bi][::-1]
            if k:
                step = _step_through(parts[-1][-1], path[0], pix[joints[k - 1]])
                for x, y in pix[joints[k - 1]] - {tuple(p) for p in step.tolist()}:
                    skel[y, x] = False
                parts.append(step)
            parts.append(path)
        (hb, hf), (tb, tf) = chain[0], chain[-1]
        head = starts[hb] if hf else ends[hb]
        tail = ends[tb] if tf else starts[tb]
        merged[chain[0][0]] = (np.concatenate(parts), head, tail)
        gone.update(b for b, _ in chain[1:])
    keep = np.ones(len(centres) + 1, bool)
    keep[np.fromiter(done, np.int64) + 1] = False
    lut = np.where(keep, np.cumsum(keep) - 1, 0).astype(np.int32)  # old label -> new label, 0: none
    cl[ry, rx] = lut[lab]  # build_graph's own image: relabelled in place
    new_id = lambda c: int(lut[c + 1]) - 1 if c >= 0 else -1  # noqa: E731
    branches = []
    for bi, path in enumerate(paths):
        if bi in gone:
            continue
        path, a, b = merged.get(bi, (path, starts[bi], ends[bi]))
        branches.append(Branch(path, new_id(a), new_id(b)))
    jp = jp[cl[jp[:, 1], jp[:, 0]] > 0] if len(jp) else jp
    return Graph(skel, jp, cl, centres[keep[1:]], branches)


_STEPS = RING[0::2] + RING[1::2]  # the straight steps first: of two shortest ways, the one along the line


def _step_through(p: np.ndarray, q: np.ndarray, cluster: set[tuple[int, int]]) -> np.ndarray:
    """The pixels of `cluster` on a shortest 8-connected way from pixel `p` to pixel `q` (both
    outside it, each next to it), as (K, 2) int (x, y); breadth first: a cluster is a few pixels."""
    start, goal = (int(p[0]), int(p[1])), (int(q[0]), int(q[1]))
    prev: dict[tuple[int, int], tuple[int, int] | None] = {start: None}
    frontier = [start]
    while frontier and goal not in prev:
        nxt = []
        for x, y in frontier:
            for dy, dx in _STEPS:
                v = (x + dx, y + dy)
                if v not in prev and (v in cluster or v == goal):
                    prev[v] = (x, y)
                    nxt.append(v)
        frontier = nxt
    if goal not in prev:  # not joined through the cluster (cannot happen on a thinned skeleton)
        return np.zeros((0, 2), np.int64)
    way, v = [], prev[goal]
    while v is not None and v != start:
        way.append(v)
        v = prev[v]
    return np.array(way[::-1], np.int64).reshape(-1, 2)


def cluster_labels(region: np.ndarray, x: np.ndarray, y: np.ndarray, offsets, width: int) -> np.ndarray:
    """Labels 1.. of the 8-connected groups of the pixels `region` (ascending flat indices into
    the framed image, at image coordinates x, y), numbered as cv2.connectedComponents numbers
    them (see `_branch_paths`: by the first 2x2 block, in raster order of blocks, holding a pixel
    of the group). Labelling the few junction pixels themselves, rather than a whole image of
    them, is most of build_graph's saving on a large image."""
    n = len(region)
    if n == 0:
        return np.zeros(0, np.int32)
    near = region[:, None] + np.asarray(offsets)[None, :]
    at = np.minimum(np.searchsorted(region, near), n - 1)
    i, k = np.nonzero(region[at] == near)
    j = at[i, k]
    label = np.arange(n)
    while True:  # the least index in each group: propagated along the links, then shortcut
        new = label.copy()
        np.minimum.at(new, i, label[j])
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    roots, group = np.unique(label, return_inverse=True)
    first_block = np.full(len(roots), np.iinfo(np.int64).max)
    np.minimum.at(first_block, group, (y // 2) * ((width + 1) // 2) + x // 2)
    rank = np.empty(len(roots), np.int64)
    rank[np.argsort(first_block, kind="stable")] = np.arange(1, len(roots) + 1)
    return rank[group].astype(np.int32)


def set_pixels(img: np.ndarray) -> np.ndarray:
    """Flat indices of the nonzero pixels of a 2-D uint8 image, ascending: np.flatnonzero's
    answer, from OpenCV's scan (many times faster on a sparse image)."""
    pts = cv2.findNonZero(img)
    if pts is None:
        return np.zeros(0, np.int64)
    pts = pts.reshape(-1, 2).astype(np.int64)
    return pts[:, 1] * img.shape[1] + pts[:, 0]


def _branch_ends(cl: np.ndarray, tips: np.ndarray) -> tuple[list[int], list[int]]:
    """The junction cluster at each end of each path, from the paths' first and last pixels
    (`tips`, (2B, 2), interleaved): the lowest cluster id next to its first pixel, and next to
    its last pixel the lowest other than the first end's (a short branch between two clusters
    touches both at each end); -1 where none is next to it."""
    if not len(tips):
        return [], []
    h, w = cl.shape
    ring = np.array([(dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    x = np.clip(tips[:, None, 0] + ring[None, :, 0], 0, w - 1)  # clipping repeats a pixel of the window
    y = np.clip(tips[:, None, 1] + ring[None, :, 1], 0, h - 1)
    ids = cl[y, x].astype(np.int64) - 1  # -1: not a cluster
    big = np.iinfo(np.int64).max
    masked = np.where(ids >= 0, ids, big)
    lowest = masked.min(axis=1)
    second = np.where(masked > lowest[:, None], masked, big).min(axis=1)  # the next lowest
    start = np.where(lowest[0::2] < big, lowest[0::2], -1)
    lo_end, second_end = lowest[1::2], second[1::2]
    end = np.where((lo_end == start) & (second_end < big), second_end, lo_end)
    end = np.where(end < big, end, -1)
    return start.tolist(), end.tolist()


def _branch_paths(flat: np.ndarray, on: np.ndarray, stride: int, offsets) -> tuple[list[np.ndarray], np.ndarray]:
    """The branches (8-connected groups of the pixels `on`, ascending flat indices into the
    framed uint8 image `flat`) as (L, 2) int (x, y) paths, each from its first end (least x,
    then least y) to the other, in the order OpenCV's connectedComponents (8-connected) numbers
    them: by the first 2x2 block, in raster order of blocks, that holds a pixel of the branch
    (checked against its labels on the skeletons of 90 photos and 200 random images; computed
    here from the traced pixels, without labelling the image); closed rings (no end) are left
    out.

    Junction pixels have three or more skeleton neighbours and are not among these, so every
    pixel here has at most two neighbours: a branch is a simple path. Its traced border runs
    along it from one end to the other and back (2 L - 2 steps), so the path is the L steps
    of the border from its first end: one border-following call orders every branch. Also
    returned: the paths' first and last pixels, (2B, 2) interleaved (a cluttered image has
    thousands of paths: taken in one step, not path by path)."""
    if len(on) == 0:
        return [], np.zeros((0, 2), np.int64)
    is_end = np.zeros(flat.shape, bool)
    is_end[on[POPCOUNT[codes_at(flat, on, offsets)] <= 1]] = True
    contours, _ = cv2.findContours(flat.reshape(-1, stride), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return [], np.zeros((0, 2), np.int64)
    length = np.fromiter(map(len, contours), np.int64, len(contours))
    head = np.cumsum(length) - length
    pts = np.concatenate(contours).reshape(-1, 2).astype(np.int64) - 1  # image (x, y), frame removed
    owner = np.repeat(np.arange(len(contours)), length)
    at_end = np.flatnonzero(is_end[(pts[:, 1] + 1) * stride + pts[:, 0] + 1])
    at_end = at_end[np.lexsort((pts[at_end, 1], pts[at_end, 0], owner[at_end]))]
    which, first = np.unique(owner[at_end], return_index=True)  # contours with an end: not rings
    start = at_end[first]
    block = (pts[:, 1] // 2) * ((stride - 1) // 2) + pts[:, 0] // 2  # blocks of the unframed image
    order = np.argsort(np.minimum.reduceat(block, head)[which], kind="stable")
    which, start = which[order], start[order]
    n = length[which] // 2 + 1
    step = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    idx = np.repeat(head[which], n) + (np.repeat(start - head[which], n) + step) % np.repeat(length[which], n)
    ordered, cum = pts[idx], np.cumsum(n)
    tips = np.stack([ordered[cum - n], ordered[cum - 1]], axis=1).reshape(-1, 2)
    ends = cum.tolist()
    return [
        ordered[a:b] for a, b in zip([0] + ends[:-1], ends)
    ], tips  # np.split's views, without its per-piece overhead


def bridge_gaps(mask: np.ndarray, graph: Graph, radius_map: np.ndarray, max_gap_px: float):
    """Close the gap a dark rim or shadow leaves between a tube that goes under another and
    the tube on top: where a free skeleton end, looking straight on, meets wire again after at
    most `max_gap_px` of background, paint the tube on across the gap. Returns (mask,
    bridges), bridges as (x0, y0, x1, y1) segments; the mask is a new array only if changed."""
    h, w = mask.shape
    bridges = []
    out = mask
    for b in graph.branches:
        for at_end in (False, True):
            if (b.end if at_end else b.start) >= 0 or b.length < 4:
                continue
            path = b.path[::-1] if at_end else b.path  # path[0] is the free end
            x0, y0 = path[0]
            r = float(radius_map[y0, x0]) or 1.0
            back = path[min(len(path) - 1, max(3, int(3 * r)))]
            d = (path[0] - back).astype(float)
            n = math.hypot(*d)
            if n == 0:
                continue
            d /= n
            # look straight on in half-pixel steps, up to the image's edge: the first wire
            # pixel after the first background pixel is the far side of the gap
            ts = np.arange(1.0, r + max_gap_px + 2.0, 0.5)
            xs, ys = np.round(x0 + ts * d[0]).astype(np.int64), np.round(y0 + ts * d[1]).astype(np.int64)
            inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
            stop = len(ts) if inside.all() else int(np.argmin(inside))
            on = mask[ys[:stop], xs[:stop]]
            off = np.flatnonzero(~on)
            after = np.flatnonzero(on[off[0] :]) if len(off) else off
            if not len(after):
                continue
            hit = ts[off[0] + after[0]]
            if out is mask:
                out = mask.copy()
            x1, y1 = x0 + (hit + r) * d[0], y0 + (hit + r) * d[1]
            cv2.line(
                out.view(np.uint8), (int(x0), int(y0)), (int(round(x1)), int(round(y1))), 1, max(1, int(round(1.6 * r)))
            )
            bridges.append((float(x0), float(y0), float(x1), float(y1)))
    return out, bridges


def _is_spur(b: Branch) -> bool:
    """A branch that is not a piece of wire between two places: a free end hanging off a
    junction, a speck with two free ends, or a tiny loop from a junction back to itself (the
    thinning's fork at a slanted tube end or around a pinhole in the mask)."""
    return (b.start < 0) != (b.end < 0) or (b.start < 0 and b.end < 0) or b.start == b.end


def prune_spurs(
    mask_skel: np.ndarray, max_length: float, rounds: int = 3, ws=DEFAULT, graph: Graph | None = None
) -> tuple[np.ndarray, Graph]:
    """Remove spurs (see `_is_spur`) shorter than `max_length` px; repeat, since a spur removed
    can leave a shorter one. `graph`: the skeleton's graph, if built already. Returns (skeleton, graph)."""
    skel = mask_skel
    graph = build_graph(skel) if graph is None else graph
    for _ in range(rounds):
        spurs = [b for b in graph.branches if b.length < max_length and _is_spur(b)]
        if not spurs:
            break
        skel = skel.copy()
        for b in spurs:
            skel[b.path[:, 1], b.path[:, 0]] = False
        # the junction a spur hung off is now a thick bit of line: thin it again
        skel = thin(skel, ws)
        graph = build_graph(skel)
    return skel, graph
