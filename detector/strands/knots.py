"""The knot diagram of traced strands: Gauss codes, Reidemeister reductions, a verdict, a plan.

A strand's *Gauss code* lists the crossings it passes, in order from its first end, each with O
(it is on top there) or U (below): "O3 U0 O1". A closed loop's code is read cyclically. The
crossing numbers are the tangles' indices in the JSON.

`reduce` applies, until none applies (each move is recorded):

- **R1**: a strand passes one crossing twice with nothing between the two passes (a curl): the
  crossing goes. On a closed loop the code is cyclic, so the last and first entries are neighbours.
- **R2**: two crossings c, d that one strand passes one right after the other on top both times,
  and another strand (or another stretch of the same one) passes right after each other below
  both times (one strand lies across the other twice): both go.
- **end**: the first (or last) crossing of an open strand, where it crosses a *different* strand:
  the free end can be pulled back through it, and two different strands are never tied into each
  other by a crossing at a free end. (Not done at a strand's own crossing: the verdict of a single
  open strand is that of its closure, the ends joined far away, so an overhand knot stays a
  trefoil.)

The verdict of a group of strands that share crossings: `free` (no crossing), `unknotted` (the
moves remove every crossing; for a single strand also when what is left has fewer than 3
crossings, or 3 that do not alternate: no knot has such a diagram), or `knotted`; `unknown` for
a group of more than `KNOT_MAX_CROSSINGS`, which is not reduced. A single strand
left with an alternating diagram of the trefoil's shape (3 crossings, "a b c a b c") is a
trefoil, of the figure-eight's shape ("a b c a d c b d", 4 crossings) a figure-eight (a reduced
alternating diagram shows a knot with its fewest crossings); crossings left between two
different strands are reported as `linked`.

`plan` (what to pull first) is in its own function below. Pure functions on small lists.
"""

from __future__ import annotations

from dataclasses import dataclass, field

Code = list  # [(crossing, over: bool), ...]


def gauss_string(code) -> str:
    return " ".join(f"{'O' if o else 'U'}{c}" for c, o in code)


def parse_gauss(text: str) -> list[tuple[int, bool]]:
    """ "O1 U2" -> [(1, True), (2, False)]."""
    out = []
    for tok in text.split():
        if tok[0] not in "OU":
            raise ValueError(f"bad Gauss code entry {tok!r}")
        out.append((int(tok[1:]), tok[0] == "O"))
    return out


@dataclass(frozen=True)
class Move:
    kind: str  # "R1", "R2", "end", "small"
    crossings: tuple[int, ...]
    strands: tuple[int, ...]
    gauss_after: dict  # strand id -> Gauss code after the move

    def to_json(self) -> dict:
        return {
            "move": self.kind,
            "crossings": list(self.crossings),
            "strands": list(self.strands),
            "gauss_after": {str(k): v for k, v in self.gauss_after.items()},
        }


@dataclass(frozen=True)
class PlanMove:
    strand: int
    end: int  # 0: the strand's first end, 1: its last
    at: tuple[float, float]  # where the end is before the move
    crossing: int  # the tangle it undoes
    over: bool  # the end's strand is on top there (lift it) or below (pull it out from under)
    to: tuple[float, float]  # where the end is pulled back to: just past the crossing, along its strand
    pull_px: float  # how far back along the strand

    def to_json(self) -> dict:
        return {
            "strand": self.strand,
            "end": self.end,
            "at": [round(float(v), 1) for v in self.at],
            "crossing": self.crossing,
            "action": "lift" if self.over else "pull out from under",
            "to": [round(float(v), 1) for v in self.to],
            "pull_px": round(float(self.pull_px), 1),
        }


@dataclass(frozen=True)
class Group:
    strands: tuple[int, ...]
    crossings: int
    reduced_crossings: int
    verdict: str  # "free", "unknotted", "knotted"; "unknown": too many crossings to reduce (`KNOT_MAX_CROSSINGS`)
    knot: str | None  # "trefoil", "figure-eight", "linked" or None
    gauss: dict  # strand id -> Gauss code
    reduced: dict  # strand id -> Gauss code after the moves
    moves: tuple[Move, ...] = ()
    plan: tuple[PlanMove, ...] = field(default=())
    doubtful: tuple = ()  # (crossing, confidence, verdict, knot were it flipped), see `analyse`

    def to_json(self) -> dict:
        return {
            "strands": list(self.strands),
            "crossings": self.crossings,
            "reduced_crossings": self.reduced_crossings,
            "verdict": self.verdict,
            "knot": self.knot,
            "gauss": {str(k): v for k, v in self.gauss.items()},
            "reduced_gauss": {str(k): v for k, v in self.reduced.items()},
            "moves": [m.to_json() for m in self.moves],
            "plan": [m.to_json() for m in self.plan],
            "doubtful": [
                {"crossing": c, "confidence": round(p, 4), "verdict_if_flipped": v, "knot_if_flipped": k}
                for c, p, v, k in self.doubtful
            ],
        }


