"""`tangle-viz sweep DATASET --grid KEY=V1,V2,...`: evaluate a grid of parameter settings (or
Optuna's trials) on a data set and write sweep.csv, sweep.json, sweep.rrd and best.toml to
`--out DIR` (`tangle_viz.evaluation.sweep`; the recording: `tangle_viz.viz.sweep_view`)."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from tangle_viz.commands.args import Parser, method_name, whole_number_at_least
from tangle_viz.config import build_params
from tangle_viz.errors import UsageError
from tangle_viz.evaluation import metrics as M
from tangle_viz.evaluation import sweep as S
from tangle_viz.evaluation.cluster import check as check_cluster
from tangle_viz.evaluation.evaluate import Progress, load_samples
from tangle_viz.evaluation.workers import capped


def parser() -> Parser:
    aliases = "; ".join(f"{a} = {' + '.join(k)}" for a, k in S.ALIASES.items())
    p = Parser(
        prog="tangle-viz sweep",
        description="Evaluate a grid of parameter settings on a data set.",
        epilog=f"Grid key aliases: {aliases}. Any parameter name works too (see 'tangle-viz params').",
    )
    p.add_argument("dataset", metavar="DATASET", help="a 'tangle-viz synth' folder or an instance-label set")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="values to try: KEY=1,2,3 or KEY=LO:HI:STEP (or KEY=LO:HI with --optimize); repeat",
    )
    p.add_argument(
        "--optimize",
        type=whole_number_at_least(1),
        default=None,
        metavar="N",
        help="run N trials of Optuna's sampler instead of the full grid (extra: tangle-viz[optuna])",
    )
    p.add_argument(
        "--objective",
        choices=S.OBJECTIVES,
        default="f1",
        help="what 'best' means (default: %(default)s, detection F1 per crossing)",
    )
    p.add_argument("--seed", type=whole_number_at_least(0), default=0, help="Optuna sampler seed (default %(default)s)")
    p.add_argument(
        "--jobs",
        type=whole_number_at_least(1),
        default=None,
        metavar="N",
        help="trials at a time: worker processes, or tasks on the cluster (default 1 / all workers)",
    )
    p.add_argument("--cluster", metavar="ADDR", help="run trials on a dask.distributed scheduler, tcp://HOST:PORT")
    p.add_argument(
        "--out",
        default="recordings/sweep",
        metavar="DIR",
        help="folder for sweep.csv, sweep.json, sweep.rrd, best.toml (default: %(default)s)",
    )
    p.add_argument("--connect", metavar="URL", help="also stream the plots live to a running viewer")
    p.add_argument("--limit", type=whole_number_at_least(1), default=None, metavar="N", help="only the first N images")
    p.add_argument(
        "--match-radius",
        type=float,
        default=None,
        metavar="PX",
        help="matching radius in px at 640x480 (default: the evaluation's)",
    )
    p.add_argument("--method", default=None, help="detection method (default: the default method)")
    p.add_argument("--color", action="append", default=[], metavar="C", help="wire colour, for every trial")
    p.add_argument("--config", metavar="FILE.toml", help="parameters the grid starts from")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one parameter")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return p


def main(argv) -> int:
    args = parser().parse_args(argv)
    base = build_params(args.config, args.set, args.color)
    method = method_name(args.method)
    radius = M.DEFAULT_RADIUS if args.match_radius is None else args.match_radius
    if not (radius >= 0 and math.isfinite(radius)):
        raise UsageError(f"--match-radius must be 0 or more, got {args.match_radius}")
    axes = S.parse_grid(args.grid, base, optimize=args.optimize is not None)
    if args.cluster is not None:
        check_cluster(args.cluster)
    proposer = S.make_proposer(axes, args.optimize, args.seed)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    samples = load_samples(args.dataset, args.limit, base.max_megapixels)
    plan = S.Plan(str(args.dataset), samples, method, radius, axes, base, proposer, args.objective)

    # nothing is written before the data set loaded and the cluster answered
    jobs = args.jobs if args.cluster else capped(args.jobs, "sweep")
    runner = S.make_runner(args.cluster, jobs, samples)
    try:
        out.mkdir(parents=True, exist_ok=True)
        from tangle_viz.viz.sweep_view import SweepRecording  # rerun is imported only once the arguments are good

        recording = SweepRecording(out / "sweep.rrd", args.connect, axes, proposer.total, base, method)
    except BaseException:
        runner.close(cancel=True)
        raise
    bar = Progress(proposer.total, not args.no_progress, width=24, label="sweep", unit="trials", every_step=True)

    def on_row(row, rows):
        recording.log_trial(row)
        bar.update(len(rows), S.progress_note(rows, args.objective))

    t0 = time.perf_counter()
    with recording:  # kept when the trials ran (or Ctrl-C stopped them), dropped on an error
        try:
            try:
                rows, interrupted = plan.run(runner, on_row)
            finally:
                bar.close()
            best = S.best_row(rows, args.objective)
            recording.log_table(S.markdown_table(rows, axes, args.objective, best))
        except BaseException:
            runner.close(cancel=True)
            raise
    report = plan.report(rows, best, interrupted is None, time.perf_counter() - t0)
    S.write_tables(out, rows, axes, report)
    print(S.terminal_table(rows, axes, best))
    S.write_best(out, best)
    print("\n" + S.best_text(best, args.objective))
    print(
        f"written: {out / 'sweep.csv'}, {out / 'sweep.json'}, {recording.written or '(no file)'}"
        + (f", {out / 'best.toml'}" if best else ""),
        file=sys.stderr,
    )
    if interrupted is not None:
        print(
            f"tangle-viz sweep: stopped after {len(rows)} of {proposer.total} trials; the files hold those",
            file=sys.stderr,
        )
        raise interrupted
    return 1 if any(r["metrics"] is None for r in rows) else 0
