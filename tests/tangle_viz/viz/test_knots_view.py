"""The strands' recording (`tangle_viz.viz.log_strands.log_knots`): what it shows is what the JSON says."""

from __future__ import annotations

import pytest

import detector
from tangle_viz.scenes import knots
from tangle_viz.viz.rrdio import read_entities
from tangle_viz.viz.stream import write_recording


@pytest.fixture(scope="module")
def ring_recording(tmp_path_factory):
    scene, _ = knots.scene("ring_and_line")
    path = tmp_path_factory.mktemp("rec") / "ring.rrd"
    result = write_recording(path, scene.image, detector.Params())
    return result, read_entities(path)


def test_each_strand_is_drawn_in_its_own_colour_with_its_id(ring_recording):
    result, ents = ring_recording
    (row,) = ents["/knots/strands"]
    assert len(row["LineStrips2D:strips"]) == len(result.strands) == 2
    assert len({tuple(c) if isinstance(c, list) else c for c in row["LineStrips2D:colors"]}) == 2
    assert row["LineStrips2D:labels"] == [f"strand {s.id}{' (loop)' if s.closed else ''}" for s in result.strands]
    (crossings,) = ents["/knots/crossings"]
    assert crossings["Points2D:labels"] == [
        f"{i}: {t.over_strand} over {t.under_strand}" for i, t in enumerate(result.tangles)
    ]


def test_the_plan_is_drawn_as_arrows_from_the_ends(ring_recording):
    result, ents = ring_recording
    (g,) = result.groups
    (row,) = ents["/knots/plan"]
    assert len(row["Arrows2D:origins"]) == len(g.plan) == 2
    for (ox, oy), m in zip(row["Arrows2D:origins"], g.plan):
        assert (ox - 0.5, oy - 0.5) == pytest.approx(m.at, abs=0.01)


def test_the_reduction_has_its_own_timeline_one_step_per_move(ring_recording):
    result, ents = ring_recording
    (g,) = result.groups
    steps = ents["/knots/reduction/step"]
    assert [r["reduction"] for r in steps] == list(range(len(g.moves) + 2))  # the diagram, each move, done
    assert "R2" in steps[1]["TextDocument:text"][0]
    (removed,) = [r["Points2D:labels"] for r in ents["/knots/reduction/removed"] if r.get("reduction") == 1]
    assert sorted(int(x) for x in removed) == sorted(g.moves[0].crossings)
    summary = ents["/knots/summary"][0]["TextDocument:text"][0]
    assert "**unknotted**" in summary and g.gauss[0] in summary


def test_the_summary_of_a_group_too_large_to_flip_says_so():
    """A doubtful crossing of a group over `knots.DOUBT_MAX_CROSSINGS` has no flipped verdict:
    the knot summary lists it as not flipped, and names the group's size."""
    import numpy as np

    from detector.strands.knots import DOUBT_MAX_CROSSINGS, analyse
    from detector.strands.tracing import Strand
    from tangle_viz.viz.log_strands import knots_summary

    n = DOUBT_MAX_CROSSINGS + 1
    codes = {0: [(c, True) for c in range(n)], 1: [(c, False) for c in range(n)]}
    groups = analyse(codes, {0: True, 1: True}, confidence=dict.fromkeys(range(n), 0.6))
    strands = [Strand(i, np.zeros((2, 2)), 1.0, True) for i in (0, 1)]
    text = knots_summary(strands, groups, ())
    assert f"crossing 0: on top with confidence 0.60 only (not flipped: {n} crossings are too many to flip each)" in (
        text
    )
    assert "the other way round" not in text


def test_the_summary_counts_strands_and_tangles_in_words():
    """ "1 strand, 1 tangle", "2 strands, 0 tangles": the count's noun agrees with it."""
    import numpy as np

    from detector.strands.tracing import Strand
    from tangle_viz.viz.log_strands import knots_summary

    one = [Strand(0, np.zeros((2, 2)), 1.0, False)]
    assert knots_summary(one, (), (object(),)).splitlines()[2].startswith("1 strand, 1 tangle. Gauss code")
    two = one + [Strand(1, np.zeros((2, 2)), 1.0, False)]
    assert knots_summary(two, (), ()).splitlines()[2].startswith("2 strands, 0 tangles. Gauss code")


def test_strands_not_reported_are_drawn_grey_with_their_wire_confidence(tmp_path):
    """A printed line's pieces the tracing left out (photo development image 4, seed 1:
    `tests/detector/strands/test_tracing.py`) are on the overlay, black, and in the summary's table."""
    pytest.importorskip("skimage")
    from detector.trace import Recorder
    from helpers import synth_image
    from tangle_viz.viz import style

    img, _ = synth_image(60, 1, 4, backgrounds="photo")
    rec = Recorder()
    detector.detect(img, trace=rec)
    (ev,) = rec.of("strands")
    write_recording(tmp_path / "floor.rrd", img, detector.Params())
    ents = read_entities(tmp_path / "floor.rrd")
    (row,) = ents["/knots/dropped"]
    assert len(row["LineStrips2D:strips"]) == len(ev["dropped"]) == 3
    labels = [f"not reported: wire_confidence {s.wire_confidence:.2f}" for s in ev["dropped"]]
    assert row["LineStrips2D:labels"] == labels
    assert row["LineStrips2D:colors"] == [int.from_bytes(bytes([*style.DROPPED, 255]), "big")]  # RGBA
    summary = ents["/knots/summary"][0]["TextDocument:text"][0]
    assert "3 traced strands not reported (black on the overlay)" in summary
    for s in ev["dropped"]:
        assert f"| {s.length_px:.0f} | {s.wire_confidence:.2f} | {s.features['p_wire']:.2f} |" in summary


def test_a_tangle_on_a_printed_line_is_a_grey_ring_with_why(tmp_path):
    """Classic seed 7's img0012 (`test_a_tangle_on_a_printed_line_is_not_reported`): the tangle left
    out for the thin line through it is on the overlay and in the summary; its cue table says why."""
    from helpers import synth_image
    from tangle_viz.viz import style

    img, _ = synth_image(60, 7, 12)
    write_recording(tmp_path / "line.rrd", img, detector.Params())
    ents = read_entities(tmp_path / "line.rrd")
    (row,) = ents["/knots/lines"]
    ((x, y),) = row["Points2D:positions"]
    assert abs(x - 373.5) < 5 and abs(y - 398.5) < 5
    assert row["Points2D:labels"][0].startswith("not reported: a thin line crosses here (wire_confidence 0.1")
    assert row["Points2D:show_labels"] == [False]  # on hover
    assert row["Points2D:colors"] == [int.from_bytes(bytes([*style.LINE_TANGLE, 255]), "big")]
    summary = ents["/knots/summary"][0]["TextDocument:text"][0]
    assert "1 tangle not reported (grey rings on the overlay)" in summary
    cues = [r["TextDocument:text"][0] for r in ents["/strands/cues/summary"]]
    assert any("not reported: a strand through it is a thin line" in t for t in cues)


def test_rejected_candidates_say_why_on_hover(tmp_path):
    """Classic seed 7's img0037, where crossings crowd: each junction taken for no crossing is a
    point with its reason, read on hover (drawn, the reasons covered the tangles' labels)."""
    from helpers import synth_image

    img, _ = synth_image(60, 7, 37)
    write_recording(tmp_path / "crowded.rrd", img, detector.Params())
    (row,) = read_entities(tmp_path / "crowded.rrd")["/strands/junctions/rejected"]
    assert "each strand leaves from one junction of the bridge: two wires that touch" in row["Points2D:labels"]
    assert row["Points2D:show_labels"] == [False]