# --- groups and reductions ----------------------------------------------------------------------


def connected_groups(codes: dict) -> list[list[int]]:
    """Strand ids joined by shared crossings, each group sorted, groups by their least id."""
    parent = {s: s for s in codes}

    def root(s):
        while parent[s] != s:
            parent[s] = parent[parent[s]]
            s = parent[s]
        return s

    first_at: dict[int, int] = {}
    for s, code in codes.items():
        for c, _ in code:
            if c in first_at:
                parent[root(s)] = root(first_at[c])
            else:
                first_at[c] = s
    out: dict[int, list[int]] = {}
    for s in codes:
        out.setdefault(root(s), []).append(s)
    return sorted((sorted(g) for g in out.values()), key=lambda g: g[0])


def _neighbours(code, closed: bool):
    """Index pairs (i, i+1) of adjacent entries (and (last, 0) on a closed loop of 3 or more)."""
    n = len(code)
    pairs = [(i, i + 1) for i in range(n - 1)]
    if closed and n >= 2:
        pairs.append((n - 1, 0))
    return pairs


def _without(codes: dict, gone: set) -> dict:
    return {s: [e for e in code if e[0] not in gone] for s, code in codes.items()}


def _find_r1(codes, closed):
    for s, code in codes.items():
        for i, j in _neighbours(code, closed[s]):
            if code[i][0] == code[j][0]:
                return (code[i][0],), (s,)
    return None


def _find_r2(codes, closed):
    # every adjacent pair of distinct crossings with the same flag, by the pair of crossings
    pairs: dict = {}
    for s, code in codes.items():
        for i, j in _neighbours(code, closed[s]):
            (c, oc), (d, od) = code[i], code[j]
            if c != d and oc == od:
                pairs.setdefault(frozenset((c, d)), []).append((s, oc))
    for key, seen in pairs.items():
        flags = {o for _, o in seen}
        if flags == {True, False}:
            c, d = sorted(key)
            return (c, d), tuple(sorted({s for s, _ in seen}))
    return None


def _find_end(codes, closed):
    owner: dict[int, set] = {}
    for s, code in codes.items():
        for c, _ in code:
            owner.setdefault(c, set()).add(s)
    for s, code in codes.items():
        if closed[s] or not code:
            continue
        for c, _ in (code[0], code[-1]):
            if len(owner[c]) == 2:  # a crossing with a different strand
                return (c,), tuple(sorted(owner[c]))
    return None


def reduce(codes: dict, closed: dict) -> tuple[dict, list[Move]]:
    """Apply R1, R2 and end moves (see the module docstring) until none applies."""
    codes = {s: list(c) for s, c in codes.items()}
    moves = []
    while True:
        found = None
        for kind, find in (("R1", _find_r1), ("R2", _find_r2), ("end", _find_end)):
            hit = find(codes, closed)
            if hit is not None:
                found = (kind, *hit)
                break
        if found is None:
            return codes, moves
        kind, crossings, strands = found
        codes = _without(codes, set(crossings))
        moves.append(Move(kind, crossings, strands, {s: gauss_string(c) for s, c in codes.items()}))


def _canonical(seq) -> tuple:
    """The crossing sequence up to rotation, reversal and renumbering (cyclic)."""
    best = None
    n = len(seq)
    for s in (list(seq), list(reversed(seq))):
        for r in range(n):
            rot = s[r:] + s[:r]
            names: dict = {}
            t = tuple(names.setdefault(c, len(names)) for c in rot)
            if best is None or t < best:
                best = t
    return best or ()


TREFOIL = _canonical([1, 2, 3, 1, 2, 3])
FIGURE_EIGHT = _canonical([1, 2, 3, 1, 4, 3, 2, 4])


def _alternating(code) -> bool:
    return len(code) % 2 == 0 and all(code[i][1] != code[(i + 1) % len(code)][1] for i in range(len(code)))


def knot_type(code) -> str | None:
    """ "trefoil" or "figure-eight" when a single strand's reduced code is that knot's shape and
    alternates, else None."""
    if not _alternating(code):
        return None
    shape = _canonical([c for c, _ in code])
    return {TREFOIL: "trefoil", FIGURE_EIGHT: "figure-eight"}.get(shape)


def _diagnose(sub: dict, closed: dict):
    """(verdict, knot, reduced codes, moves, crossings left) of one group's codes."""
    members = sorted(sub)
    n = len({c for code in sub.values() for c, _ in code})
    reduced, moves = reduce(sub, {s: closed[s] for s in members})
    left = {c for code in reduced.values() for c, _ in code}
    knot = None
    if n == 0:
        verdict = "free"
    elif not left:
        verdict = "unknotted"
    elif len(members) == 1:
        (code,) = reduced.values()
        knot = knot_type(code)
        if knot is None and (len(left) < 3 or (len(left) == 3 and not _alternating(code))):
            verdict = "unknotted"  # every diagram with fewer than 3 crossings is the unknot
            moves = moves + [Move("small", tuple(sorted(left)), tuple(members), {members[0]: ""})]
            left = set()
        else:
            verdict = "knotted"
    else:
        verdict = "knotted"
        owners: dict[int, set] = {}
        for s, code in reduced.items():
            for c, _ in code:
                owners.setdefault(c, set()).add(s)
        if any(len(v) == 2 for v in owners.values()):
            knot = "linked"
    return verdict, knot, reduced, moves, left


