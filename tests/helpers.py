"""What many test files share: the repository's paths and the drawn scenes, built once.

Imported by name (`from helpers import REPO, needs_mbest, x_crossing`): tests/ is on sys.path
through tests/conftest.py. The fixtures in tests/conftest.py hand out the same scenes.

The scenes are cached, one object for every test that asks with the same arguments, so their
arrays are made read-only: a test that wants to change an image copies it first.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from tangle_viz.scenes import draw

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"  # files the tests ship (hand labels)
MBEST = REPO.parent / "shared" / "data" / "mbest"  # the mBEST photographs, beside the repository when present
needs_mbest = pytest.mark.skipif(not MBEST.exists(), reason="../shared/data/mbest is not here")
RERUN = Path(sys.executable).parent / "rerun"  # the venv's `rerun` (rrd verify)


def start_paused(argv, ready: Path, after: int = 1, env: dict | None = None, **popen) -> subprocess.Popen:
    """`python -m tangle_viz.cli *argv`, returned once it waits after its `after`th image or trial
    (`tangle_viz.testhook`: it writes `ready`, then waits), so that a test signals it at a fixed
    point of the run, never racing its speed. stderr is a text pipe."""
    from tangle_viz import testhook

    proc = subprocess.Popen(
        [sys.executable, "-m", "tangle_viz.cli", *map(str, argv)],
        cwd=REPO,
        env={**repo_env(), testhook.ENV: f"{after}:{ready}", **(env or {})},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )
    deadline = time.monotonic() + 120
    while not ready.exists():
        assert proc.poll() is None, f"the run ended before it reached its pause: {proc.stderr.read()}"
        assert time.monotonic() < deadline, "the run never reached its pause"
        time.sleep(0.02)
    return proc


def repo_env() -> dict:
    """This process's environment, with the checkout first on the import path (for child processes)."""
    return dict(os.environ, PYTHONPATH=str(REPO))


def rrd_verify(*paths, timeout: float = 120) -> subprocess.CompletedProcess:
    """`rerun rrd verify` on the recordings: returncode 0 when each one is whole and readable."""
    return subprocess.run(
        [str(RERUN), "rrd", "verify", *map(str, paths)], capture_output=True, text=True, timeout=timeout
    )


# --- drawn scenes, built once ------------------------------------------------------------------


def frozen(scene: draw.Scene) -> draw.Scene:
    """`scene` with its arrays read-only: shared scenes cannot be changed by one test for the next."""
    scene.image.flags.writeable = False
    scene.owner.flags.writeable = False
    return scene


@functools.cache
def demo_scene(size=(640, 480)) -> draw.Scene:
    """`draw.demo_scene`: three tubes, three crossings."""
    return frozen(draw.demo_scene(size))


@functools.cache
def x_crossing(*args, **kwargs) -> draw.Scene:
    """`draw.x_crossing` (the same arguments; tuples, not lists): two straight tubes, one crossing."""
    return frozen(draw.x_crossing(*args, **kwargs))


@functools.cache
def curved_wire(*args, **kwargs) -> draw.Scene:
    """`draw.curved_wire`: one curved tube, no crossing."""
    return frozen(draw.curved_wire(*args, **kwargs))


@functools.cache
def straight_wire(size=(640, 480), **strand) -> draw.Scene:
    """One straight tube through the middle at 20 degrees, 420 px long; `strand`: width, color."""
    w, h = size
    return frozen(draw.render([draw.Strand(draw.line((w / 2, h / 2), 20.0, 420.0), **strand)], size))


def synth_image(n: int, seed: int, i: int, backgrounds: str = "classic"):
    """(BGR image, truth dict) of image `i` of `tangle-viz synth OUT --n n --seed seed
    --backgrounds backgrounds`, made in memory as `synth.write_dataset` makes it, before its PNG
    or JPEG."""
    import numpy as np

    from tangle_viz.scenes import synth

    size, crossing = synth.plan_images(n, seed)[i]
    image, _, truth = synth.make_image(np.random.default_rng([seed, i]), size, crossing, backgrounds=backgrounds)
    return image, truth


def write_labelled_set(folder: Path, scenes: list[draw.Scene]) -> None:
    """The scenes as a data set in the layout `tangle-viz synth` writes: imgNNNN.png with its
    truth in imgNNNN.json (strands and crossings numbered from 1)."""
    folder.mkdir(parents=True, exist_ok=True)
    for i, scene in enumerate(scenes):
        name = f"img{i:04d}.png"
        cv2.imwrite(str(folder / name), scene.image)
        h, w = scene.image.shape[:2]
        truth = {
            "image": name,
            "width": w,
            "height": h,
            "strands": [{"id": k + 1} for k in range(len(scene.strands))],
            "crossings": [
                {
                    "x": c.x,
                    "y": c.y,
                    "over": c.over + 1,
                    "under": c.under + 1,
                    "over_angle_deg": c.over_angle_deg,
                    "under_angle_deg": c.under_angle_deg,
                    "self": c.over == c.under,
                }
                for c in scene.crossings
            ],
        }
        (folder / f"img{i:04d}.json").write_text(json.dumps(truth))


def write_mask_set(folder: Path, scenes: dict[str, draw.Scene], whole: bool = False) -> None:
    """The scenes as one's own labelled photos: NAME.png with a mask per wire, NAME_mask_K.png
    (docs/evaluation.md). `whole`: each mask the whole wire (hidden parts too), so masks overlap;
    else what is visible, the lower wire's mask cut where the upper lies on it."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, scene in scenes.items():
        cv2.imwrite(str(folder / f"{name}.png"), scene.image)
        size = scene.image.shape[1::-1]
        for k, strand in enumerate(scene.strands):
            if whole:
                mask = draw.render([strand], size).owner >= 0
            else:
                mask = scene.owner == k
            cv2.imwrite(str(folder / f"{name}_mask_{k}.png"), mask.astype("uint8") * 255)


def write_crossings_set(folder: Path, scenes: dict[str, draw.Scene]) -> list[dict]:
    """The scenes as hand-labelled photos: NAME.png and one crossings.json (docs/evaluation.md)."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, scene in scenes.items():
        cv2.imwrite(str(folder / f"{name}.png"), scene.image)
        rows += [
            {"image": f"{name}.png", "x": round(c.x, 1), "y": round(c.y, 1), "over_angle_deg": round(c.over_angle_deg)}
            for c in scene.crossings
        ] or [{"image": f"{name}.png"}]
    (folder / "crossings.json").write_text(json.dumps(rows, indent=1))
    return rows
