"""eval on one's own labelled photos: a mask per wire, or a crossings.json (issue 19).

The small labelled examples of both formats (docs/evaluation.md) are drawn here: x.png (two
tubes, the blue one on top at 125 degrees) and straight.png (one tube, no crossing)."""

import json

import cv2
import numpy as np
import pytest

from helpers import straight_wire, write_crossings_set, write_mask_set, x_crossing
from tangle_viz.cli import main as cli_main
from tangle_viz.evaluation.datasets import load_dataset
from tangle_viz.scenes import draw

SCENES = {"x": x_crossing(), "straight": straight_wire()}


def _by_name(samples):
    return {s.image_path.rsplit("/", 1)[-1]: s.truth for s in samples}


def test_masks_as_seen_give_the_crossing_and_the_strand_on_top(tmp_path):
    write_mask_set(tmp_path, SCENES)
    truth = _by_name(load_dataset(tmp_path))
    assert set(truth) == {"x.png", "straight.png"}
    assert truth["straight.png"].crossings == () and truth["straight.png"].error is None
    (c,) = truth["x.png"].crossings
    (want,) = x_crossing().crossings
    assert abs(c.x - want.x) < 4 and abs(c.y - want.y) < 4
    assert (c.over, c.under) == (2, 1)  # x_mask_1.png, the blue tube, is on top
    assert abs(c.over_angle_deg - want.over_angle_deg) < 5 and abs(c.under_angle_deg - want.under_angle_deg) < 5
    assert truth["x.png"].strand_ids == (1, 2) and truth["x.png"].label_path.endswith("x_mask_0.png")


def test_whole_wire_masks_overlap_a_crossing_whose_top_is_unknown(tmp_path):
    write_mask_set(tmp_path, {"x": x_crossing()}, whole=True)
    (sample,) = load_dataset(tmp_path)
    (c,) = sample.truth.crossings
    assert abs(c.x - 320) < 4 and abs(c.y - 240) < 4
    assert c.over is None and sorted(c.strands) == [1, 2]
    assert sorted(round(a / 5) * 5 for a in c.branch_angles_deg) == [30, 125]


def test_crossings_json_by_hand(tmp_path):
    rows = write_crossings_set(tmp_path, SCENES)
    assert rows[-1] == {"image": "straight.png"}
    truth = _by_name(load_dataset(tmp_path))
    (c,) = truth["x.png"].crossings
    assert (c.over_angle_deg, c.under_angle_deg) == (125.0, 35.0)  # no under angle given: at right angles
    assert truth["straight.png"].crossings == ()


def _eval(capsys, folder, *more):
    code = cli_main(["eval", str(folder), "--no-progress", *more])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("kind", ["masks", "crossings"])
def test_eval_scores_both_formats(tmp_path, capsys, kind):
    (write_mask_set if kind == "masks" else write_crossings_set)(tmp_path, SCENES)
    report = tmp_path / "report.json"
    code, out, err = _eval(capsys, tmp_path, "--json", str(report))
    assert code == 0, err
    totals = json.loads(report.read_text())["totals"]
    crossing = totals["per_crossing"]
    assert (crossing["tp"], crossing["fp"], crossing["fn"]) == (1, 0, 0)
    assert totals["over_under"]["matched_with_known_top"] == totals["over_under"]["correct"] == 1


def test_the_strands_are_scored_against_every_wires_mask(tmp_path, capsys):
    # not the first mask alone: x_mask_1.png, the blue tube on top, is a wire of its own
    write_mask_set(tmp_path, SCENES)
    report = tmp_path / "report.json"
    code, out, err = _eval(capsys, tmp_path, "--json", str(report))
    assert code == 0, err
    strands = json.loads(report.read_text())["totals"]["strands"]
    counts = [strands[k] for k in ("matched_crossings", "pair_right", "top_known", "top_right")]
    assert counts == [1, 1, 1, 1]
    assert strands["end_to_end"] == strands["strands"] == 3  # two tubes here, one in straight.png
    # the printed report says it too
    line = next(x for x in out.splitlines() if x.startswith("strands "))
    n = strands["images"]
    assert line.split(None, 1)[1] == (
        f"count right on {strands['count_right']} of {n} images; at 1 matched crossing the right pair 1, "
        "the right one on top 1 of 1; 3 of 3 strands without a switch"
    )