# A group with more crossings than this lists its doubtful crossings without their flipped
# verdicts (None), and so does every group once an image's groups have had `DOUBT_MAX_FLIPS`:
# each flip is a whole reduction of its group. Noise images given as their own masks made groups
# of 173 / 351 crossings whose analysis took 4 / 37 s, and 2269 crossings in groups of up to 60
# whose 797 reductions took 24 s
DOUBT_MAX_CROSSINGS, DOUBT_MAX_FLIPS = 60, 100
# A group with more crossings than this is not reduced: its verdict is "unknown" (the reduction
# grows with the square of the crossings: 2161 took 11 s, from a noise image given as its own mask)
KNOT_MAX_CROSSINGS = 500


def analyse(codes: dict, closed: dict, confidence: dict | None = None, doubt_below: float = 0.9) -> list[Group]:
    """One `Group` per set of strands that share crossings (strand id -> code, strand id -> closed).

    `confidence`: crossing -> the probability that its strand on top is right (the tangles'
    `confidence`). Each crossing below `doubt_below` is listed in the group's `doubtful` with the
    verdict the group would get were its over and under the other way round: whether the
    verdict hangs on it (None in a group of more than `DOUBT_MAX_CROSSINGS` crossings, and after
    `DOUBT_MAX_FLIPS` flips)."""
    out = []
    flips = 0
    for members in connected_groups(codes):
        sub = {s: codes[s] for s in members}
        crossings = {c for code in sub.values() for c, _ in code}
        n = len(crossings)
        if n > KNOT_MAX_CROSSINGS:
            verdict, knot, reduced, moves, left = "unknown", None, sub, [], crossings
        else:
            verdict, knot, reduced, moves, left = _diagnose(sub, closed)
        doubtful = []
        for c in sorted(crossings):
            p = (confidence or {}).get(c)
            if p is None or p >= doubt_below:
                continue
            if n > DOUBT_MAX_CROSSINGS or flips >= DOUBT_MAX_FLIPS:  # (an "unknown" group is larger still)
                doubtful.append((c, float(p), None, None))
                continue
            flips += 1
            flipped = {s: [(x, (not o) if x == c else o) for x, o in code] for s, code in sub.items()}
            v, k, *_ = _diagnose(flipped, closed)
            doubtful.append((c, float(p), v, k))
        out.append(
            Group(
                tuple(members),
                n,
                len(left),
                verdict,
                knot,
                {s: gauss_string(sub[s]) for s in members},
                {s: gauss_string(reduced[s]) for s in members},
                tuple(moves),
                doubtful=tuple(doubtful),
            )
        )
    return out


# --- what to pull first ---------------------------------------------------------------------------


def plan(entries: dict, closed: dict, position, lengths: dict, margin_px: float = 12.0) -> list[PlanMove]:
    """Moves that each take one crossing away and make none.

    `entries`: strand id -> [(crossing, over, arc length px from the first end)]; `position(s, a)`:
    the point at arc length a on strand s; `lengths`: strand id -> length px.

    The rule: a free end pulled back along its own path, past the first crossing it meets, takes
    that crossing away, and makes no new one, since the end only leaves places the strand lay on
    (the rest of the picture stays). At each step every free end's nearest crossing is a move;
    the one taken is an end on top there (it is lifted off, touching nothing) before an end below
    (pulled out from under), then the shortest pull. The end then rests `margin_px` past the
    crossing (or half way to the next one), and its crossing is gone from every strand.
    Closed loops have no end: a group of loops gets no move."""
    live = {s: list(e) for s, e in entries.items() if not closed[s]}
    others = {s: list(e) for s, e in entries.items() if closed[s]}
    tip = {s: [0.0, float(lengths[s])] for s in live}
    moves = []
    while True:
        best = None
        for s, es in live.items():
            if not es:
                continue
            second = (es[1], es[-2]) if len(es) > 1 else (None, None)
            for end, entry, nxt in ((0, es[0], second[0]), (1, es[-1], second[1])):
                pull = abs(entry[2] - tip[s][end])
                key = (0 if entry[1] else 1, pull, s, end)
                if best is None or key < best[0]:
                    best = (key, s, end, entry, nxt)
        if best is None:
            return moves
        _, s, end, (c, over, a), nxt = best
        room = abs(nxt[2] - a) / 2.0 if nxt is not None else margin_px
        to = a + min(margin_px, room) * (1 if end == 0 else -1)
        moves.append(PlanMove(s, end, position(s, tip[s][end]), c, bool(over), position(s, to), abs(to - tip[s][end])))
        tip[s][end] = to
        for group in (live, others):
            for k in group:
                group[k] = [e for e in group[k] if e[0] != c]
