"""The web viewer really shows a recording: serve it, photograph it with headless Chromium, and
find the logged image in the screenshot.

The helpers at the top need no pytest fixture, so any recording can be checked the same way:

    shot = screenshot_or_skip("recordings/demo.rrd", "/tmp/demo.png")
    match = find_image(shot, scene.image)
    assert match.score > 0.8
"""

from __future__ import annotations

import contextlib
import os
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun as rr

from detector import Params
from tangle_viz.scenes import draw
from tangle_viz.viz.stream import write_recording
from tangle_viz.viz.webview import (
    CHROMIUM,
    _alive,
    _group_members,
    is_loopback,
    screenshot_recording,
    serve_recording,
)

# --- fixture-free helpers --------------------------------------------------------------------------


def require_chromium() -> None:
    """Skip without Chromium; on CI (env CI set) a missing browser is a failure instead."""
    if Path(CHROMIUM).exists():
        return
    if os.environ.get("CI"):
        pytest.fail(f"{CHROMIUM} is missing on CI")
    pytest.skip(f"{CHROMIUM} not installed")


def screenshot_or_skip(rrd_path, png_path, **screenshot_kw) -> np.ndarray:
    """Serve `rrd_path`, screenshot it to `png_path`, return the screenshot (BGR); skip without Chromium."""
    require_chromium()
    screenshot_recording(rrd_path, png_path, **screenshot_kw)
    shot = cv2.imread(str(png_path), cv2.IMREAD_COLOR)
    assert shot is not None, f"no screenshot written to {png_path}"
    return shot


def cpu_seconds(pids) -> float:
    """User and system CPU time of the processes `pids` so far (Linux /proc)."""
    ticks = 0
    for pid in pids:
        with contextlib.suppress(OSError):
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            ticks += int(fields[11]) + int(fields[12])  # utime, stime: fields 14 and 15 of stat
    return ticks / os.sysconf("SC_CLK_TCK")


def write_image_recording(path, image_bgr: np.ndarray, entity: str = "input/image") -> None:
    rec = rr.RecordingStream("tangle-viz-browser-test")
    rec.save(str(path))
    rec.log(entity, rr.Image(image_bgr, color_model="BGR"))
    rec.disconnect()  # the file is complete only now


@dataclass(frozen=True)
class Match:
    score: float  # normalised cross-correlation, 1 = identical
    x: int  # top-left corner of the image in the screenshot, px
    y: int
    scale: float  # displayed size / image size

    def region(self, image_shape) -> tuple[slice, slice]:
        h, w = image_shape[:2]
        return (slice(self.y, self.y + round(h * self.scale)), slice(self.x, self.x + round(w * self.scale)))


SCALES = np.geomspace(0.2, 3.0, 48)  # the displayed sizes searched for, relative to the image's


def find_image(shot: np.ndarray, image: np.ndarray, scales=SCALES) -> Match:
    """Where and how large `image` is shown in `shot`: a coarse multi-scale template search at
    quarter resolution, refined at full resolution around the best scale."""
    coarse = 0.25
    small = cv2.resize(shot, None, fx=coarse, fy=coarse, interpolation=cv2.INTER_AREA)
    best = (-1.0, 0, 0, 1.0)
    for s in scales:
        tmpl = cv2.resize(image, None, fx=s * coarse, fy=s * coarse, interpolation=cv2.INTER_AREA)
        if min(tmpl.shape[:2]) < 12 or tmpl.shape[0] > small.shape[0] or tmpl.shape[1] > small.shape[1]:
            continue
        _, score, _, (x, y) = cv2.minMaxLoc(cv2.matchTemplate(small, tmpl, cv2.TM_CCOEFF_NORMED))
        if score > best[0]:
            best = (score, x / coarse, y / coarse, s)
    if best[0] < 0:
        return Match(-1.0, 0, 0, 1.0)
    _, cx, cy, cs = best
    pad = 12
    for s in cs * np.linspace(0.96, 1.04, 17):
        interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
        tmpl = cv2.resize(image, None, fx=s, fy=s, interpolation=interp)
        x0, y0 = max(0, int(cx) - pad), max(0, int(cy) - pad)
        roi = shot[y0 : y0 + tmpl.shape[0] + 2 * pad, x0 : x0 + tmpl.shape[1] + 2 * pad]
        if roi.shape[0] < tmpl.shape[0] or roi.shape[1] < tmpl.shape[1]:
            continue
        _, score, _, (x, y) = cv2.minMaxLoc(cv2.matchTemplate(roi, tmpl, cv2.TM_CCOEFF_NORMED))
        if score > best[0]:
            best = (score, x0 + x, y0 + y, s)
    score, x, y, s = best
    return Match(float(score), int(round(x)), int(round(y)), float(s))


