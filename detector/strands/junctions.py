"""The `strands` method, step 3: where two strands cross, and which skeleton arms form each strand.

On a skeleton an X crossing shows either as one junction with four branches or, more often,
as two three-way junctions joined by a short *bridge* along the acute angle's bisector (the
thinning meets the two tubes' union as one fat band there). So a candidate crossing is a
junction cluster of degree 4 (or of degree 5, where a third wire ends at the crossing or crosses
close by: the four ends that pair straightest, `straightest_four`), or two clusters of degree 3
joined by a bridge shorter than `strands_bridge_widths` tube widths. Its four *arms* are paired
into two strands by direction continuity (a strand runs on nearly straight through a crossing)
and, across a bridge, by colour where that joins two colours and another pairing does not
(`by_colour`); each strand's centre line through the crossing is a parabola fitted to its two
arms, and the crossing is where the two parabolas meet. Across a bridge each strand must pass
through it, one arm at each junction: a pairing that keeps both of a strand's arms at one
junction is two wires that touch, not a crossing.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from detector.common.small_arrays import median
from detector.strands.pixels import at_all, mean_inside
from detector.strands.skeleton import Graph


@dataclass(frozen=True)
class Arm:
    branch: int  # index into Graph.branches
    points: np.ndarray  # (K, 2) float: centre-line samples used for the fit, ordered outward
    direction: np.ndarray  # (2,) unit vector pointing away from the crossing
    radius: float  # px, half the tube width along this arm (distance transform on its centre line)
    from_end: bool = False  # the arm leaves the crossing from the branch's last pixel (see `make_arms`)


@dataclass(frozen=True)
class StrandAxis:
    """A strand's centre line near the crossing: v = c0 + c1 u + c2 u^2 in a local frame."""

    origin: np.ndarray  # (2,)
    axis: np.ndarray  # (2,) unit, along the strand
    normal: np.ndarray  # (2,) unit, axis turned +90 degrees
    coeffs: tuple[float, float, float]
    arms: tuple[int, int]  # indices into Candidate.arms
    radius: float  # px, half width

    def point(self, u):
        u = np.asarray(u, float)
        c0, c1, c2 = self.coeffs
        return self.origin + u[..., None] * self.axis + (c0 + c1 * u + c2 * u * u)[..., None] * self.normal

    def tangent(self, u) -> np.ndarray:
        return np.array(self._tangent(float(u)))

    def angle_deg(self, u) -> float:
        tx, ty = self._tangent(float(u))
        return math.degrees(math.atan2(ty, tx)) % 180.0

    def _tangent(self, u: float) -> tuple[float, float]:
        # in Python floats: numpy's overhead on 2-vectors is most of the cost here
        (ax, ay), (nx, ny) = self.axis.tolist(), self.normal.tolist()
        slope = self.coeffs[1] + 2 * self.coeffs[2] * u
        dx, dy = ax + slope * nx, ay + slope * ny
        n = math.sqrt(dx * dx + dy * dy)
        return dx / n, dy / n


@dataclass
class Candidate:
    """One crossing of two strands found on the skeleton."""

    x: float
    y: float
    clusters: tuple[int, ...]  # junction clusters it was built from
    centre: np.ndarray  # (2,) mean of those clusters' centres
    arms: list[Arm]
    strands: tuple[StrandAxis, StrandAxis]
    u: tuple[float, float]  # each strand's parameter at the crossing
    bend_deg: tuple[float, float]  # how far each strand's two arms are from straight on
    bridge_px: float = 0.0  # length of the bridge between the two 3-way junctions (0: one 4-way)

    @property
    def angle_deg(self) -> float:
        """Crossing angle, 0..90 degrees."""
        d = abs(self.strands[0].angle_deg(self.u[0]) - self.strands[1].angle_deg(self.u[1])) % 180.0
        return min(d, 180.0 - d)


def _unit(v):
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 0 else np.array([1.0, 0.0])


