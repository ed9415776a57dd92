"""`tangle_viz.memory`: the command line keeps freed memory mapped, so that one image after
another does not fault the same pages in again (measured as page faults, not time)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

CHILD = r"""
import json, resource, sys
from tangle_viz.scenes import draw
from tangle_viz import memory
import detector
on = memory.keep_freed_memory() if sys.argv[1] == "1" else False
img = draw.demo_scene().image
for _ in range(3):
    detector.detect(img)
# the fewest of three rounds: the kernel may reclaim a busy machine's idle pages at any moment
# (its faults are not the detector's); the memory kept shows in a round it leaves alone
rounds = []
for _ in range(3):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        detector.detect(img)
    rounds.append((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5)
faults = min(rounds)
print(json.dumps({"on": on, "faults_per_image": faults}))
"""


def _child(keep: bool, env=None) -> dict:
    # a caller's process as it starts: not the settings the command line, run by other tests
    # in this one, left in its environment
    clean = {k: v for k, v in os.environ.items() if not k.startswith("TANGLE_VIZ_KEEP")}
    done = subprocess.run(
        [sys.executable, "-c", CHILD, "1" if keep else "0"],
        capture_output=True,
        text=True,
        env={**clean, **(env or {})},
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc's")
def test_kept_memory_stops_the_page_faults_of_each_image():
    kept, default = _child(True), _child(False)
    if not kept["on"]:
        pytest.skip("not glibc: mallopt unavailable")
    assert kept["faults_per_image"] < 100
    assert default["faults_per_image"] > 5 * max(kept["faults_per_image"], 1)


def test_it_can_be_switched_off():
    assert _child(True, {"TANGLE_VIZ_KEEP_FREED_MEMORY": "0"})["on"] is False


def test_the_command_line_turns_it_on(tmp_path):
    code = (
        "import sys\nfrom tangle_viz import cli, memory\nrc = cli.main(['params'])\n"
        "print('ON' if memory.in_effect() else 'OFF', file=sys.stderr)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0
    assert done.stderr.strip().splitlines()[-1] == ("ON" if sys.platform.startswith("linux") else "OFF")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
@pytest.mark.parametrize(
    "env, want",
    [
        ({}, "True True"),
        ({"TANGLE_VIZ_KEEP_FREED_MEMORY": "0"}, "True False"),
        ({"TANGLE_VIZ_KEEP_BUFFERS": "0"}, "True False"),
        ({"TANGLE_VIZ_NO_NATIVE": "1"}, "False True"),
    ],
)
def test_the_command_lines_workspace_follows_its_memory_setting(env, want):
    """The command line's workspace keeps the cues' arrays where freed memory is kept, unless
    switched off; TANGLE_VIZ_NO_NATIVE=1 runs the numpy code. The detector itself reads none of
    these: it is handed the workspace."""
    code = (
        "from tangle_viz import memory; memory.keep_freed_memory(); ws = memory.workspace(); "
        "print(ws.native, ws.keep_buffers)"
    )
    clean = {k: v for k, v in os.environ.items() if not k.startswith("TANGLE_VIZ_")}
    out = subprocess.run(
        [sys.executable, "-c", code], env={**clean, **env}, capture_output=True, text=True, check=True
    ).stdout.strip()
    if want.startswith("True") and "NO_NATIVE" not in str(env):
        from detector import workspace

        want = want.replace("True", str(workspace.COMPILED is not None), 1)
    assert out == want