def tube_colour_mask(image: np.ndarray, reference_bgr, hue_tol: int = 8) -> np.ndarray:
    """Pixels of a shaded tube of colour `reference_bgr`: its hue, saturated, not too dark."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(np.int32)
    ref_hue = int(cv2.cvtColor(np.uint8([[reference_bgr]]), cv2.COLOR_BGR2HSV)[0, 0, 0])
    dh = np.abs(hsv[..., 0] - ref_hue)
    dh = np.minimum(dh, 180 - dh)  # hue is circular (0..179 in OpenCV)
    return (dh <= hue_tol) & (hsv[..., 1] >= 100) & (hsv[..., 2] >= 60)


def shown_tube_fraction(shot: np.ndarray, image: np.ndarray, match: Match, reference_bgr) -> float:
    """How many of the tube's pixels the shown image has, relative to the input (1 = all of them)."""
    expected = tube_colour_mask(image, reference_bgr).sum() * match.scale**2
    shown = tube_colour_mask(shot[match.region(image.shape)], reference_bgr).sum()
    return float(shown / expected)


def assert_shows_image(shot: np.ndarray, image: np.ndarray, tube_colours, min_score=0.8, scales=SCALES) -> Match:
    """The screenshot contains `image` (found by template search) and its tubes in their colours."""
    match = find_image(shot, image, scales)
    assert match.score >= min_score, f"input image not found in the screenshot: {match}"
    for colour in tube_colours:
        fraction = shown_tube_fraction(shot, image, match, colour)
        assert 0.6 <= fraction <= 1.6, f"tube colour {colour}: {fraction:.2f} of the expected pixels shown"
    return match


# --- tests -------------------------------------------------------------------------------------------

RED, BLUE = (45, 45, 205), (205, 110, 35)  # demo_scene's red and blue tubes, BGR


@pytest.mark.browser
def test_web_viewer_shows_the_input_of_a_detector_recording(tmp_path, demo_scene):
    """The product's own recording (every stage of the detector, its blueprint) opens in the
    web viewer with the input image on screen, not an empty viewer."""
    require_chromium()
    scene = demo_scene
    rrd = tmp_path / "demo.rrd"
    write_recording(rrd, scene.image, Params())
    red_in_input = int(tube_colour_mask(scene.image, RED).sum())
    assert red_in_input > 3000  # the checks below mean something only if the input has red tube

    # the main view shows the input large (crosshairs and labels drawn over it); the small
    # "filtered colour" view is a copy too, so only large scales count
    large = np.geomspace(0.5, 3.0, 40)

    def input_drawn_large(shot):  # stop polling as soon as the check below holds
        if tube_colour_mask(shot, RED).sum() < 0.25 * red_in_input:  # cheap: no red tube on screen yet
            return False
        try:
            assert_shows_image(shot, scene.image, [RED, BLUE], scales=large)
        except AssertionError:
            return False
        return True

    # a window of 1120x700, not the README screenshots' 1600x1000: software rendering takes the
    # longer the more pixels it fills (here some 20 % longer at 1600x1000); the main view shows
    # the input at 0.82x there, found with a score of 0.85
    t0 = time.monotonic()
    shot = screenshot_or_skip(
        rrd, tmp_path / "viewer.png", wait_s=400, size=(1120, 700), poll_s=0.25, ready=input_drawn_large
    )
    print(f"screenshot took {time.monotonic() - t0:.1f} s")

    match = assert_shows_image(shot, scene.image, [RED, BLUE], scales=large)
    assert 0.5 < match.scale < 3.0

    # the same check rejects a viewer that shows no image: blank the found region
    empty = shot.copy()
    empty[match.region(scene.image.shape)] = (17, 16, 13)
    with pytest.raises(AssertionError):
        assert_shows_image(empty, scene.image, [RED, BLUE], scales=large)


def test_served_viewer_answers_and_stops_completely(tmp_path):
    rrd = tmp_path / "image.rrd"
    write_image_recording(rrd, draw.demo_scene((160, 120)).image)
    with serve_recording(rrd) as viewer:
        assert viewer.url == (
            f"http://127.0.0.1:{viewer.web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{viewer.grpc_port}%2Fproxy"
        )
        with urllib.request.urlopen(f"http://127.0.0.1:{viewer.web_port}/", timeout=5) as response:
            assert b"Rerun" in response.read()
        members = _alive(_group_members(viewer.process.pid))
        assert len(members) >= 2  # the Python wrapper and the real rerun binary
        # serving, idle: next to no CPU (`rerun --web-viewer FILE` spun a thread at 100 %)
        before = cpu_seconds(members)
        time.sleep(2.0)
        assert cpu_seconds(members) - before < 0.5
    assert viewer.process.poll() is not None
    assert _alive(members) == []
    with pytest.raises(OSError):
        urllib.request.urlopen(f"http://127.0.0.1:{viewer.web_port}/", timeout=2)


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
