"""tangle_viz.log_detection: a detection logged into the caller's own recording (issue 19)."""

from __future__ import annotations

import pytest
import rerun as rr

import detector
import tangle_viz
from detector import Params
from detector.trace import Recorder
from helpers import rrd_verify
from tangle_viz.viz.rrdio import has_blueprint, read_entities
from tangle_viz.viz.stream import write_recording


def _save(tmp_path, name, log):
    """Log into a RecordingStream of our own, as a user would, and read back what it holds."""
    rec = rr.RecordingStream("my-app", send_properties=False)
    log(rec)  # before any sink: rerun keeps it until one is set
    path = tmp_path / f"{name}.rrd"
    rec.save(str(path))
    rec.flush()
    rec.disconnect()
    assert rrd_verify(path).returncode == 0
    return path, read_entities(path)


@pytest.mark.parametrize("method", ["strands", "paper"])
def test_a_recorded_trace_logs_what_detect_save_records(tmp_path, demo_scene, method):
    image = demo_scene.image
    trace = Recorder()
    result = detector.detect(image, Params(), trace, method=method)
    path, mine = _save(tmp_path, "mine", lambda rec: tangle_viz.log_detection(rec, image, trace, params=Params()))
    theirs = read_entities(
        write_recording(tmp_path / "theirs.rrd", image, Params(), method) and tmp_path / "theirs.rrd"
    )
    assert set(mine) == set(theirs)
    assert has_blueprint(path)
    (over,) = mine["/tangles/over"][-1:]
    assert len(over["LineStrips2D:strips"]) == len(result.tangles) > 0


def test_a_result_logs_the_input_and_the_tangles(tmp_path, demo_scene):
    result = detector.detect(demo_scene.image)
    nxt = []
    path, ents = _save(tmp_path, "r", lambda rec: nxt.append(tangle_viz.log_detection(rec, demo_scene.image, result)))
    assert {"/input/image", "/tangles/over", "/tangles/under", "/tangles/crosshair", "/params"} <= set(ents)
    assert not any(k.startswith("/strands/") for k in ents)  # no trace: no intermediate stages
    assert nxt == [1] and has_blueprint(path)


def test_two_images_under_a_prefix_of_a_recording_of_ones_own(tmp_path, demo_scene, x_crossing):
    def log(rec):
        rec.log("my/own/thing", rr.Points2D([[1, 2]]))
        step = tangle_viz.log_detection(rec, demo_scene.image, detector.detect(demo_scene.image), prefix="tv")
        tangle_viz.log_detection(
            rec, x_crossing().image, detector.detect(x_crossing().image), prefix="tv", image_index=1, first_step=step
        )

    path, ents = _save(tmp_path, "p", log)
    assert "/my/own/thing" in ents and "/tv/input/image" in ents and "/input/image" not in ents
    assert not has_blueprint(path)  # the caller's layout, not ours, unless asked
    assert {r["image"] for r in ents["/tv/input/image"]} == {0, 1}


def test_bad_arguments_are_plain_errors(demo_scene):
    rec = rr.RecordingStream("my-app")
    with pytest.raises(TypeError, match="detector.Result or a detector.trace.Recorder"):
        tangle_viz.log_detection(rec, demo_scene.image, {"tangles": []})
    with pytest.raises(ValueError, match="with a prefix, pass blueprint=False"):
        tangle_viz.log_detection(rec, demo_scene.image, detector.detect(demo_scene.image), prefix="a", blueprint=True)


def test_import_tangle_viz_does_not_import_rerun():
    import subprocess
    import sys

    code = "import sys, tangle_viz; assert 'rerun' not in sys.modules; tangle_viz.draw_result; print('ok')"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout == "ok\n"
