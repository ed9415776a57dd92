"""Evaluation data sets behind one loader: `load_dataset(path) -> list[Sample]`.

Two kinds of folder are understood:

- synthetic sets written by `tangle_viz.scenes.synth` (a ``dataset.json`` index, or ``imgNNNN.json``
  truth files beside the images): the truth is exact, read from the JSON.
- instance-label sets like mBEST's (``SET/images/imgN.jpg`` + ``SET/labels/imgN.png``, uint8,
  0 background, 1..k strand id), or a folder of such sets. Their crossings are derived from
  the labels (`crossings_from_labels`):

  * two different strands: where strand A lies on strand B, the crossing pixels carry A's id
    and B's mask has a gap. Each gap shows in B's skeleton as two free ends that face each
    other across A; the crossing is the middle of A's part of the line joining them, A over B.
  * a strand crossing itself: the label is one id throughout, so the skeleton has an
    X-shaped junction (two forks joined by a short bridge, merged here). The labels cannot say
    which branch is on top: such crossings have ``over = under = None`` (detection only).

- one's own photos (`tangle_viz.evaluation.own_labels`): a mask per wire (``NAME_mask_0.png``,
  ...) beside each image, or a ``crossings.json`` of crossings labelled by hand.

Every crossing has the same fields as a synthetic one (x, y, over, under, over_angle_deg,
under_angle_deg, self), see `TruthCrossing.to_json`. Strand ids are the label values (or the
synthetic ``id``s, which follow the same convention).

Skeletons are Zhang-Suen thinning in numpy (OpenCV's thinning lives in the contrib module,
absent from the headless wheels).
"""

from __future__ import annotations

import glob
import itertools
import json
import math
import os
import re
from dataclasses import dataclass, field

import cv2
import numpy as np

from tangle_viz.errors import InputError, shown
from tangle_viz.imageio import read_image


@dataclass(frozen=True)
class TruthCrossing:
    """One true crossing. Angles: strand directions in image coordinates, degrees in [0, 180)."""

    x: float  # px, column
    y: float  # px, row
    over: int | None  # id of the strand on top; None when the truth cannot tell
    under: int | None  # id of the strand below; None when the truth cannot tell
    over_angle_deg: float | None  # None when over/under is unknown
    under_angle_deg: float | None
    self_crossing: bool  # a strand crossing itself
    strands: tuple[int, ...] = ()  # ids of the strands that meet: (over, under) or (id,)
    branch_angles_deg: tuple[float, ...] = ()  # both directions, whether or not over is known

    def to_json(self) -> dict:
        r = lambda v: None if v is None else round(float(v), 2)  # noqa: E731
        return {
            "x": r(self.x),
            "y": r(self.y),
            "over": self.over,
            "under": self.under,
            "over_angle_deg": r(self.over_angle_deg),
            "under_angle_deg": r(self.under_angle_deg),
            "self": self.self_crossing,
            "strands": list(self.strands),
        }


@dataclass(frozen=True)
class Truth:
    width: int
    height: int
    crossings: tuple[TruthCrossing, ...]
    strand_ids: tuple[int, ...] = ()
    source: str = ""  # "synth" (drawn, exact) or "labels" (derived from instance labels)
    label_path: str | None = None
    extra: dict = field(default_factory=dict, compare=False)  # e.g. the synthetic scene description
    error: str | None = field(default=None, compare=False)  # labels of this image that cannot be used: its error


@dataclass(frozen=True)
class Sample:
    image_path: str
    truth: Truth


# --- loading ----------------------------------------------------------------------------------


def load_dataset(path, limit: int | None = None, max_megapixels: float | None = None) -> list[Sample]:
    """All samples of the data set at `path` (see the module docstring for the layouts).

    `limit` keeps the first samples only (per label set when `path` holds several); label
    images and masks above `max_megapixels` are refused (`imageio.read_image`).
    Raises ValueError when `path` is not a data set.
    """
    path = os.fspath(path)
    if os.path.isfile(path) and os.path.basename(path) == "dataset.json":
        return _load_synth(os.path.dirname(path) or ".", limit)
    if not os.path.isdir(path):
        raise ValueError(f"no such data set folder: {shown(path)}")
    if os.path.isfile(os.path.join(path, "dataset.json")) or glob.glob(os.path.join(path, "img*.json")):
        return _load_synth(path, limit)
    if _is_label_set(path):
        return _load_label_set(path, limit, max_megapixels)
    from tangle_viz.evaluation import own_labels

    if own_labels.is_crossings_set(path):
        return own_labels.load_crossings_json(path, limit)
    if own_labels.is_mask_set(path):
        return own_labels.load_mask_set(path, limit, max_megapixels)
    subsets = sorted(d for d in glob.glob(os.path.join(path, "*")) if os.path.isdir(d) and _is_label_set(d))
    if subsets:
        return [s for d in subsets for s in _load_label_set(d, limit, max_megapixels)]
    raise ValueError(
        f"not a data set (no dataset.json, img*.json, images/+labels/, crossings.json or NAME_mask_0.png): {path}"
    )


