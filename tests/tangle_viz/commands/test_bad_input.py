"""Bad input through the real CLI: one line on stderr naming the input and the problem, the
right exit code (2 bad usage, 1 some images failed), no traceback, and a batch goes on.

Unreadable files: tests run as root, who can read a chmod 000 file. So the chmod 000 file is
read by a child running as the unprivileged user `nobody` (uid 65534); a read that fails
even for root is simulated with /proc/self/mem (reading it at offset 0 gives EIO), and a path
through a file (ENOTDIR), a FIFO and a device are refused before anything is read.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from helpers import REPO, repo_env

NOBODY = 65534


def run_cli(*args, cwd=None, timeout=60, launcher=()) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*launcher, sys.executable, "-m", "tangle_viz.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd or REPO,
        env=repo_env(),
    )


def one_line(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """The single stderr line, which must hold every needle (case-insensitive)."""
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for n in needles:
        assert n.lower() in lines[0].lower(), (n, lines[0])
    return lines[0]


def json_lines(proc) -> list[dict]:
    return [json.loads(line) for line in proc.stdout.splitlines()]


def image_error(image, *needles, extra=()) -> str:
    """Run detect on one bad image: exit 1, one stderr line, and an error record in the JSON."""
    proc = run_cli("detect", image, *extra)
    assert proc.returncode == 1, proc.stderr
    line = one_line(proc, str(image), *needles)
    (record,) = json_lines(proc)
    assert record["image"] == str(image) and record["error"] in line
    return line


def batch_error(batch, image, *needles) -> str:
    """In the shared batch run: exactly one stderr line names `image`, it is an error holding
    every needle, and the image's JSON record carries the same message."""
    proc, _ = batch
    mine = [line for line in proc.stderr.splitlines() if str(image) in line]
    assert len(mine) == 1, proc.stderr
    assert mine[0].startswith(f"tangle-viz detect: error: {image}: "), mine[0]
    for n in needles:
        assert n.lower() in mine[0].lower(), (n, mine[0])
    (record,) = [r for r in json_lines(proc) if r["image"] == str(image)]
    assert record["error"] and record["error"] in mine[0]
    return mine[0]


def usage_error(*args, needles=()) -> str:
    proc = run_cli("detect", *args)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    return one_line(proc, *needles)


@pytest.fixture(scope="module")
def scene(x_crossing):
    return x_crossing(size=(200, 160), length=150, widths=(12.0, 12.0))


