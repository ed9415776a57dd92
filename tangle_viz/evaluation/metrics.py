"""How well the detector did: pure functions from true crossings and detected tangles to numbers.

Definitions (the README's results table uses exactly these):

Matching. A tangle and a true crossing *match* when they are at most the matching radius
apart. The radius is given at 640x480 (default 20 px) and scales with the image diagonal:
``radius_px = radius_at_640x480 * hypot(w, h) / 800``, so 20 px at 640x480 is 36.7 px at
1280x720 and 28 px at the mBEST photos' 672x896. Matching is one-to-one and *optimal*: the
largest possible number of pairs within the radius, and among those the smallest total
distance (Hungarian algorithm, `match`).

Per crossing. TP = matched pairs, FP = tangles matched to nothing, FN = true crossings
matched to nothing. TN has no natural meaning for points, so an *image* with no true crossing
and no tangle counts as one TN (a clean picture correctly left clean). Precision, recall and F1
use TP, FP and FN only. ``per_crossing_with_top`` is stricter: a matched pair whose strand
on top is wrong is a wrong claim and a missed truth at once (one FP and one FN, as a wrongly
classified detection counts in multi-class detection); pairs whose top is unknown count as TP.

Per window (as the paper seems to count, Section VII). Every position of the detector's
sliding-window raster scan (its window size and stride) is one sample. A window is *truly
positive* when a true crossing lies in it and *predicted positive* when a final tangle lies in
it. Windows overlap, so one crossing makes several windows positive; most windows hold no
crossing, so TN dominates and this accuracy is high even for a weak detector.

Per image. An image is positive when it has a true crossing, predicted positive when the
detector reports any tangle.

Accuracy is the paper's eq. 6, (TP + TN) / (TP + TN + FP + FN), for each of these.

Over/under. For a matched pair whose truth knows the strand on top (not the mBEST
self-crossings), the tangle's ``over_angle_deg`` is compared with the truth's over and under
angles modulo 180 degrees: the nearer one is the strand it called on top (a tie is broken by
its ``under_angle_deg``; if still tied it counts as wrong). Over/under accuracy = correct /
matched pairs with a known top.

Position error: distance between matched tangle and truth, in px of the image.

Confidence. Each tangle is *right* when it is matched and its top is correct or unknown.
`calibration` bins tangles by confidence and gives the fraction right per bin; `roc_auc`
says whether higher confidence means right more often (0.5 = the confidence carries no
information, 1 = it separates right from wrong perfectly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

REFERENCE_DIAGONAL = 800.0  # px, the diagonal of 640x480
DEFAULT_RADIUS = 20.0  # px at 640x480


# --- reading truth and tangles -------------------------------------------------------------------


def _get(obj, name, default=None):
    """Attribute or dict key: truth crossings may be dataclasses or parsed JSON."""
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _xy(points) -> np.ndarray:
    return np.array([(float(_get(p, "x")), float(_get(p, "y"))) for p in points], float).reshape(-1, 2)


def top_known(crossing) -> bool:
    """Whether the truth says which strand is on top (mBEST self-crossings do not)."""
    return (
        _get(crossing, "over") is not None
        and _get(crossing, "over_angle_deg") is not None
        and _get(crossing, "under_angle_deg") is not None
    )


# --- matching -------------------------------------------------------------------------------------


def match_radius_px(width: int, height: int, radius_at_640x480: float = DEFAULT_RADIUS) -> float:
    """The matching radius for a `width` x `height` image: scaled by its diagonal."""
    return radius_at_640x480 * math.hypot(width, height) / REFERENCE_DIAGONAL


@dataclass(frozen=True)
class Match:
    truth: int  # index into the true crossings
    tangle: int  # index into the tangles
    distance: float  # px


def assign(cost: np.ndarray) -> list[tuple[int, int]]:
    """Minimum-cost one-to-one assignment (Hungarian algorithm with potentials).

    Every row of an n x m matrix (n <= m, else it is transposed) gets a distinct column.
    Returns (row, column) pairs.
    """
    cost = np.asarray(cost, float)
    if cost.size == 0:
        return []
    if cost.shape[0] > cost.shape[1]:
        return [(r, c) for c, r in assign(cost.T)]
    n, m = cost.shape
    u = np.zeros(n + 1)  # row potentials (1-based; index 0 is the virtual start)
    v = np.zeros(m + 1)  # column potentials
    row_of = np.zeros(m + 1, int)  # row assigned to each column, 0 = none
    for i in range(1, n + 1):
        row_of[0] = i
        j0 = 0
        min_slack = np.full(m + 1, np.inf)
        came_from = np.zeros(m + 1, int)
        used = np.zeros(m + 1, bool)
        while True:  # grow a shortest augmenting path from row i
            used[j0] = True
            i0 = row_of[j0]
            free = ~used[1:]
            slack = cost[i0 - 1] - u[i0] - v[1:]
            better = free & (slack < min_slack[1:])
            min_slack[1:][better] = slack[better]
            came_from[1:][better] = j0
            candidates = np.where(free, min_slack[1:], np.inf)
            j1 = int(np.argmin(candidates)) + 1
            delta = candidates[j1 - 1]
            u[row_of[used]] += delta
            v[used] -= delta
            min_slack[~used] -= delta
            j0 = j1
            if row_of[j0] == 0:
                break
        while j0:  # flip the path
            j1 = came_from[j0]
            row_of[j0] = row_of[j1]
            j0 = j1
    return [(int(row_of[j]) - 1, j - 1) for j in range(1, m + 1) if row_of[j]]


def match(truth_xy, tangle_xy, radius: float) -> list[Match]:
    """Optimal one-to-one matching within `radius`: most pairs, then least total distance."""
    t = np.asarray(truth_xy, float).reshape(-1, 2)
    d = np.asarray(tangle_xy, float).reshape(-1, 2)
    if not len(t) or not len(d):
        return []
    dist = np.hypot(*(t[:, None, :] - d[None, :, :]).transpose(2, 0, 1))
    within = dist <= radius
    # A pair beyond the radius costs more than any set of pairs within it, so the assignment
    # first maximises the number of pairs within the radius, then minimises their distance.
    too_far = (min(len(t), len(d)) + 1) * (radius + 1.0)
    cost = np.where(within, dist, too_far)
    pairs = [(i, j) for i, j in assign(cost) if within[i, j]]
    return sorted((Match(i, j, float(dist[i, j])) for i, j in pairs), key=lambda m: m.truth)


# --- over / under --------------------------------------------------------------------------------


def angle_diff_deg(a: float, b: float) -> float:
    """Difference of two line directions, modulo 180 degrees: in [0, 90]."""
    d = abs(float(a) - float(b)) % 180.0
    return min(d, 180.0 - d)


def top_correct(tangle, crossing) -> bool | None:
    """Whether `tangle` put the right strand on top of `crossing`; None when the truth does not know."""
    if not top_known(crossing):
        return None
    over, under = float(_get(crossing, "over_angle_deg")), float(_get(crossing, "under_angle_deg"))
    to_over = angle_diff_deg(_get(tangle, "over_angle_deg"), over)
    to_under = angle_diff_deg(_get(tangle, "over_angle_deg"), under)
    if to_over != to_under:
        return to_over < to_under
    # tangle's over angle is halfway: its under angle decides
    t_under = _get(tangle, "under_angle_deg")
    if t_under is None:
        return False
    return angle_diff_deg(t_under, under) < angle_diff_deg(t_under, over)


# --- counts ---------------------------------------------------------------------------------------


def _ratio(a: float, b: float) -> float | None:
    return a / b if b else None


@dataclass(frozen=True)
class Counts:
    """TP, TN, FP, FN of one definition, with the paper's accuracy (eq. 6) and P/R/F1."""

    tp: int = 0
    tn: int = 0
    fp: int = 0
    fn: int = 0

    def __add__(self, other: Counts) -> Counts:
        return Counts(self.tp + other.tp, self.tn + other.tn, self.fp + other.fp, self.fn + other.fn)

    @property
    def total(self) -> int:
        return self.tp + self.tn + self.fp + self.fn

    @property
    def accuracy(self) -> float | None:
        """Eq. 6: (TP + TN) / (TP + TN + FP + FN)."""
        return _ratio(self.tp + self.tn, self.total)

    @property
    def precision(self) -> float | None:
        return _ratio(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float | None:
        return _ratio(self.tp, self.tp + self.fn)

    @property
    def f1(self) -> float | None:
        return _ratio(2 * self.tp, 2 * self.tp + self.fp + self.fn)

    def to_json(self) -> dict:
        n = self.total
        return {
            "tp": self.tp,
            "tn": self.tn,
            "fp": self.fp,
            "fn": self.fn,
            # as the paper's Table 2: each count as a fraction of all samples
            "fractions": {k: (round(getattr(self, k) / n, 4) if n else None) for k in ("tp", "tn", "fp", "fn")},
            "accuracy": round_or_none(self.accuracy),
            "precision": round_or_none(self.precision),
            "recall": round_or_none(self.recall),
            "f1": round_or_none(self.f1),
        }


def round_or_none(v, digits=4):
    """`v` rounded, or None when there is no value (a rate with nothing to count)."""
    return None if v is None else round(float(v), digits)


def window_counts(truth_xy, tangle_xy, boxes) -> Counts:
    """Per-window counts over the raster-scan `boxes` (x0, y0, x1, y1), half-open in x and y."""
    b = np.asarray(boxes, float).reshape(-1, 4)

    def holds(points) -> np.ndarray:
        p = np.asarray(points, float).reshape(-1, 2)
        if not len(p) or not len(b):
            return np.zeros(len(b), bool)
        inside = (
            (p[None, :, 0] >= b[:, None, 0])
            & (p[None, :, 0] < b[:, None, 2])
            & (p[None, :, 1] >= b[:, None, 1])
            & (p[None, :, 1] < b[:, None, 3])
        )
        return inside.any(axis=1)

    true, said = holds(truth_xy), holds(tangle_xy)
    return Counts(
        int((true & said).sum()), int((~true & ~said).sum()), int((~true & said).sum()), int((true & ~said).sum())
    )


# --- one image ------------------------------------------------------------------------------------


@dataclass
class ImageScore:
    """Everything measured on one image; `summarize` adds these up."""

    n_truth: int
    n_tangles: int
    radius_px: float
    matches: list[Match]
    missed: list[int]  # true crossings matched to nothing
    false: list[int]  # tangles matched to nothing
    tops: list[bool | None]  # per match: top correct, or None when unknown
    windows: Counts = field(default_factory=Counts)
    confidences: list[float] = field(default_factory=list)  # per tangle
    right: list[bool] = field(default_factory=list)  # per tangle: matched and top not wrong
    crossing_confidences: list = field(default_factory=list)  # per tangle: P(real crossing), or None
    matched: list[bool] = field(default_factory=list)  # per tangle: matched to a true crossing

    @property
    def wrong_top(self) -> list[Match]:
        return [m for m, ok in zip(self.matches, self.tops) if ok is False]

    @property
    def crossing(self) -> Counts:
        clean = self.n_truth == 0 and self.n_tangles == 0
        return Counts(len(self.matches), int(clean), len(self.false), len(self.missed))

    @property
    def crossing_with_top(self) -> Counts:
        wrong = len(self.wrong_top)
        c = self.crossing
        return Counts(c.tp - wrong, c.tn, c.fp + wrong, c.fn + wrong)

    @property
    def image(self) -> Counts:
        truth, said = self.n_truth > 0, self.n_tangles > 0
        return Counts(
            int(truth and said), int(not truth and not said), int(said and not truth), int(truth and not said)
        )

    @property
    def errors(self) -> int:
        """Missed crossings + false tangles + wrong strands on top: how bad this image is."""
        return len(self.missed) + len(self.false) + len(self.wrong_top)

    @property
    def position_errors(self) -> list[float]:
        return [m.distance for m in self.matches]


def score_image(
    truth, tangles, width: int, height: int, radius_at_640x480: float = DEFAULT_RADIUS, boxes=()
) -> ImageScore:
    """Score the `tangles` found in one image against its true crossings `truth`.

    `boxes` are the detector's window positions, for the per-window counts.
    """
    truth, tangles = list(truth), list(tangles)
    radius = match_radius_px(width, height, radius_at_640x480)
    t_xy, d_xy = _xy(truth), _xy(tangles)
    matches = match(t_xy, d_xy, radius)
    tops = [top_correct(tangles[m.tangle], truth[m.truth]) for m in matches]
    matched_truth = {m.truth for m in matches}
    matched_tangle = {m.tangle: ok for m, ok in zip(matches, tops)}
    return ImageScore(
        n_truth=len(truth),
        n_tangles=len(tangles),
        radius_px=radius,
        matches=matches,
        missed=[i for i in range(len(truth)) if i not in matched_truth],
        false=[j for j in range(len(tangles)) if j not in matched_tangle],
        tops=tops,
        windows=window_counts(t_xy, d_xy, boxes),
        confidences=[float(_get(t, "confidence", 0.0)) for t in tangles],
        right=[j in matched_tangle and matched_tangle[j] is not False for j in range(len(tangles))],
        crossing_confidences=[_get(t, "crossing_confidence") for t in tangles],
        matched=[j in matched_tangle for j in range(len(tangles))],
    )


# --- confidence -----------------------------------------------------------------------------------


def calibration(confidences, right, edges) -> list[dict]:
    """Fraction of right tangles per confidence bin [lo, hi) (the last bin includes hi)."""
    c = np.asarray(confidences, float)
    r = np.asarray(right, bool)
    edges = np.asarray(edges, float)
    rows = []
    for k in range(len(edges) - 1):
        lo, hi = edges[k], edges[k + 1]
        last = k == len(edges) - 2
        inside = (c >= lo) & ((c <= hi) if last else (c < hi))
        n = int(inside.sum())
        rows.append(
            {
                "lo": round(float(lo), 4),
                "hi": round(float(hi), 4),
                "n": n,
                "mean_confidence": round_or_none(c[inside].mean()) if n else None,
                "right": round_or_none(r[inside].mean()) if n else None,
            }
        )
    return rows


def quantile_edges(confidences, bins: int) -> list[float]:
    """Bin edges holding about equally many tangles each (repeated edges merged)."""
    c = np.asarray(confidences, float)
    if not len(c):
        return [0.0, 1.0]
    edges = np.unique(np.quantile(c, np.linspace(0, 1, bins + 1)))
    if len(edges) == 1:
        edges = np.array([edges[0], edges[0]])
    return [float(e) for e in edges]


def expected_calibration_error(rows) -> float | None:
    """Mean |fraction right - mean confidence| over bins, weighted by their size."""
    n = sum(r["n"] for r in rows)
    if not n:
        return None
    return sum(r["n"] * abs(r["right"] - r["mean_confidence"]) for r in rows if r["n"]) / n


def roc_auc(confidences, right) -> float | None:
    """Chance that a right tangle has a higher confidence than a wrong one (ties count half)."""
    c = np.asarray(confidences, float)
    r = np.asarray(right, bool)
    pos, neg = c[r], c[~r]
    if not len(pos) or not len(neg):
        return None
    greater = (pos[:, None] > neg[None, :]).sum()
    ties = (pos[:, None] == neg[None, :]).sum()
    return float((greater + 0.5 * ties) / (len(pos) * len(neg)))


def crossing_confidence_summary(confidences, matched, bins: int = 10) -> dict:
    """How well P(real crossing) separates the tangles matched to a true crossing from the false
    ones: ROC AUC, calibration per fixed bin and its expected error. Tangles without a
    crossing confidence (None: the `paper` method) are left out."""
    pairs = [(float(c), bool(m)) for c, m in zip(confidences, matched) if c is not None]
    c = [p[0] for p in pairs]
    m = [p[1] for p in pairs]
    rows = calibration(c, m, np.linspace(0.0, 1.0, bins + 1))
    return {
        "tangles": len(pairs),
        "real": int(sum(m)),
        "roc_auc": round_or_none(roc_auc(c, m)),
        "expected_calibration_error": round_or_none(expected_calibration_error(rows)),
        "bins": rows,
    }


# --- a data set -----------------------------------------------------------------------------------


def _median(values) -> float | None:
    return round_or_none(np.median(values), 3) if len(values) else None


def summarize(scores: list[ImageScore], bins: int = 10) -> dict:
    """Totals over images: every definition's counts and rates, over/under, position, confidence."""
    add = lambda name: sum((getattr(s, name) for s in scores), Counts())  # noqa: E731
    tops = [ok for s in scores for ok in s.tops if ok is not None]
    errors = [e for s in scores for e in s.position_errors]
    conf = [c for s in scores for c in s.confidences]
    right = [r for s in scores for r in s.right]
    fixed = calibration(conf, right, np.linspace(0.0, 1.0, bins + 1))
    by_quantile = calibration(conf, right, quantile_edges(conf, min(bins, 5)))
    return {
        "images": len(scores),
        "true_crossings": sum(s.n_truth for s in scores),
        "tangles": sum(s.n_tangles for s in scores),
        "per_crossing": add("crossing").to_json(),
        "per_crossing_with_top": add("crossing_with_top").to_json(),
        "per_window": add("windows").to_json(),
        "per_image": add("image").to_json(),
        "over_under": {
            "matched_with_known_top": len(tops),
            "correct": int(sum(tops)),
            "accuracy": round_or_none(_ratio(sum(tops), len(tops))),
        },
        "position_error_px": {
            "median": _median(errors),
            "mean": round_or_none(np.mean(errors), 3) if errors else None,
            "matched": len(errors),
        },
        "confidence": {
            "bins": fixed,
            "quantile_bins": by_quantile,
            "expected_calibration_error": round_or_none(expected_calibration_error(fixed)),
            "roc_auc": round_or_none(roc_auc(conf, right)),
            "right": int(sum(right)),
            "tangles": len(right),
        },
        "crossing_confidence": crossing_confidence_summary(
            [c for s in scores for c in s.crossing_confidences], [m for s in scores for m in s.matched], bins
        ),
    }


# --- strands (issue 17) ----------------------------------------------------------------------------
#
# Strand identity. Each traced strand is mapped to the labelled wire most of its points lie on
# (`strand_labels`; a label image: 0 background, else the wire's id; a synthetic scene's owner
# map + 1 does the same). At a matched crossing whose truth names its strands:
#   * `same_or_two`: the tangle's over_strand == under_strand exactly when the truth is a strand
#     crossing itself;
#   * `pair`: the two traced strands map to the truth's two wires (self: to its one wire);
#   * `top`: the strand named on top maps to the wire the truth has on top (truth top known only).
# Unmatched crossings and tangles with no strand count as wrong for `same_or_two` and `pair`.


def strand_labels(strands, labels: np.ndarray) -> dict:
    """Traced strand id -> the labelled wire most of its points lie on (0: none)."""
    h, w = labels.shape
    out = {}
    for s in strands:
        pts = np.asarray(_get(s, "points"), float).round().astype(int).reshape(-1, 2)
        v = labels[pts[:, 1].clip(0, h - 1), pts[:, 0].clip(0, w - 1)]
        v = v[v > 0]
        out[_get(s, "id")] = int(np.bincount(v).argmax()) if len(v) else 0
    return out


def strand_identity(truth, tangles, strand_wire: dict, radius: float) -> dict:
    """Counts at the true crossings (see above): crossings, matched, same_or_two, pair, top,
    top_known."""
    out = dict(crossings=len(truth), matched=0, same_or_two=0, pair=0, top=0, top_known=0)
    for m in match(_xy(truth), _xy(tangles), radius):
        c, t = truth[m.truth], tangles[m.tangle]
        out["matched"] += 1
        over, under = _get(t, "over_strand"), _get(t, "under_strand")
        if over is None:
            continue
        is_self = bool(_get(c, "self_crossing", _get(c, "self", False)))
        out["same_or_two"] += (over == under) == is_self
        wires = {strand_wire.get(over), strand_wire.get(under)}
        ids = set(_get(c, "strands", ()) or ())
        out["pair"] += bool(ids) and wires == ids
        if _get(c, "over") is not None and not is_self:
            out["top_known"] += 1
            out["top"] += strand_wire.get(over) == _get(c, "over")
    return out


def strands_end_to_end(strands, owner_ids: np.ndarray) -> tuple[int, int]:
    """(traced strands whose points stay on one drawn strand, traced strands): a strand that
    switches to another drawn one part way is not traced end to end. `owner_ids`: the label of
    the visible strand at every pixel (0 background); points on background or on crossings
    (another strand visible on top) are skipped when they are short runs."""
    good = 0
    for s in strands:
        pts = np.asarray(_get(s, "points"), float).round().astype(int).reshape(-1, 2)
        h, w = owner_ids.shape
        v = owner_ids[pts[:, 1].clip(0, h - 1), pts[:, 0].clip(0, w - 1)]
        v = v[v > 0]
        if not len(v):
            continue
        main = np.bincount(v).argmax()
        # another strand over more than 12 points in a row (60 px) is a switch; a crossing shows
        # the strand on top for about a tube width
        other = v != main
        run = best = 0
        for o in other.tolist():
            run = run + 1 if o else 0
            best = max(best, run)
        good += best <= 12
    return good, len(strands)


def verdict_right(groups, knot_truth) -> bool:
    """The drawn knot's truth ({"verdict", "knot"}) against the detected groups: one group with
    crossings, with that verdict and knot name (a scene with no crossing: no such group)."""
    crossed = [g for g in groups if _get(g, "crossings")]
    if knot_truth.get("verdict") == "free":
        return not crossed
    return len(crossed) == 1 and (_get(crossed[0], "verdict"), _get(crossed[0], "knot")) == (
        knot_truth.get("verdict"),
        knot_truth.get("knot"),
    )


def strand_row(
    truth_crossings, result, labels: np.ndarray, n_wires: int, radius: float, knot_truth=None, n_pieces=None
) -> dict:
    """One image's strand measurements: strands against labelled wires (`labels`: 0 background,
    else the wire id, as the mBEST labels and the synthetic `_label.png` files), strand identity
    at the crossings, strands traced end to end, and the verdict where the truth has one.
    `n_pieces`: the wires' pieces the picture shows (a wire that leaves it and comes back is
    two: `datasets.pieces_in_frame`), where the truth has their centre lines; else the wires."""
    wire_of = strand_labels(result.strands, labels)
    good, n = strands_end_to_end(result.strands, labels)
    row = {
        "n_strands": len(result.strands),
        "n_wires": n_wires,
        "n_pieces": n_wires if n_pieces is None else n_pieces,
        "end_to_end": good,
        **strand_identity(truth_crossings, result.tangles, wire_of, radius),
    }
    if knot_truth:
        row["verdict_right"] = verdict_right(result.groups, knot_truth)
        if knot_truth.get("gauss"):
            row["plan_allowed"], row["plan_moves"] = plan_moves_valid(
                result.groups, result.tangles, wire_of, truth_crossings, knot_truth["gauss"], radius
            )
        row["verdicts"] = [[_get(g, "verdict"), _get(g, "knot")] for g in result.groups if _get(g, "crossings")]
    return row


def strand_totals(rows) -> dict:
    """`strand_row`s summed: rates of strand count = the wires' pieces in the picture per image, identity at matched
    crossings (same or two strands, right pair, right one on top), strands traced end to end, and
    verdicts right."""
    rs = [r["strands"] for r in rows if r.get("strands")]
    if not rs:
        return {}
    s = lambda k: sum(int(r.get(k, 0)) for r in rs)  # noqa: E731
    out = {
        "images": len(rs),
        "count_right": sum(r["n_strands"] == r.get("n_pieces", r["n_wires"]) for r in rs),
        "matched_crossings": s("matched"),
        "same_or_two_right": s("same_or_two"),
        "pair_right": s("pair"),
        "top_known": s("top_known"),
        "top_right": s("top"),
        "strands": s("n_strands"),
        "end_to_end": s("end_to_end"),
    }
    out["count_rate"] = round_or_none(_ratio(out["count_right"], out["images"]))
    out["same_or_two_rate"] = round_or_none(_ratio(out["same_or_two_right"], out["matched_crossings"]))
    out["pair_rate"] = round_or_none(_ratio(out["pair_right"], out["matched_crossings"]))
    out["top_rate"] = round_or_none(_ratio(out["top_right"], out["top_known"]))
    out["end_to_end_rate"] = round_or_none(_ratio(out["end_to_end"], out["strands"]))
    if any("plan_moves" in r for r in rs):
        out["plan_moves"], out["plan_allowed"] = s("plan_moves"), s("plan_allowed")
    verdicts = [r["verdict_right"] for r in rs if "verdict_right" in r]
    if verdicts:
        out["verdicts"] = len(verdicts)
        out["verdicts_right"] = sum(verdicts)
        out["verdict_rate"] = round_or_none(_ratio(sum(verdicts), len(verdicts)))
    return out


def plan_moves_valid(groups, tangles, strand_wire: dict, truth_crossings, truth_gauss: dict, radius: float):
    """(moves the truth allows, moves) of the detected plans, against the truth's Gauss codes
    (wire id -> "O0 U1 ...", crossings numbered as `truth_crossings`). A move (pull end e of a
    strand back past crossing c) is allowed when, in the truth, c is the first crossing left from
    that end of the strand's wire after the moves before it: then it makes no crossing. The
    strand's direction against its wire's comes from their codes (the same order or reversed);
    a move whose strand or crossing cannot be put on the truth counts as not allowed."""
    to_truth = {m.tangle: m.truth for m in match(_xy(truth_crossings), _xy(tangles), radius)}
    seqs = {int(w): [int(tok[1:]) for tok in code.split()] for w, code in truth_gauss.items()}
    ok = total = 0
    for g in groups:
        left = {w: list(s) for w, s in seqs.items()}
        for m in _get(g, "plan", ()):
            total += 1
            strand, end, crossing = _get(m, "strand"), _get(m, "end"), _get(m, "crossing")
            w = strand_wire.get(strand)
            code = _get(g, "gauss", {}).get(strand) or _get(g, "gauss", {}).get(str(strand), "")
            mine = [to_truth.get(int(tok[1:])) for tok in code.split()]
            if w not in seqs or crossing not in to_truth or None in mine:
                continue
            if mine == seqs[w]:
                truth_end = end
            elif mine == seqs[w][::-1]:
                truth_end = 1 - end
            else:
                continue
            c = to_truth[crossing]
            rest = left[w]
            if rest and (rest[0] if truth_end == 0 else rest[-1]) == c:
                ok += 1
            for k in left:
                left[k] = [x for x in left[k] if x != c]
    return ok, total
