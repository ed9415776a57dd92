"""`tangle-viz sweep DATASET --grid sigma=1,2,3 --grid window=48,64,96`: tune on a data set.

Every combination of the grid values (or, with `--optimize N`, N trials proposed by Optuna's
sampler) is evaluated on the data set with `tangle_viz.evaluation.evaluate` (the metrics of
`tangle_viz.evaluation.metrics`). Written to `--out DIR`, each file atomically:

- `sweep.csv`: one row per trial: the swept knobs, then the metrics.
- `sweep.json`: the same with the full parameters of every trial, the grid and the best trial.
- `sweep.rrd`: one point per trial on the `trial` timeline: F1, precision, recall, over/under
  accuracy and time per image as plots, the swept values, a log line per trial and the table.
- `best.toml`: the best setting as a parameters file (`tangle-viz detect --config best.toml`).

Grid values: `KEY=V1,V2,...`, or `KEY=LO:HI:STEP` (inclusive), or, with `--optimize` only,
`KEY=LO:HI` (any value in the range). KEY is a parameter name or one of the aliases below.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import io
import itertools
import math
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from detector import Params

from tangle_viz.commands.args import Parser, method_name
from tangle_viz.evaluation.cluster import Cluster, check as check_cluster
from tangle_viz.config import build_params, parse_value, to_toml
from tangle_viz.errors import InputError, UsageError
from tangle_viz.imageio import write_json_atomic, write_text_atomic
from tangle_viz.memory import keep_freed_memory
from tangle_viz.evaluation.evaluate import Progress

# short names for the knobs tuned most; "window" sets the square window's width and height
ALIASES = {
    "sigma": ("blur_sigma",),
    "ksize": ("blur_ksize",),
    "window": ("window_width", "window_height"),
    "stride": ("window_stride",),
    "passes": ("min_passes",),
    "degree": ("max_degree",),
}

# metric name -> (path in evaluate()'s totals, label in the table)
METRICS = {
    "f1": (("per_crossing", "f1"), "F1"),
    "precision": (("per_crossing", "precision"), "precision"),
    "recall": (("per_crossing", "recall"), "recall"),
    "f1_with_top": (("per_crossing_with_top", "f1"), "F1+top"),
    "over_under_accuracy": (("over_under", "accuracy"), "over/under"),
    "accuracy_per_window": (("per_window", "accuracy"), "acc/window"),
    "accuracy_per_crossing": (("per_crossing", "accuracy"), "acc/crossing"),
    "position_error_px": (("position_error_px", "median"), "pos.err px"),
    "time_ms_per_image": (("time_ms_per_image", "mean"), "ms/image"),
    "tp": (("per_crossing", "tp"), "TP"),
    "fp": (("per_crossing", "fp"), "FP"),
    "fn": (("per_crossing", "fn"), "FN"),
    "failed_images": (("failed_images",), "failed"),
}
OBJECTIVES = ("f1", "f1_with_top", "over_under_accuracy", "accuracy_per_window", "accuracy_per_crossing")
MAX_TRIALS = 10000


# --- the grid ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Axis:
    """One swept key: its name as given, the knobs it sets, and its values or range."""

    key: str
    knobs: tuple[str, ...]
    values: tuple | None = None  # explicit values (a grid)
    low: float | None = None  # a continuous range (only with --optimize)
    high: float | None = None
    integer: bool = False

    def updates(self, value) -> dict:
        return {k: value for k in self.knobs}


def _knobs_of(key: str) -> tuple[str, ...]:
    names = {f.name for f in Params.knobs()}
    if key in ALIASES:
        return ALIASES[key]
    if key in names:
        return (key,)
    try:
        Params().with_updates(**{key: None})  # let Params phrase the "unknown parameter" message
    except ValueError as e:
        aliases = ", ".join(f"{a} ({'+'.join(k)})" for a, k in ALIASES.items())
        raise UsageError(f"--grid {key}: {e}; aliases: {aliases}") from None
    raise AssertionError("unreachable")


def _number(text: str, item: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"--grid {item}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise UsageError(f"--grid {item}: {text!r} is not a finite number")
    return v


def parse_axis(item: str, base: Params, optimize: bool) -> Axis:
    """`sigma=1,2,3`, `sigma=1:3:0.5` or (optimize) `sigma=0.5:4` -> Axis, every value validated."""
    key, eq, spec = item.partition("=")
    key, spec = key.strip(), spec.strip()
    if not eq or not key or not spec:
        raise UsageError(f"--grid {item!r}: expected KEY=V1,V2,... or KEY=LO:HI:STEP")
    knobs = _knobs_of(key)
    fields = {f.name: f for f in Params.knobs()}
    integer = all(isinstance(fields[k].default, int) for k in knobs)
    numeric = all(isinstance(fields[k].default, (int, float)) for k in knobs)

    def check(value):
        try:
            return getattr(base.with_updates(**{k: value for k in knobs}), knobs[0])
        except ValueError as e:
            raise UsageError(f"--grid {item}: {e}") from None

    if ":" in spec and numeric:
        parts = [_number(p, item) for p in spec.split(":")]
        if len(parts) not in (2, 3) or parts[1] < parts[0]:
            raise UsageError(f"--grid {item}: a range is LO:HI:STEP (or LO:HI with --optimize), LO <= HI")
        lo, hi = parts[0], parts[1]
        if integer and not (lo.is_integer() and hi.is_integer()):
            raise UsageError(f"--grid {item}: {'+'.join(knobs)} takes integers")
        check(int(lo) if integer else lo)
        check(int(hi) if integer else hi)
        if len(parts) == 2:
            if not optimize:
                raise UsageError(f"--grid {item}: a grid needs a step (LO:HI:STEP); LO:HI is for --optimize")
            return Axis(key, knobs, low=lo, high=hi, integer=integer)
        step = parts[2]
        if step <= 0:
            raise UsageError(f"--grid {item}: the step must be > 0")
        n = int(math.floor((hi - lo) / step + 1e-9)) + 1
        if n > MAX_TRIALS:
            raise UsageError(f"--grid {item}: {n} values, more than {MAX_TRIALS}")
        raw = [round(lo + i * step, 10) for i in range(n)]
        values = [int(v) if integer else v for v in raw]
        if integer and any(not float(v).is_integer() for v in raw):
            raise UsageError(f"--grid {item}: {'+'.join(knobs)} takes integers; use an integer step")
    else:
        values = [parse_value(v.strip()) for v in spec.split(",") if v.strip()]
        if not values:
            raise UsageError(f"--grid {item!r}: no values")
    checked = []
    for v in values:
        c = check(v)
        checked.append(",".join(c) if isinstance(c, tuple) else c)
    if len(set(map(repr, checked))) != len(checked):
        raise UsageError(f"--grid {item}: a value is given twice")
    return Axis(key, knobs, values=tuple(checked), integer=integer)


def parse_grid(items, base: Params, optimize: bool) -> list[Axis]:
    if not items:
        raise UsageError("give at least one --grid KEY=V1,V2,... (see 'tangle-viz sweep --help')")
    axes = [parse_axis(i, base, optimize) for i in items]
    seen = {}
    for a in axes:
        for k in a.knobs:
            if k in seen:
                raise UsageError(f"--grid {a.key}: sets {k}, which --grid {seen[k]} sets already")
            seen[k] = a.key
    return axes


def grid_settings(axes: list[Axis]) -> list[dict]:
    """Every combination, the first --grid varying slowest: [{key: value}, ...]."""
    return [dict(zip((a.key for a in axes), combo)) for combo in itertools.product(*(a.values for a in axes))]


def apply_setting(base: Params, axes: list[Axis], setting: dict) -> Params:
    updates = {}
    for a in axes:
        updates.update(a.updates(setting[a.key]))
    return base.with_updates(**updates)


def setting_text(setting: dict) -> str:
    return " ".join(f"{k}={_fmt(v)}" for k, v in setting.items())


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


# --- one trial (may run in a worker process or on a dask worker) ----------------------------------

def metrics_of(totals: dict) -> dict:
    """The sweep's metrics from evaluate()'s totals."""
    out = {}
    for name, (path, _) in METRICS.items():
        v = totals
        for part in path:
            v = v.get(part) if isinstance(v, dict) else None
        out[name] = v
    out["images"] = totals.get("images")
    out["wall_s"] = totals.get("wall_s")
    return out


def run_trial(samples, params: Params, method: str, radius: float) -> dict:
    """Evaluate one setting on every sample; the metrics of the sweep table."""
    from tangle_viz.evaluation.evaluate import evaluate

    report = evaluate(samples, params, method=method, jobs=1, progress=False, radius=radius)
    return metrics_of(report["totals"])


# --- where trials run ------------------------------------------------------------------------------

class InlineRunner:
    """Runs each trial right away in this process (--jobs 1): no start-up cost."""

    capacity = 1

    def submit(self, fn, *args):
        fut = cf.Future()
        try:
            fut.set_result(fn(*args))
        except Exception as e:  # reported per trial, like a worker's error
            fut.set_exception(e)
        return fut

    def wait_first(self, futures):
        return set(futures)

    def close(self, cancel=False):
        pass


class ProcessRunner:
    """N trials at a time in fresh worker processes on this machine (--jobs N). A
    multiprocessing Pool rather than concurrent.futures: on Ctrl-C or kill its workers can be
    terminated at once instead of finishing their trials first."""

    def __init__(self, jobs: int):
        self.capacity = jobs
        # "spawn": a forked child would inherit rerun's threads and their locks half-held
        self.pool = mp.get_context("spawn").Pool(jobs, initializer=keep_freed_memory)

    def submit(self, fn, *args):
        fut = cf.Future()
        self.pool.apply_async(fn, args, callback=fut.set_result, error_callback=fut.set_exception)
        return fut

    def wait_first(self, futures):
        return cf.wait(futures, return_when=cf.FIRST_COMPLETED).done

    def close(self, cancel=False):
        if cancel:
            self.pool.terminate()
        else:
            self.pool.close()
        self.pool.join()


class DaskRunner:
    """Trials on a dask.distributed cluster (--cluster tcp://HOST:PORT; see tangle_viz.evaluation.cluster),
    as many at a time as it has worker threads, or --jobs."""

    def __init__(self, address: str, jobs: int | None, samples):
        self.cluster = Cluster(address)
        self.capacity = jobs or max(1, self.cluster.threads())
        try:
            self.samples = self.cluster.scatter(samples)  # sent once, not with every trial
        except BaseException:
            self.cluster.close()
            raise

    def submit(self, fn, samples, *args):
        return self.cluster.submit(fn, self.samples, *args)

    def wait_first(self, futures):
        return self.cluster.wait_first(futures)

    def close(self, cancel=False):
        self.cluster.close()


# --- what to try next -------------------------------------------------------------------------------

class GridProposer:
    def __init__(self, settings: list[dict]):
        self.settings = list(settings)
        self.next_index = 0

    @property
    def total(self) -> int:
        return len(self.settings)

    def ask(self):
        """(trial number, setting), or None when every setting was handed out."""
        if self.next_index >= len(self.settings):
            return None
        i = self.next_index
        self.next_index += 1
        return i, self.settings[i]

    def tell(self, number: int, value: float | None) -> None:
        pass


class OptunaProposer:
    """N trials of Optuna's default (TPE) sampler over the grid's values or ranges, maximising
    the objective. Trials are asked for one at a time, so each learns from those finished."""

    def __init__(self, axes: list[Axis], n_trials: int, seed: int):
        try:
            import optuna
        except ImportError:
            raise UsageError("--optimize needs Optuna: pip install 'tangle-viz[optuna]'") from None
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.axes, self.total = axes, n_trials
        self.study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=seed))
        self.trials = {}

    def ask(self):
        if len(self.trials) >= self.total:
            return None
        trial = self.study.ask()
        setting = {}
        for a in self.axes:
            if a.values is not None:
                setting[a.key] = trial.suggest_categorical(a.key, list(a.values))
            elif a.integer:
                setting[a.key] = trial.suggest_int(a.key, int(a.low), int(a.high))
            else:
                setting[a.key] = trial.suggest_float(a.key, a.low, a.high)
        self.trials[trial.number] = trial
        return trial.number, setting

    def tell(self, number: int, value: float | None) -> None:
        import optuna

        trial = self.trials[number]
        if value is None:
            self.study.tell(trial, state=optuna.trial.TrialState.FAIL)
        else:
            self.study.tell(trial, value)


# --- progress ----------------------------------------------------------------------------------------

# --- the recording -----------------------------------------------------------------------------------

PLOTS = {  # entity under sweep/ -> (metric, series name, colour)
    "detection/f1": ("f1", "F1", (0, 200, 120)),
    "detection/precision": ("precision", "precision", (70, 140, 255)),
    "detection/recall": ("recall", "recall", (255, 170, 40)),
    "detection/f1_with_top": ("f1_with_top", "F1 with strand on top", (200, 80, 220)),
    "over_under/accuracy": ("over_under_accuracy", "over/under accuracy", (255, 90, 90)),
    "over_under/accuracy_per_window": ("accuracy_per_window", "eq. 6 accuracy per window", (150, 150, 150)),
    "time/ms_per_image": ("time_ms_per_image", "time per image (ms)", (60, 200, 230)),
}


def sweep_blueprint(axes: list[Axis], n_trials: int):
    """Top: the metrics per trial (rates on a fixed 0..1 axis, so plots compare at a glance).
    Bottom: the value of each swept key per trial, the table of trials best first, the log.
    Every plot spans all planned trials with a trial's margin, so none sits on the edge."""
    import rerun as rr
    import rerun.blueprint as rrb

    from tangle_viz.viz.blueprint import side_panels

    trials = rrb.TimeAxis(view_range=rr.TimeRange(start=rr.TimeRangeBoundary.absolute(seq=-1),
                                                  end=rr.TimeRangeBoundary.absolute(seq=n_trials)))

    unit = rrb.ScalarAxis(range=(0.0, 1.04), zoom_lock=False)  # a little headroom: 100 % stays visible
    # legends where the points rarely are: detection rates of the paper's method sit low, the
    # over/under and per-window accuracies high
    low_legend, high_legend = rrb.PlotLegend(rrb.Corner2D.LeftBottom), rrb.PlotLegend(rrb.Corner2D.LeftTop)
    settings = [rrb.TimeSeriesView(name=f"{a.key} per trial", origin=f"/sweep/setting/{a.key}", axis_x=trials,
                                   plot_legend=rrb.PlotLegend(visible=False)) for a in axes]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.TimeSeriesView(name="detection: F1, precision, recall", origin="/sweep/detection",
                                   axis_x=trials, axis_y=unit, plot_legend=high_legend),
                rrb.TimeSeriesView(name="strand on top: over/under accuracy", origin="/sweep/over_under",
                                   axis_x=trials, axis_y=unit, plot_legend=low_legend),
                rrb.TimeSeriesView(name="time per image (ms)", origin="/sweep/time", axis_x=trials,
                                   plot_legend=rrb.PlotLegend(visible=False)),
            ),
            rrb.Horizontal(
                rrb.Vertical(*settings, name="swept values"),
                rrb.Tabs(rrb.TextDocumentView(name="trials, best first", origin="/sweep/table"),
                         rrb.TextDocumentView(name="parameters", origin="/sweep/params")),
                rrb.TextLogView(name="trials", origin="/sweep/log"),
                column_shares=[1, 2, 1],
            ),
            row_shares=[3, 2],
        ),
        *side_panels("trial"),
    )


