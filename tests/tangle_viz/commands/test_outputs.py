"""Where outputs go (`imageio.output_target`): a regular file is replaced atomically; through a
symbolic link its target is (the link stays a link); a character device or a FIFO is written
directly (no temporary file, no rename); a directory, a socket or a block device is never
replaced. And every write error (disk full, file too large) is one line, exit 1, and leaves no
temporary file, recordings too: rerun's own file writer stopped at the first error and its flush
then waited forever, deaf to SIGTERM.

The devices are nodes made in the test's folder (mknod, as root), never the machine's own
/dev/null or /dev/full: code that replaced its output would replace them."""

from __future__ import annotations

import os
import resource
import select
import signal
import socket
import stat
import subprocess
import sys
import threading
from pathlib import Path

import cv2
import pytest

from helpers import REPO, repo_env, rrd_verify, write_labelled_set

NULL, FULL = os.makedev(1, 3), os.makedev(1, 7)


def run_cli(*args, cwd=None, file_limit=None, timeout=120) -> subprocess.CompletedProcess:
    """The CLI in a child; `file_limit`: no file it writes may grow beyond this many bytes
    (RLIMIT_FSIZE, with SIGXFSZ ignored: the write fails with EFBIG, as on a full disk)."""

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (file_limit, file_limit))

    return subprocess.run(
        [sys.executable, "-m", "tangle_viz.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd or REPO,
        env=repo_env(),
        preexec_fn=limit if file_limit is not None else None,
    )


def one_line(proc) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


def device(path: Path, which) -> Path:
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, which)
        with open(path, "w"):
            pass
    except OSError as e:
        pytest.skip(f"cannot make a device node here ({e.strerror})")
    return path


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*.tmp"))


@pytest.fixture(scope="module")
def image(tmp_path_factory, x_crossing):
    path = tmp_path_factory.mktemp("in") / "x.png"
    cv2.imwrite(str(path), x_crossing(size=(200, 160), length=150, widths=(12.0, 12.0)).image)
    return path


# --- where an output goes -------------------------------------------------------------------


def test_symlink_is_followed_and_stays_a_link(image, tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "out.jsonl").write_text("old\n")
    (tmp_path / "out.jsonl").symlink_to(tmp_path / "real" / "out.jsonl")
    (tmp_path / "run.rrd").symlink_to(tmp_path / "real" / "new.rrd")  # dangling: its target is made
    (tmp_path / "drawn.png").symlink_to(tmp_path / "real" / "drawn.png")
    links = [tmp_path / n for n in ("out.jsonl", "run.rrd", "drawn.png")]
    proc = run_cli("detect", image, "--json", links[0], "--save", links[1], "--draw", links[2])
    assert proc.returncode == 0, proc.stderr
    assert all(link.is_symlink() for link in links)
    assert cv2.imread(str(tmp_path / "real" / "drawn.png")) is not None
    assert '"tangles"' in (tmp_path / "real" / "out.jsonl").read_text()
    assert rrd_verify(tmp_path / "real" / "new.rrd").returncode == 0
    assert leftovers(tmp_path) == []


def test_eval_json_through_a_symlink(tmp_path, x_crossing):
    write_labelled_set(tmp_path / "set", [x_crossing(size=(200, 160), length=150, widths=(12.0, 12.0))])
    (tmp_path / "report.json").write_text("{}")
    (tmp_path / "link.json").symlink_to(tmp_path / "report.json")
    proc = run_cli("eval", tmp_path / "set", "--no-progress", "--json", tmp_path / "link.json")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "link.json").is_symlink() and '"totals"' in (tmp_path / "report.json").read_text()


def test_character_device_is_written_not_replaced(image, tmp_path):
    null = device(tmp_path / "null", NULL)
    proc = run_cli("detect", image, "--json", null, "--save", null)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_ISCHR(os.stat(null).st_mode)
    assert leftovers(tmp_path) == []


def _fifo_read_in_background(fifo):
    """A FIFO at `fifo`, a started thread reading it whole, and the list its bytes go to."""
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    return fifo, reader, got


def test_fifo_is_written_not_replaced(image, tmp_path):
    fifo, reader, got = _fifo_read_in_background(tmp_path / "out.fifo")
    proc = run_cli("detect", image, "--json", fifo)
    assert proc.returncode == 0, proc.stderr
    reader.join(timeout=60)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert got and b'"tangles"' in got[0]


def test_recording_into_a_fifo(image, tmp_path):
    fifo, reader, got = _fifo_read_in_background(tmp_path / "run.fifo")
    proc = run_cli("detect", image, "--save", fifo)
    assert proc.returncode == 0, proc.stderr
    reader.join(timeout=60)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and got
    (tmp_path / "copy.rrd").write_bytes(got[0])
    assert rrd_verify(tmp_path / "copy.rrd").returncode == 0


