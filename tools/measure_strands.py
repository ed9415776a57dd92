"""Issue 17's measurements: the traced strands against labelled wires and drawn knots.

    python tools/measure_strands.py /work/shared/data/mbest/S1 [--limit N] [--json out.json] [--method paper]

Per image set: images whose number of strands equals the number of labelled wires, strand
identity at matched crossings (`tangle_viz.evaluation.metrics.strand_identity`), and the time the
tracing and knot analysis take against the whole detection (the `tracing` stage of `timings`;
`--method paper`: the whole tracing, mask and skeleton included, against the paper's detection).
The drawn knots: `tangle-viz synth OUT --knots` then `tangle-viz eval OUT --json` (totals.strands).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import cv2
import numpy as np

from detector import Params
from detector.strands import method as strands_method
from tangle_viz.evaluation import metrics
from tangle_viz.evaluation.datasets import load_dataset, read_labels


def _detect(image, method: str, timings: dict):
    if method == "strands":
        return strands_method.detect(image, Params(), timings=timings)
    from dataclasses import replace

    from detector.paper import method as paper_method
    from detector.strands.tracing import for_tangles

    result = paper_method.detect(image, Params())
    t0 = time.perf_counter()
    tangles, traced, groups = for_tangles(image, Params(), result.tangles)
    timings["tracing"] = time.perf_counter() - t0
    return replace(result, tangles=tangles, strands=traced, groups=groups)


def measure_set(path: str, limit: int | None, method: str = "strands") -> dict:
    tot = dict(images=0, strands_equal_wires=0, crossings=0, matched=0, same_or_two=0, pair=0, top=0, top_known=0)
    t_all = t_trace = 0.0
    misses = []
    for sample in load_dataset(path, limit):
        image = cv2.imread(sample.image_path)
        timings: dict = {}
        t0 = time.perf_counter()
        result = _detect(image, method, timings)
        t_all += time.perf_counter() - t0
        t_trace += timings.get("tracing", 0.0)
        labels = read_labels(sample.truth.label_path)
        wire_of = metrics.strand_labels(result.strands, labels)
        n_wires = len(sample.truth.strand_ids)
        tot["images"] += 1
        ok = len(result.strands) == n_wires
        tot["strands_equal_wires"] += ok
        if not ok:
            misses.append((sample.image_path, len(result.strands), n_wires))
        radius = metrics.match_radius_px(result.width, result.height)
        for k, v in metrics.strand_identity(sample.truth.crossings, result.tangles, wire_of, radius).items():
            tot[k] += v
    tot["ms_per_image"] = round(1000 * t_all / max(tot["images"], 1), 1)
    tot["tracing_ms_per_image"] = round(1000 * t_trace / max(tot["images"], 1), 2)
    tot["strand_count_misses"] = misses
    return tot


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sets", nargs="*")
    ap.add_argument("--limit", type=int)
    ap.add_argument("--method", default="strands", choices=("strands", "paper"))
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    out = {s: measure_set(s, a.limit, a.method) for s in a.sets}
    text = json.dumps(out, indent=1, default=lambda o: o.item() if isinstance(o, np.generic) else str(o))
    print(text)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