def _outward_path(graph: Graph, bi: int, from_end: bool) -> np.ndarray:
    """Branch `bi`'s pixels ordered away from the junction it leaves (from its end if `from_end`)."""
    path = graph.branches[bi].path.astype(float)
    return path[::-1] if from_end else path


def arm_samples(path: np.ndarray, centre, d0: float, d1: float, min_points: int = 4, distance=None) -> np.ndarray:
    """The samples of an outward path between distances d0 and d1 from `centre` (walking out,
    stopping at the first sample beyond d1). Short arms give their outermost few samples.
    `distance`: each sample's distance to `centre`, if made already."""
    d = np.hypot(*(path - centre).T) if distance is None else distance
    beyond = np.nonzero(d > d1)[0]
    stop = beyond[0] if len(beyond) else len(path)
    sel = np.nonzero(d[:stop] >= d0)[0]
    if len(sel) >= min_points:
        return path[sel]
    k = min(len(path), max(min_points, 2))
    return path[max(0, stop - k) : max(stop, k)]


def _direction(points: np.ndarray, centre) -> np.ndarray:
    """The samples' principal axis (unit), pointing away from `centre`."""
    mean = points.mean(axis=0)
    q = points - mean
    x, y = q[:, 0], q[:, 1]
    sxx, syy, sxy = float(x @ x), float(y @ y), float(x @ y)
    mx, my = float(mean[0]) - float(centre[0]), float(mean[1]) - float(centre[1])
    if len(points) >= 2 and sxx + syy > 0:
        # the major axis of the 2x2 scatter matrix, in closed form
        angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
        dx, dy = math.cos(angle), math.sin(angle)
    else:
        n = math.hypot(mx, my)
        dx, dy = (mx / n, my / n) if n > 0 else (1.0, 0.0)
    return np.array([dx, dy] if dx * mx + dy * my >= 0 else [-dx, -dy])


def make_arms(graph: Graph, ends: list[tuple[int, bool]], centre, radius_map, d0, d1, d_fit) -> list[Arm]:
    """Arms for branch ends (branch index, the branch leaves from its last pixel).

    The direction comes from the samples between d0 and d1 from the centre (near the
    crossing, where a tight bend has not turned the arm yet); the centre-line samples kept
    for the strand's fit run on to d_fit (a longer stretch pins the line down better)."""
    arms = []
    for bi, from_end in ends:
        path = _outward_path(graph, bi, from_end)
        d = np.hypot(*(path - centre).T)
        near = arm_samples(path, centre, d0, d1, distance=d)
        pts = arm_samples(path, centre, d0, max(d1, d_fit), distance=d)
        ip = pts.astype(np.intp)  # skeleton pixels: whole numbers, inside the image
        r = float(median(radius_map[ip[:, 1], ip[:, 0]]))
        arms.append(Arm(bi, pts, _direction(near, centre), r, from_end))
    return arms


PAIRINGS = (((0, 1), (2, 3)), ((0, 2), (1, 3)), ((0, 3), (1, 2)))  # of four arms into two strands


def _bend(arms: list[Arm], pair) -> float:
    """How far a strand's two arms are from running straight on, degrees."""
    (ax, ay), (bx, by) = arms[pair[0]].direction.tolist(), arms[pair[1]].direction.tolist()
    return math.degrees(math.acos(min(1.0, max(-1.0, -(ax * bx + ay * by)))))


def bend_cost(bends) -> float:
    """What a pairing's bends (degrees) cost: the sum of 1 - cos over its strands."""
    return sum(1.0 - math.cos(math.radians(x)) for x in bends)


def pair_arms(arms: list[Arm]) -> tuple[tuple[int, int], tuple[int, int], tuple[float, float]]:
    """The pairing of four arms into two strands that bends them least (`bend_cost`): ((a, b), (c, d), bends)."""
    best = None
    for (a, b), (c, d) in PAIRINGS:
        bends = (_bend(arms, (a, b)), _bend(arms, (c, d)))
        cost = bend_cost(bends)
        if best is None or cost < best[0]:
            best = (cost, (a, b), (c, d), bends)
    return best[1], best[2], best[3]


