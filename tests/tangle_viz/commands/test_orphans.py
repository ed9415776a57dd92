"""`kill -9` of `eval --jobs 2 --review DIR` or `sweep --jobs 2`: the workers and the
multiprocessing resource tracker end with it, no temporary file is left and nothing is printed
(issue 20 item 4). The kill comes at a fixed point (`tangle_viz.testhook`), not after a delay."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from helpers import start_paused, write_labelled_set, x_crossing

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the workers in /proc")


def _children(pid: int) -> list[int]:
    found = []
    for p in Path("/proc").iterdir():
        try:
            if p.name.isdigit() and int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(p.name))
        except (OSError, IndexError, ValueError):
            pass  # ended meanwhile
    return found


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    folder = tmp_path_factory.mktemp("orphans") / "set"
    write_labelled_set(folder, [x_crossing((320, 240), length=200, angles=(10.0 + 9 * i, 80.0)) for i in range(8)])
    return folder


@pytest.mark.parametrize(
    "command, processes",
    [
        (["eval", "{set}", "--jobs", "2", "--review", "{out}", "--match-radius", "0", "--method", "paper"], 2),
        (["sweep", "{set}", "--jobs", "2", "--grid", "sigma=1,1.5,2,2.5", "--out", "{out}", "--method", "paper"], 3),
    ],
    ids=["eval", "sweep"],
)
def test_kill_9_takes_the_workers_along(dataset, tmp_path, command, processes):
    """`processes`: eval's one worker (this process is the other) or sweep's two, and the tracker."""
    argv = [str(a).replace("{set}", str(dataset)).replace("{out}", str(tmp_path / "out")) for a in command]
    proc = start_paused([*argv, "--no-progress"], tmp_path / "ready")
    workers = _children(proc.pid)
    assert len(workers) == processes, workers
    proc.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    deadline = time.monotonic() + 60
    while any(map(_alive, workers)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(map(_alive, workers)), [w for w in workers if _alive(w)]
    assert err == ""
    assert [p.name for p in tmp_path.rglob("*") if p.name.endswith(".tmp")] == []


def test_ctrl_c_on_sweep_with_workers_is_one_line(dataset, tmp_path):
    """Ctrl-C reaches the whole process group (the terminal sends it to every process): the
    workers ignore it and the parent stops them; the trials finished so far are kept."""
    argv = ["sweep", str(dataset), "--jobs", "2", "--grid", "sigma=1,1.5,2,2.5", "--out", str(tmp_path / "out")]
    argv += ["--method", "paper", "--no-progress"]
    proc = start_paused(argv, tmp_path / "ready", start_new_session=True)  # its own process group, as a job
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip().splitlines()[-1] == "tangle-viz sweep: interrupted (SIGINT)"


def test_a_worker_killed_on_an_image_is_that_images_error_row(dataset, tmp_path):
    """`eval --jobs 2` whose worker is killed while it holds an image: that image is an error row
    saying so, the image it held next is run by the parent, every other row is whole, and the run
    ends (exit 1, images failed) rather than waiting on the dead worker. The worker waits
    before its first image (`testhook.WORKER_ENV`) and the parent after its first, so the kill
    comes while the worker holds two jobs."""
    from tangle_viz import testhook

    worker_ready = tmp_path / "worker_ready"
    argv = ["eval", dataset, "--jobs", "2", "--method", "paper", "--json", tmp_path / "out.json", "--no-progress"]
    proc = start_paused(argv, tmp_path / "ready", env={testhook.WORKER_ENV: f"1:{worker_ready}"})
    deadline = time.monotonic() + 120
    while not worker_ready.exists():
        assert time.monotonic() < deadline, "the worker never took a job"
        time.sleep(0.02)
    worker = int(worker_ready.read_text())
    assert worker in _children(proc.pid)
    os.kill(worker, signal.SIGKILL)
    (tmp_path / "ready").unlink()  # the parent goes on
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err, err
    import json

    rows = json.loads((tmp_path / "out.json").read_text())["rows"]
    assert [r["index"] for r in rows] == list(range(8))
    failed = [r for r in rows if "error" in r]
    assert len(failed) == 1, failed
    assert failed[0]["error"].endswith("its worker process died (killed by signal 9 (SIGKILL))")
    assert all(r["n_truth"] == 1 and "tp" in r for r in rows if "error" not in r), rows
