"""`tangle-viz sweep`: a grid of settings evaluated on a small data set; CSV, JSON, TOML and the
recording are read back and checked against `evaluate` run directly."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

from detector import Params
from helpers import curved_wire, demo_scene, rrd_verify, write_labelled_set, x_crossing
from tangle_viz import cli
from tangle_viz.config import build_params
from tangle_viz.errors import UsageError
from tangle_viz.evaluation import sweep
from tangle_viz.evaluation.datasets import load_dataset
from tangle_viz.evaluation.evaluate import evaluate
from tangle_viz.evaluation.sweep import InlineRunner, apply_setting, grid_settings, metrics_of, parse_grid, rank_key
from tangle_viz.viz.rrdio import has_blueprint, read_entities

SIGMAS = (1.5, 3.0)
# every metric except the time, which differs from run to run
EXACT = (
    "f1",
    "precision",
    "recall",
    "f1_with_top",
    "over_under_accuracy",
    "accuracy_per_window",
    "accuracy_per_crossing",
    "position_error_px",
    "tp",
    "fp",
    "fn",
    "failed_images",
)


def write_drawn_dataset(folder: Path) -> None:
    """Three drawn images in the layout `tangle-viz synth` writes (imgNNNN.png + imgNNNN.json).

    Drawn with tangle_viz.scenes.draw on plain backgrounds rather than with synth's textured scenes,
    which take the detector seconds per image: the test must stay fast."""
    scenes = [demo_scene((320, 240)), x_crossing((200, 160), length=200), curved_wire((200, 160))]  # 2, 1, 0 crossings
    write_labelled_set(folder, scenes)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    folder = tmp_path_factory.mktemp("drawn")
    write_drawn_dataset(folder)
    return folder


@pytest.fixture(scope="module")
def expected(dataset):
    """What `tangle-viz eval` measures for each sigma: the sweep must report the same."""
    samples = load_dataset(dataset)
    return {s: metrics_of(evaluate(samples, Params(blur_sigma=s), "paper", progress=False)["totals"]) for s in SIGMAS}


def run_sweep(out, dataset, *extra):
    argv = [
        "sweep",
        str(dataset),
        "--method",
        "paper",
        "--grid",
        "sigma=" + ",".join(map(str, SIGMAS)),
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]
    return cli.main(argv)


@pytest.fixture(scope="module")
def swept(tmp_path_factory, dataset):
    out = tmp_path_factory.mktemp("sweep") / "out"
    assert run_sweep(out, dataset) == 0
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    return {
        "out": out,
        "csv": rows,
        "json": json.loads((out / "sweep.json").read_text()),
        "ents": read_entities(out / "sweep.rrd"),
    }


def test_files_written_and_nothing_else(swept):
    assert sorted(p.name for p in swept["out"].iterdir()) == ["best.toml", "sweep.csv", "sweep.json", "sweep.rrd"]


def test_csv_has_one_row_per_setting_with_the_evaluation_metrics(swept, expected):
    rows = swept["csv"]
    assert [float(r["blur_sigma"]) for r in rows] == list(SIGMAS)
    assert [int(r["trial"]) for r in rows] == [0, 1]
    for r, sigma in zip(rows, SIGMAS):
        for k in EXACT:
            want = expected[sigma][k]
            assert (r[k] == "") if want is None else float(r[k]) == pytest.approx(want), (sigma, k)
        assert float(r["time_ms_per_image"]) > 0 and int(r["images"]) == 3
    # the two settings measure differently, so a sweep that ignored the grid would fail above
    assert any(expected[SIGMAS[0]][k] != expected[SIGMAS[1]][k] for k in EXACT)


def test_json_table_holds_full_params_and_the_best(swept, expected):
    report = swept["json"]
    assert report["complete"] and report["mode"] == "grid" and report["images"] == 3
    trials = report["trials"]
    assert [t["params"] for t in trials] == [Params(blur_sigma=s).to_dict() for s in SIGMAS]
    assert [t["setting"] for t in trials] == [{"sigma": s} for s in SIGMAS]
    for t, sigma in zip(trials, SIGMAS):
        assert {k: t["metrics"][k] for k in EXACT} == {k: expected[sigma][k] for k in EXACT}
    best = min(trials, key=lambda t: rank_key(t, "f1"))
    assert report["best"]["trial"] == best["trial"]
    assert report["best"]["metrics"]["f1"] == max(t["metrics"]["f1"] for t in trials)


def test_best_setting_is_written_as_toml(swept):
    best = swept["json"]["best"]
    assert build_params(swept["out"] / "best.toml") == Params.from_dict(best["params"])
    assert build_params(swept["out"] / "best.toml").blur_sigma == best["setting"]["sigma"]


def test_recording_has_one_point_per_trial(swept):
    ents, rows = swept["ents"], swept["csv"]
    for entity, column in (
        ("/sweep/detection/f1", "f1"),
        ("/sweep/detection/precision", "precision"),
        ("/sweep/detection/recall", "recall"),
        ("/sweep/over_under/accuracy", "over_under_accuracy"),
        ("/sweep/time/ms_per_image", "time_ms_per_image"),
    ):
        points = sorted((r["trial"], r["Scalars:scalars"][0]) for r in ents[entity] if "Scalars:scalars" in r)
        want = [(int(r["trial"]), float(r[column])) for r in rows if r[column] != ""]
        assert [t for t, _ in points] == [t for t, _ in want], entity
        assert [v for _, v in points] == pytest.approx([v for _, v in want], abs=1e-4), entity
    sigma = sorted(
        (r["trial"], r["Scalars:scalars"][0]) for r in ents["/sweep/setting/sigma"] if "Scalars:scalars" in r
    )
    assert sigma == [(0, 1.5), (1, 3.0)]
    logs = [r["TextLog:text"][0] for r in ents["/sweep/log"]]
    assert len(logs) == 2 and logs[0].startswith("trial 0: sigma=1.5")
    table = ents["/sweep/table"][0]["TextDocument:text"][0]
    assert f"trial {swept['json']['best']['trial']}" in table and "| sigma |" in table
    shared = ents["/sweep/params"][0]["TextDocument:text"][0]
    assert "| `sigma` | `blur_sigma` | 1.5, 3 |" in shared and "| `window_width` | `64` |" in shared
    assert "`blur_sigma` |" not in shared.split("value in every trial")[1]  # swept, so not listed as shared
    assert has_blueprint(swept["out"] / "sweep.rrd")
    assert not any(k.startswith("/passes") or k.startswith("/plots") for k in ents)  # no detector clutter


def test_recording_verifies(swept):
    out = rrd_verify(swept["out"] / "sweep.rrd")
    assert out.returncode == 0, out.stderr


def test_parallel_trials_measure_the_same(tmp_path, dataset, swept):
    assert run_sweep(tmp_path / "par", dataset, "--jobs", "2") == 0
    rows = list(csv.DictReader((tmp_path / "par" / "sweep.csv").open()))
    assert [{k: r[k] for k in EXACT} for r in rows] == [{k: r[k] for k in EXACT} for r in swept["csv"]]


# --- the grid ------------------------------------------------------------------------------------


def test_aliases_and_ranges():
    axes = parse_grid(["window=48,64", "sigma=1:2:0.5", "stride=16"], Params(), optimize=False)
    assert [a.knobs for a in axes] == [("window_width", "window_height"), ("blur_sigma",), ("window_stride",)]
    assert axes[1].values == (1.0, 1.5, 2.0)
    settings = grid_settings(axes)
    assert len(settings) == 6 and settings[0] == {"window": 48, "sigma": 1.0, "stride": 16}
    p = apply_setting(Params(), axes, settings[-1])
    assert (p.window_width, p.window_height, p.blur_sigma, p.window_stride) == (64, 64, 2.0, 16)
    assert parse_grid(["window_width=40:56:8"], Params(), optimize=False)[0].values == (40, 48, 56)
    assert parse_grid(["color_mode=hue,rgb"], Params(), optimize=False)[0].values == ("hue", "rgb")
    cont = parse_grid(["sigma=0.5:4"], Params(), optimize=True)[0]
    assert (cont.values, cont.low, cont.high) == (None, 0.5, 4.0)


@pytest.mark.parametrize(
    "grid, words",
    [
        ("sigm=1,2", ["sigm", "unknown", "blur_sigma", "aliases"]),
        ("sigma=1,50", ["blur_sigma", "[0, 20]", "50"]),
        ("window=48.5", ["window_width", "integer"]),
        ("sigma=1:3", ["step"]),
        ("sigma=3:1:1", ["LO <= HI"]),
        ("sigma=", ["KEY=V1,V2"]),
        ("sigma=1,1", ["twice"]),
    ],
)
def test_bad_grid_is_one_line_and_writes_nothing(tmp_path, dataset, capsys, grid, words):
    out = tmp_path / "out"
    code = cli.main(["sweep", str(dataset), "--grid", grid, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()


def test_key_swept_twice_is_rejected():
    with pytest.raises(UsageError, match="blur_sigma"):
        parse_grid(["sigma=1,2", "blur_sigma=3"], Params(), optimize=False)


@pytest.mark.parametrize(
    "argv, words",
    [
        ([], ["--grid"]),
        (["--grid", "sigma=1", "--cluster", "127.0.0.1:8786"], ["tcp://HOST:PORT"]),
        (["--grid", "sigma=1", "--objective", "speed"], ["objective"]),
    ],
)
def test_bad_options(tmp_path, dataset, capsys, argv, words):
    code = cli.main(["sweep", str(dataset), "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and all(w in err for w in words) and not (tmp_path / "o").exists()


def test_jobs_beyond_the_cores_are_capped_with_a_note(tmp_path, dataset, capsys, monkeypatch):
    import os

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    asked = []
    monkeypatch.setattr(sweep, "make_runner", lambda cluster, jobs, samples: asked.append(jobs) or InlineRunner())
    assert run_sweep(tmp_path / "o", dataset, "--jobs", "4") == 0
    assert asked == [1] and "--jobs 4 capped at 1, the cores" in capsys.readouterr().err


def test_missing_dataset(tmp_path, capsys):
    code = cli.main(["sweep", str(tmp_path / "nothing"), "--grid", "sigma=1", "--out", str(tmp_path / "o")])
    assert code == 2 and "nothing" in capsys.readouterr().err and not (tmp_path / "o").exists()  # bad usage


# --- optional extras -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "module, option", [("optuna", ["--optimize", "2"]), ("distributed", ["--cluster", "tcp://127.0.0.1:8786"])]
)
def test_missing_extra_is_a_clear_error(tmp_path, dataset, capsys, monkeypatch, module, option):
    monkeypatch.setitem(sys.modules, module, None)  # import now fails, as if not installed
    code = cli.main(["sweep", str(dataset), "--grid", "sigma=1,2", "--out", str(tmp_path / "o"), *option])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "pip install" in err and not (tmp_path / "o").exists()


def test_optimize_runs_n_trials_of_the_sampler(tmp_path, dataset, expected):
    pytest.importorskip("optuna")
    out = tmp_path / "opt"
    assert run_sweep(out, dataset, "--optimize", "2", "--seed", "1") == 0
    report = json.loads((out / "sweep.json").read_text())
    assert report["mode"] == "optuna" and len(report["trials"]) == 2
    for t in report["trials"]:  # categorical choices come from the grid; each measures as evaluate does
        sigma = t["setting"]["sigma"]
        assert sigma in SIGMAS
        assert {k: t["metrics"][k] for k in EXACT} == {k: expected[sigma][k] for k in EXACT}
    assert len(list(csv.DictReader((out / "sweep.csv").open()))) == 2


def test_cluster_runs_trials_on_dask(tmp_path, dataset, swept):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, host="127.0.0.1", protocol="tcp", dashboard_address=None
    ) as cluster:
        assert run_sweep(tmp_path / "dask", dataset, "--cluster", cluster.scheduler_address) == 0
    rows = list(csv.DictReader((tmp_path / "dask" / "sweep.csv").open()))
    assert [{k: r[k] for k in EXACT} for r in rows] == [{k: r[k] for k in EXACT} for r in swept["csv"]]


def test_interrupted_sweep_keeps_the_finished_trials(tmp_path, dataset, capsys, monkeypatch):
    """Ctrl-C during the second trial: exit 130, and the files hold the first trial, complete."""
    import tangle_viz.evaluation.sweep as sweep

    calls = []

    def interrupted_on_second(*args):
        calls.append(args)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args)

    real = sweep.run_trial
    monkeypatch.setattr(sweep, "run_trial", interrupted_on_second)
    out = tmp_path / "int"
    assert run_sweep(out, dataset) == 130
    assert "stopped after 1 of 2 trials" in capsys.readouterr().err
    report = json.loads((out / "sweep.json").read_text())
    assert report["complete"] is False and [t["trial"] for t in report["trials"]] == [0]
    assert len(list(csv.DictReader((out / "sweep.csv").open()))) == 1
    points = read_entities(out / "sweep.rrd")["/sweep/detection/f1"]
    assert [r["trial"] for r in points if "Scalars:scalars" in r] == [0]
    assert sorted(p.name for p in out.iterdir()) == ["best.toml", "sweep.csv", "sweep.json", "sweep.rrd"]


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc")
def test_trial_workers_ignore_ctrl_c_from_their_start():
    """Ctrl-C is the parent's to handle (it stops the pool): a worker born with SIGINT ignored
    prints no KeyboardInterrupt traceback (12 of 30 Ctrl-Cs on `sweep --jobs 2` did)."""
    import signal

    runner = sweep.ProcessRunner(1)
    try:
        pid = runner.pool.workers[0].process.pid
        status = Path(f"/proc/{pid}/status").read_text().splitlines()
        ignored = next(line for line in status if line.startswith("SigIgn:"))
        assert int(ignored.split()[1], 16) & (1 << (signal.SIGINT - 1))
    finally:
        runner.close(cancel=True)


def test_a_trial_whose_worker_dies_fails_and_the_worker_is_replaced():
    """A trial that kills its worker process (here by SIGKILL) is that trial's error, at once,
    not a wait for ever; the next trial runs on a fresh worker."""
    import math
    import os
    import signal

    from tangle_viz.evaluation.workers import WorkerDied

    runner = sweep.ProcessRunner(1)
    try:
        first = runner.pool.workers[0].process
        died = runner.submit(os.kill, first.pid, signal.SIGKILL)
        assert runner.wait_first([died]) == {died}
        with pytest.raises(WorkerDied, match=r"its worker process died \(killed by signal 9 \(SIGKILL\)\)"):
            died.result()
        works = runner.submit(math.sqrt, 4.0)
        assert runner.wait_first([works]) == {works} and works.result() == 2.0
        assert runner.pool.workers[0].process is not first
        failing = runner.submit(math.sqrt, -1.0)  # an exception in the trial is the trial's, as before
        runner.wait_first([failing])
        with pytest.raises(ValueError):
            failing.result()
    finally:
        runner.close(cancel=True)


def test_ties_are_broken_by_trial_order_never_by_time():
    from tangle_viz.evaluation.sweep import best_row

    same = {"f1": 0.5, "over_under_accuracy": 0.75}
    rows = [{"trial": k, "metrics": {**same, "time_ms_per_image": ms}} for k, ms in ((0, 30.0), (1, 10.0), (2, 20.0))]
    assert best_row(rows, "f1")["trial"] == 0
    assert best_row(rows[::-1], "f1")["trial"] == 0