class SweepRecording:
    """One point per trial on the `trial` timeline; the table of trials at the end."""

    def __init__(self, path: Path | None, connect: str | None, axes: list[Axis], n_trials: int, base: Params,
                 method: str):
        import rerun as rr

        from tangle_viz.viz.stream import Stream

        self.rr = rr
        self.stream = Stream(path, connect, blueprint=sweep_blueprint(axes, n_trials), styling=False)
        rec = self.stream.rec
        for entity, (_, name, color) in PLOTS.items():
            rec.log(f"sweep/{entity}", rr.SeriesLines(names=[name], colors=[color], widths=[1.5]), static=True)
            rec.log(f"sweep/{entity}", rr.SeriesPoints(names=[name], colors=[color], markers="circle",
                                                       marker_sizes=[4.0]), static=True)
        for a in axes:
            rec.log(f"sweep/setting/{a.key}", rr.SeriesPoints(names=[a.key], markers="diamond",
                                                             marker_sizes=[4.0]), static=True)
        rec.log("sweep/params", rr.TextDocument(params_markdown(axes, base, method),
                                                media_type=rr.MediaType.MARKDOWN), static=True)

    def log_trial(self, row: dict) -> None:
        rr, rec = self.rr, self.stream.rec
        rec.set_time("trial", sequence=row["trial"])
        m = row["metrics"]
        if m is None:
            rec.log("sweep/log", rr.TextLog(f"trial {row['trial']}: {row['setting_text']}: {row['error']}",
                                            level="ERROR"))
            return
        for entity, (metric, _, _) in PLOTS.items():
            if m.get(metric) is not None:
                rec.log(f"sweep/{entity}", rr.Scalars(float(m[metric])))
        for key, value in row["setting"].items():
            if isinstance(value, (int, float)):
                rec.log(f"sweep/setting/{key}", rr.Scalars(float(value)))
        rec.log("sweep/log", rr.TextLog(f"trial {row['trial']}: {row['setting_text']}: {summary_text(m)}",
                                        level="INFO"))

    def log_table(self, markdown: str) -> None:
        self.stream.rec.log("sweep/table", self.rr.TextDocument(markdown, media_type=self.rr.MediaType.MARKDOWN),
                            static=True)

    def close(self, keep=True):
        return self.stream.close(keep=keep)