def test_mask_from_truth_gives_each_image_its_wires_masks(tmp_path, capsys):
    # a third tube crosses both labelled ones but has no mask: with its labels as the mask,
    # only the labelled crossing is found
    size = (640, 480)
    strands = [
        draw.Strand(draw.line((320, 240), a, 600), 16.0, col)
        for a, col in ((30.0, (200, 60, 60)), (125.0, (60, 60, 200)))
    ] + [draw.Strand(draw.line((320, 120), 0.0, 600), 16.0, (60, 200, 60))]
    scene = draw.render(strands, size, (25, 25, 25))
    cv2.imwrite(str(tmp_path / "x.png"), scene.image)
    for k in (0, 1):
        cv2.imwrite(str(tmp_path / f"x_mask_{k}.png"), (scene.owner == k).astype(np.uint8) * 255)
    found = {}
    for flag in ((), ("--mask-from-truth",)):
        report = tmp_path / "report.json"
        code, _, err = _eval(capsys, tmp_path, "--json", str(report), *flag)
        assert code == 0, err
        c = json.loads(report.read_text())["totals"]["per_crossing"]
        found[flag] = (c["tp"], c["fp"], c["fn"])
    assert found[()][:2] == (1, 2)  # the green tube's two crossings are no labelled crossing
    assert found[("--mask-from-truth",)] == (1, 0, 0)
    assert json.loads(report.read_text())["mask_from_truth"] is True
    code, _, err = _eval(capsys, tmp_path, "--review", str(tmp_path / "review"))  # without: 2 false tangles
    assert code == 0, err
    assert "given as the mask" not in (tmp_path / "review" / "index.md").read_text()
    code, _, err = _eval(capsys, tmp_path, "--review", str(tmp_path / "review_masked"), "--mask-from-truth")
    assert code == 0, err
    assert "own wire labels given as the mask" in (tmp_path / "review_masked" / "index.md").read_text()


def test_mask_from_truth_of_crossings_by_hand_is_each_images_error(tmp_path, capsys):
    write_crossings_set(tmp_path, SCENES)
    code, _, err = _eval(capsys, tmp_path, "--mask-from-truth")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 2 and all("no wire labels to give as the mask" in line for line in lines)


def test_bad_labels_are_one_line_each_and_the_rest_is_scored(tmp_path, capsys):
    write_mask_set(tmp_path, SCENES)
    (tmp_path / "x_mask_1.png").write_bytes((tmp_path / "x_mask_0.png").read_bytes()[:50])  # cut short
    (tmp_path / "lone.png").write_bytes((tmp_path / "x.png").read_bytes())  # no masks
    code, out, err = _eval(capsys, tmp_path)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 2 and "Traceback" not in err
    assert any("x_mask_1.png" in line for line in lines) and any("lone.png: no masks" in line for line in lines)
    assert "straight.png" not in err


def test_a_crossings_json_naming_an_unknown_image(tmp_path, capsys):
    write_crossings_set(tmp_path, SCENES)
    rows = json.loads((tmp_path / "crossings.json").read_text())
    rows.append({"image": "gone.jpg", "x": 1, "y": 2})
    rows.append({"image": "straight.png", "x": "left", "y": 2})
    (tmp_path / "crossings.json").write_text(json.dumps(rows))
    code, out, err = _eval(capsys, tmp_path)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 2
    assert "names gone.jpg, which is not in" in lines[1] or "names gone.jpg, which is not in" in lines[0]
    assert any("entry 4: x must be a number" in line for line in lines)


@pytest.mark.parametrize(
    "content, words",
    [
        ("{not json", "not JSON"),
        ('{"crossings": 3}', "expected a list"),
        ('[{"x": 1}]', 'expected an object with "image"'),
    ],
)
def test_unreadable_crossings_json_is_bad_usage(tmp_path, capsys, content, words):
    (tmp_path / "crossings.json").write_text(content)
    code, out, err = _eval(capsys, tmp_path)
    assert code == 2 and err.count("\n") == 1 and words in err and "crossings.json" in err


def test_a_folder_that_is_no_data_set_is_bad_usage(tmp_path, capsys):
    (tmp_path / "a.png").write_bytes(b"")
    code, out, err = _eval(capsys, tmp_path)
    assert code == 2 and err.count("\n") == 1 and "not a data set" in err
