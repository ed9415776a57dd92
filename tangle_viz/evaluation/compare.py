"""`tangle-viz compare IMAGE --config a.toml --config b.toml`: two settings side by side.

Both runs go into one recording, under the entity prefixes `a/` and `b/` (each the full tree
of a `detect` recording: `a/input/image`, `a/passes/...`, `a/tangles/...`, `a/params`), on
the same timelines, so scrubbing `step` moves both windows at once. Tangles found by only one
run are ringed in a bright colour under `a/only` and `b/only`; `compare` holds a summary of
the differing parameters and tangles. A JSON object with both results goes to stdout.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

import detector

from tangle_viz.commands.args import Parser, method_name
from tangle_viz.config import build_params
from tangle_viz.errors import InputError, UsageError
from tangle_viz.imageio import read_image
from tangle_viz.evaluation.metrics import match
from tangle_viz.report import dumps

RUNS = ("a", "b")
ONLY_COLORS = {"a": (255, 120, 0), "b": (0, 220, 255)}  # bright orange / cyan rings
RING_RADIUS_PX = 22.0


def parser() -> Parser:
    p = Parser(prog="tangle-viz compare",
               description="Run two parameter settings on one image and record them side by side.")
    p.add_argument("image", metavar="IMAGE")
    p.add_argument("--config", action="append", default=[], metavar="FILE.toml",
                   help="parameters of run a, then of run b (give it twice)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter in both runs")
    p.add_argument("--color", action="append", default=[], metavar="C", help="wire colour, for both runs")
    p.add_argument("--mask", metavar="FILE", help="binary mask image (non-zero = wire), for both runs")
    p.add_argument("--method", action="append", default=[], metavar="NAME",
                   help="detection method for both runs, or give it twice: one for a, one for b")
    p.add_argument("--match-radius", type=float, default=None, metavar="PX",
                   help="tangles closer than this are the same crossing (default: the larger merge_radius_px)")
    p.add_argument("--save", metavar="FILE.rrd", help="recording to write (default: recordings/compare-<image>.rrd)")
    p.add_argument("--connect", metavar="URL", help="also stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    p.add_argument("--json", default="-", metavar="PATH|-", help="where the JSON summary goes (default: stdout)")
    return p


def match_tangles(a, b, radius: float) -> tuple[list[tuple[int, int, float]], list[int], list[int]]:
    """Pair the tangles of run a with those of run b within `radius` px, one to one (the
    evaluation's optimal matching, `metrics.match`, with run a in the place of the truth).

    Returns (pairs (i, j, distance), indices only in a, indices only in b)."""
    pairs = [(m.truth, m.tangle, m.distance) for m in match([(t.x, t.y) for t in a], [(t.x, t.y) for t in b], radius)]
    only_a = sorted(set(range(len(a))) - {i for i, _, _ in pairs})
    only_b = sorted(set(range(len(b))) - {j for _, j, _ in pairs})
    return pairs, only_a, only_b


def _ring(x: float, y: float, r: float, n: int = 40) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n + 1)
    return np.stack([x + r * np.cos(t), y + r * np.sin(t)], axis=1)


def _methods(given: list[str]) -> tuple[str, str]:
    if len(given) > 2:
        raise UsageError("--method: give it at most twice (run a, run b)")
    names = given or [detector.DEFAULT_METHOD]
    names = names * 2 if len(names) == 1 else names
    return method_name(names[0]), method_name(names[1])


def _param_diff(pa, pb) -> list[tuple[str, object, object]]:
    da, db = pa.to_dict(), pb.to_dict()
    return [(k, da[k], db[k]) for k in da if da[k] != db[k]]


def summary_markdown(image, configs, methods, params, results, matched, only) -> str:
    """The `compare` document: what differs between the runs and what each found alone."""
    lines = [f"# {Path(image).name}: a vs b", ""]
    lines += ["| | a | b |", "|---|---|---|",
              f"| config | `{configs[0]}` | `{configs[1]}` |",
              f"| method | `{methods[0]}` | `{methods[1]}` |",
              f"| tangles | {len(results[0].tangles)} | {len(results[1].tangles)} |",
              f"| found by both | {len(matched)} | {len(matched)} |",
              f"| found only here | {len(only[0])} | {len(only[1])} |", ""]
    diff = _param_diff(*params)
    if diff:
        lines += ["## parameters that differ", "", "| parameter | a | b |", "|---|---|---|"]
        lines += [f"| `{k}` | `{va}` | `{vb}` |" for k, va, vb in diff]
    else:
        lines += ["The parameters are the same."]
    for run, idx, result in zip(RUNS, only, results):
        if idx:
            lines += ["", f"## only in {run}", ""]
            for i in idx:
                t = result.tangles[i]
                lines.append(f"- tangle {i + 1} at ({t.x:.1f}, {t.y:.1f}), confidence {t.confidence:.2f}, "
                             f"passes {','.join(t.passes) or t.pass_name}")
    return "\n".join(lines) + "\n"


def log_only(rec, run: str, result, indices) -> None:
    """Ring the tangles only `run` found, at the image's first step so they always show."""
    import rerun as rr

    rec.reset_time()
    rec.set_time("image", sequence=0)
    rec.set_time("step", sequence=0)
    if not indices:
        rec.log(f"{run}/only", rr.Clear(recursive=True))
        return
    ts = [result.tangles[i] for i in indices]
    rec.log(f"{run}/only/rings", rr.LineStrips2D(
        [_ring(t.x + 0.5, t.y + 0.5, RING_RADIUS_PX) for t in ts], colors=[ONLY_COLORS[run]],
        radii=rr.Radius.ui_points(3.0),
        labels=[f"only {run}: tangle {i + 1} ({t.confidence:.2f})" for i, t in zip(indices, ts)]))


def _run_json(config, method, params, result, elapsed_ms) -> dict:
    return {"config": str(config), "method": method, "params": params.to_dict(),
            "elapsed_ms": round(elapsed_ms, 2), "tangles": [t.to_json() for t in result.tangles]}


def compare_main(argv) -> int:
    args = parser().parse_args(argv)
    if len(args.config) != 2:
        raise UsageError(f"give --config exactly twice (run a, run b), got {len(args.config)}")
    if args.match_radius is not None and not (0 <= args.match_radius < math.inf):
        raise UsageError(f"--match-radius must be a number of pixels >= 0, got {args.match_radius}")
    methods = _methods(args.method)
    params = tuple(build_params(c, args.set, args.color) for c in args.config)
    radius = args.match_radius if args.match_radius is not None else max(p.merge_radius_px for p in params)
    mask = None
    if args.mask:
        try:
            mask = read_image(args.mask)
        except InputError as e:
            raise UsageError(f"--mask {e}") from None
    image = read_image(args.image)
    save = Path(args.save) if args.save else (None if args.connect else
                                             Path("recordings") / f"compare-{Path(args.image).stem}.rrd")
    if save is not None and save.suffix.lower() != ".rrd":
        raise UsageError(f"--save {save}: the file name must end in .rrd")

    from tangle_viz.viz.blueprint import compare_blueprint  # rerun is imported only once the arguments are good
    from tangle_viz.viz.log import log_static_styling
    from tangle_viz.viz.stream import Stream, logger_for

    names = [Path(c).name for c in args.config]
    stream = Stream(save, args.connect, blueprint=compare_blueprint(*names), styling=False)  # styled per run below
    try:
        results, elapsed = [], []
        for run, method, p in zip(RUNS, methods, params):
            log_static_styling(stream.rec, prefix=run)
            trace = logger_for(method)(stream.rec, 0, 0, str(args.image), prefix=run)
            trace.log_params(p, method)
            t0 = time.perf_counter()
            try:
                results.append(detector.detect(image, p, trace, method=method, mask=mask))
            except ValueError as e:
                raise InputError(f"{args.image}: {e}") from None
            elapsed.append((time.perf_counter() - t0) * 1000)
        matched, only_a, only_b = match_tangles(results[0].tangles, results[1].tangles, radius)
        for run, result, idx in zip(RUNS, results, (only_a, only_b)):
            log_only(stream.rec, run, result, idx)
        import rerun as rr

        stream.rec.log("compare", rr.TextDocument(
            summary_markdown(args.image, args.config, methods, params, results, matched, (only_a, only_b)),
            media_type=rr.MediaType.MARKDOWN), static=True)
    except BaseException:
        stream.discard()
        raise
    written = stream.close()
    summary = {
        "image": str(args.image), "width": results[0].width, "height": results[0].height,
        "a": _run_json(args.config[0], methods[0], params[0], results[0], elapsed[0]),
        "b": _run_json(args.config[1], methods[1], params[1], results[1], elapsed[1]),
        "match_radius_px": radius,
        "matched": [{"a": i, "b": j, "distance_px": round(d, 2)} for i, j, d in matched],
        "only_a": only_a, "only_b": only_b,
    }
    if args.json == "-":
        print(dumps(summary))
    else:
        from tangle_viz.imageio import write_text_atomic

        write_text_atomic(args.json, dumps(summary) + "\n")
    if written:
        print(f"recording written: {written}", file=sys.stderr)
    print(f"a: {len(results[0].tangles)} tangles, b: {len(results[1].tangles)}; both {len(matched)}, "
          f"only a {len(only_a)}, only b {len(only_b)}", file=sys.stderr)
    return 0
