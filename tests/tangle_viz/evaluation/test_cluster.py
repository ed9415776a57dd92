"""`--cluster`: `tangle-viz eval` on a real dask.distributed LocalCluster gives the rows of a
local `--jobs 1` run; tasks in flight are bounded, stopping early cancels the rest; bad,
unreachable and unsupported addresses are one-line errors. Tests that need `distributed`
skip without it."""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

import cv2
import pytest

import detector
from tangle_viz.cli import main as cli_main
from tangle_viz.errors import InputError
from tangle_viz.evaluation import cluster as tv_cluster
from tangle_viz.evaluation import evaluate as ev
from tangle_viz.scenes import synth


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Three synthetic images (6 crossings at seed 1), the layout `tangle-viz synth` writes."""
    folder = tmp_path_factory.mktemp("synth")
    synth.generate(folder, n=3, seed=1)
    return folder


@pytest.fixture(scope="module")
def local_cluster():
    distributed = pytest.importorskip("distributed")
    # threads in this process, talking over TCP: the tasks and results are serialized as on a
    # real cluster, without two worker processes to start
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, host="127.0.0.1", protocol="tcp", dashboard_address=None
    ) as cluster:
        yield cluster


def run_eval(dataset, out: Path, *extra) -> tuple[int, dict | None]:
    # a zero matching radius misses every crossing, so every image with one gets a review
    code = cli_main(["eval", str(dataset), "--match-radius", "0", "--json", str(out), *extra])
    return code, (json.loads(out.read_text()) if out.exists() else None)


def untimed(rows):
    return [{k: v for k, v in r.items() if k != "time_ms"} for r in rows]


def wait_idle(cluster, timeout=20.0):
    """Until no worker is running a task (a cancelled task that had started still finishes)."""
    deadline = time.monotonic() + timeout
    while any(w.state.executing_count for w in cluster.workers.values()):
        assert time.monotonic() < deadline, "the workers never went idle"
        time.sleep(0.05)


def test_eval_on_the_cluster_gives_the_local_rows(tmp_path, dataset, local_cluster):
    code, local = run_eval(
        dataset, tmp_path / "local.json", "--jobs", "1", "--review", str(tmp_path / "rl"), "--no-progress"
    )
    assert code == 0
    address = local_cluster.scheduler_address
    code, remote = run_eval(dataset, tmp_path / "remote.json", "--cluster", address, "--review", str(tmp_path / "rr"))
    assert code == 0
    assert untimed(remote["rows"]) == untimed(local["rows"])
    assert [r["index"] for r in remote["rows"]] == [0, 1, 2]
    assert sum(r["n_tangles"] for r in local["rows"]) > 0 and all(r["review"] for r in local["rows"])
    assert remote["cluster"] == address and remote["jobs"] is None
    drop = {"time_ms_per_image", "wall_s"}
    assert {k: v for k, v in remote["totals"].items() if k not in drop} == {
        k: v for k, v in local["totals"].items() if k not in drop
    }
    # the workers wrote the review recordings and pictures where the client said
    names = sorted(p.name for p in (tmp_path / "rl").iterdir())
    assert sorted(p.name for p in (tmp_path / "rr").iterdir()) == names and len(names) == 3 * 2 + 2
    index = [json.loads((tmp_path / d / "index.json").read_text())["failures"] for d in ("rl", "rr")]
    assert index[0] == index[1]


def test_progress_bar_counts_the_cluster_results(tmp_path, dataset, local_cluster, capsys):
    code, report = run_eval(
        dataset, tmp_path / "r.json", "--cluster", local_cluster.scheduler_address, "--jobs", "1", "--limit", "2"
    )
    out, err = capsys.readouterr()
    assert code == 0 and report["jobs"] == 1 and len(report["rows"]) == 2
    assert "eval [" in err and "2/2" in err  # not a terminal: one line per 10 %
    assert f"on {local_cluster.scheduler_address}, 1 task(s) at a time" in out


def _slow_square(x):
    """A task that counts how many run at once (the workers are threads here). It waits until
    `_want` have run at once (so two overlap for sure when two may), or 0.3 s with `_want` 1."""
    with _changed:
        _running[0] += 1
        _running[1] = max(_running[1], _running[0])
        _started.append(x)
        _changed.notify_all()
        if _want[0] > 1:
            assert _changed.wait_for(lambda: _running[1] >= _want[0], 60), "the tasks never overlapped"
    if _want[0] == 1:
        time.sleep(0.3)  # long enough for a second task to start, were the limit not kept
    with _lock:
        _running[0] -= 1
    if x < 0:
        raise ValueError(f"negative: {x}")
    return x * x


_lock = threading.Lock()
_changed = threading.Condition(_lock)
_running = [0, 0]  # now, most at once
_want = [1]
_started: list = []


def _reset(want=1):
    _running[:] = [0, 0]
    _want[0] = want
    _started.clear()


@pytest.mark.parametrize("limit, most", [(1, 1), (None, 2)])
def test_limit_bounds_the_tasks_in_flight(local_cluster, limit, most):
    _reset(want=most)
    with tv_cluster.Cluster(local_cluster.scheduler_address) as cl:
        assert cl.threads() == 2
        got = list(cl.map_unordered(_slow_square, [1, 2, -3, 4], limit))
    assert sorted((x, r) for x, r, e in got if e is None) == [(1, 1), (2, 4), (4, 16)]
    [(x, _, error)] = [g for g in got if g[2] is not None]  # a failed task is reported, not raised
    assert x == -3 and isinstance(error, ValueError) and "negative" in str(error)
    assert _running[1] == most


def _gated_square(x):
    """A task that waits at the gate (the test opens it), unless one of `_free` lets it through."""
    with _lock:
        _started.append(x)
        free = _free[0] > 0
        _free[0] -= free
    if not free:
        assert _gate.wait(60), "the test never opened the gate"
    return x * x


_gate = threading.Event()
_free = [0]


def until(condition, what, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


def test_stopping_early_cancels_the_pending_tasks(local_cluster):
    _reset()
    _gate.clear()
    _free[0] = 1
    workers = list(local_cluster.workers.values())
    with tv_cluster.Cluster(local_cluster.scheduler_address) as cl:
        results = cl.map_unordered(_gated_square, range(8))
        next(results)  # the one task let through; both workers then wait at the gate
        results.close()  # what Ctrl-C in the loop does (evaluate closes its iterator)
        until(lambda: not local_cluster.scheduler.tasks, "the scheduler kept the tasks")
        until(lambda: not any(w.state.ready for w in workers), "a worker kept tasks queued")
        _gate.set()  # the two that had started finish; nothing else may start
        wait_idle(local_cluster)
        assert len(_started) <= 3, _started
        assert not local_cluster.scheduler.tasks  # still connected, and nothing left on the scheduler


def test_ctrl_c_writes_no_report_and_no_index(tmp_path, dataset, local_cluster, monkeypatch, capsys):
    def interrupt(self, done, note=""):
        raise KeyboardInterrupt

    monkeypatch.setattr(ev.Progress, "update", interrupt)  # Ctrl-C when the first image is in
    code, report = run_eval(
        dataset,
        tmp_path / "r.json",
        "--cluster",
        local_cluster.scheduler_address,
        "--review",
        str(tmp_path / "rev"),
        "--record",
        str(tmp_path / "m.rrd"),
    )
    assert code == 130 and report is None and "interrupted" in capsys.readouterr().err
    wait_idle(local_cluster)
    left = sorted(p.name for p in (tmp_path / "rev").iterdir())
    assert "index.json" not in left and not any(n.endswith(".tmp") for n in left)  # only finished recordings
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rev"]


@pytest.mark.parametrize(
    "address",
    [
        "127.0.0.1:8786",
        "tcp://127.0.0.1",
        "tcp://127.0.0.1:http",
        "http://127.0.0.1:8786",
        "tcp://:8786",
        "tcp://127.0.0.1:70000",
        "",
    ],
)
def test_malformed_address_is_a_usage_error(tmp_path, dataset, capsys, address):
    code, report = run_eval(dataset, tmp_path / "r.json", "--cluster", address)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "expected tcp://HOST:PORT" in err and "Traceback" not in err
    assert report is None and list(tmp_path.iterdir()) == []


def test_unreachable_scheduler_is_one_line(tmp_path, dataset, capsys, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(tv_cluster, "CONNECT_TIMEOUT_S", 1)
    t0 = time.monotonic()
    code, report = run_eval(dataset, tmp_path / "r.json", "--cluster", "tcp://127.0.0.1:1")  # nothing listens
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "--cluster tcp://127.0.0.1:1: cannot connect (" in err and time.monotonic() - t0 < 8
    assert report is None and list(tmp_path.iterdir()) == []


def test_missing_extra_is_a_clear_error(tmp_path, dataset, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import now fails, as if not installed
    code, _ = run_eval(dataset, tmp_path / "r.json", "--cluster", "tcp://127.0.0.1:8786")
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "pip install 'tangle-viz[dask]'" in err
    assert list(tmp_path.iterdir()) == []


def test_relative_image_paths_are_read_from_the_clients_folder(tmp_path, monkeypatch, x_crossing):
    """A worker started in another folder reads `set/a.png` from the client's folder; rows and
    errors still name the image as the data set does."""
    (tmp_path / "set").mkdir()
    cv2.imwrite(str(tmp_path / "set" / "a.png"), x_crossing((200, 160), length=150).image)
    elsewhere = tmp_path / "worker"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    jobs = [
        ev._Job(i, name, {"crossings": []}, detector.Params(), detector.DEFAULT_METHOD, 12.0, None, str(tmp_path))
        for i, name in enumerate(["set/a.png", "set/missing.png"])
    ]
    found, missing = (ev._run_one(j)[0] for j in jobs)
    assert "error" not in found and found["image"] == "set/a.png" and found["n_tangles"] >= 1
    assert missing["error"].startswith("set/missing.png:") and str(tmp_path) not in missing["error"]


def test_a_cancelled_task_is_one_error(local_cluster):
    """What losing the scheduler looks like to the client: its tasks are cancelled."""
    distributed = pytest.importorskip("distributed")
    _reset()
    _gate.clear()
    _free[0] = 1
    with tv_cluster.Cluster(local_cluster.scheduler_address) as cl:
        results = cl.map_unordered(_gated_square, range(6))
        next(results)  # the one let through: the others wait at the gate, unfinished
        others = [distributed.Future(key, cl.client) for key in list(cl.client.futures)]
        cl.client.cancel(others, reason="scheduler-connection-lost")
        with pytest.raises(InputError, match=r"tcp://.*: a task was cancelled \(scheduler-connection-lost\)"):
            list(results)
        _gate.set()
        wait_idle(local_cluster)
