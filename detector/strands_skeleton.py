"""The `strands` method, step 2: the wires' centre lines as a one-pixel skeleton and its graph.

Thinning is Zhang and Suen's two-subiteration algorithm (CACM 1984) done with a lookup
table over the 8-neighbourhood code, so each subiteration is a handful of numpy operations
on the whole image (OpenCV's `ximgproc.thinning` is only in the contrib build). A last
sequential pass removes the staircase corners Zhang-Suen leaves, so that every pixel in the
middle of a line has exactly two neighbours and junctions are where three or more lines meet.

The graph: *junction clusters* (junction pixels with their skeleton neighbours, 8-connected)
and *branches* (the rest of the skeleton, 8-connected paths), each branch an ordered pixel
path with the cluster (or free end) at either end. Short spurs, the thinning's answer to a
bump on a tube's outline, are pruned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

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
        code |= b[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] << k
    return code


def zhang_suen(mask: np.ndarray, max_iterations: int = 1000) -> np.ndarray:
    """Thin a boolean mask to (mostly) one-pixel-wide lines.

    Only pixels with a background neighbour can go (an inner pixel has eight neighbours set),
    so each subiteration looks up the neighbourhood codes of those alone; all codes of a
    subiteration are read before any pixel is dropped, as the algorithm's parallel rule
    demands. The border pixels are found once, by an erosion; after that a pixel joins them
    only when a neighbour is dropped, so the work per subiteration follows the pixels on the
    outline, not the image's size."""
    out = np.zeros(mask.shape, bool)
    x0, y0, bw, bh = cv2.boundingRect(mask.view(np.uint8) if mask.dtype == bool else mask.astype(np.uint8))
    if bw == 0:
        return out
    y1, x1 = y0 + bh, x0 + bw
    img = np.pad(mask[y0:y1, x0:x1], 1).astype(np.uint8)  # a background frame: no bounds checks
    stride = img.shape[1]
    flat = img.reshape(-1)
    offsets = [dy * stride + dx for dy, dx in RING]
    inner = cv2.erode(img, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    border = np.flatnonzero(img & ~inner)  # set pixels with a background neighbour
    in_border = np.zeros_like(flat)
    in_border[border] = 1
    slot = np.empty(flat.shape, np.int64)  # for dropping repeats without sorting
    ring = np.array(offsets)
    for _ in range(max_iterations):
        changed = False
        for table in (_ZS1, _ZS2):
            if len(border) == 0:
                break
            drop = table[codes_at(flat, border, offsets)]
            if not drop.any():
                continue
            gone = border[drop]
            flat[gone] = 0
            changed = True
            # the border now: the old one less the dropped pixels, plus the set neighbours of those
            near = (gone[:, None] + ring[None, :]).ravel()
            near = near[(flat[near] != 0) & (in_border[near] == 0)]
            if len(near):
                # each pixel once: a repeated pixel keeps the one place its writes left in `slot`
                order = np.arange(len(near))
                slot[near] = order
                near = near[slot[near] == order]
                in_border[near] = 1
                border = np.concatenate([border[~drop], near])
            else:
                border = border[~drop]
        if not changed:
            break
    out[y0:y1, x0:x1] = img[1:-1, 1:-1].astype(bool)
    return out


def remove_staircases(skel: np.ndarray) -> np.ndarray:
    """Drop pixels that only thicken a line: two edge neighbours set that touch each other
    (N and E, say) while the pixel's neighbours stay one 8-connected group without it.
    Sequential, in raster order, because dropping two such pixels at once can cut a line."""
    pad = np.pad(skel, 1).astype(np.uint8)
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


def thin(mask: np.ndarray) -> np.ndarray:
    """One-pixel-wide skeleton of a boolean mask."""
    return remove_staircases(zhang_suen(mask))


# --- graph ---------------------------------------------------------------------------------------

@dataclass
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
    flat = np.zeros((h + 2) * stride, np.uint8)
    flat.reshape(h + 2, stride)[1:-1, 1:-1] = skel
    on = np.flatnonzero(flat)
    junction = on[POPCOUNT[codes_at(flat, on, offsets)] >= 3]
    # a cluster is the junction pixels plus their skeleton neighbours: what is left between
    # two clusters then never touches a branch of the other side diagonally
    near = (junction[:, None] + np.array(offsets)[None, :]).ravel()
    region = np.union1d(junction, near[flat[near] != 0])
    rx, ry = region % stride - 1, region // stride - 1
    region_img = np.zeros((h, w), np.uint8)
    region_img[ry, rx] = 1
    n_cl, cl = cv2.connectedComponents(region_img, connectivity=8)
    lab = cl[ry, rx]
    count = np.bincount(lab, minlength=n_cl)[1:]
    centres = np.stack([np.bincount(lab, rx, n_cl)[1:] / count, np.bincount(lab, ry, n_cl)[1:] / count], axis=1)
    rest = flat.copy()
    rest[region] = 0
    # OpenCV's labels give the branches their order
    _, br = cv2.connectedComponents(rest.reshape(h + 2, stride)[1:-1, 1:-1], connectivity=8)
    branches = []
    for path in _branch_paths(rest, on[rest[on] != 0], stride, offsets, br):
        ends = []
        for k, (x, y) in enumerate((path[0], path[-1])):
            nb = cl[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2]
            ids = [int(v) - 1 for v in np.unique(nb[nb > 0])]
            if k == 1 and len(ids) > 1 and ends[0] in ids:
                ids.remove(ends[0])  # a short branch between two clusters touches both at each end
            ends.append(ids[0] if ids else -1)
        branches.append(Branch(path, ends[0], ends[1]))
    # a cluster with a single branch is a blob at a line's end (what is left of a pruned
    # fork): that branch simply ends there
    degree = np.zeros(max(n_cl - 1, 0), int)
    for b in branches:
        for e in (b.start, b.end):
            if e >= 0:
                degree[e] += 1
    for b in branches:
        if b.start >= 0 and degree[b.start] == 1:
            b.start = -1
        if b.end >= 0 and degree[b.end] == 1:
            b.end = -1
    jp = np.stack([junction % stride - 1, junction // stride - 1], axis=1).astype(int).reshape(-1, 2)
    return Graph(skel, jp, cl, centres.reshape(-1, 2), branches)


def _branch_paths(flat: np.ndarray, on: np.ndarray, stride: int, offsets, labels: np.ndarray) -> list[np.ndarray]:
    """The branches (8-connected groups of the pixels `on`, ascending flat indices into the
    framed uint8 image `flat`) as (L, 2) int (x, y) paths, each from its first end (least x,
    then least y) to the other, in the order of their `labels` (an HxW label image of the
    same pixels); closed rings (no end) are left out.

    Junction pixels have three or more skeleton neighbours and are not among these, so every
    pixel here has at most two neighbours: a branch is a simple path, and walking it is
    following the one neighbour that is not the pixel just left."""
    if len(on) == 0:
        return []
    code = codes_at(flat, on, offsets)
    where = np.empty(flat.shape, np.int64)  # read only at set pixels, all of them written here
    where[on] = np.arange(len(on))
    nb = np.full((2, len(on)), -1, np.int64)  # the (up to two) neighbours, as indices into `on`
    for k, off in enumerate(offsets):
        i = np.flatnonzero((code >> k) & 1)
        slot = (nb[0, i] >= 0).astype(np.int64)
        nb[slot, i] = where[on[i] + off]
    xs, ys = on % stride - 1, on // stride - 1
    end = np.flatnonzero(POPCOUNT[code] <= 1)
    end = end[np.lexsort((ys[end], xs[end]))]
    nb0, nb1 = nb[0].tolist(), nb[1].tolist()
    seen = bytearray(len(on))
    walks = []
    for cur in end.tolist():
        if seen[cur]:
            continue  # the other end of a branch already walked
        walk, prev = [cur], -1
        seen[cur] = 1
        while True:
            a = nb0[cur]
            nxt = nb1[cur] if a == prev else a
            if nxt < 0:
                break
            walk.append(nxt)
            seen[nxt] = 1
            prev, cur = cur, nxt
        walks.append((int(labels[ys[cur], xs[cur]]), walk))
    walks.sort(key=lambda lw: lw[0])
    return [np.stack([xs[walk], ys[walk]], axis=1) for _, walk in walks]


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
            left_wire, hit = False, None
            for t in np.arange(1.0, r + max_gap_px + 2.0, 0.5):
                x, y = int(round(x0 + t * d[0])), int(round(y0 + t * d[1]))
                if not (0 <= x < w and 0 <= y < h):
                    break
                if not mask[y, x]:
                    left_wire = True
                elif left_wire:
                    hit = t
                    break
            if hit is None:
                continue
            if out is mask:
                out = mask.copy()
            x1, y1 = x0 + (hit + r) * d[0], y0 + (hit + r) * d[1]
            cv2.line(out.view(np.uint8), (int(x0), int(y0)), (int(round(x1)), int(round(y1))), 1,
                     max(1, int(round(1.6 * r))))
            bridges.append((float(x0), float(y0), float(x1), float(y1)))
    return out, bridges


def _is_spur(b: Branch) -> bool:
    """A branch that is not a piece of wire between two places: a free end hanging off a
    junction, a speck with two free ends, or a tiny loop from a junction back to itself (the
    thinning's fork at a slanted tube end or around a pinhole in the mask)."""
    return (b.start < 0) != (b.end < 0) or (b.start < 0 and b.end < 0) or b.start == b.end


def prune_spurs(mask_skel: np.ndarray, max_length: float, rounds: int = 3) -> tuple[np.ndarray, Graph]:
    """Remove spurs (see `_is_spur`) shorter than `max_length` px; repeat, since a spur removed
    can leave a shorter one. Returns (skeleton, graph)."""
    skel = mask_skel
    graph = build_graph(skel)
    for _ in range(rounds):
        spurs = [b for b in graph.branches if b.length < max_length and _is_spur(b)]
        if not spurs:
            break
        skel = skel.copy()
        for b in spurs:
            skel[b.path[:, 1], b.path[:, 0]] = False
        # the junction a spur hung off is now a thick bit of line: thin it again
        skel = thin(skel)
        graph = build_graph(skel)
    return skel, graph
