"""Drawn knots (`tangle_viz.scenes.knots`): the truth's Gauss codes say what the drawing shows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from detector.strands.knots import analyse, parse_gauss
from tangle_viz.evaluation.datasets import load_dataset
from tangle_viz.scenes import knots


@pytest.mark.parametrize("name", sorted(knots.catalogue()))
def test_the_truth_codes_reduce_to_the_scene_s_verdict(name):
    image, label, truth = knots.make_knot_image(np.random.default_rng([0, 1]), name)
    k = truth["knot"]
    codes = {int(s): parse_gauss(c) for s, c in k["gauss"].items()}
    closed = {s["id"]: s["closed"] for s in truth["strands"]}
    groups = [g for g in analyse(codes, closed) if g.crossings]
    assert len(groups) == 1
    assert (groups[0].verdict, groups[0].knot) == (k["verdict"], k["knot"])
    # each crossing is passed twice, once over and once under, by the strands the truth names
    n = len(truth["crossings"])
    passes = sorted((c, o) for code in codes.values() for c, o in code)
    assert passes == sorted([(i, False) for i in range(n)] + [(i, True) for i in range(n)])
    for i, c in enumerate(truth["crossings"]):
        assert (i, True) in codes[c["over"]] and (i, False) in codes[c["under"]]
    assert image.shape == (480, 640, 3) and set(np.unique(label)) == {0, *codes}


def test_a_knot_set_is_written_and_loaded_with_its_verdicts(tmp_path):
    entries = knots.generate(tmp_path, 3, seed=4)
    assert len(entries) == 3
    samples = load_dataset(tmp_path)
    assert [s.truth.extra["knot"]["verdict"] for s in samples] == [
        knots.catalogue()[n][2] for n in list(knots.catalogue())[:3]
    ]
    again = tmp_path / "again"
    knots.generate(again, 3, seed=4)
    for e in entries:  # same seed, same files
        assert (tmp_path / e["image"]).read_bytes() == (again / e["image"]).read_bytes()
        assert json.loads((tmp_path / e["truth"]).read_text()) == json.loads((again / e["truth"]).read_text())
