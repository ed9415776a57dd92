"""`tangle-viz compare IMAGE --config a.toml --config b.toml`: two settings side by side.

`run_pair` runs both settings on one image, `match_tangles` pairs their tangles, and
`summary_markdown` / `summary_json` say what differs. The recording is drawn by
`tangle_viz.viz.compare_view`: both runs under the entity prefixes `a/` and `b/` (each the
full tree of a `detect` recording: `a/input/image`, `a/passes/...`, `a/tangles/...`,
`a/params`), on the same timelines, so scrubbing `step` moves both windows at once. Tangles
found by only one run are ringed in a bright colour under `a/only` and `b/only`; `compare`
holds the summary. The command is `tangle_viz.commands.compare`.
"""

from __future__ import annotations

import time
from pathlib import Path

import detector
from tangle_viz import memory
from tangle_viz.errors import InputError
from tangle_viz.evaluation.metrics import match

RUNS = ("a", "b")


def match_tangles(a, b, radius: float) -> tuple[list[tuple[int, int, float]], list[int], list[int]]:
    """Pair the tangles of run a with those of run b within `radius` px, one to one (the
    evaluation's optimal matching, `metrics.match`, with run a in the place of the truth).

    Returns (pairs (i, j, distance), indices only in a, indices only in b)."""
    pairs = [(m.truth, m.tangle, m.distance) for m in match([(t.x, t.y) for t in a], [(t.x, t.y) for t in b], radius)]
    only_a = sorted(set(range(len(a))) - {i for i, _, _ in pairs})
    only_b = sorted(set(range(len(b))) - {j for _, j, _ in pairs})
    return pairs, only_a, only_b


def _param_diff(pa, pb) -> list[tuple[str, object, object]]:
    da, db = pa.to_dict(), pb.to_dict()
    return [(k, da[k], db[k]) for k in da if da[k] != db[k]]


def summary_markdown(image, configs, methods, params, results, matched, only) -> str:
    """The `compare` document: what differs between the runs and what each found alone."""
    lines = [f"# {Path(image).name}: a vs b", ""]
    lines += [
        "| | a | b |",
        "|---|---|---|",
        f"| config | `{configs[0]}` | `{configs[1]}` |",
        f"| method | `{methods[0]}` | `{methods[1]}` |",
        f"| tangles | {len(results[0].tangles)} | {len(results[1].tangles)} |",
        f"| found by both | {len(matched)} | {len(matched)} |",
        f"| found only here | {len(only[0])} | {len(only[1])} |",
        "",
    ]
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
                lines.append(
                    f"- tangle {i + 1} at ({t.x:.1f}, {t.y:.1f}), confidence {t.confidence:.2f}, "
                    f"passes {','.join(t.passes) or t.pass_name}"
                )
    return "\n".join(lines) + "\n"


def run_pair(image, name: str, params, methods, mask=None, trace_for=None) -> tuple[list, list[float]]:
    """Detect with run a's parameters and method, then with b's: (results, times in ms).
    `trace_for(run, params, method)` gives each run's trace (None: no trace); a detector
    ValueError is an InputError of the image `name`."""
    results, elapsed = [], []
    for run, method, p in zip(RUNS, methods, params):
        trace = trace_for(run, p, method) if trace_for else None
        t0 = time.perf_counter()
        try:
            results.append(detector.detect(image, p, trace, method=method, mask=mask, workspace=memory.workspace()))
        except ValueError as e:
            raise InputError(f"{name}: {e}") from None
        elapsed.append((time.perf_counter() - t0) * 1000)
    return results, elapsed


def _run_json(config, method, params, result, elapsed_ms) -> dict:
    return {
        "config": str(config),
        "method": method,
        "params": params.to_dict(),
        "elapsed_ms": round(elapsed_ms, 2),
        "tangles": [t.to_json() for t in result.tangles],
    }


def summary_json(image, configs, methods, params, results, elapsed, radius, matched, only_a, only_b) -> dict:
    """The JSON object `tangle-viz compare` prints: both runs, and which tangles they share."""
    return {
        "image": str(image),
        "width": results[0].width,
        "height": results[0].height,
        "a": _run_json(configs[0], methods[0], params[0], results[0], elapsed[0]),
        "b": _run_json(configs[1], methods[1], params[1], results[1], elapsed[1]),
        "match_radius_px": radius,
        "matched": [{"a": i, "b": j, "distance_px": round(d, 2)} for i, j, d in matched],
        "only_a": only_a,
        "only_b": only_b,
    }
