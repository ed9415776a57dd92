"""`tangle-viz compare IMAGE --config a.toml --config b.toml`: run two settings on one image
(`tangle_viz.evaluation.compare`), record them side by side (`tangle_viz.viz.compare_view`) and
print a JSON object with both results."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import detector
from tangle_viz.commands.args import Parser, method_name
from tangle_viz.config import build_params
from tangle_viz.errors import InputError, UsageError
from tangle_viz.evaluation.compare import RUNS, match_tangles, run_pair, summary_json, summary_markdown
from tangle_viz.imageio import read_image, write_text_atomic
from tangle_viz.report import dumps


def parser() -> Parser:
    p = Parser(
        prog="tangle-viz compare", description="Run two parameter settings on one image and record them side by side."
    )
    p.add_argument("image", metavar="IMAGE")
    p.add_argument(
        "--config",
        action="append",
        default=[],
        metavar="FILE.toml",
        help="parameters of run a, then of run b (give it twice)",
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override one parameter in both runs"
    )
    p.add_argument("--color", action="append", default=[], metavar="C", help="wire colour, for both runs")
    p.add_argument("--mask", metavar="FILE", help="binary mask image (non-zero = wire), for both runs")
    p.add_argument(
        "--method",
        action="append",
        default=[],
        metavar="NAME",
        help="detection method for both runs, or give it twice: one for a, one for b",
    )
    p.add_argument(
        "--match-radius",
        type=float,
        default=None,
        metavar="PX",
        help="tangles closer than this are the same crossing (default: the larger merge_radius_px)",
    )
    p.add_argument("--save", metavar="FILE.rrd", help="recording to write (default: recordings/compare-<image>.rrd)")
    p.add_argument(
        "--connect", metavar="URL", help="also stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy"
    )
    p.add_argument("--json", default="-", metavar="PATH|-", help="where the JSON summary goes (default: stdout)")
    return p


def _methods(given: list[str]) -> tuple[str, str]:
    if len(given) > 2:
        raise UsageError("--method: give it at most twice (run a, run b)")
    names = given or [detector.DEFAULT_METHOD]
    names = names * 2 if len(names) == 1 else names
    return method_name(names[0]), method_name(names[1])


def main(argv) -> int:
    args = parser().parse_args(argv)
    if len(args.config) != 2:
        raise UsageError(f"give --config exactly twice (run a, run b), got {len(args.config)}")
    if args.match_radius is not None and not (0 <= args.match_radius < math.inf):
        raise UsageError(f"--match-radius must be a number of pixels >= 0, got {args.match_radius}")
    methods = _methods(args.method)
    params = tuple(build_params(c, args.set, args.color) for c in args.config)
    radius = args.match_radius if args.match_radius is not None else max(p.merge_radius_px for p in params)
    mask, limit = None, min(p.max_megapixels for p in params)
    if args.mask:
        try:
            mask = read_image(args.mask, limit)
        except InputError as e:
            raise UsageError(f"--mask {e}") from None
    image = read_image(args.image, limit)
    save = (
        Path(args.save)
        if args.save
        else (None if args.connect else Path("recordings") / f"compare-{Path(args.image).stem}.rrd")
    )
    if save is not None and save.suffix.lower() != ".rrd":
        raise UsageError(f"--save {save}: the file name must end in .rrd")

    from tangle_viz.viz.compare_view import CompareRecording  # rerun is imported only once the arguments are good

    with CompareRecording(save, args.connect, [Path(c).name for c in args.config]) as view:
        results, elapsed = run_pair(
            image,
            str(args.image),
            params,
            methods,
            mask,
            lambda run, p, method: view.trace(run, str(args.image), p, method),
        )
        matched, only_a, only_b = match_tangles(results[0].tangles, results[1].tangles, radius)
        for run, result, idx in zip(RUNS, results, (only_a, only_b)):
            view.log_only(run, result, idx)
        view.log_summary(summary_markdown(args.image, args.config, methods, params, results, matched, (only_a, only_b)))
    summary = summary_json(args.image, args.config, methods, params, results, elapsed, radius, matched, only_a, only_b)
    if args.json == "-":
        print(dumps(summary))
    else:
        write_text_atomic(args.json, dumps(summary) + "\n")
    if view.written:
        print(f"recording written: {view.written}", file=sys.stderr)
    print(
        f"a: {len(results[0].tangles)} tangles, b: {len(results[1].tangles)}; both {len(matched)}, "
        f"only a {len(only_a)}, only b {len(only_b)}",
        file=sys.stderr,
    )
    return 0