# --- tables ------------------------------------------------------------------------------------------

def params_markdown(axes: list[Axis], base: Params, method: str) -> str:
    """What every trial shares (the parameters the grid starts from) and what it varies."""
    swept = {k for a in axes for k in a.knobs}
    lines = [f"method: `{method}`", "", "| swept | knobs | values |", "|---|---|---|"]
    for a in axes:
        values = ", ".join(_fmt(v) for v in a.values) if a.values else f"{_fmt(a.low)} .. {_fmt(a.high)}"
        lines.append(f"| `{a.key}` | {', '.join(f'`{k}`' for k in a.knobs)} | {values} |")
    lines += ["", "| parameter | value in every trial |", "|---|---|"]
    lines += [f"| `{k}` | `{v}` |" for k, v in base.to_dict().items() if k not in swept]
    return "\n".join(lines) + "\n"


def summary_text(m: dict) -> str:
    return (f"F1 {_pct(m['f1'])}, P {_pct(m['precision'])}, R {_pct(m['recall'])}, "
            f"over/under {_pct(m['over_under_accuracy'])}, {_ms(m['time_ms_per_image'])}/image")


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"


def _ms(v) -> str:
    return "-" if v is None else f"{v:.0f} ms"


def rank_key(row: dict, objective: str):
    """Best first: the objective, then over/under accuracy, then less time per image."""
    m = row["metrics"] or {}
    def num(v, missing=-math.inf):
        return missing if v is None else float(v)
    return (-num(m.get(objective)), -num(m.get("over_under_accuracy")), num(m.get("time_ms_per_image"), math.inf),
            row["trial"])