def _numeric_key(p: str):
    m = re.search(r"(\d+)\D*$", os.path.basename(p))
    return (int(m.group(1)) if m else -1, os.path.basename(p))


def _load_synth(folder: str, limit) -> list[Sample]:
    index = os.path.join(folder, "dataset.json")
    if os.path.isfile(index):
        try:
            with open(index) as f:
                truth_files = [os.path.join(folder, e["truth"]) for e in json.load(f)["images"]]
        except (OSError, ValueError, KeyError, TypeError, RecursionError) as e:
            raise ValueError(f"bad data set index {index}: {e}") from None
    else:
        truth_files = sorted(glob.glob(os.path.join(folder, "img*.json")), key=_numeric_key)
    samples = []
    for tf in truth_files[:limit]:
        try:
            with open(tf) as f:
                t = json.load(f)
            samples.append(_synth_sample(folder, t))
        except (OSError, ValueError, KeyError, TypeError, RecursionError) as e:
            raise ValueError(f"bad truth file {tf}: {e}") from None
    return samples


def _finite(obj: dict, key: str, optional: bool = False) -> float | None:
    """obj[key] as a float; a ValueError naming the key unless it is a finite number (or None when `optional`)."""
    v = obj[key]
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{key} must be a finite number, got {json.dumps(v)[:40]}")
    return float(v)


def _objects(t: dict, key: str, default=None) -> list[dict]:
    """t[key] (missing: `default`, else a KeyError), which must be a list of JSON objects."""
    items = t[key] if default is None else t.get(key, default)
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ValueError(f"{key} must be a list of objects, got {json.dumps(items)[:40]}")
    return items


def _synth_sample(folder: str, t: dict) -> Sample:
    if not isinstance(t, dict):
        raise ValueError("expected a JSON object")
    crossings = []
    for c in _objects(t, "crossings"):
        is_self = bool(c.get("self", c["over"] == c["under"]))
        over, under = _finite(c, "over_angle_deg", optional=True), _finite(c, "under_angle_deg", optional=True)
        crossings.append(
            TruthCrossing(
                _finite(c, "x"),
                _finite(c, "y"),
                c["over"],
                c["under"],
                over,
                under,
                is_self,
                (c["over"],) if is_self else (c["over"], c["under"]),
                (over, under),
            )
        )
    label = os.path.join(folder, t["label"]) if t.get("label") else None
    width, height = _finite(t, "width"), _finite(t, "height")
    if not (width >= 1 and height >= 1 and width.is_integer() and height.is_integer()):
        raise ValueError(f"width and height must be whole numbers of pixels, got {width:g}x{height:g}")
    # a strand's description without its centre line (the points take about 100 KB an image as
    # Python floats, and an evaluation of thousands of images would hold them all), with the
    # number of pieces of it the picture shows
    strands = []
    for s in _objects(t, "strands", []):
        d = {k: v for k, v in s.items() if k != "points"}
        if "points" in s and "thickness" in s:
            d["pieces"] = pieces_in_frame(s["points"], _finite(s, "thickness"), int(width), int(height))
        strands.append(d)
    truth = Truth(
        int(width),
        int(height),
        tuple(crossings),
        tuple(s["id"] for s in strands),
        "synth",
        label,
        {"scene": t.get("scene", {}), "strands": strands, **({"knot": t["knot"]} if "knot" in t else {})},
    )
    return Sample(os.path.join(folder, t["image"]), truth)


MIN_PIECE_WIDTHS = 2.0  # a stretch of a wire in the picture shorter than this many widths is no piece


