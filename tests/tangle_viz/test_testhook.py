"""The fixed point tests signal a run at (`tangle_viz.testhook`)."""

import os
import threading
import time

from tangle_viz import testhook


def test_the_pause_file_appears_whole_and_the_pause_ends_when_it_is_removed(tmp_path, monkeypatch):
    ready = tmp_path / "ready"
    monkeypatch.setenv(testhook.ENV, f"2:{ready}")
    testhook.pause_point(1)  # not the Nth: no pause, no file
    assert not ready.exists()
    t = threading.Thread(target=testhook.pause_point, args=(2,))
    t.start()
    deadline = time.monotonic() + 30
    while not ready.exists():
        assert time.monotonic() < deadline
        time.sleep(0.001)
    assert ready.read_text() == str(os.getpid())  # renamed into place: never seen empty
    assert [p.name for p in tmp_path.iterdir()] == ["ready"]
    ready.unlink()
    t.join(timeout=30)
    assert not t.is_alive()
