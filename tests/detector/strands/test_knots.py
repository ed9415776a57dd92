"""The knot diagram (`detector.strands.knots`) on hand-written Gauss codes, and the plan on drawn tangles."""

from __future__ import annotations

import pytest

import detector
from detector.strands.knots import analyse, connected_groups, gauss_string, knot_type, parse_gauss, plan, reduce
from helpers import x_crossing
from tangle_viz.scenes import knots as drawn


def _analyse(closed_codes: dict):
    """{id: ("O1 U2", closed)} -> groups."""
    codes = {k: parse_gauss(c) for k, (c, _) in closed_codes.items()}
    return analyse(codes, {k: cl for k, (_, cl) in closed_codes.items()})


def test_gauss_codes_read_and_write_back():
    assert parse_gauss("O1 U12") == [(1, True), (12, False)]
    assert gauss_string(parse_gauss("U3 O0 O7")) == "U3 O0 O7"
    with pytest.raises(ValueError):
        parse_gauss("X1")


@pytest.mark.parametrize("closed", [True, False])
def test_a_trefoil_does_not_reduce_and_is_named(closed):
    (g,) = _analyse({0: ("O1 U2 O3 U1 O2 U3", closed)})
    assert (g.verdict, g.knot, g.crossings, g.reduced_crossings) == ("knotted", "trefoil", 3, 3)
    assert g.moves == ()  # an overhand knot's ends are not pulled through its own crossings


def test_a_figure_eight_does_not_reduce_and_is_named():
    (g,) = _analyse({0: ("O1 U2 O3 U1 O4 U3 O2 U4", True)})
    assert (g.verdict, g.knot, g.reduced_crossings) == ("knotted", "figure-eight", 4)


def test_an_unknot_loses_its_curl_by_r1_and_the_strand_across_it_by_r2():
    (g,) = _analyse({0: ("O5 U5 O1 O2", True), 1: ("U2 U1", True)})
    assert [m.kind for m in g.moves] == ["R1", "R2"]
    assert g.moves[0].crossings == (5,) and set(g.moves[1].crossings) == {1, 2}
    assert (g.verdict, g.reduced_crossings, g.crossings) == ("unknotted", 0, 3)
    assert g.moves[0].gauss_after == {0: "O1 O2", 1: "U2 U1"}


def test_r1_sees_the_last_and_first_entries_of_a_loop_as_neighbours_but_not_of_an_open_strand():
    codes = {0: parse_gauss("U4 O1 U2 O3 U1 O2 U3 O4")}
    reduced, moves = reduce(codes, {0: True})
    assert moves[0].kind == "R1" and moves[0].crossings == (4,)
    reduced, moves = reduce(codes, {0: False})
    assert moves == [] and reduced == codes


def test_a_trefoil_drawn_with_a_crossing_flipped_is_an_unknot():
    (g,) = _analyse({0: ("O1 U2 U3 U1 O2 O3", True)})
    assert g.verdict == "unknotted" and g.knot is None


def test_two_open_strands_lying_across_each_other_come_apart():
    (g,) = _analyse({0: ("O1", False), 1: ("U1", False)})
    assert (g.verdict, [m.kind for m in g.moves]) == ("unknotted", ["end"])
    (g,) = _analyse({0: ("O1 O2", False), 1: ("U2 U1", False)})
    assert g.verdict == "unknotted"


def test_linked_loops_stay_linked_and_an_open_strand_threaded_through_a_loop_comes_out():
    (g,) = _analyse({0: ("O1 U2", True), 1: ("U1 O2", True)})
    assert (g.verdict, g.knot, g.reduced_crossings) == ("knotted", "linked", 2)
    (g,) = _analyse({0: ("O1 U2", False), 1: ("U1 O2", True)})
    assert g.verdict == "unknotted" and [m.kind for m in g.moves] == ["end", "end"]


