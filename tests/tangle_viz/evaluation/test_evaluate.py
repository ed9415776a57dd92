"""`tangle-viz eval` and `tangle-viz review` end to end on three drawn images."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import cv2
import pytest

from helpers import curved_wire, rrd_verify, write_labelled_set, x_crossing
from tangle_viz.cli import main as cli_main
from tangle_viz.scenes import draw
from tangle_viz.viz.rrdio import read_entities


def _write_set(folder: Path) -> list[draw.Scene]:
    """Three drawn images with their truth in the synthetic set's JSON layout."""
    small = (320, 240)  # small images keep the traced review runs quick
    scenes = [
        x_crossing(small, length=180, widths=(10, 10)),  # an easy crossing
        curved_wire(small, width=10),  # no crossing at all
        x_crossing(small, angles=(10.0, 25.0), length=180, widths=(10, 10)),  # shallow: hard
    ]
    write_labelled_set(folder, scenes)
    return scenes


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two runs over the same set: in two worker processes with a zero matching radius (so
    every true crossing is missed and has a review recording), and in this process."""
    root = tmp_path_factory.mktemp("eval")
    scenes = _write_set(root / "set")
    strict = cli_main(
        [
            "eval",
            str(root / "set"),
            "--method",
            "paper",
            "--jobs",
            "2",
            "--match-radius",
            "0",
            "--no-progress",
            "--json",
            str(root / "strict.json"),
            "--review",
            str(root / "review"),
            "--record",
            str(root / "metrics.rrd"),
        ]
    )
    default = cli_main(
        ["eval", str(root / "set"), "--method", "paper", "--no-progress", "--json", str(root / "default.json")]
    )
    return {
        "root": root,
        "scenes": scenes,
        "codes": (strict, default),
        "strict": json.loads((root / "strict.json").read_text()),
        "default": json.loads((root / "default.json").read_text()),
    }


def test_json_report_adds_up(runs):
    assert runs["codes"] == (0, 0)
    for report in (runs["strict"], runs["default"]):
        rows, t = report["rows"], report["totals"]
        assert [Path(r["image"]).name for r in rows] == ["img0000.png", "img0001.png", "img0002.png"]
        assert [r["n_truth"] for r in rows] == [len(s.crossings) for s in runs["scenes"]] == [1, 0, 1]
        assert t["images"] == 3 and t["true_crossings"] == 2
        pc = t["per_crossing"]
        assert pc["tp"] == sum(r["tp"] for r in rows) and pc["fp"] == sum(r["fp"] for r in rows)
        assert pc["fn"] == sum(r["fn"] for r in rows)
        assert pc["tp"] + pc["fn"] == 2 and pc["tp"] + pc["fp"] == t["tangles"]
        assert pc["tn"] == sum(r["n_truth"] == 0 and r["n_tangles"] == 0 for r in rows)
        assert all(r["time_ms"] > 0 for r in rows) and t["time_ms_per_image"]["mean"] > 0
        assert t["per_window"]["tp"] + t["per_window"]["fn"] > 0  # the crossings' windows
    # a zero radius can match nothing; the default one finds the easy crossing
    assert runs["strict"]["totals"]["per_crossing"]["tp"] == 0
    easy = runs["default"]["rows"][0]
    assert easy["tp"] == 1 and easy["matches"][0]["distance_px"] <= easy["match_radius_px"]
    assert easy["matches"][0]["top"] == "right"


def test_parallel_run_finds_what_the_serial_run_finds(runs):
    serial = [r["tangles"] for r in runs["default"]["rows"]]
    parallel = [r["tangles"] for r in runs["strict"]["rows"]]
    assert serial == parallel


def test_review_has_a_verified_recording_per_failure_worst_first(runs):
    review = runs["root"] / "review"
    index = json.loads((review / "index.json").read_text())
    failing = {r["image"] for r in runs["strict"]["rows"] if r["errors"]}
    assert {e["image"] for e in index["failures"]} == failing
    assert len(failing) >= 2  # both crossings are missed with a zero radius
    errors = [e["errors"] for e in index["failures"]]
    assert errors == sorted(errors, reverse=True)
    md = (review / "index.md").read_text()
    assert "| rank |" in md
    for e in index["failures"]:  # truth beside the result, linked from the index
        picture = cv2.imread(str(review / e["picture"]))
        assert picture is not None and picture.shape[1] > 2 * 320 and f"]({e['picture']})" in md
    files = [review / e["recording"] for e in index["failures"]]
    done = rrd_verify(*files)
    assert done.returncode == 0, done.stderr
    first = next(e for e in index["failures"] if e["image"].endswith("img0000.png"))
    ents = read_entities(review / first["recording"])
    truth = runs["scenes"][0].crossings[0]
    x, y = ents["/truth/crossings"][0]["Points2D:positions"][0]
    assert (x, y) == pytest.approx((truth.x + 0.5, truth.y + 0.5), abs=0.01)
    assert "/truth/over" in ents and "/review/missed" in ents
    # the truth's words drawn beside it, as the tangles' are, each with its leader
    (labels,) = ents["/truth/labels"][-1:]
    assert [str(t).startswith("truth ") for t in labels["Points2D:labels"]] == [True] * len(runs["scenes"][0].crossings)
    assert len(ents["/truth/leaders"][-1]["LineStrips2D:strips"]) == len(runs["scenes"][0].crossings)
    assert "/passes/N/edges" in ents and "/input/image" in ents  # the detector's full trace


def test_metrics_recording_has_per_image_series_and_totals(runs):
    path = runs["root"] / "metrics.rrd"
    done = rrd_verify(path, timeout=60)
    assert done.returncode == 0, done.stderr
    ents = read_entities(path)
    missed = sorted((r for r in ents["/metrics/image/counts/fn"] if r.get("Scalars:scalars")), key=lambda r: r["image"])
    assert [r["image"] for r in missed] == [0, 1, 2]
    assert [r["Scalars:scalars"][0] for r in missed] == [1.0, 0.0, 1.0]  # zero radius: every crossing missed
    assert "per crossing" in ents["/metrics/totals"][0]["TextDocument:text"][0]
    assert "/metrics/confidence/right" in ents


def test_review_command_lists_the_failures(runs, capsys):
    assert cli_main(["review", str(runs["root"] / "review"), "--list"]) == 0
    out = capsys.readouterr().out
    assert "img0000.png" in out and "tangle-viz view" in out


@pytest.mark.parametrize(
    "argv, code, words",
    [
        (["eval", "/nonexistent/set"], 2, "no such data set"),  # bad usage, like a bad option
        (["eval", "{set}", "--jobs", "0"], 2, "--jobs"),
        (["eval", "{set}", "--set", "window_width=2"], 2, "window_width"),
        (["review", "/nonexistent/review"], 2, "no such folder"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(runs, tmp_path, capsys, argv, code, words):
    out = tmp_path / "out.json"
    argv = [a.replace("{set}", str(runs["root"] / "set")) for a in argv]
    if argv[0] == "eval":
        argv += ["--json", str(out), "--no-progress"]
    assert cli_main(argv) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_an_image_that_does_not_fit_its_truth_is_left_out(tmp_path):
    from tangle_viz.evaluation.datasets import Sample, Truth, TruthCrossing
    from tangle_viz.evaluation.evaluate import evaluate

    scene = x_crossing((320, 240), length=180, widths=(10, 10))
    path = tmp_path / "a.png"
    cv2.imwrite(str(path), scene.image)
    c = scene.crossings[0]
    crossing = TruthCrossing(c.x, c.y, c.over + 1, c.under + 1, c.over_angle_deg, c.under_angle_deg, False)
    fits = Sample(str(path), Truth(320, 240, (crossing,)))
    turned = Sample(str(path), Truth(240, 320, (crossing,)))  # as a JPEG whose orientation tag was ignored
    report = evaluate([fits, turned], None, progress=False)
    assert "error" not in report["rows"][0]
    assert "240x320" in report["rows"][1]["error"]
    assert report["totals"]["images"] == 1 and report["totals"]["failed_images"] == 1


def test_parallel_run_shares_the_images_with_this_process(tmp_path, monkeypatch):
    """`--jobs 2` is this process and one worker, each taking the next image not yet taken
    (a worker's start-up would otherwise idle both cores): both run some, none twice, and the
    rows equal a one-job run's. This process is slowed so the worker surely gets a share."""
    import time

    from tangle_viz.evaluation import evaluate as ev
    from tangle_viz.evaluation.datasets import load_dataset

    _write_set(tmp_path / "set")
    samples = load_dataset(tmp_path / "set") * 3  # nine images
    alone = ev.evaluate(samples, None, jobs=1, progress=False)
    here = []
    run_one = ev._run_one

    def slow_here(job):
        here.append(job.index)
        time.sleep(0.3)
        return run_one(job)

    monkeypatch.setattr(ev, "_run_one", slow_here)
    shared = ev.evaluate(samples, None, jobs=2, progress=False)
    untimed = [[{k: v for k, v in r.items() if k != "time_ms"} for r in rep["rows"]] for rep in (alone, shared)]
    assert untimed[0] == untimed[1]
    assert 0 < len(here) < len(samples) and len(set(here)) == len(here)


def test_eval_starts_its_worker_first_and_takes_it(tmp_path, monkeypatch, capsys):
    """`tangle-viz eval --jobs 2` starts its one worker before its own imports
    (`tangle_viz.evaluation.workers.start_early`: the two start side by side) and the run takes that
    worker rather than starting another; the rows equal a one-process run's."""
    import multiprocessing

    from tangle_viz.evaluation import workers

    _write_set(tmp_path / "set")
    started = []
    real_start = workers.start
    monkeypatch.setattr(workers, "start", lambda n: started.append(n) or real_start(n))
    common = [str(tmp_path / "set"), "--method", "paper", "--no-progress", "--json"]
    assert cli_main(["eval", *common, str(tmp_path / "two.json"), "--jobs", "2"]) == 0
    assert started == [1]
    assert cli_main(["eval", *common, str(tmp_path / "one.json")]) == 0
    assert started == [1]  # one job: no worker
    rows = [
        [{k: v for k, v in r.items() if k != "time_ms"} for r in json.loads((tmp_path / f).read_text())["rows"]]
        for f in ("one.json", "two.json")
    ]
    assert rows[0] == rows[1]
    assert multiprocessing.active_children() == [] and workers._early is None


@pytest.mark.parametrize(
    "argv",
    [
        ["eval", "/nonexistent/set", "--jobs", "2"],
        ["eval", "{set}", "--jobs=3", "--set", "window_width=2"],
        ["eval", "{set}", "--jobs", "2", "--limit", "1"],
    ],
)
def test_early_workers_are_stopped_when_the_run_does_not_take_them(runs, argv, capsys):
    import multiprocessing

    from tangle_viz.evaluation import workers

    argv = [a.replace("{set}", str(runs["root"] / "set")) for a in argv] + ["--no-progress"]
    assert cli_main(argv) in (0, 1, 2)
    assert multiprocessing.active_children() == [] and workers._early is None


def test_jobs_option_is_read_from_the_arguments():
    from tangle_viz.evaluation.workers import _jobs_option

    assert _jobs_option(["set", "--jobs", "4"]) == 4
    assert _jobs_option(["set", "--jobs=3", "--no-progress"]) == 3
    assert _jobs_option(["set", "--jobs", "two"]) is None
    assert _jobs_option(["set", "--jobs"]) is None
    assert _jobs_option(["set", "--", "--jobs", "2"]) is None
    assert _jobs_option(["set"]) is None


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc")
def test_workers_ignore_ctrl_c_from_their_start():
    """A worker is born with SIGINT ignored (Ctrl-C is the parent's to handle): one still
    importing when Ctrl-C comes prints no traceback. This process's handler stays as it was."""
    import signal

    from tangle_viz.evaluation import workers

    before = signal.getsignal(signal.SIGINT)
    w = workers.start(1)
    try:
        pid = w.workers[0].process.pid
        ignored = next(
            line for line in Path(f"/proc/{pid}/status").read_text().splitlines() if line.startswith("SigIgn:")
        )
        assert int(ignored.split()[1], 16) & (1 << (signal.SIGINT - 1))
        assert signal.getsignal(signal.SIGINT) is before
    finally:
        w.stop()


def _sigterm_to_another_thread() -> bool:
    """A worker's task: start a thread that stays (as OpenCV's pool does), then block SIGTERM in
    the main thread, so that the kernel must hand a SIGTERM to the other thread: what it may do
    by its own choice with any worker that has more than one."""
    import signal
    import threading

    threading.Thread(target=threading.Event().wait, daemon=True).start()
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
    return True


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="POSIX signal masks")
def test_stopping_ends_an_idle_worker_whose_sigterm_went_to_another_thread():
    """A SIGTERM given to a thread of an idle worker other than its main thread does not wake the
    main thread from its read of the pipe: `stop` must still end the worker (it closes the pipe
    first), not wait for it for ever."""
    import threading

    from tangle_viz.evaluation import workers

    pool = workers.start(1, workers.init_trial_worker)
    w = pool.workers[0]
    try:
        assert w.give("t", _sigterm_to_another_thread)
        assert [(value, error) for _, _, value, error in pool.results(60)] == [(True, None)]
        done = threading.Thread(target=pool.stop, daemon=True)
        done.start()
        done.join(60)  # a guard against the hang, not a timing: stop returns at once
        assert not done.is_alive() and not w.process.is_alive()
    finally:
        if w.process.is_alive():
            w.process.kill()


def test_jobs_beyond_the_cores_are_capped_with_a_note(tmp_path, monkeypatch, capsys):
    """`--jobs 3` on two cores starts one worker (this process is the other), and says so in
    one line; with a data set that does not exist, no worker is started at all."""
    import os

    from tangle_viz.evaluation import workers

    _write_set(tmp_path / "set")
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    started = []
    real_start = workers.start
    monkeypatch.setattr(workers, "start", lambda n: started.append(n) or real_start(n))
    common = ["--method", "paper", "--no-progress", "--jobs", "3"]
    assert cli_main(["eval", str(tmp_path / "set"), *common]) == 0
    assert started == [1]
    assert "--jobs 3 capped at 2, the cores" in capsys.readouterr().err
    assert cli_main(["eval", str(tmp_path / "nothing"), *common]) == 2
    assert started == [1]


@pytest.mark.parametrize("jobs", ["0", "-1"])
def test_jobs_below_one_are_refused(tmp_path, capsys, jobs):
    assert cli_main(["eval", str(tmp_path), "--jobs", jobs]) == 2
    assert "--jobs" in capsys.readouterr().err
