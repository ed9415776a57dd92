"""`tangle-viz sweep DATASET --grid sigma=1,2,3 --grid window=48,64,96`: tune on a data set.

Every combination of the grid values (or, with `--optimize N`, N trials proposed by Optuna's
sampler) is evaluated on the data set with `tangle_viz.evaluation.evaluate` (the metrics of
`tangle_viz.evaluation.metrics`). Written to `--out DIR`, each file atomically:

- `sweep.csv`: one row per trial: the swept knobs, then the metrics.
- `sweep.json`: the same with the full parameters of every trial, the grid and the best trial.
- `sweep.rrd`: one point per trial on the `trial` timeline: F1, precision, recall, over/under
  accuracy and time per image as plots, the swept values, a log line per trial and the table
  (`tangle_viz.viz.sweep_view`).
- `best.toml`: the best setting as a parameters file (`tangle-viz detect --config best.toml`).

Grid values: `KEY=V1,V2,...`, or `KEY=LO:HI:STEP` (inclusive), or, with `--optimize` only,
`KEY=LO:HI` (any value in the range). KEY is a parameter name or one of the aliases below.
Here: the grid, the runners, the proposers, the tables and the report; the command is
`tangle_viz.commands.sweep`.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import io
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

from detector import Params
from tangle_viz import testhook
from tangle_viz.config import parse_value, to_toml
from tangle_viz.errors import UsageError
from tangle_viz.evaluation.cluster import Cluster
from tangle_viz.imageio import write_json_atomic, write_text_atomic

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
        steps = (hi - lo) / step  # inf when the step is tiny enough
        if not steps + 1 <= MAX_TRIALS:
            raise UsageError(f"--grid {item}: {steps + 1:.3g} values, more than {MAX_TRIALS}")
        n = int(math.floor(steps + 1e-9)) + 1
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
    """N trials at a time in fresh worker processes on this machine (--jobs N), each with a
    pipe of its own (`tangle_viz.evaluation.workers`): on Ctrl-C or kill they are terminated at
    once instead of finishing their trials first, and a worker that dies fails its trial
    (`workers.WorkerDied`, that trial's error row) and is replaced."""

    def __init__(self, jobs: int):
        from tangle_viz.evaluation import workers

        self.capacity = jobs
        # born ignoring Ctrl-C (the parent stops them), ended with the parent however it ends
        self.pool = workers.start(jobs, workers.init_trial_worker)

    def submit(self, fn, *args):
        fut = cf.Future()
        idle = [w for w in self.pool.workers if not w.held]
        worker = idle[0] if idle else self.pool.add()
        while not worker.give(fut, fn, *args):  # it died since its last trial
            self.pool.workers.remove(worker)
            worker = self.pool.add()
        return fut

    def wait_first(self, futures):
        done = set()
        while not done:
            for w, fut, value, error in self.pool.results(None):
                if w is None:  # cannot be: a worker holds one trial at a time
                    fut.set_exception(RuntimeError("the trial's worker process died before it started"))
                elif error is not None:
                    fut.set_exception(error)
                else:
                    fut.set_result(value)
                done.add(fut)
        return done

    def close(self, cancel=False):
        self.pool.stop()  # the trials are all done unless cancelled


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
    return (
        f"F1 {_pct(m['f1'])}, P {_pct(m['precision'])}, R {_pct(m['recall'])}, "
        f"over/under {_pct(m['over_under_accuracy'])}, {_ms(m['time_ms_per_image'])}/image"
    )


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"


def _ms(v) -> str:
    return "-" if v is None else f"{v:.0f} ms"


def rank_key(row: dict, objective: str):
    """Best first: the objective, then over/under accuracy, then the earlier trial. Never the
    time per image: it is measured, so equal trials would rank differently from run to run
    (three runs picked three best.toml)."""
    m = row["metrics"] or {}

    def num(v):
        return -math.inf if v is None else float(v)

    return (-num(m.get(objective)), -num(m.get("over_under_accuracy")), row["trial"])


def best_row(rows: list[dict], objective: str) -> dict | None:
    scored = [r for r in rows if r["metrics"] and r["metrics"].get(objective) is not None]
    return min(scored, key=lambda r: rank_key(r, objective)) if scored else None


def best_text(best: dict | None, objective: str) -> str:
    """The line the command ends its table with: the best trial, or why there is none."""
    if best is None:
        return f"no trial gave a {objective} (no crossings in the data set?); best.toml not written"
    return f"best by {objective}: trial {best['trial']}: {best['setting_text']}: {summary_text(best['metrics'])}"


def progress_note(rows: list[dict], objective: str) -> str:
    """The progress bar's note: the best objective so far."""
    best = best_row(rows, objective)
    return f"best {objective} {_pct(best['metrics'][objective])}" if best else ""


TABLE_METRICS = (
    "f1",
    "precision",
    "recall",
    "f1_with_top",
    "over_under_accuracy",
    "accuracy_per_window",
    "time_ms_per_image",
)


def terminal_table(rows: list[dict], axes: list[Axis], best: dict | None) -> str:
    head = ["trial"] + [a.key for a in axes] + [METRICS[m][1] for m in TABLE_METRICS]
    body = []
    for r in rows:
        m = r["metrics"] or {}
        cells = [f"{r['trial']}{' *' if best is r else ''}"] + [_fmt(r["setting"][a.key]) for a in axes]
        cells += [
            (_ms(m.get(k)) if k == "time_ms_per_image" else _pct(m.get(k))) if r["metrics"] else "error"
            for k in TABLE_METRICS
        ]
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
        w.writerow(
            [r["trial"]]
            + [_csv(r["params"][k]) for k in knobs]
            + [_csv(m.get(k)) for k in metric_names]
            + [r.get("error", "")]
        )
    return buf.getvalue()


def _csv(v):
    if v is None:
        return ""
    if isinstance(v, list):
        return ",".join(v)
    return v


# --- a sweep ------------------------------------------------------------------------------------------


def make_runner(cluster: str | None, jobs: int | None, samples):
    """Where the trials run: on the dask cluster at `cluster`, in `jobs` processes, or here."""
    if cluster is not None:
        return DaskRunner(cluster, jobs, samples)
    if (jobs or 1) > 1:
        return ProcessRunner(jobs)
    return InlineRunner()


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
                row = {
                    "trial": number,
                    "setting": setting,
                    "setting_text": setting_text(setting),
                    "params": params.to_dict(),
                }
                try:
                    row["metrics"] = fut.result()
                except Exception as e:  # one trial failing must not lose the others
                    row["metrics"], row["error"] = None, f"{type(e).__name__}: {' '.join(str(e).split())}"
                proposer.tell(number, (row["metrics"] or {}).get(objective))
                rows.append(row)
                on_row(row, rows)
                testhook.pause_point(len(rows))
    except KeyboardInterrupt as e:  # Ctrl-C or kill
        runner.close(cancel=True)
        return sorted(rows, key=lambda r: r["trial"]), e
    runner.close()
    return sorted(rows, key=lambda r: r["trial"]), None


@dataclass
class Plan:
    """One sweep: the samples, the method and matching radius, the grid over `base` and who
    proposes the trials (`GridProposer` or `OptunaProposer`), ranked by `objective`."""

    dataset: str
    samples: list
    method: str
    radius: float
    axes: list[Axis]
    base: Params
    proposer: object
    objective: str

    def run(self, runner, on_row):
        """`run_trials` of this plan on `runner`: (rows in trial order, the KeyboardInterrupt or None)."""
        return run_trials(
            self.proposer,
            runner,
            lambda setting: apply_setting(self.base, self.axes, setting),
            self.samples,
            self.method,
            self.radius,
            self.objective,
            on_row,
        )

    def report(self, rows: list[dict], best: dict | None, complete: bool, wall_s: float) -> dict:
        """The sweep.json document."""
        return {
            "dataset": self.dataset,
            "images": len(self.samples),
            "method": self.method,
            "mode": "optuna" if isinstance(self.proposer, OptunaProposer) else "grid",
            "objective": self.objective,
            "complete": complete,
            "trials_planned": self.proposer.total,
            "wall_s": round(wall_s, 2),
            "match_radius_at_640x480": self.radius,
            "aliases": {k: list(v) for k, v in ALIASES.items()},
            "grid": [
                {
                    "key": a.key,
                    "knobs": list(a.knobs),
                    "values": list(a.values) if a.values else None,
                    "low": a.low,
                    "high": a.high,
                }
                for a in self.axes
            ],
            "base_params": self.base.to_dict(),
            "best": None
            if best is None
            else {
                "trial": best["trial"],
                "setting": best["setting"],
                "metrics": best["metrics"],
                "params": best["params"],
            },
            "trials": rows,
        }


def make_proposer(axes: list[Axis], optimize: int | None, seed: int):
    """`optimize` trials of Optuna's sampler, or (None) every combination of the grid."""
    if optimize is not None:
        return OptunaProposer(axes, optimize, seed)
    settings = grid_settings(axes)
    if len(settings) > MAX_TRIALS:
        raise UsageError(f"the grid has {len(settings)} combinations, more than {MAX_TRIALS}: use --optimize N")
    return GridProposer(settings)


def write_tables(out: Path, rows: list[dict], axes: list[Axis], report: dict) -> None:
    """sweep.csv and sweep.json in `out`, each atomically."""
    write_text_atomic(out / "sweep.csv", csv_text(rows, axes))
    write_json_atomic(out / "sweep.json", report)


def write_best(out: Path, best: dict | None) -> None:
    """best.toml: the best trial's parameters; a previous sweep's is removed when none is best."""
    if best is not None:
        write_text_atomic(out / "best.toml", to_toml(Params.from_dict(best["params"])))
    else:
        (out / "best.toml").unlink(missing_ok=True)  # a previous sweep's best is not this one's