def test_strands_are_grouped_by_shared_crossings_and_a_strand_alone_is_free():
    codes = {0: parse_gauss("O1"), 1: parse_gauss("U1"), 2: parse_gauss("O2 U2"), 3: []}
    assert connected_groups(codes) == [[0, 1], [2], [3]]
    groups = analyse(codes, {0: False, 1: False, 2: False, 3: False})
    assert [g.verdict for g in groups] == ["unknotted", "unknotted", "free"]


def test_knot_type_needs_the_shape_and_alternation():
    assert knot_type(parse_gauss("U3 O1 U2 O3 U1 O2")) == "trefoil"  # any numbering, any start
    assert knot_type(parse_gauss("O1 U2 O1 U2")) is None
    assert knot_type(parse_gauss("O1 O2 U3 U1 O2 U3")) is None


# --- the plan ---------------------------------------------------------------------------------------


def _line_position(lengths):
    return lambda s, a: (float(a), float(10 * s))


def test_the_plan_lifts_an_end_on_top_before_pulling_one_out_from_under():
    # strand 0 over crossing 0 at 100 px of 300; strand 1 under it at 40 px of 300
    entries = {0: [(0, True, 100.0)], 1: [(0, False, 40.0)]}
    moves = plan(entries, {0: False, 1: False}, _line_position(None), {0: 300.0, 1: 300.0})
    (m,) = moves
    assert (m.strand, m.end, m.crossing, m.over) == (0, 0, 0, True)  # the top end, though farther
    assert m.to == (112.0, 0.0) and m.pull_px == pytest.approx(112.0)


def test_the_plan_unties_an_overhand_knot_one_nearest_crossing_at_a_time():
    code = parse_gauss("O1 U2 O3 U1 O2 U3")
    arcs = [100.0, 150.0, 200.0, 250.0, 300.0, 350.0]
    entries = {0: [(c, o, a) for (c, o), a in zip(code, arcs)]}
    moves = plan(entries, {0: False}, _line_position(None), {0: 450.0})
    assert sorted(m.crossing for m in moves) == [1, 2, 3]
    left = list(entries[0])
    tips = [0.0, 450.0]
    for m in moves:  # each move takes the crossing nearest its end at that time: it makes none
        nearest = left[0] if m.end == 0 else left[-1]
        assert m.crossing == nearest[0] and m.at[0] == pytest.approx(tips[m.end])
        tips[m.end] = m.to[0]
        left = [e for e in left if e[0] != m.crossing]
    assert moves[0].over  # "O1" from the first end: lifted first


def test_closed_loops_get_no_plan():
    entries = {0: [(1, True, 10.0), (2, False, 50.0)], 1: [(1, False, 5.0), (2, True, 60.0)]}
    assert plan(entries, {0: True, 1: True}, _line_position(None), {0: 100.0, 1: 100.0}) == []


def test_on_drawn_tubes_the_plan_lifts_the_tube_on_top():
    r = detector.detect(x_crossing().image)
    (g,) = r.groups
    (m,) = g.plan
    assert m.strand == r.tangles[0].over_strand and m.over and m.crossing == 0
    assert tuple(m.at) in [tuple(round(v, 6) for v in e) for e in r.strands[m.strand].ends]


@pytest.mark.parametrize("name, moves", [("ring_and_line", 2), ("rings_linked", 0), ("curl", 1)])
def test_on_drawn_knots_every_crossing_an_end_can_reach_is_taken_once(name, moves):
    scene, truth = drawn.scene(name)
    r = detector.detect(scene.image)
    plans = [m for g in r.groups for m in g.plan]
    assert len(plans) == moves
    assert len({m.crossing for m in plans}) == moves
    for m in plans:  # the strand pulled lies on top there, as the drawing has it
        t = r.tangles[m.crossing]
        assert m.over == (t.over_strand == m.strand)