def test_socket_is_never_replaced(image, tmp_path):
    path = tmp_path / "s.sock"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(path))
        proc = run_cli("detect", image, "--json", path)
    assert proc.returncode == 2
    assert "is a socket" in one_line(proc)
    assert stat.S_ISSOCK(os.stat(path).st_mode)


# --- write errors ---------------------------------------------------------------------------


def test_full_device(image, tmp_path):
    full = device(tmp_path / "full", FULL)
    for option in ("--json", "--save"):
        proc = run_cli("detect", image, option, full)
        assert proc.returncode == 1, proc.stderr
        assert one_line(proc) == f"tangle-viz detect: error: {full}: no space left on device"
        assert stat.S_ISCHR(os.stat(full).st_mode)


@pytest.mark.parametrize("option", ["--save", "--json"])
def test_file_too_large_detect(image, tmp_path, option):
    out = tmp_path / ("run.rrd" if option == "--save" else "run.jsonl")
    proc = run_cli("detect", image, image, image, option, out, file_limit=1000)
    assert proc.returncode == 1
    assert one_line(proc) == f"tangle-viz detect: error: {out}: file too large"
    assert list(tmp_path.iterdir()) == []


def test_file_too_large_detect_write_mask(image, tmp_path):
    out = tmp_path / "x_mask.png"
    proc = run_cli("detect", image, "--write-mask", out, file_limit=200)
    assert proc.returncode == 1
    assert one_line(proc) == f"tangle-viz detect: error: {out}: file too large"
    assert list(tmp_path.iterdir()) == []


def test_file_too_large_detect_record(image, tmp_path):
    proc = run_cli("detect", image, "--record", cwd=tmp_path, file_limit=1000)
    assert proc.returncode == 1
    assert one_line(proc) == "tangle-viz detect: error: recordings/x.rrd: file too large"
    assert leftovers(tmp_path) == [] and not (tmp_path / "recordings" / "x.rrd").exists()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, x_crossing):
    folder = tmp_path_factory.mktemp("set")
    scene = x_crossing(size=(200, 160), length=150, widths=(12.0, 12.0))
    write_labelled_set(folder, [scene])
    # no truth crossings: the detector's tangle is a false one, so --review writes a case
    truth = folder / "img0000.json"
    truth.write_text(truth.read_text().replace('"crossings": [', '"crossings": [], "x": [', 1))
    return folder


def test_file_too_large_eval_record(dataset, tmp_path):
    """It hung in the recording's flush, and SIGTERM did not stop it."""
    out = tmp_path / "metrics.rrd"
    proc = run_cli("eval", dataset, "--no-progress", "--record", out, file_limit=1000)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1] == f"tangle-viz eval: error: {out}: file too large", proc.stderr
    assert "Traceback" not in proc.stderr and list(tmp_path.iterdir()) == []


def test_file_too_large_eval_review(dataset, tmp_path):
    proc = run_cli("eval", dataset, "--no-progress", "--review", tmp_path / "review", file_limit=1000)
    assert proc.returncode == 1
    assert "file too large" in proc.stderr.strip().splitlines()[-1], proc.stderr
    assert "Traceback" not in proc.stderr and leftovers(tmp_path) == []


def test_file_too_large_sweep_out(dataset, tmp_path):
    out = tmp_path / "sweep"
    proc = run_cli("sweep", dataset, "--grid", "blur_sigma=1,2", "--out", out, "--no-progress", file_limit=300)
    assert proc.returncode == 1
    assert "file too large" in proc.stderr.strip().splitlines()[-1], proc.stderr
    assert "Traceback" not in proc.stderr and leftovers(tmp_path) == []


def test_sigterm_while_a_recording_waits_on_its_reader(demo_image_path, tmp_path):
    """The recording goes into a FIFO whose reader never reads: the stream's flush waits. SIGTERM
    then ends the run (one line, 143) instead of being ignored inside the flush."""
    fifo = tmp_path / "run.fifo"
    os.mkfifo(fifo)
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # there, but never reading
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tangle_viz.cli", "detect", str(demo_image_path), "--save", str(fifo)],
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            text=True,
            cwd=REPO,
            env=repo_env(),
        )
        try:
            ready, _, _ = select.select([reader], [], [], 60)  # the recording has started to arrive
            assert ready, "nothing was written into the FIFO"
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=60)
        finally:
            proc.kill()
    finally:
        os.close(reader)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.strip() == "tangle-viz detect: interrupted (SIGTERM)"


def test_file_too_large_params_write(tmp_path):
    """A write error is exit 1 for every output (params --write said 2, bad usage)."""
    out = tmp_path / "p.toml"
    proc = run_cli("params", "--write", out, file_limit=100)
    assert proc.returncode == 1
    assert one_line(proc) == f"tangle-viz params: error: {out}: file too large"
    assert list(tmp_path.iterdir()) == []