def fit_strand(arms: list[Arm], pair: tuple[int, int], centre) -> StrandAxis:
    a, b = arms[pair[0]], arms[pair[1]]
    axis = _unit(a.direction - b.direction)
    normal = np.array([-axis[1], axis[0]])
    pts = np.vstack([a.points, b.points])
    q = pts - centre
    u, v = q @ axis, q @ normal
    # a parabola needs samples on both sides of the junction; otherwise a line
    lo, hi = (float(u.min()), float(u.max())) if len(u) else (0.0, 0.0)
    deg = 2 if min(hi, -lo) > 2.0 and len(pts) >= 6 else 1
    scale = max(hi, -lo, 1.0)
    c = _least_squares_poly(u / scale, v, deg)
    coeffs = (c[0], c[1] / scale, c[2] / (scale * scale) if deg == 2 else 0.0)
    return StrandAxis(np.asarray(centre, float), axis, normal, coeffs, pair, 0.5 * (a.radius + b.radius))


def _least_squares_poly(x: np.ndarray, y: np.ndarray, deg: int) -> list[float]:
    """Coefficients c_0..c_deg (increasing powers) of the least-squares polynomial through
    (x, y), x within [-1, 1]: the normal equations, solved by elimination in Python floats
    (numpy's lstsq costs about 40 us on a few dozen points). Left to lstsq when the points do
    not pin the polynomial down (fewer distinct x than coefficients)."""
    m = deg + 1
    rows = np.empty((m + 1, len(x)))  # 1, x, (x^2,) y
    rows[0], rows[1] = 1.0, x
    if deg == 2:
        np.multiply(x, x, out=rows[2])
    rows[m] = y
    g = (rows[:m] @ rows.T).tolist()  # the normal equations' matrix and right-hand side
    scale = max(g[i][i] for i in range(m))
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(g[r][col]) > abs(g[piv][col]):
                piv = r
        if not abs(g[piv][col]) > 1e-9 * scale:
            return [float(c) for c in np.linalg.lstsq(rows[:m].T, y, rcond=None)[0]]
        g[col], g[piv] = g[piv], g[col]
        for r in range(col + 1, m):
            f = g[r][col] / g[col][col]
            g[r] = [g[r][k] - f * g[col][k] for k in range(m + 1)]
    c = [0.0] * m
    for i in reversed(range(m)):
        c[i] = (g[i][m] - sum(g[i][k] * c[k] for k in range(i + 1, m))) / g[i][i]
    return c


def meet(sa: StrandAxis, sb: StrandAxis, limit: float) -> tuple[float, float] | None:
    """Parameters (ua, ub) where the two centre lines cross (Newton from the centre), or None
    when they do not within `limit` px of the origin."""
    # in Python floats, the 2x2 system solved by Cramer's rule: numpy's overhead on 2-vectors
    # was most of the cost
    (oxa, oya), (axa, aya), (nxa, nya) = sa.origin.tolist(), sa.axis.tolist(), sa.normal.tolist()
    (oxb, oyb), (axb, ayb), (nxb, nyb) = sb.origin.tolist(), sb.axis.tolist(), sb.normal.tolist()
    a0, a1, a2 = sa.coeffs
    b0, b1, b2 = sb.coeffs

    def gap(ua: float, ub: float) -> tuple[float, float]:  # sa.point(ua) - sb.point(ub)
        va, vb = a0 + a1 * ua + a2 * ua * ua, b0 + b1 * ub + b2 * ub * ub
        return (oxa + ua * axa + va * nxa) - (oxb + ub * axb + vb * nxb), (oya + ua * aya + va * nya) - (
            oyb + ub * ayb + vb * nyb
        )

    ua = ub = 0.0
    for _ in range(12):
        fx, fy = gap(ua, ub)
        sla, slb = a1 + 2 * a2 * ua, b1 + 2 * b2 * ub
        jax, jay = axa + sla * nxa, aya + sla * nya  # d point_a / d ua
        jbx, jby = -(axb + slb * nxb), -(ayb + slb * nyb)  # d (-point_b) / d ub
        det = jax * jby - jbx * jay
        if abs(det) < 1e-6:
            return None
        da, db = (jbx * fy - fx * jby) / det, (fx * jay - jax * fy) / det
        ua, ub = ua + da, ub + db
        if abs(ua) > limit or abs(ub) > limit:
            return None
        if math.hypot(da, db) < 1e-3:
            break
    if math.hypot(*gap(ua, ub)) > 0.5:
        return None
    return ua, ub