def pieces_in_frame(points, thickness: float, width: int, height: int) -> int:
    """How many pieces of a drawn wire (its centre line `points`, (x, y) px) the picture shows:
    the runs of its centre line where some of the tube is inside the image (the centre line
    within half the `thickness` of it), each at least `MIN_PIECE_WIDTHS` times the thickness
    long. A wire that leaves the picture and comes back is two; one that runs along the edge,
    its centre line just outside, stays one; a closed one (its last point its first) that the
    edge cuts, one run fewer."""
    p = np.asarray(points, float).reshape(-1, 2)
    if not len(p):
        return 0
    r = 0.5 * thickness
    x, y = p[:, 0], p[:, 1]
    inside = (x > -0.5 - r) & (x < width - 0.5 + r) & (y > -0.5 - r) & (y < height - 0.5 + r)
    step = np.r_[0.0, np.hypot(*np.diff(p, axis=0).T)]
    runs, start = [], None  # (first, last) point index of each run inside
    for i, ok in enumerate(inside.tolist()):
        if ok and start is None:
            start = i
        if not ok and start is not None:
            runs.append((start, i - 1))
            start = None
    if start is not None:
        runs.append((start, len(p) - 1))
    lengths = [float(step[a + 1 : b + 1].sum()) for a, b in runs]
    closed = len(p) > 2 and np.hypot(*(p[0] - p[-1])) <= 1.0
    if closed and len(runs) > 1 and runs[0][0] == 0 and runs[-1][1] == len(p) - 1:
        lengths = [lengths[0] + lengths[-1], *lengths[1:-1]]  # the run through the first point is one
    return sum(length >= MIN_PIECE_WIDTHS * thickness for length in lengths)


def _is_label_set(folder: str) -> bool:
    return os.path.isdir(os.path.join(folder, "images")) and os.path.isdir(os.path.join(folder, "labels"))


def _load_label_set(folder: str, limit, max_megapixels=None) -> list[Sample]:
    images = sorted(
        (p for p in glob.glob(os.path.join(folder, "images", "*")) if p.lower().endswith((".jpg", ".jpeg", ".png"))),
        key=_numeric_key,
    )
    samples = []
    for img in images[:limit]:
        stem = os.path.splitext(os.path.basename(img))[0]
        label_path = os.path.join(folder, "labels", stem + ".png")
        if not os.path.isfile(label_path):
            raise ValueError(f"image without a label file: {img} (expected {label_path})")
        labels = read_labels(label_path, max_megapixels)
        h, w = labels.shape
        ids = tuple(int(v) for v in np.unique(labels) if v != 0)
        truth = Truth(w, h, tuple(crossings_from_labels(labels)), ids, "labels", label_path)
        samples.append(Sample(img, truth))
    return samples


def read_labels(path: str, max_megapixels: float | None = None) -> np.ndarray:
    """An instance-label image as a 2-D uint8 array (0 background, 1..k strand id); ValueError
    when it cannot be read or is above `max_megapixels`."""
    try:
        labels = read_image(path, max_megapixels)
    except InputError as e:
        raise ValueError(f"label image {e}") from None
    if labels.ndim == 3:  # a label saved as colour: all channels carry the id
        labels = labels[..., 0]
    return labels.astype(np.uint8)


# --- skeletons --------------------------------------------------------------------------------

# neighbour offsets (dy, dx) in Zhang-Suen's order P2..P9: N, NE, E, SE, S, SW, W, NW
_RING = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))


def _ring_tables():
    """Per 8-bit neighbourhood code: neighbour count B, 0->1 transitions A, and the two
    Zhang-Suen deletion rules."""
    codes = np.arange(256)
    bits = (codes[:, None] >> np.arange(8)) & 1  # bit k = neighbour _RING[k]
    count = bits.sum(1)
    transitions = ((bits == 0) & (np.roll(bits, -1, axis=1) == 1)).sum(1)
    p2, p4, p6, p8 = bits[:, 0], bits[:, 2], bits[:, 4], bits[:, 6]
    base = (count >= 2) & (count <= 6) & (transitions == 1)
    first = base & (p2 * p4 * p6 == 0) & (p4 * p6 * p8 == 0)
    second = base & (p2 * p4 * p8 == 0) & (p2 * p6 * p8 == 0)
    return count, transitions, first, second


_COUNT, _TRANSITIONS, _DELETE_FIRST, _DELETE_SECOND = _ring_tables()


