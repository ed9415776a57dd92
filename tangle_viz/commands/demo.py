"""`tangle-viz demo` (and `make demo`): the built-in example, end to end.

Draws three shaded tubes (tangle_viz.scenes.draw.demo_scene), runs the detector, prints the tangles
as JSON Lines next to the drawn ground truth, and writes recordings/demo.rrd.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2

from tangle_viz.commands.args import Parser, add_params_options
from tangle_viz.config import build_params
from tangle_viz.report import dumps, result_record
from tangle_viz.scenes.draw import demo_scene
from tangle_viz.viz.stream import write_recording


def main(argv) -> int:
    p = Parser(prog="tangle-viz demo", description="Run on the built-in example and write a recording.")
    p.add_argument("--out", default="recordings/demo.rrd", help="recording to write (default: %(default)s)")
    p.add_argument("--image", default="recordings/demo.png", help="where the drawn example is saved")
    add_params_options(p)
    args = p.parse_args(argv)
    params = build_params(args.config, args.set, args.color)
    scene = demo_scene()
    Path(args.image).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(args.image, scene.image)
    t0 = time.perf_counter()
    result = write_recording(args.out, scene.image, params, args.method)
    elapsed = (time.perf_counter() - t0) * 1000
    print(dumps(result_record(args.image, result, params, elapsed)))
    print(f"drawn ground truth: {len(scene.crossings)} crossings", file=sys.stderr)
    for c in scene.crossings:
        print(
            f"  ({c.x:.1f}, {c.y:.1f}) strand {c.over} over {c.under}, over angle {c.over_angle_deg:.1f} deg",
            file=sys.stderr,
        )
    print(f"detected: {len(result.tangles)} tangles; recording written: {args.out}", file=sys.stderr)
    print(f"open it with:  .venv/bin/tangle-viz view {args.out}   (web viewer on 127.0.0.1)", file=sys.stderr)
    return 0