def branch_ends(graph: Graph) -> list[list[tuple[int, bool]]]:
    """Per junction cluster, the branches that end there: (branch index, True where its path
    ends at the cluster, False where it starts there)."""
    ends_at: list[list[tuple[int, bool]]] = [[] for _ in range(len(graph.cluster_centres))]
    for bi, b in enumerate(graph.branches):
        if b.start >= 0:
            ends_at[b.start].append((bi, False))
        if b.end >= 0:
            ends_at[b.end].append((bi, True))
    return ends_at


def candidates(graph: Graph, radius_map: np.ndarray, params, lab=None) -> tuple[list[Candidate], list[dict]]:
    """Crossing candidates of a skeleton graph, and the rejected ones (with why) for the trace.

    `radius_map` is the mask's distance transform (px to the nearest background pixel); `lab`, a
    callable giving the image in CIE L*a*b* (`pixels.lazy_lab`): with it, arms are paired by
    colour where the pairing that bends least joins arms of very different colours (`by_colour`)."""
    n = len(graph.cluster_centres)
    on_skel = radius_map[graph.skeleton]
    width = 2.0 * float(median(on_skel)) if on_skel.size else 10.0
    ends_at = branch_ends(graph)
    groups: list[tuple[tuple[int, ...], list[tuple[int, bool]], float]] = []
    used = set()
    # two 3-way junctions joined by a short bridge: one crossing, shortest bridges first
    bridges = sorted(
        (b.length, bi)
        for bi, b in enumerate(graph.branches)
        if b.start >= 0
        and b.end >= 0
        and b.start != b.end
        and len(ends_at[b.start]) == 3
        and len(ends_at[b.end]) == 3
        and b.length <= params.strands_bridge_widths * width
    )
    for length, bi in bridges:
        b = graph.branches[bi]
        if b.start in used or b.end in used:
            continue
        ends = [e for e in ends_at[b.start] + ends_at[b.end] if e[0] != bi]
        if len(ends) != 4:
            continue
        used.update((b.start, b.end))
        groups.append(((b.start, b.end), ends, float(length)))
    for c in range(n):
        if c not in used and len(ends_at[c]) == 4:
            groups.append(((c,), ends_at[c], 0.0))
        elif c not in used and len(ends_at[c]) == 5:
            four = straightest_four(graph, ends_at[c], graph.cluster_centres[c], radius_map, params, width)
            groups.append(((c,), four, 0.0))
    found, rejected = [], []
    for clusters, ends, bridge in groups:
        centre = graph.cluster_centres[list(clusters)].mean(axis=0)
        cand, why = _candidate(graph, radius_map, params, clusters, ends, centre, bridge, width, lab)
        if cand is None:
            rejected.append({"x": float(centre[0]), "y": float(centre[1]), "clusters": clusters, "why": why})
        else:
            found.append(cand)
    return found, rejected


def straightest_four(graph: Graph, ends, centre, radius_map, params, width: float) -> list:
    """Of a 5-way junction's branch ends, the four whose pairing into two strands bends least:
    where a third wire crosses near a crossing, or ends at it, the skeleton meets in five
    branches, and the crossing is the two strands that run on straightest through it."""
    d0, d1 = params.strands_arm_from_widths * width, params.strands_arm_to_widths * width
    arms = make_arms(graph, ends, centre, radius_map, d0, d1, d1)

    def cost(four):
        return bend_cost(pair_arms([arms[k] for k in four])[2])

    best = min(itertools.combinations(range(len(ends)), 4), key=cost)
    return [ends[k] for k in best]