def test_a_doubtful_crossing_is_listed_with_the_verdict_it_would_give_flipped():
    codes = {0: parse_gauss("O1 U2 O3 U1 O2 U3")}
    (g,) = analyse(codes, {0: True}, confidence={1: 0.7, 2: 0.95, 3: 0.99})
    assert (g.verdict, g.knot) == ("knotted", "trefoil")
    assert g.doubtful == ((1, 0.7, "unknotted", None),)  # the verdict hangs on crossing 1
    assert g.to_json()["doubtful"] == [
        {"crossing": 1, "confidence": 0.7, "verdict_if_flipped": "unknotted", "knot_if_flipped": None}
    ]
    (g,) = analyse({0: parse_gauss("O1"), 1: parse_gauss("U1")}, {0: False, 1: False}, confidence={1: 0.6})
    assert g.doubtful == ((1, 0.6, "unknotted", None),)  # two strands across: it does not matter


def test_a_large_groups_doubtful_crossings_are_listed_without_flipping():
    """Over `DOUBT_MAX_CROSSINGS` crossings the group's doubtful crossings are listed with no
    flipped verdict (None): each would be a reduction of the whole group, and a noise image's
    351 crossings took 37 s. At the limit they are flipped."""
    from detector.strands.knots import DOUBT_MAX_CROSSINGS

    for n in (DOUBT_MAX_CROSSINGS, DOUBT_MAX_CROSSINGS + 1):
        # two closed strands, one always on top: linked n times, every crossing doubtful
        codes = {0: [(c, True) for c in range(n)], 1: [(c, False) for c in range(n)]}
        (g,) = analyse(codes, {0: True, 1: True}, confidence=dict.fromkeys(range(n), 0.6))
        assert g.crossings == n and len(g.doubtful) == n
        flipped = {v for _, _, v, _ in g.doubtful}
        assert (flipped == {None}) == (n > DOUBT_MAX_CROSSINGS)
        assert all(d["verdict_if_flipped"] is None for d in g.to_json()["doubtful"]) == (n > DOUBT_MAX_CROSSINGS)


def test_an_images_flips_are_bounded():
    """After `DOUBT_MAX_FLIPS` flipped reductions the image's remaining doubtful crossings are
    listed unflipped, in the groups' order."""
    from detector.strands.knots import DOUBT_MAX_FLIPS

    codes, closed = {}, {}
    for g in range(DOUBT_MAX_FLIPS // 2 + 1):  # groups of two strands crossing twice
        codes[2 * g] = [(2 * g, True), (2 * g + 1, True)]
        codes[2 * g + 1] = [(2 * g, False), (2 * g + 1, False)]
        closed[2 * g] = closed[2 * g + 1] = True
    groups = analyse(codes, closed, confidence=dict.fromkeys(range(len(codes)), 0.6))
    verdicts = [v for g in groups for _, _, v, _ in g.doubtful]
    assert len(verdicts) == len(codes) > DOUBT_MAX_FLIPS
    assert None not in verdicts[:DOUBT_MAX_FLIPS] and set(verdicts[DOUBT_MAX_FLIPS:]) == {None}


def test_a_group_too_large_to_reduce_is_unknown():
    """Over `KNOT_MAX_CROSSINGS` a group is not reduced (the reduction grows with the square of
    the crossings): its verdict is "unknown", with no moves and every crossing left."""
    from detector.strands.knots import KNOT_MAX_CROSSINGS

    for n in (KNOT_MAX_CROSSINGS, KNOT_MAX_CROSSINGS + 1):
        # an open strand across a closed one n times, alternately on top: R2 pairs remove them all
        codes = {0: [(c, c % 2 == 0) for c in range(n)], 1: [(c, c % 2 == 1) for c in range(n)]}
        (g,) = analyse(codes, {0: False, 1: True})
        if n > KNOT_MAX_CROSSINGS:
            assert (g.verdict, g.knot, g.moves, g.reduced_crossings) == ("unknown", None, (), n)
            assert g.to_json()["verdict"] == "unknown"
        else:
            assert g.verdict == "unknotted" and g.reduced_crossings == 0