@pytest.fixture(scope="module")
def files(tmp_path_factory, scene):
    """Every test input, written once."""
    d = tmp_path_factory.mktemp("inputs")
    img = scene.image
    cv2.imwrite(str(d / "x.png"), img)
    cv2.imwrite(str(d / "x.jpg"), img)
    png, jpg = (d / "x.png").read_bytes(), (d / "x.jpg").read_bytes()
    (d / "cut.png").write_bytes(png[: len(png) // 2])
    (d / "cut.jpg").write_bytes(jpg[: len(jpg) // 2])
    (d / "cut_marked.jpg").write_bytes(jpg[: len(jpg) // 2] + b"\xff\xd9")  # cut, end marker put back
    broken = bytearray(png)
    broken[len(png) // 2 : len(png) // 2 + 64] = bytes(64)  # zeroed compressed data, IEND intact
    (d / "garbled.png").write_bytes(bytes(broken))
    (d / "empty.png").write_bytes(b"")
    (d / "notes.png").write_text("these are my notes, not a picture\n")
    (d / "folder.png").mkdir()
    (d / "a_file").write_text("x")
    cv2.imwrite(str(d / "small.png"), img[:40, :50])
    cv2.imwrite(str(d / "row.png"), img[80:81, :])
    cv2.imwrite(str(d / "long.png"), np.zeros((40, 40000), np.uint8))
    cv2.imwrite(str(d / "gray.png"), cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    cv2.imwrite(str(d / "bgra.png"), cv2.cvtColor(img, cv2.COLOR_BGR2BGRA))
    cv2.imwrite(str(d / "deep.png"), img.astype(np.uint16) * 257)
    (d / "bomb.png").write_bytes(_png_claiming(8000, 8000))
    (d / "bomb.jpg").write_bytes(_jpeg_claiming(9000, 7000, jpg))
    (d / "bad.toml").write_text("[params]\nblur_sigma = = 2\n")
    (d / "typed.toml").write_text('[params]\nwindow_width = "wide"\n')
    return d


BAD_IMAGES = [
    "nope.png",
    "folder.png",
    "a_file/x.png",
    "pipe.png",
    "notes.png",
    "empty.png",
    "cut.png",
    "cut.jpg",
    "cut_marked.jpg",
    "garbled.png",
    "row.png",
    "long.png",
    "bomb.png",
    "bomb.jpg",
]
SPECIAL = ["/proc/self/mem", "/dev/zero"]


@pytest.fixture(scope="module")
def batch(files):
    """One detect run over every bad image (plus one good one): Python starts once, not 15 times."""
    if not (files / "pipe.png").exists():
        os.mkfifo(files / "pipe.png")  # a blocking read of it would run into the timeout
    images = [files / name for name in BAD_IMAGES] + [Path(p) for p in SPECIAL if Path(p).exists()]
    return run_cli("detect", *images, files / "x.png"), images


def test_batch_of_bad_images_says_one_line_each_and_no_more(batch):
    """No traceback, and no decoder chatter (libpng, libjpeg, OpenCV's log) besides our lines."""
    proc, images = batch
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == len(images), proc.stderr
    assert all(line.startswith("tangle-viz detect: error: ") for line in lines), proc.stderr
    records = json_lines(proc)
    assert len(records) == len(images) + 1 and "error" not in records[-1] and records[-1]["tangles"]


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _png_claiming(width: int, height: int) -> bytes:
    """A well-formed PNG header that claims a huge RGB image, with a tiny IDAT: decoding it
    would allocate width*height*3 bytes before failing, so refusing it proves the header was
    checked first."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\0" * (1 + 3 * width))  # one row only
    return b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", idat) + _png_chunk(b"IEND", b"")


def _jpeg_claiming(width: int, height: int, real_jpeg: bytes) -> bytes:
    """A real JPEG with the frame size in its SOF0 header rewritten."""
    i = real_jpeg.index(b"\xff\xc0")
    return real_jpeg[: i + 5] + struct.pack(">HH", height, width) + real_jpeg[i + 9 :]


# --- paths that are not image files ---------------------------------------------------------


def test_missing_path(files):
    image_error(files / "nope.png", "no such file")


def test_directory(batch, files):
    batch_error(batch, files / "folder.png", "is a directory")


def test_path_through_a_file(batch, files):
    batch_error(batch, files / "a_file" / "x.png", "no such file", "is a file")


def test_unreadable_file(files):
    """chmod 000. Root reads it anyway, so as root the CLI runs as `nobody` (via setpriv), from a
    folder that user may enter."""
    launcher = ()
    if os.geteuid() == 0:
        if not shutil.which("setpriv"):
            pytest.skip("running as root and no setpriv to drop to an unprivileged user")
        launcher = ("setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups")
        # that user must be able to reach the project itself (a clone inside a private 0700
        # folder, as `mktemp -d` makes, is out of its reach)
        reach = subprocess.run(
            [*launcher, sys.executable, "-c", "import tangle_viz.cli"], cwd="/", capture_output=True, timeout=60
        )
        if reach.returncode != 0:
            pytest.skip("the unprivileged user cannot read this checkout")
    with tempfile.TemporaryDirectory() as d:
        os.chmod(d, 0o755)
        locked = Path(d) / "locked.png"
        locked.write_bytes((files / "x.png").read_bytes())
        locked.chmod(0)
        proc = run_cli("detect", locked, cwd=d, launcher=launcher)
    assert proc.returncode == 1, proc.stderr
    one_line(proc, str(locked), "permission denied")
    assert "error" in json_lines(proc)[0]


@pytest.mark.skipif(not Path("/proc/self/mem").exists(), reason="needs Linux /proc")
def test_read_error_even_for_root(batch):
    batch_error(batch, "/proc/self/mem", "cannot read")


def test_fifo_is_refused_not_waited_on(batch, files):
    batch_error(batch, files / "pipe.png", "not a regular file", "fifo")


def test_device_is_refused(batch):
    batch_error(batch, "/dev/zero", "not a regular file")


# --- files that are not (whole) images ----------------------------------------------------


def test_not_an_image(batch, files):
    batch_error(batch, files / "notes.png", "not an image")


def test_empty_file(batch, files):
    batch_error(batch, files / "empty.png", "empty file")


def test_truncated_png(batch, files):
    batch_error(batch, files / "cut.png", "truncated PNG")


def test_truncated_jpeg(batch, files):
    batch_error(batch, files / "cut.jpg", "truncated JPEG")


def test_truncated_jpeg_with_end_marker(batch, files):
    """libjpeg would pad the missing half with grey and print a warning; we refuse, in one line."""
    batch_error(batch, files / "cut_marked.jpg", "truncated or corrupt JPEG", "premature end")


def test_garbled_png(batch, files):
    batch_error(batch, files / "garbled.png", "corrupt PNG")


# --- image sizes ----------------------------------------------------------------------------


def test_image_smaller_than_one_window(files):
    """Accepted by the paper method (searched as one clipped window), with a one-line warning and
    a JSON warning; the strands method, which has no windows, says the image is small."""
    proc = run_cli("detect", files / "small.png", "--method", "paper")
    assert proc.returncode == 0, proc.stderr
    line = one_line(proc, str(files / "small.png"), "warning", "50x40", "64x64 window")
    (record,) = json_lines(proc)
    assert "error" not in record and (record["width"], record["height"]) == (50, 40)
    assert any(w in line for w in record["warnings"])
    proc = run_cli("detect", files / "small.png")
    assert proc.returncode == 0, proc.stderr
    (record,) = json_lines(proc)
    assert [w for w in record["warnings"] if "50x40" in w and "window" not in w]


def test_one_pixel_high_image(batch, files):
    batch_error(batch, files / "row.png", "200x1", "too thin")


def test_image_longer_than_opencv_takes(batch, files):
    """A strip 40000 px long (1.6 Mpx, under the pixel limit) is refused in one line: OpenCV's
    remap takes no side of 32767 px or more (a traceback before)."""
    batch_error(batch, files / "long.png", "40000x40", "at most 32766 px each way")


def test_image_above_the_pixel_limit(files):
    """The limit is a parameter; the message names it and the knob."""
    image_error(files / "x.png", "200x160", "0.02 Mpx", "max_megapixels", extra=("--set", "max_megapixels=0.02"))


def test_window_memory_above_the_limit(files):
    """The paper method's windows grow as 1 / window_stride**2 (stride 1 on 640x480 took 21.5
    GB): their memory is estimated before they are traced and refused above `max_memory_mb`,
    in one line naming the knobs. The same image with the defaults fits in the limit."""
    stride = ("--method", "paper", "--set", "window_stride=2")
    image_error(files / "x.png", "window_stride=2", "MB", "max_memory_mb", extra=(*stride, "--set", "max_memory_mb=16"))
    assert run_cli("detect", files / "x.png", "--method", "paper", "--set", "max_memory_mb=16").returncode == 0


def test_png_bomb_refused_from_its_header(batch, files):
    batch_error(batch, files / "bomb.png", "8000x8000", "above the limit of 50 Mpx")


def test_jpeg_bomb_refused_from_its_header(batch, files):
    batch_error(batch, files / "bomb.jpg", "9000x7000", "above the limit of 50 Mpx")


# --- image kinds that are accepted ------------------------------------------------------------


@pytest.fixture(scope="module")
def accepted(files):
    """One run over the drawn image saved as BGR, BGRA, 16-bit and grayscale PNGs."""
    names = ["x.png", "bgra.png", "deep.png", "gray.png"]
    proc = run_cli("detect", *(files / n for n in names))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # no warning either
    records = json_lines(proc)
    assert [r["image"] for r in records] == [str(files / n) for n in names]
    assert not any("error" in r for r in records)
    return {n: r for n, r in zip(names, records)}


def test_bgra_and_16_bit_give_the_same_tangles_as_bgr(accepted):
    reference = accepted["x.png"]["tangles"]
    assert reference, "the drawn crossing must be found"
    assert accepted["bgra.png"]["tangles"] == reference
    assert accepted["deep.png"]["tangles"] == reference


def test_grayscale_accepted(accepted, scene):
    c = scene.crossings[0]
    record = accepted["gray.png"]
    assert (record["width"], record["height"]) == scene.image.shape[1::-1]
    assert any(abs(t["x"] - c.x) < 12 and abs(t["y"] - c.y) < 12 for t in record["tangles"]), record


# --- bad options and configs (exit 2, nothing on stdout) --------------------------------------


def test_unknown_colour(files):
    usage_error(files / "x.png", "--color", "blurple", needles=("--color", "blurple"))


def test_bad_set_key(files):
    usage_error(files / "x.png", "--set", "blur_sigmaa=2", needles=("--set", "blur_sigmaa"))


def test_bad_set_value(files):
    usage_error(files / "x.png", "--set", "window_width=wide", needles=("window_width", "wide"))


def test_set_out_of_range(files):
    usage_error(files / "x.png", "--set", "blur_sigma=-1", needles=("blur_sigma", "-1"))


def test_set_without_equals(files):
    usage_error(files / "x.png", "--set", "blur_sigma", needles=("--set", "KEY=VALUE"))


def test_malformed_toml(files):
    usage_error(files / "x.png", "--config", files / "bad.toml", needles=(str(files / "bad.toml"), "malformed TOML"))


def test_wrong_typed_toml(files):
    usage_error(
        files / "x.png", "--config", files / "typed.toml", needles=(str(files / "typed.toml"), "window_width", "wide")
    )


def test_missing_config(files):
    usage_error(files / "x.png", "--config", files / "nope.toml", needles=(str(files / "nope.toml"), "not found"))


def test_config_is_a_fifo(files):
    fifo = files / "pipe.toml"
    if not fifo.exists():
        os.mkfifo(fifo)
    usage_error(files / "x.png", "--config", fifo, needles=(str(fifo), "not a regular file"))


def test_missing_mask(files):
    usage_error(files / "x.png", "--mask", files / "nope_mask.png", needles=("--mask", "nope_mask.png"))


def test_unknown_option(files):
    usage_error(files / "x.png", "--colour", "red", needles=("--colour",))


def test_json_output_is_a_directory(files):
    usage_error(files / "x.png", "--json", files / "folder.png", needles=("--json", "is a directory"))


def test_params_command_reports_bad_config_too(files):
    proc = run_cli("params", "--config", files / "typed.toml")
    assert proc.returncode == 2
    one_line(proc, str(files / "typed.toml"), "window_width")


# --- batches ----------------------------------------------------------------------------------


def test_batch_goes_on_past_bad_images(files):
    good, bad = files / "x.png", [files / "empty.png", files / "nope.png", files / "cut.jpg"]
    proc = run_cli("detect", good, *bad, good)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 3 and all(str(b) in line for b, line in zip(bad, lines))
    records = json_lines(proc)
    assert [r["image"] for r in records] == [str(p) for p in [good, *bad, good]]
    assert ["error" in r for r in records] == [False, True, True, True, False]
    assert records[0]["tangles"] and records[0]["tangles"] == records[-1]["tangles"]


# --- names with control characters ------------------------------------------------------------


def test_missing_image_with_a_newline_in_its_name(tmp_path):
    """The name is shown quoted with its newline escaped: still one line, the name unmistakable."""
    name = tmp_path / "two\nlines.png"
    proc = run_cli("detect", name)
    assert proc.returncode == 1
    assert one_line(proc) == f"tangle-viz detect: error: {str(name)!r}: no such file"
    assert json_lines(proc)[0]["error"] == f"{str(name)!r}: no such file"


@pytest.mark.parametrize(
    "args",
    [
        ("detect", "x.png", "--config", "a\nb.toml"),
        ("detect", "x.png", "--json", "a_file/\r\x1b[31mx.json"),
        ("eval", "no\nsuch\tset"),
    ],
)
def test_control_characters_in_names_stay_on_one_line(files, args):
    proc = run_cli(*args, cwd=files)
    assert proc.returncode in (1, 2)
    line = one_line(proc)
    assert "\x1b" not in line and "\r" not in line and "\t" not in line
