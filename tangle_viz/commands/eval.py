"""`tangle-viz eval DATASET`: measure the detector on a labelled data set
(`tangle_viz.evaluation.evaluate`): a table on the terminal, `--json` for the whole report,
`--record` for the metrics as a Rerun recording (`tangle_viz.viz.eval_view`), `--review DIR`
for a recording per failure case."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import detector
from tangle_viz.batch import check_output
from tangle_viz.commands.args import Parser, color_help, int_at_least, method_name, non_negative_float
from tangle_viz.config import build_params
from tangle_viz.errors import UsageError, one_line
from tangle_viz.evaluation import metrics as M
from tangle_viz.evaluation import workers
from tangle_viz.evaluation.evaluate import evaluate, format_table, load_samples
from tangle_viz.imageio import write_json_atomic


def parser() -> Parser:
    p = Parser(prog="tangle-viz eval", description="Measure the detector on a labelled data set.")
    p.add_argument(
        "dataset",
        metavar="DATASET",
        help="a 'tangle-viz synth' folder, an instance-label set such as ../shared/data/mbest/S1, a folder of "
        "images with a mask per wire (NAME_mask_0.png, ...) or with a crossings.json (docs/evaluation.md)",
    )
    p.add_argument(
        "--method",
        default=None,
        help=f"detection method: {', '.join(detector.METHODS)} (default: {detector.DEFAULT_METHOD})",
    )
    p.add_argument(
        "--jobs",
        type=int_at_least(1),
        default=None,
        metavar="N",
        help="processes, each with one OpenCV thread: N uses N cores (default 1); with --cluster, "
        "tasks at a time (default: all at once)",
    )
    p.add_argument(
        "--cluster",
        metavar="ADDR",
        help="run each image as a task on a dask.distributed scheduler, tcp://HOST:PORT "
        "(extra: tangle-viz[dask]); its workers need the data set and --review DIR at the same paths",
    )
    p.add_argument("--limit", type=int_at_least(1), default=None, metavar="N", help="only the first N images")
    p.add_argument(
        "--match-radius",
        type=non_negative_float,
        default=M.DEFAULT_RADIUS,
        metavar="PX",
        help="matching radius in px at 640x480, scaled by the image diagonal (default %(default)s)",
    )
    p.add_argument("--review", metavar="DIR", help="write a recording per failure case and an index to DIR")
    p.add_argument("--json", metavar="OUT", help="write the whole report (totals and per-image rows) as JSON")
    p.add_argument("--record", metavar="OUT.rrd", help="write the metrics as a Rerun recording")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument(
        "--color",
        action="append",
        default=[],
        metavar="C",
        help=color_help(),
    )
    p.add_argument(
        "--colors-from-truth",
        action="store_true",
        help="select each image's wires by the colours its ground truth gives (synthetic sets): "
        "the paper's setting, where the wires of interest are known by colour",
    )
    p.add_argument(
        "--mask-from-truth",
        action="store_true",
        help="give each image its own wire labels as the mask (label images, mask sets; not a "
        "crossings.json): what the method does where the wire mask is right",
    )
    p.add_argument("--config", metavar="FILE.toml", help="parameters file (see 'tangle-viz params')")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one parameter")
    return p


def _check_output(path, what):
    if path is not None and path != "-":
        check_output(path, what)


def _connected(address):
    if address is None:
        return contextlib.nullcontext()
    from tangle_viz.evaluation.cluster import Cluster

    cluster = Cluster(address)
    if not cluster.threads():
        print(f"tangle-viz eval: {address} has no workers yet; the images wait for one", file=sys.stderr)
    return cluster


def main(argv) -> int:
    args = parser().parse_args(argv)
    params = build_params(args.config, args.set, args.color)
    method = method_name(args.method)
    _check_output(args.json, "--json")
    _check_output(args.record, "--record")
    if args.review and Path(args.review).exists() and not Path(args.review).is_dir():
        raise UsageError(f"--review {args.review}: exists and is not a directory")
    if args.cluster is not None:
        from tangle_viz.evaluation.cluster import check

        check(args.cluster)  # a bad address or a missing extra, before the data set loads
    jobs = args.jobs if args.cluster else workers.capped(args.jobs, "eval")
    samples = load_samples(args.dataset, args.limit, params.max_megapixels)
    with _connected(args.cluster) as cluster:
        report = evaluate(
            samples,
            params,
            method,
            jobs=jobs,
            progress=not args.no_progress,
            review_dir=args.review,
            radius=args.match_radius,
            colors_from_truth=args.colors_from_truth,
            cluster=cluster,
            mask_from_truth=args.mask_from_truth,
        )
    report["dataset"] = str(args.dataset)
    print(format_table(report, str(args.dataset)))
    for row in report["rows"]:
        if "error" in row:
            print(f"tangle-viz eval: error: {one_line(row['error'])}", file=sys.stderr)
    if args.json:
        write_json_atomic(args.json, report)
        print(f"report written: {args.json}", file=sys.stderr)
    if args.record:
        from tangle_viz.viz.eval_view import write_metrics_recording  # rerun is imported only when wanted

        write_metrics_recording(args.record, report, str(args.dataset))
        print(f"recording written: {args.record}", file=sys.stderr)
    return 1 if report["totals"]["failed_images"] else 0