def _simple_table():
    """Per neighbourhood code: can the centre go without changing the skeleton's topology?

    True when its foreground neighbours form one 8-connected group, it touches the background
    through a 4-neighbour, and it is not an end (at least two neighbours). Removing such
    pixels one by one turns Zhang-Suen's staircases into a one-pixel-wide 8-connected line.
    """
    table = np.zeros(256, bool)
    for code in range(256):
        on = [(code >> k) & 1 for k in range(8)]
        if sum(on) < 2 or all(on[k] for k in (0, 2, 4, 6)):
            continue
        # ring positions k, k+1 are always 8-adjacent; 4-neighbours k, k+2 (k even) too
        seen, groups = set(), 0
        for start in range(8):
            if not on[start] or start in seen:
                continue
            groups += 1
            stack = [start]
            while stack:
                k = stack.pop()
                if k in seen:
                    continue
                seen.add(k)
                nbs = [(k + 1) % 8, (k - 1) % 8] + ([(k + 2) % 8, (k - 2) % 8] if k % 2 == 0 else [])
                stack.extend(n for n in nbs if on[n] and n not in seen)
        table[code] = groups == 1
    return table


_SIMPLE = _simple_table()


def _codes(img: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Neighbourhood codes at (ys, xs) of a 0/1 image padded by one pixel."""
    code = np.zeros(len(ys), np.int32)
    for k, (dy, dx) in enumerate(_RING):
        code |= img[ys + dy, xs + dx].astype(np.int32) << k
    return code


def skeletonize(mask: np.ndarray) -> np.ndarray:
    """One-pixel-wide, 8-connected centre lines of a binary mask (Zhang-Suen thinning)."""
    img = np.pad((np.asarray(mask) > 0).astype(np.uint8), 1)
    ys, xs = np.nonzero(img)
    while len(ys):
        changed = False
        for table in (_DELETE_FIRST, _DELETE_SECOND):
            gone = table[_codes(img, ys, xs)]
            if gone.any():
                img[ys[gone], xs[gone]] = 0
                ys, xs = ys[~gone], xs[~gone]
                changed = True
        if not changed:
            break
    # Zhang-Suen leaves two-pixel-thick corners; drop redundant pixels one at a time
    cand_y, cand_x = np.nonzero(img)
    simple = _SIMPLE[_codes(img, cand_y, cand_x)]
    for y, x in zip(cand_y[simple], cand_x[simple]):
        if _SIMPLE[_codes(img, np.array([y]), np.array([x]))[0]]:
            img[y, x] = 0
    return img[1:-1, 1:-1].astype(bool)


@dataclass
class _Branch:
    pixels: np.ndarray  # (n, 2) row, col
    ends: list  # per free or joined end: (pixel (row, col), node id or None)


@dataclass
class _Graph:
    node_pixels: dict  # node id -> (n, 2) row, col
    branches: list


def _skeleton_graph(skel: np.ndarray) -> _Graph:
    """Junctions (nodes) and the pixel runs between them (branches) of a skeleton."""
    img = np.pad(skel.astype(np.uint8), 1)
    ys, xs = np.nonzero(img)
    code = _codes(img, ys, xs)
    junction = _COUNT[code] >= 3
    jmask = np.zeros_like(img)
    jmask[ys[junction], xs[junction]] = 1
    n_nodes, node_lab = cv2.connectedComponents(jmask, connectivity=8)
    rest = img & (1 - jmask)
    n_br, br_lab = cv2.connectedComponents(rest, connectivity=8)
    node_pixels = {k: np.argwhere(node_lab == k) - 1 for k in range(1, n_nodes)}
    branches = []
    if n_br > 1:
        bys, bxs = np.nonzero(br_lab)
        bid = br_lab[bys, bxs]
        order = np.argsort(bid, kind="stable")
        bys, bxs, bid = bys[order], bxs[order], bid[order]
        starts = np.searchsorted(bid, np.arange(1, n_br + 1))
        for k in range(1, n_br):
            sl = slice(starts[k - 1], starts[k])
            py, px = bys[sl], bxs[sl]
            ends = []
            for y, x in zip(py, px):
                own = int((br_lab[y - 1 : y + 2, x - 1 : x + 2] == k).sum()) - 1
                if own > 1:
                    continue  # an inner pixel of the run
                nodes = [int(v) for v in np.unique(node_lab[y - 1 : y + 2, x - 1 : x + 2]) if v]
                p = (int(y) - 1, int(x) - 1)
                if own == 1:
                    ends.append((p, nodes[0] if nodes else None))
                else:  # a one-pixel run: both of its ends are here
                    nodes = (nodes + [None, None])[:2]
                    ends.extend([(p, nodes[0]), (p, nodes[1])])
            branches.append(_Branch(np.stack([py - 1, px - 1], 1), ends))
    return _Graph(node_pixels, branches)


# --- crossings from instance labels ------------------------------------------------------------


def crossings_from_labels(labels: np.ndarray, min_area: int = 30) -> list[TruthCrossing]:
    """Crossings derived from an instance-label image (see the module docstring).

    Components of a strand smaller than `min_area` px are label noise and ignored.
    """
    labels = np.asarray(labels)
    ids = [int(v) for v in np.unique(labels) if v != 0]
    info = {}
    clean = np.zeros_like(labels)
    for sid in ids:
        mask = _drop_specks(labels == sid, min_area)
        if not mask.any():
            continue
        clean[mask] = sid
    for sid in ids:
        mask = clean == sid
        if not mask.any():
            continue
        info[sid] = _strand_info(mask)
    out: list[TruthCrossing] = []
    for sid, st in info.items():
        out.extend(_self_crossings(sid, st))
    for sid, st in info.items():
        out.extend(_gap_crossings(sid, st, clean, info))
    return _dedupe(out)


def _drop_specks(mask: np.ndarray, min_area: int) -> np.ndarray:
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area
    return keep[lab]


@dataclass
class _StrandInfo:
    width: float  # px, estimated tube diameter
    skeleton: np.ndarray  # bool, full image
    graph: _Graph
    dist: np.ndarray  # float32, full image: distance to the strand's boundary (0 outside)
    branches: list = field(default_factory=list)  # the graph's branches after `_prune`


def _strand_info(mask: np.ndarray) -> _StrandInfo:
    """Skeleton, its graph and the tube width of one strand's mask."""
    rows, cols = np.nonzero(mask)
    pad = 2
    r0, c0 = max(rows.min() - pad, 0), max(cols.min() - pad, 0)
    r1, c1 = rows.max() + pad + 1, cols.max() + pad + 1
    crop = _fill_small_holes(mask[r0:r1, c0:c1])
    skel = skeletonize(crop)
    dist = cv2.distanceTransform(crop.astype(np.uint8), cv2.DIST_L2, 5)
    width = 2.0 * float(np.median(dist[skel])) if skel.any() else 1.0
    full = np.zeros(mask.shape, bool)
    full[r0:r1, c0:c1] = skel
    graph = _skeleton_graph(skel)
    # into image coordinates
    for k in graph.node_pixels:
        graph.node_pixels[k] = graph.node_pixels[k] + [r0, c0]
    for b in graph.branches:
        b.pixels = b.pixels + [r0, c0]
        b.ends = [((p[0] + r0, p[1] + c0), n) for p, n in b.ends]
    dist_full = np.zeros(mask.shape, np.float32)
    dist_full[r0:r1, c0:c1] = dist
    st = _StrandInfo(max(width, 1.0), full, graph, dist_full)
    st.branches = _prune(st)
    return st


def _fill_small_holes(mask: np.ndarray, max_area: int = 64) -> np.ndarray:
    """Fill specks of background inside a strand (label noise) that would ring its skeleton."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats((~mask).astype(np.uint8), connectivity=4)
    small = np.zeros(n, bool)
    small[1:] = stats[1:, cv2.CC_STAT_AREA] <= max_area
    return mask | small[lab]


def _prune(st: _StrandInfo):
    """Branches minus short spurs (a free end within about a tube width of a junction).

    A junction left with a single branch after that (a tube end that forked into two short
    spurs towards the corners of a slanted cut) becomes a free end of that branch.
    """
    spur = max(4.0, 0.9 * st.width)
    split = max(6.0, 1.6 * st.width)  # the two prongs of a split end may be a bit longer
    branches = [_Branch(b.pixels, list(b.ends)) for b in st.graph.branches]
    for _ in range(3):
        prongs: dict[int, int] = {}
        for b in branches:
            nodes = [n for _, n in b.ends if n is not None]
            if len(nodes) == 1 and len(b.ends) == 2 and len(b.pixels) < split:
                prongs[nodes[0]] = prongs.get(nodes[0], 0) + 1
        kept = []
        for b in branches:
            nodes = [n for _, n in b.ends if n is not None]
            free = len(nodes) < len(b.ends)
            if free and nodes and len(b.pixels) < spur:
                continue
            if free and len(nodes) == 1 and len(b.pixels) < split and prongs.get(nodes[0], 0) == 2:
                continue
            if not nodes and len(b.pixels) < max(3.0, 0.5 * st.width):
                continue  # an isolated fleck of skeleton
            kept.append(b)
        degree: dict[int, int] = {}
        for b in kept:
            for _, n in b.ends:
                if n is not None:
                    degree[n] = degree.get(n, 0) + 1
        changed = False
        for b in kept:
            for k, (_, n) in enumerate(b.ends):
                if n is not None and degree[n] == 1:
                    cy, cx = st.graph.node_pixels[n].mean(axis=0)
                    b.ends[k] = ((int(round(cy)), int(round(cx))), None)
                    changed = True
        branches = kept
        if not changed:
            break
    return branches


def _self_crossings(sid: int, st: _StrandInfo) -> list[TruthCrossing]:
    """X-shaped junctions of one strand's skeleton: forks joined by short bridges, merged."""
    branches = st.branches
    if not st.graph.node_pixels:
        return []
    parent = {k: k for k in st.graph.node_pixels}

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    degree: dict[int, int] = {}
    for b in branches:
        for _, n in b.ends:
            if n is not None:
                degree[n] = degree.get(n, 0) + 1
    # thinning splits an X into two forks (three arms each) joined by a short bridge, about a
    # width long (more for flat angles). Join forks pairwise, shortest bridge first; a
    # junction that already has four arms is an X on its own.
    bridge = 2.5 * st.width
    arms = dict(degree)
    internal = set()
    candidates = []
    for bi, b in enumerate(branches):
        nodes = [n for _, n in b.ends if n is not None]
        if len(nodes) == 2 and len(b.ends) == 2 and nodes[0] != nodes[1] and len(b.pixels) <= bridge:
            candidates.append((len(b.pixels), bi, nodes[0], nodes[1]))
    for _, bi, n1, n2 in sorted(candidates):
        r1, r2 = find(n1), find(n2)
        if r1 != r2 and arms.get(r1) == 3 and arms.get(r2) == 3:
            parent[r1] = r2
            arms[r2] = 4
            internal.add(bi)
    # A flat crossing makes a long bridge. Two tubes merely lying side by side look the same
    # to the skeleton, but their union is two tubes wide along the bridge, while crossing
    # tubes overlap: somewhere in its middle the bridge is only one tube wide.
    centre_at: dict[int, tuple[float, float]] = {}
    for bi, b in enumerate(branches):
        nodes = [n for _, n in b.ends if n is not None]
        if not (len(nodes) == 2 and len(b.ends) == 2 and nodes[0] != nodes[1]):
            continue
        if not (bridge < len(b.pixels) <= 15 * st.width):
            continue
        r1, r2 = find(nodes[0]), find(nodes[1])
        if r1 == r2 or arms.get(r1) != 3 or arms.get(r2) != 3:
            continue
        ends = np.array([st.graph.node_pixels[n].mean(axis=0) for n in nodes])
        far = np.min(np.hypot(b.pixels[:, None, 0] - ends[None, :, 0], b.pixels[:, None, 1] - ends[None, :, 1]), 1)
        middle = b.pixels[far >= st.width]
        if not len(middle):
            continue
        half = st.dist[middle[:, 0], middle[:, 1]]
        k = int(np.argmin(half))
        if half[k] < 0.65 * st.width:
            parent[r1] = r2
            arms[r2] = 4
            internal.add(bi)
            centre_at[r2] = (float(middle[k, 0]), float(middle[k, 1]))
    clusters: dict[int, dict] = {}
    for k, px in st.graph.node_pixels.items():
        c = clusters.setdefault(find(k), {"pixels": [], "arms": [], "root": find(k)})
        c["pixels"].append(px)
    for bi, b in enumerate(branches):
        for end, n in b.ends:
            if n is None:
                continue
            c = clusters[find(n)]
            if bi in internal:
                c["pixels"].append(b.pixels)
            else:
                c["arms"].append((b, end))
    out = []
    for c in clusters.values():
        if len(c["arms"]) < 4:
            continue  # a fork (T) or a plain bend: no crossing
        pix = np.vstack(c["pixels"]).astype(float)
        cy, cx = centre_at.get(c["root"], pix.mean(axis=0))
        reach = float(np.hypot(pix[:, 0] - cy, pix[:, 1] - cx).max()) + 0.75 * st.width
        steps = int(2 * (reach + st.width)) + 4
        dirs = [_arm_direction(_walk(b.pixels, end, steps), cy, cx, reach, st.width) for b, end in c["arms"]]
        dirs = [d for d in dirs if d is not None]
        lines = _pair_lines(dirs)
        if lines is None:
            continue
        out.append(TruthCrossing(float(cx), float(cy), None, None, None, None, True, (sid,), lines))
    return out


def _arm_direction(pixels, cy, cx, reach, width):
    """Direction (radians, image coordinates) from the junction centre along one arm, given
    the arm's pixels next to the junction."""
    d = np.hypot(pixels[:, 0] - cy, pixels[:, 1] - cx)
    sel = (d >= reach) & (d <= reach + width)
    if not sel.any():
        sel = d >= 0.5 * d.max()
    if not sel.any():
        return None
    py, px = pixels[sel].mean(axis=0)
    return math.atan2(py - cy, px - cx)


def _pair_lines(dirs):
    """The two lines through an X: pair the arms so that each pair is as straight as possible."""
    if len(dirs) < 4:
        return None
    # with more than four arms (two crossings merged, a spur), keep the four most spread out
    dirs = sorted(dirs)[:4] if len(dirs) == 4 else _spread_four(dirs)
    best = None
    for a, b, c, d in ((0, 1, 2, 3), (0, 2, 1, 3), (0, 3, 1, 2)):
        bend = _bend(dirs[a], dirs[b]) + _bend(dirs[c], dirs[d])
        if best is None or bend < best[0]:
            best = (bend, (a, b), (c, d))
    _, p, q = best
    return tuple(_line_angle(dirs[i], dirs[j]) for i, j in (p, q))


def _spread_four(dirs):
    """The four of `dirs` (radians) whose smallest angular gap is largest."""

    def smallest_gap(sel):
        a = sorted(sel)
        return min((a[(i + 1) % 4] - a[i]) % (2 * math.pi) for i in range(4))

    return sorted(max(itertools.combinations(sorted(dirs), 4), key=smallest_gap))


def _bend(a, b) -> float:
    """How far two arm directions are from pointing straight away from each other (radians)."""
    diff = abs((a - b + math.pi) % (2 * math.pi) - math.pi)
    return math.pi - diff


def _line_angle(a, b) -> float:
    """Axis angle in degrees [0, 180) of the line made of two opposite arms."""
    v = np.array([math.cos(a) - math.cos(b), math.sin(a) - math.sin(b)])
    return math.degrees(math.atan2(v[1], v[0])) % 180.0


def _walk(pixels: np.ndarray, start, max_steps: int) -> np.ndarray:
    """Pixels of a one-pixel-wide branch in order, from the one nearest `start` (row, col),
    at most `max_steps` of them: the stretch next to one end, even on a branch that loops
    back past that end."""
    here = tuple(int(v) for v in pixels[np.argmin(np.hypot(pixels[:, 0] - start[0], pixels[:, 1] - start[1]))])
    todo = {tuple(int(v) for v in p) for p in pixels}
    path = [here]
    todo.discard(here)
    while len(path) < max_steps:
        y, x = path[-1]
        # 4-neighbours first, so that a corner is not cut
        nxt = next(
            (
                q
                for q in (
                    (y - 1, x),
                    (y + 1, x),
                    (y, x - 1),
                    (y, x + 1),
                    (y - 1, x - 1),
                    (y - 1, x + 1),
                    (y + 1, x - 1),
                    (y + 1, x + 1),
                )
                if q in todo
            ),
            None,
        )
        if nxt is None:
            break
        path.append(nxt)
        todo.discard(nxt)
    return np.array(path)


def _free_ends(st: _StrandInfo):
    """Free skeleton ends: an anchor point on the centre line about a tube width behind the
    end and the outward direction there (unit vector), both x then y."""
    out = []
    for b in st.branches:
        for (y, x), node in b.ends:
            if node is not None:
                continue
            # the last half width curls towards a corner where the gap cuts the tube at a
            # slant: take the direction from the stretch behind it
            stretch = _walk(b.pixels, (y, x), int(4 * st.width) + 4)
            d = np.hypot(stretch[:, 0] - y, stretch[:, 1] - x)
            near = stretch[(d >= 0.5 * st.width) & (d <= 1.25 * st.width)]
            far = stretch[(d > 1.25 * st.width) & (d <= 2.5 * st.width)]
            if len(near) < 2 or len(far) < 2:
                continue
            (ny, nx), (fy, fx) = near.mean(axis=0), far.mean(axis=0)
            v = np.array([nx - fx, ny - fy], float)
            n = np.linalg.norm(v)
            if n < 1e-6:
                continue
            # anchor: a point on the tube's centre line just behind the end
            out.append((np.array([nx, ny], float), v / n))
    return out


def _gap_crossings(sid: int, st: _StrandInfo, labels, info) -> list[TruthCrossing]:
    """Crossings where strand `sid` goes under another: pairs of its free ends facing each other
    across another strand's pixels."""
    ends = _free_ends(st)
    others = [k for k in info if k != sid]
    if len(ends) < 2 or not others:
        return []
    widest = max(info[k].width for k in others)
    # the lower tube is hidden over the upper one's width (more at a slant), and the anchors
    # sit about a width behind the ends of the skeleton
    max_gap = widest / math.sin(math.radians(20)) + 5.0 * st.width + 10
    facing = math.cos(math.radians(50))
    candidates = []
    for a in range(len(ends)):
        for b in range(a + 1, len(ends)):
            (p, u), (q, v) = ends[a], ends[b]
            gap = q - p
            d = float(np.linalg.norm(gap))
            if d < 2 or d > max_gap:
                continue
            cu, cv = float(u @ gap) / d, float(-(v @ gap)) / d
            if cu < facing or cv < facing:
                continue
            candidates.append((d * (3 - cu - cv), a, b))
    used: set[int] = set()
    out = []
    for _, a, b in sorted(candidates):
        if a in used or b in used:
            continue
        found = _crossings_on_gap(sid, ends[a][0], ends[b][0], labels, info)
        if found:
            used |= {a, b}
            out.extend(found)
    return out


def _crossings_on_gap(sid, p, q, labels, info) -> list[TruthCrossing]:
    """Runs of other strands on the straight line p -> q; the line must stay on strands."""
    h, w = labels.shape
    n = max(2, int(np.ceil(np.linalg.norm(q - p))) + 1)
    t = np.linspace(0, 1, n)
    pts = p[None, :] + t[:, None] * (q - p)[None, :]
    xs = np.clip(np.round(pts[:, 0]).astype(int), 0, w - 1)
    ys = np.clip(np.round(pts[:, 1]).astype(int), 0, h - 1)
    along = labels[ys, xs].astype(int)
    if (along == 0).mean() > 0.15:
        return []  # the ends do not face each other across a strand: not a gap
    under_angle = math.degrees(math.atan2(q[1] - p[1], q[0] - p[0])) % 180.0
    out = []
    k = 0
    while k < n:
        lab = along[k]
        j = k
        while j + 1 < n and along[j + 1] == lab:
            j += 1
        if lab != 0 and lab != sid and lab in info and (j - k + 1) >= 0.4 * info[lab].width:
            mx, my = pts[(k + j) // 2] if (k + j) % 2 == 0 else (pts[(k + j) // 2] + pts[(k + j) // 2 + 1]) / 2
            over_angle = _skeleton_angle(info[lab].skeleton, mx, my, 1.5 * info[lab].width)
            if over_angle is None:
                over_angle = (under_angle + 90.0) % 180.0
            out.append(
                TruthCrossing(
                    float(mx),
                    float(my),
                    int(lab),
                    int(sid),
                    over_angle,
                    under_angle,
                    False,
                    (int(lab), int(sid)),
                    (over_angle, under_angle),
                )
            )
        k = j + 1
    return out


def _skeleton_angle(skel, x, y, radius):
    """Main direction (degrees, [0, 180)) of the skeleton pixels within `radius` of (x, y)."""
    h, w = skel.shape
    r = int(math.ceil(radius))
    y0, y1 = max(0, int(y) - r), min(h, int(y) + r + 1)
    x0, x1 = max(0, int(x) - r), min(w, int(x) + r + 1)
    ys, xs = np.nonzero(skel[y0:y1, x0:x1])
    ys, xs = ys + y0, xs + x0
    sel = np.hypot(xs - x, ys - y) <= radius
    if sel.sum() < 3:
        return None
    pts = np.stack([xs[sel], ys[sel]], 1).astype(float)
    pts -= pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts, full_matrices=False)
    return math.degrees(math.atan2(vt[0, 1], vt[0, 0])) % 180.0


def _dedupe(crossings, radius: float = 6.0):
    """One crossing per place and strand pair (a gap can be found from both of its sides)."""
    out: list[TruthCrossing] = []
    for c in crossings:
        if any(
            o.self_crossing == c.self_crossing
            and set(o.strands) == set(c.strands)
            and math.hypot(o.x - c.x, o.y - c.y) < radius
            for o in out
        ):
            continue
        out.append(c)
    return out
