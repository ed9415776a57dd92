"""`tangle-viz bench`: time the detector per stage and per image (`tangle_viz.evaluation.bench`)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

# isort: off
from tangle_viz.evaluation import bench  # before the imports that load numpy: it holds BLAS to one thread
from tangle_viz.commands.args import Parser, int_at_least
from tangle_viz.errors import UsageError
from tangle_viz.imageio import write_json_atomic, write_text_atomic
# isort: on


def parser() -> Parser:
    p = Parser(prog="tangle-viz bench", description="Time the detector per stage and per image on one core.")
    p.add_argument(
        "--repeat",
        type=int_at_least(1),
        default=31,
        metavar="N",
        help="runs per measurement (default 31, interleaved across methods and sizes)",
    )
    p.add_argument(
        "--ref-repeat",
        type=int_at_least(1),
        default=3,
        metavar="N",
        help="runs of the straightforward implementation (default 3; it is slow)",
    )
    p.add_argument("--rec-repeat", type=int_at_least(1), default=3, metavar="N", help="recordings written (default 3)")
    p.add_argument(
        "--photos",
        type=int_at_least(1),
        default=3,
        metavar="N",
        help="synthetic photos per size for the typical time (default 3)",
    )
    p.add_argument(
        "--real",
        type=int_at_least(0),
        default=10,
        metavar="N",
        help="mBEST photographs and synthetic photo-background images, each set against the yardstick (10; 0: none)",
    )
    p.add_argument(
        "--mbest",
        metavar="DIR",
        default=str(bench.MBEST),
        help="the mBEST data set folder (S1, S2, S3; default ../shared/data/mbest beside the repo; skipped if absent)",
    )
    p.add_argument("--json", metavar="OUT", help="write the whole report as JSON")
    p.add_argument("--markdown", metavar="OUT", help="write the README table as markdown")
    g = p.add_argument_group("batch evaluation (slow)")
    g.add_argument("--batch", action="store_true", help="also time tangle-viz eval with 1 and --jobs workers")
    g.add_argument("--batch-dir", metavar="DIR", help="a tangle-viz synth folder to use (default: draw one)")
    g.add_argument(
        "--batch-images", type=int_at_least(1), default=100, metavar="N", help="images for the speed-up (100)"
    )
    g.add_argument(
        "--batch-large",
        type=int_at_least(1),
        default=1000,
        metavar="N",
        help="images for the memory check against --batch-images (1000)",
    )
    g.add_argument("--jobs", type=int_at_least(1), default=2, metavar="N", help="workers for the speed-up (2)")
    return p


def main(argv) -> int:
    args = parser().parse_args(argv)
    for path, what in ((args.json, "--json"), (args.markdown, "--markdown")):
        if path and Path(path).is_dir():
            raise UsageError(f"{what} {path}: is a directory")
    if args.batch_dir and not Path(args.batch_dir, "dataset.json").is_file():
        raise UsageError(f"--batch-dir {args.batch_dir}: not a tangle-viz synth folder (no dataset.json)")
    batch = None
    if args.batch:
        batch = {
            "dataset": args.batch_dir,
            "small": args.batch_images,
            "large": args.batch_large,
            "jobs": args.jobs,
            "seed": 0,
        }
    print(f"machine: {bench.machine()['cpu']}, {os.cpu_count()} cores", file=sys.stderr)
    report = bench.run(
        args.repeat,
        args.ref_repeat,
        args.rec_repeat,
        batch,
        log=lambda s: print(s, file=sys.stderr),
        photos=args.photos,
        real=args.real,
        mbest_dir=args.mbest,
    )
    table = bench.markdown(report)
    print(table)
    if args.json:
        write_json_atomic(args.json, report)
        print(f"report written: {args.json}", file=sys.stderr)
    if args.markdown:
        write_text_atomic(args.markdown, table)
        print(f"table written: {args.markdown}", file=sys.stderr)
    return 0