def _candidate(graph, radius_map, params, clusters, ends, centre, bridge, width, lab=None):
    d0, d1 = params.strands_arm_from_widths * width, params.strands_arm_to_widths * width
    d_fit = params.strands_fit_to_widths * width
    arms = make_arms(graph, ends, centre, radius_map, d0, d1, d_fit)
    pa, pb, bends = pair_arms(arms)
    sa, sb = fit_strand(arms, pa, centre), fit_strand(arms, pb, centre)
    # shallow crossings: the two tubes only part well away from the junction, so fit again
    # on samples beyond the point where their centre lines are a tube width apart
    ang = _angle_between(sa.axis, sb.axis)
    if ang < 60.0:
        reach = (sa.radius + sb.radius) / max(math.sin(math.radians(max(ang, 8.0))), 1e-3)
        if reach > d0:
            arms = make_arms(graph, ends, centre, radius_map, reach, reach + (d1 - d0), reach + (d_fit - d0))
            pa, pb, bends = pair_arms(arms)
            sa, sb = fit_strand(arms, pa, centre), fit_strand(arms, pb, centre)
    paired = by_colour(arms, (pa, pb), lab) if lab is not None and bridge >= BY_COLOUR_BRIDGE * width else None
    if paired is not None:
        (pa, pb), bends = paired, (_bend(arms, paired[0]), _bend(arms, paired[1]))
        sa, sb = fit_strand(arms, pa, centre), fit_strand(arms, pb, centre)
    if bridge > 0 and {pa, pb} == set(PAIRINGS[0]):  # arms 0, 1 leave the bridge's one end, 2, 3 its other
        return None, "each strand leaves from one junction of the bridge: two wires that touch"
    if max(bends) > params.strands_max_bend_deg:
        arms_of = "arms of one colour" if paired is not None else "arms"
        return None, f"{arms_of} bend {max(bends):.0f} deg > {params.strands_max_bend_deg:g}: not two strands through"
    uv = meet(sa, sb, 2.5 * width + bridge)
    if uv is None:
        return None, "the two centre lines do not meet near the junction"
    p = sa.point(uv[0])
    if at_all(radius_map, p[None])[0][0] <= 0:
        return None, "the two centre lines meet off the wire mask"
    cand = Candidate(float(p[0]), float(p[1]), tuple(clusters), centre, arms, (sa, sb), uv, bends, bridge)
    if cand.angle_deg < params.strands_min_angle_deg:
        return None, f"crossing angle {cand.angle_deg:.0f} deg < {params.strands_min_angle_deg:g}"
    return cand, ""


APART_LAB, ALIKE_LAB = 60.0, 25.0  # Lab distances (OpenCV's 8-bit scale) of `by_colour`
BY_COLOUR_BRIDGE = 1.0  # tube widths: `by_colour` asked of two 3-way junctions this far apart and more


def by_colour(arms: list[Arm], pairing, lab):
    """Another pairing of four arms than `pairing`, where `pairing` joins two arms of very
    different colours (a strand's two arms further apart than APART_LAB in mean L*a*b*) and the
    other joins arms of one colour each (ALIKE_LAB at most): a strand keeps its colour through a
    crossing. Where one wire runs under another and back (a U), the skeleton meets the top wire in
    two 3-way junctions joined along it, and the pairing that bends least joins the top wire's arm
    to the U's: one false crossing between the two real ones. None: keep `pairing`."""
    image = lab()
    colours = [mean_inside(image, a.points) for a in arms]

    def apart(p):
        return max(float(np.linalg.norm(colours[i] - colours[j])) for i, j in p)

    if apart(pairing) <= APART_LAB:
        return None
    best = min(PAIRINGS, key=apart)
    return best if apart(best) <= ALIKE_LAB else None


def _angle_between(a, b) -> float:
    (ax, ay), (bx, by) = a.tolist(), b.tolist()
    return math.degrees(math.acos(min(1.0, abs(ax * bx + ay * by))))