def best_row(rows: list[dict], objective: str) -> dict | None:
    scored = [r for r in rows if r["metrics"] and r["metrics"].get(objective) is not None]
    return min(scored, key=lambda r: rank_key(r, objective)) if scored else None


TABLE_METRICS = ("f1", "precision", "recall", "f1_with_top", "over_under_accuracy", "accuracy_per_window",
                 "time_ms_per_image")


def terminal_table(rows: list[dict], axes: list[Axis], best: dict | None) -> str:
    head = ["trial"] + [a.key for a in axes] + [METRICS[m][1] for m in TABLE_METRICS]
    body = []
    for r in rows:
        m = r["metrics"] or {}
        cells = [f"{r['trial']}{' *' if best is r else ''}"] + [_fmt(r["setting"][a.key]) for a in axes]
        cells += [(_ms(m.get(k)) if k == "time_ms_per_image" else _pct(m.get(k))) if r["metrics"] else "error"
                  for k in TABLE_METRICS]
        body.append(cells)
    widths = [max(len(row[i]) for row in [head] + body) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in [head] + body]
    return "\n".join(lines)


def markdown_table(rows: list[dict], axes: list[Axis], objective: str, best: dict | None) -> str:
    ranked = sorted(rows, key=lambda r: rank_key(r, objective))
    head = ["trial"] + [a.key for a in axes] + [METRICS[m][1] for m in TABLE_METRICS]
    lines = []
    if best:
        lines += [f"**best (by {objective})**: trial {best['trial']}: `{best['setting_text']}`", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in ranked:
        m = r["metrics"] or {}
        cells = [str(r["trial"])] + [_fmt(r["setting"][a.key]) for a in axes]
        cells += [(_ms(m.get(k)) if k == "time_ms_per_image" else _pct(m.get(k))) for k in TABLE_METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def csv_text(rows: list[dict], axes: list[Axis]) -> str:
    knobs = [k for a in axes for k in a.knobs]
    metric_names = list(METRICS) + ["images", "wall_s"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["trial"] + knobs + metric_names + ["error"])
    for r in rows:
        m = r["metrics"] or {}
        w.writerow([r["trial"]] + [_csv(r["params"][k]) for k in knobs]
                   + [_csv(m.get(k)) for k in metric_names] + [r.get("error", "")])
    return buf.getvalue()


def _csv(v):
    if v is None:
        return ""
    if isinstance(v, list):
        return ",".join(v)
    return v


# --- the command ---------------------------------------------------------------------------------------

def parser() -> Parser:
    aliases = "; ".join(f"{a} = {' + '.join(k)}" for a, k in ALIASES.items())
    p = Parser(prog="tangle-viz sweep", description="Evaluate a grid of parameter settings on a data set.",
               epilog=f"Grid key aliases: {aliases}. Any parameter name works too (see 'tangle-viz params').")
    p.add_argument("dataset", metavar="DATASET", help="a 'tangle-viz synth' folder or an instance-label set")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="values to try: KEY=1,2,3 or KEY=LO:HI:STEP (or KEY=LO:HI with --optimize); repeat")
    p.add_argument("--optimize", type=_at_least(1), default=None, metavar="N",
                   help="run N trials of Optuna's sampler instead of the full grid (extra: tangle-viz[optuna])")
    p.add_argument("--objective", choices=OBJECTIVES, default="f1",
                   help="what 'best' means (default: %(default)s, detection F1 per crossing)")
    p.add_argument("--seed", type=_at_least(0), default=0, help="Optuna sampler seed (default %(default)s)")
    p.add_argument("--jobs", type=_at_least(1), default=None, metavar="N",
                   help="trials at a time: worker processes, or tasks on the cluster (default 1 / all workers)")
    p.add_argument("--cluster", metavar="ADDR", help="run trials on a dask.distributed scheduler, tcp://HOST:PORT")
    p.add_argument("--out", default="recordings/sweep", metavar="DIR",
                   help="folder for sweep.csv, sweep.json, sweep.rrd, best.toml (default: %(default)s)")
    p.add_argument("--connect", metavar="URL", help="also stream the plots live to a running viewer")
    p.add_argument("--limit", type=_at_least(1), default=None, metavar="N", help="only the first N images")
    p.add_argument("--match-radius", type=float, default=None, metavar="PX",
                   help="matching radius in px at 640x480 (default: the evaluation's)")
    p.add_argument("--method", default=None, help="detection method (default: the default method)")
    p.add_argument("--color", action="append", default=[], metavar="C", help="wire colour, for every trial")
    p.add_argument("--config", metavar="FILE.toml", help="parameters the grid starts from")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one parameter")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return p


def _at_least(lo: int):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise UsageError(f"not an integer: {text!r}") from None
        if v < lo:
            raise UsageError(f"must be at least {lo}: {v}")
        return v
    return parse


def _load_samples(dataset: str, limit):
    from tangle_viz.evaluation.datasets import load_dataset

    try:
        samples = list(load_dataset(dataset, limit=limit))  # the limit applies per label set there
    except ValueError as e:
        raise InputError(str(e)) from None
    except (OSError, KeyError, TypeError) as e:
        raise InputError(f"{dataset}: cannot load data set ({' '.join(str(e).split())})") from None
    samples = samples[:limit] if limit else samples
    if not samples:
        raise InputError(f"{dataset}: no images")
    return samples


def run_trials(proposer, runner, make_params, samples, method: str, radius: float, objective: str, on_row):
    """Keep the runner busy with the proposer's trials until they are all done (or Ctrl-C).

    `on_row(row, rows)` sees each finished trial. Returns (rows in trial order, the
    KeyboardInterrupt that stopped it or None): the trials finished so far are never lost."""
    rows, pending = [], {}
    try:
        while True:
            while len(pending) < runner.capacity:
                asked = proposer.ask()
                if asked is None:
                    break
                number, setting = asked
                params = make_params(setting)
                pending[runner.submit(run_trial, samples, params, method, radius)] = (number, setting, params)
            if not pending:
                break
            for fut in runner.wait_first(list(pending)):
                number, setting, params = pending.pop(fut)
                row = {"trial": number, "setting": setting, "setting_text": setting_text(setting),
                       "params": params.to_dict()}
                try:
                    row["metrics"] = fut.result()
                except Exception as e:  # one trial failing must not lose the others
                    row["metrics"], row["error"] = None, f"{type(e).__name__}: {' '.join(str(e).split())}"
                proposer.tell(number, (row["metrics"] or {}).get(objective))
                rows.append(row)
                on_row(row, rows)
    except KeyboardInterrupt as e:  # Ctrl-C or kill
        runner.close(cancel=True)
        return sorted(rows, key=lambda r: r["trial"]), e
    runner.close()
    return sorted(rows, key=lambda r: r["trial"]), None


def _make_runner(args, samples):
    if args.cluster is not None:
        return DaskRunner(args.cluster, args.jobs, samples)
    if (args.jobs or 1) > 1:
        return ProcessRunner(args.jobs)
    return InlineRunner()


def _report(args, samples, method, radius, axes, base, proposer, rows, best, complete, wall_s) -> dict:
    """The sweep.json document."""
    return {
        "dataset": str(args.dataset), "images": len(samples), "method": method,
        "mode": "optuna" if args.optimize is not None else "grid", "objective": args.objective,
        "complete": complete, "trials_planned": proposer.total, "wall_s": round(wall_s, 2),
        "match_radius_at_640x480": radius, "aliases": {k: list(v) for k, v in ALIASES.items()},
        "grid": [{"key": a.key, "knobs": list(a.knobs), "values": list(a.values) if a.values else None,
                  "low": a.low, "high": a.high} for a in axes],
        "base_params": base.to_dict(),
        "best": None if best is None else {"trial": best["trial"], "setting": best["setting"],
                                           "metrics": best["metrics"], "params": best["params"]},
        "trials": rows,
    }


def sweep_main(argv) -> int:
    from tangle_viz.evaluation import metrics as M

    args = parser().parse_args(argv)
    base = build_params(args.config, args.set, args.color)
    method = method_name(args.method)
    radius = M.DEFAULT_RADIUS if args.match_radius is None else args.match_radius
    if not (radius >= 0 and math.isfinite(radius)):
        raise UsageError(f"--match-radius must be 0 or more, got {args.match_radius}")
    axes = parse_grid(args.grid, base, optimize=args.optimize is not None)
    if args.cluster is not None:
        check_cluster(args.cluster)
    if args.optimize is not None:
        proposer = OptunaProposer(axes, args.optimize, args.seed)
    else:
        settings = grid_settings(axes)
        if len(settings) > MAX_TRIALS:
            raise UsageError(f"the grid has {len(settings)} combinations, more than {MAX_TRIALS}: use --optimize N")
        proposer = GridProposer(settings)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    samples = _load_samples(args.dataset, args.limit)

    # nothing is written before the data set loaded and the cluster answered
    runner = _make_runner(args, samples)
    try:
        out.mkdir(parents=True, exist_ok=True)
        recording = SweepRecording(out / "sweep.rrd", args.connect, axes, proposer.total, base, method)
    except BaseException:
        runner.close(cancel=True)
        raise
    bar = Progress(proposer.total, not args.no_progress, width=24, label="sweep", unit="trials", every_step=True)

    def on_row(row, rows):
        recording.log_trial(row)
        best = best_row(rows, args.objective)
        bar.update(len(rows), f"best {args.objective} {_pct(best['metrics'][args.objective])}" if best else "")

    t0 = time.perf_counter()
    try:
        try:
            rows, interrupted = run_trials(proposer, runner, lambda s: apply_setting(base, axes, s),
                                           samples, method, radius, args.objective, on_row)
        finally:
            bar.close()
        best = best_row(rows, args.objective)
        recording.log_table(markdown_table(rows, axes, args.objective, best))
    except BaseException:
        runner.close(cancel=True)
        recording.close(keep=False)
        raise
    written = recording.close()
    report = _report(args, samples, method, radius, axes, base, proposer, rows, best, interrupted is None,
                     time.perf_counter() - t0)
    write_text_atomic(out / "sweep.csv", csv_text(rows, axes))
    write_json_atomic(out / "sweep.json", report)
    print(terminal_table(rows, axes, best))
    if best is not None:
        write_text_atomic(out / "best.toml", to_toml(Params.from_dict(best["params"])))
        print(f"\nbest by {args.objective}: trial {best['trial']}: {best['setting_text']}: {summary_text(best['metrics'])}")
    else:
        (out / "best.toml").unlink(missing_ok=True)  # a previous sweep's best is not this one's
        print(f"\nno trial gave a {args.objective} (no crossings in the data set?); best.toml not written")
    print(f"written: {out / 'sweep.csv'}, {out / 'sweep.json'}, {written or '(no file)'}"
          + (f", {out / 'best.toml'}" if best else ""), file=sys.stderr)
    if interrupted is not None:
        print(f"tangle-viz sweep: stopped after {len(rows)} of {proposer.total} trials; "
              "the files hold those", file=sys.stderr)
        raise interrupted
    return 1 if any(r["metrics"] is None for r in rows) else 0
