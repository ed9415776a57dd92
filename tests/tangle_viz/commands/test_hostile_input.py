"""Hostile input through the real CLI (issue 20, item 5): each case is one line on stderr and a
non-zero exit, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import pytest

from helpers import REPO, repo_env, write_labelled_set, x_crossing

DEEP = "[" * 3000 + "]" * 3000


def run_cli(*args, cwd=None, shell_suffix=None, env=None) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "tangle_viz.cli", *map(str, args)]
    if shell_suffix:  # e.g. '>&-': run through sh to close a descriptor
        argv = ["sh", "-c", 'exec "$@" ' + shell_suffix, "sh", *argv]
    out = None if shell_suffix else subprocess.PIPE
    return subprocess.run(
        argv, stdout=out, stderr=subprocess.PIPE, text=True, timeout=60, cwd=cwd or REPO, env=env or repo_env()
    )


def one_line_error(proc, *needles, code=None) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0], proc.stderr
    assert proc.returncode != 0 if code is None else proc.returncode == code, (proc.returncode, proc.stderr)
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    cv2.imwrite(str(d / "x.png"), x_crossing((160, 120), length=100).image)
    (d / "deep.toml").write_text(f"a = {DEEP}\n")
    write_labelled_set(d / "set", [x_crossing((160, 120), length=100)])
    return d


def test_stdout_closed(files):
    proc = run_cli("detect", files / "x.png", shell_suffix=">&-")
    one_line_error(proc, "standard output is closed", code=1)


@pytest.mark.parametrize(
    "args",
    [
        ["detect", "{x}", "--config", "{deep}"],
        ["detect", "{x}", "--set", f"blur_sigma={DEEP}"],
        ["sweep", "{set}", "--grid", f"sigma={DEEP}", "--out", "{out}"],
    ],
    ids=["config", "set", "grid"],
)
def test_toml_nested_too_deeply(files, tmp_path, args):
    subst = {"{x}": files / "x.png", "{deep}": files / "deep.toml", "{set}": files / "set", "{out}": tmp_path / "o"}
    proc = run_cli(*(subst.get(a, a) for a in args))
    one_line_error(proc, "nested too deeply", code=2)
    assert not (tmp_path / "o").exists()


def test_grid_step_too_small(files, tmp_path):
    proc = run_cli("sweep", files / "set", "--grid", "sigma=0:20:1e-320", "--out", tmp_path / "o")
    one_line_error(proc, "more than 10000", code=2)


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda t: t.update(width=float("inf")), "width must be a finite number, got Infinity"),
        (lambda t: t.update(strands="abc"), "strands must be a list of objects"),
        (lambda t: t.update(crossings=[5]), "crossings must be a list of objects"),
        (lambda t: t["crossings"][0].update(over_angle_deg="abc"), "over_angle_deg must be a finite number"),
        (lambda t: t.update(scene=json.loads("[" * 100000 + "]" * 100000)), "bad truth file"),
    ],
    ids=["infinite-width", "strands-string", "crossing-number", "angle-string", "deep"],
)
def test_bad_truth_file(files, tmp_path, change, words):
    write_labelled_set(tmp_path / "set", [x_crossing((160, 120), length=100)])
    truth_file = tmp_path / "set" / "img0000.json"
    if words == "bad truth file":  # json cannot write it back: text of its own
        text = truth_file.read_text()[:-1] + ', "scene": ' + "[" * 100000 + "]" * 100000 + "}"
    else:
        truth = json.loads(truth_file.read_text())
        change(truth)
        text = json.dumps(truth)
    truth_file.write_text(text)
    proc = run_cli("eval", tmp_path / "set", "--no-progress")
    one_line_error(proc, "img0000.json", words, code=2)


def test_deep_dataset_index(tmp_path):
    write_labelled_set(tmp_path / "set", [x_crossing((160, 120), length=100)])
    (tmp_path / "set" / "dataset.json").write_text('{"images": ' + "[" * 100000 + "]" * 100000 + "}")
    one_line_error(run_cli("eval", tmp_path / "set", "--no-progress"), "dataset.json", code=2)


ENTRY = {"rank": 1, "errors": 1, "missed": 1, "false": 0, "wrong_top": 0, "image": "a.png", "recording": "a.rrd"}


@pytest.mark.parametrize(
    "index",
    [
        {"failures": [5]},
        {
            "failures": [
                {"rank": "1", "errors": 1, "missed": 1, "false": 0, "wrong_top": 0, "image": "a", "recording": "r"}
            ]
        },
        {"failures": [{"rank": 1, "errors": 1, "missed": 1, "false": 0, "wrong_top": 0, "image": 3, "recording": "r"}]},
        [1, 2],
    ],
)
def test_review_index_of_the_wrong_types(tmp_path, index):
    (tmp_path / "index.json").write_text(json.dumps(index))
    one_line_error(run_cli("review", tmp_path, "--list"), "not a review index", code=1)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--port", "99999"], "1..65535"),
        (["--web-port", "99999"], "1..65535"),
        (["--port", "45123", "--web-port", "45123"], "both 45123"),
    ],
)
def test_view_bad_ports(recording, args, words):
    one_line_error(run_cli("view", recording, "--web", *args), words, code=2)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--connect", "notaurl"], "expected rerun+http://HOST:PORT/proxy"),
        (["--connect", "rerun+http://127.0.0.1:1/proxy"], "no viewer answers"),
        (["--spawn"], "needs a display"),
    ],
)
def test_detect_viewer_that_is_not_there(files, args, words):
    env = {k: v for k, v in repo_env().items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    one_line_error(run_cli("detect", files / "x.png", *args, env=env), words, code=2)


# --- view: only recordings, and SIGTERM is an interruption ---------------------------------------


@pytest.fixture(scope="module")
def recording(files):
    proc = run_cli("detect", files / "x.png", "--save", files / "ok.rrd", "--json", files / "out.jsonl")
    assert proc.returncode == 0, proc.stderr
    return files / "ok.rrd"


@pytest.mark.parametrize(
    "content, words",
    [
        (b"", "empty file"),
        (b"hello, not a recording\n", "not a Rerun recording"),
        (None, "truncated or damaged"),
    ],
    ids=["empty", "text", "truncated"],
)
def test_view_refuses_what_is_no_recording(recording, tmp_path, content, words):
    """Before: served with a URL; only the viewer's own log said "Not an RRD file"."""
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(recording.read_bytes()[: recording.stat().st_size // 2] if content is None else content)
    one_line_error(run_cli("view", bad, "--web"), str(bad), words, code=1)


def test_view_refuses_a_recording_cut_between_two_messages(recording, tmp_path):
    """Cut inside a message's header, what is left reads as a whole recording, with no footer:
    `view` served such a file (the half cut above landed there now and then)."""
    import re

    from tangle_viz.viz.rrdio import recording_problem

    data = recording.read_bytes()
    bad = tmp_path / "cut.rrd"
    bad.write_bytes(data[: len(data) // 2])
    cut_in = re.search(r"start (\d+)", recording_problem(bad))  # the message the half cut is in
    if cut_in:  # its payload's start: its 16-byte header ends there
        bad.write_bytes(data[: int(cut_in.group(1)) - 8])
    one_line_error(run_cli("view", bad, "--web"), str(bad), "not written to the end", code=1)


def test_view_on_localhost_serves_and_sigterm_exits_143(recording):
    """`--bind localhost` (rerun takes only addresses) serves; SIGTERM stops it with 143, as
    every command (it exited 0). The test waits for the URL line, not for a time."""
    import signal

    proc = subprocess.Popen(
        [sys.executable, "-m", "tangle_viz.cli", "view", str(recording), "--web", "--bind", "localhost"],
        cwd=REPO,
        env=repo_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()  # printed once the viewer answers
        assert line.startswith(f"serving {recording} at http://"), (line, proc.stderr.read() if not line else "")
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "tangle-viz view: interrupted (SIGTERM)"


@pytest.mark.parametrize("method", ["strands", "paper"])
def test_all_ones_mask_warns_nothing_from_numpy(files, tmp_path, method):
    """A mask of all 255 has no background: the distances to it were OpenCV's 3.4e38, whose
    median overflowed (a numpy RuntimeWarning, 2 lines on stderr)."""
    import numpy as np

    cv2.imwrite(str(tmp_path / "ones.png"), np.full((120, 160), 255, np.uint8))
    proc = run_cli("detect", files / "x.png", "--mask", tmp_path / "ones.png", "--method", method)
    assert proc.returncode == 0, proc.stderr
    assert "RuntimeWarning" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("entry", [["-m", "tangle_viz"], ["-m", "tangle_viz.cli"]])
def test_ctrl_c_before_the_imports_is_one_line(files, entry):
    """Ctrl-C in a command's first ~50 ms (its imports) printed a KeyboardInterrupt traceback;
    the run sends itself SIGINT at that point (TANGLE_VIZ_TEST_EARLY_SIGINT), no timing."""
    proc = subprocess.run(
        [sys.executable, *entry, "detect", str(files / "x.png")],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
        env={**repo_env(), "TANGLE_VIZ_TEST_EARLY_SIGINT": "1"},
    )
    assert proc.returncode == 130 and proc.stdout == "", proc.stderr
    assert proc.stderr == "tangle-viz: interrupted (SIGINT)\n"


def test_ctrl_c_while_the_command_imports_is_one_line(files, monkeypatch):
    """After the early handler, Ctrl-C raises as usual and the command line reports it."""
    from tangle_viz import cli

    def interrupted(name):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.importlib, "import_module", interrupted)
    assert cli.main(["detect", str(files / "x.png")]) == 130
