"""Run the detector over a labelled data set and measure it (`tangle-viz eval`).

`evaluate(samples, params)` runs every image (in parallel with `jobs` worker processes, or
as tasks on a dask.distributed cluster: `tangle_viz.evaluation.cluster`), scores it with
`tangle_viz.evaluation.metrics` (definitions there) and returns a JSON-ready dict: the totals, one row
per image and the time per image. With `review_dir`, every image with a
missed crossing, a false tangle or a wrong strand on top gets a recording with the ground
truth beside the detector's trace (`tangle_viz.viz.review_view`), indexed by
`tangle_viz.evaluation.review`. `format_table` is the terminal table, `totals_markdown` the
totals as markdown.

`tangle-viz eval` is `tangle_viz.commands.eval`; `--record` draws the report as a Rerun
recording with `tangle_viz.viz.eval_view`.
"""

from __future__ import annotations

import os
import statistics
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

import detector
from tangle_viz import memory, testhook
from tangle_viz.errors import InputError, UsageError, shown
from tangle_viz.evaluation import metrics as M
from tangle_viz.evaluation import workers
from tangle_viz.imageio import read_image
from tangle_viz.progress import Progress  # noqa: F401  (sweep and the tests use it from here)


def _get(obj, name, default=None):
    return obj.get(name, default) if isinstance(obj, dict) else getattr(obj, name, default)


def crossings_of(truth) -> list:
    """The true crossings of a sample's truth (an object or dict with `crossings`, or a list)."""
    found = _get(truth, "crossings")
    return list(truth if found is None else found)


# --- one image (runs in a worker process or on a cluster's worker) ------------------------------


@dataclass(frozen=True)
class _Job:
    index: int
    image_path: str
    truth: object
    params: detector.Params
    method: str
    radius: float
    review_dir: str | None
    root: str = ""  # relative image paths are read from here: a cluster's workers run elsewhere
    mask_from_truth: bool = False  # the truth's wire labels given as the mask


def _review_name(index: int, image_path: str) -> str:
    return f"{index:04d}_{Path(image_path).stem}.rrd"


def _run_one(job: _Job):
    """Detect, time and score one image; write its review recording when it failed."""
    row = {"index": job.index, "image": job.image_path}
    if _get(job.truth, "error"):  # its labels could not be used (tangle_viz.evaluation.own_labels)
        row["error"] = _get(job.truth, "error")
        return row, None
    path = os.path.join(job.root, job.image_path)
    try:
        image = read_image(path, job.params.max_megapixels)
        wires = truth_wires(job.truth, job.params.max_megapixels) if job.mask_from_truth else None
        if job.mask_from_truth and wires is None:
            raise ValueError("no wire labels to give as the mask (its truth names crossings only)")
        mask = wires[1] if wires else None
        t0 = time.perf_counter()
        result = detector.detect(image, job.params, method=job.method, mask=mask, workspace=memory.workspace())
        elapsed_ms = (time.perf_counter() - t0) * 1000.0
    except (InputError, ValueError) as e:
        name = shown(job.image_path)
        msg = str(e).replace(shown(path), name)  # the row names the image as the data set does
        row["error"] = msg if msg.startswith(name) else f"{name}: {e}"
        return row, None
    size = (_get(job.truth, "width"), _get(job.truth, "height"))
    if None not in size and size != (result.width, result.height):
        # the truth's coordinates would not mean the same pixels: scoring would be nonsense
        labels = _get(job.truth, "label_path")
        row["error"] = (
            f"{job.image_path}: the image is {result.width}x{result.height} but its truth"
            + (f" ({labels})" if labels else "")
            + f" is {size[0]}x{size[1]} (a JPEG orientation tag the reader did not apply?)"
        )
        return row, None
    truth = crossings_of(job.truth)
    from detector.paper.window import window_boxes

    p = job.params
    boxes = window_boxes(result.width, result.height, p.window_width, p.window_height, p.window_stride)
    score = M.score_image(truth, result.tangles, result.width, result.height, job.radius, boxes)
    row.update(_row(score, result, elapsed_ms))
    row["strands"] = _strand_row(job.truth, truth, result, score.radius_px, job.params.max_megapixels, wires)
    if job.review_dir and score.errors:
        from tangle_viz.viz.review_view import write_failure_picture, write_review_recording

        name = _review_name(job.index, job.image_path)
        same = write_review_recording(
            Path(job.review_dir) / name,
            image,
            job.image_path,
            job.params,
            job.method,
            truth,
            score,
            result.tangles,
            mask,
        )
        row["review"] = name
        row["picture"] = name[:-4] + ".jpg"  # truth beside result, for the index
        write_failure_picture(Path(job.review_dir) / row["picture"], image, truth, result.tangles, score)
        if not same:
            row["warning"] = "the traced run found other tangles than the timed run"
    return row, score


def _strand_row(truth, crossings, result, radius: float, max_megapixels: float, wires=None) -> dict | None:
    """The traced strands against the truth's wire labels (`metrics.strand_row`); None when the
    truth has no label image. `wires`: `truth_wires` of it, when read already."""
    wires = wires or truth_wires(truth, max_megapixels)
    if wires is None:
        return None
    n_wires = len(_get(truth, "strand_ids", ()) or ())
    extra = _get(truth, "extra", None) or {}
    drawn = extra.get("strands") or ()  # a synthetic scene's: with the pieces the picture shows
    pieces = sum(d["pieces"] for d in drawn) if drawn and all("pieces" in d for d in drawn) else None
    return M.strand_row(crossings, result, wires[0], n_wires, radius, extra.get("knot"), n_pieces=pieces)


def truth_wires(truth, max_megapixels: float):
    """The wires a sample's truth comes from, or None where it has none (a crossings.json names
    crossings, not wires): (its instance-label image, 0 background, else the wire id; its wire
    pixels, bool HxW, for `--mask-from-truth`) from the label image of a synthetic or an
    mBEST-style set, or from one's own masks (`own_labels`: put together, and their union, hidden
    parts too where they have them)."""
    masks = (_get(truth, "extra", None) or {}).get("masks")
    if masks:
        from tangle_viz.evaluation.own_labels import instance_labels, read_masks

        read = read_masks(masks, max_megapixels)
        return instance_labels(read), np.any(read, axis=0)
    label_path = _get(truth, "label_path")
    if not label_path or not os.path.isfile(label_path) or str(label_path).endswith(".json"):
        return None
    from tangle_viz.evaluation.datasets import read_labels

    labels = read_labels(label_path, max_megapixels)
    return labels, labels > 0


def _row(score: M.ImageScore, result, elapsed_ms: float) -> dict:
    c = score.crossing
    errs = score.position_errors
    return {
        "width": result.width,
        "height": result.height,
        "n_truth": score.n_truth,
        "n_tangles": score.n_tangles,
        "tp": c.tp,
        "fp": c.fp,
        "fn": c.fn,
        "tn": c.tn,
        "top_known": sum(ok is not None for ok in score.tops),
        "top_correct": sum(ok is True for ok in score.tops),
        "wrong_top": len(score.wrong_top),
        "precision": M.round_or_none(c.precision),
        "recall": M.round_or_none(c.recall),
        "f1": M.round_or_none(c.f1),
        "position_error_px": M.round_or_none(statistics.median(errs), 3) if errs else None,
        "windows": {k: getattr(score.windows, k) for k in ("tp", "tn", "fp", "fn")},
        "time_ms": round(elapsed_ms, 2),
        "errors": score.errors,
        "match_radius_px": round(score.radius_px, 2),
        "matches": [
            {
                "truth": m.truth,
                "tangle": m.tangle,
                "distance_px": round(m.distance, 2),
                "top": {True: "right", False: "wrong", None: "unknown"}[ok],
            }
            for m, ok in zip(score.matches, score.tops)
        ],
        "missed": score.missed,
        "false": score.false,
        "tangles": [t.to_json() for t in result.tangles],
        "review": None,
        "picture": None,
    }


# --- a data set ---------------------------------------------------------------------------------


def truth_colors(truth) -> list[str]:
    """The colours of an image's strands where its ground truth knows them (synthetic sets)."""
    extra = _get(truth, "extra", None) or {}
    return sorted({s["color"] for s in extra.get("strands", []) if s.get("color")})


def load_samples(dataset, limit: int | None = None, max_megapixels: float | None = None) -> list:
    """The data set's samples (the first `limit`); UsageError (exit 2, bad usage) when unreadable or empty."""
    from tangle_viz.evaluation.datasets import load_dataset

    try:
        # the limit applies per label set there
        samples = load_dataset(dataset, limit=limit, max_megapixels=max_megapixels)
    except ValueError as e:
        msg = str(e)
        raise UsageError(msg if str(dataset) in msg else f"{dataset}: {msg}") from None
    except (OSError, KeyError, TypeError) as e:
        raise UsageError(f"{shown(dataset)}: cannot load data set ({' '.join(str(e).split())})") from None
    samples = list(samples)[:limit] if limit else list(samples)
    if not samples:
        raise UsageError(f"{shown(dataset)}: no images")
    return samples


def evaluate(
    samples,
    params,
    method=None,
    jobs: int | None = 1,
    progress: bool = True,
    review_dir=None,
    radius: float = M.DEFAULT_RADIUS,
    bins: int = 10,
    colors_from_truth: bool = False,
    cluster=None,
    mask_from_truth: bool = False,
) -> dict:
    """Run and score every sample (objects with `image_path` and `truth`); see the module doc.

    With `cluster` (a connected `tangle_viz.evaluation.cluster.Cluster`) every image is a task on it, at
    most `jobs` at a time (None: no limit); its workers must see the images and `review_dir`
    at the same paths. Returns {"method", "params", "match_radius_at_640x480", "jobs",
    "totals", "rows"} (and "cluster"). Rows are in sample order, the same wherever they ran;
    images that cannot be read, or whose size differs from their truth's, get a row with
    "error" and are left out of the totals.
    """
    params = params or detector.Params()
    method = method or detector.DEFAULT_METHOD
    if method not in detector.METHODS:
        raise ValueError(f"unknown method {method!r}: choose from {', '.join(detector.METHODS)}")
    if jobs is None and cluster is None:
        jobs = 1
    if jobs is not None and jobs < 1:
        raise ValueError("jobs must be at least 1")
    if review_dir is not None:
        Path(review_dir).mkdir(parents=True, exist_ok=True)

    def params_for(truth):
        # the paper's setting: the wires of interest are known by their colours
        cols = truth_colors(truth) if colors_from_truth else []
        return params.with_updates(colors=cols) if cols else params

    root = os.getcwd() if cluster is not None else ""
    review_to = None if review_dir is None else os.path.abspath(review_dir)
    work = [
        _Job(
            i,
            str(_get(s, "image_path")),
            _get(s, "truth"),
            params_for(_get(s, "truth")),
            method,
            float(radius),
            review_to,
            root,
            mask_from_truth,
        )
        for i, s in enumerate(samples)
    ]
    bar = Progress(len(work), progress)
    results = [None] * len(work)
    t0 = time.perf_counter()
    running = _map(work, jobs) if cluster is None else _map_on(cluster, work, jobs)
    try:
        for done, (row, score) in enumerate(running, 1):
            results[row["index"]] = (row, score)
            bar.update(done, Path(row["image"]).name)
            testhook.pause_point(done)
    finally:
        running.close()  # now, not when the traceback lets go: stops the pool, cancels the tasks
        bar.close()
    wall = time.perf_counter() - t0
    rows = [r for r, _ in results]
    scores = [s for _, s in results if s is not None]
    times = [r["time_ms"] for r in rows if "time_ms" in r]
    totals = M.summarize(scores, bins)
    totals["failed_images"] = sum("error" in r for r in rows)
    strands = M.strand_totals(rows)
    if strands:
        totals["strands"] = strands
    totals["time_ms_per_image"] = {
        "mean": round(statistics.fmean(times), 2) if times else None,
        "median": round(statistics.median(times), 2) if times else None,
        "max": round(max(times), 2) if times else None,
    }
    totals["wall_s"] = round(wall, 2)
    report = {
        "method": method,
        "params": params.to_dict(),
        "match_radius_at_640x480": float(radius),
        "jobs": jobs,
        "totals": totals,
        "rows": rows,
    }
    if mask_from_truth:
        report["mask_from_truth"] = True
    if cluster is not None:
        report["cluster"] = cluster.address
    if review_dir is not None:
        from tangle_viz.evaluation.review import write_index

        meta = {"method": method, "images": len(rows), "match_radius_at_640x480": float(radius)}
        if mask_from_truth:
            meta["mask_from_truth"] = True
        report["review"] = {
            "dir": str(review_dir),
            "failures": len(write_index(review_dir, rows, {**meta, **_dataset_meta(samples)})),
        }
    return report


def _dataset_meta(samples) -> dict:
    paths = [str(_get(s, "image_path")) for s in samples]
    return {"dataset": os.path.commonpath(paths) if paths else ""}


def _map(work, jobs):
    """Results as they come: in this process for one job; for N jobs, in this process and in
    N-1 fresh worker processes (`tangle_viz.evaluation.workers`), each kept `workers.AHEAD` jobs
    ahead, this process taking the next image itself whenever none has a result ready. This
    process works too because a fresh worker takes about 0.25 s of a core to start: with N
    workers and an idle parent, `--jobs 2` of 100 images lost that on both cores. The command
    line starts the workers before its own imports (`workers.start_early`). An image whose
    worker died is that image's error row; the run goes on without the worker."""
    threads = cv2.getNumThreads()
    if jobs == 1 or len(work) <= 1:
        workers.discard()
        cv2.setNumThreads(1)  # --jobs N uses N cores: one process, one thread
        try:
            yield from map(_run_one, work)
        finally:
            cv2.setNumThreads(threads)
        return
    count = min(jobs, len(work)) - 1
    pool = workers.claim(count) or workers.start(count)
    # the largest images first: the run then ends on small ones, and no process is left with a
    # large last image while the others wait (the rows keep the samples' order)
    pending = deque(sorted(work, key=_pixels, reverse=True))
    cv2.setNumThreads(1)  # as in the workers: N processes on N cores
    try:
        for _ in range(workers.AHEAD):
            for w in pool.workers:
                _give(w, pending)
        while pending or pool.busy():
            for w, job, result, error in pool.results(timeout=0 if pending else None):
                if w is None:  # held by a worker that died, not started: to be run again
                    pending.appendleft(job)
                elif isinstance(error, workers.WorkerDied):
                    yield _lost(job, error)
                elif error is not None:
                    raise error  # as it would have been in this process
                else:
                    yield result
                    _give(w, pending)
            if pending:
                yield _run_one(pending.popleft())
    finally:
        cv2.setNumThreads(threads)
        # done or not, the workers end at once: idle ones exit, busy ones are interrupted
        pool.stop()


def _give(worker, pending: deque) -> None:
    """The next job to the worker, if there is one and it can take it (else it stays next)."""
    if pending and worker.give(pending[0], _run_in_worker, pending[0]):
        pending.popleft()


def _run_in_worker(job: _Job):
    """`_run_one` as the worker's own module has it (sent by name: what this process has under
    that name may be another function, as in a test)."""
    return _run_one(job)


def _lost(job: _Job, died: Exception):
    """The row of an image whose worker process died on it."""
    return {"index": job.index, "image": job.image_path, "error": f"{job.image_path}: {died}"}, None


def _pixels(job: _Job) -> int:
    """The image's size as its truth gives it (0 where it does not)."""
    w, h = _get(job.truth, "width"), _get(job.truth, "height")
    return w * h if isinstance(w, int) and isinstance(h, int) else 0


def _map_on(cluster, work, limit):
    """Results as they come from the cluster's workers; a task that failed there (a worker
    without tangle-viz, or one that died) is that image's error row, not the end of the run."""
    for job, result, error in cluster.map_unordered(_run_one, work, limit):
        if error is not None:
            result = (
                {
                    "index": job.index,
                    "image": job.image_path,
                    "error": f"{job.image_path}: failed on the cluster ({type(error).__name__}: "
                    f"{' '.join(str(error).split())})",
                },
                None,
            )
        yield result


# --- the terminal table -------------------------------------------------------------------------


def _ms(v) -> str:
    return "-" if v is None else f"{v:.0f} ms"


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"


def _ran_on(report: dict) -> str:
    if "cluster" not in report:
        return f"with {report['jobs']} job(s)"
    return f"on {report['cluster']}" + (f", {report['jobs']} task(s) at a time" if report["jobs"] else "")


def format_table(report: dict, dataset: str = "") -> str:
    t = report["totals"]
    lines = [
        f"data set {dataset or '?'}: {t['images']} images, {t['true_crossings']} true crossings, "
        f"{t['tangles']} tangles; method {report['method']}; matching radius "
        f"{report['match_radius_at_640x480']:g} px at 640x480 (scaled by the image diagonal)",
        "",
        f"{'eq. 6 accuracy':<22}{'TP':>7}{'TN':>8}{'FP':>7}{'FN':>7}{'accuracy':>10}"
        f"{'precision':>11}{'recall':>8}{'F1':>8}",
    ]
    for key, name in (
        ("per_window", "per window"),
        ("per_crossing", "per crossing"),
        ("per_crossing_with_top", "per crossing + top"),
        ("per_image", "per image"),
    ):
        c = t[key]
        lines.append(
            f"{name:<22}{c['tp']:>7}{c['tn']:>8}{c['fp']:>7}{c['fn']:>7}{_pct(c['accuracy']):>10}"
            f"{_pct(c['precision']):>11}{_pct(c['recall']):>8}{_pct(c['f1']):>8}"
        )
    ou, pe, tm, cf = t["over_under"], t["position_error_px"], t["time_ms_per_image"], t["confidence"]
    med = "-" if pe["median"] is None else f"{pe['median']:.1f} px"
    mean = "-" if pe["mean"] is None else f"{pe['mean']:.1f} px"
    lines += [
        "",
        f"over/under accuracy     {_pct(ou['accuracy'])} ({ou['correct']} of {ou['matched_with_known_top']} "
        "matched crossings with a known top)",
        f"position error          median {med}, mean {mean} ({pe['matched']} matched)",
        f"time per image          mean {_ms(tm['mean'])}, median {_ms(tm['median'])}, max {_ms(tm['max'])} "
        f"(wall {t['wall_s']} s {_ran_on(report)})",
        f"confidence              ROC AUC {cf['roc_auc']}, calibration error {cf['expected_calibration_error']} "
        f"({cf['right']} of {cf['tangles']} tangles right)",
        "  right by confidence   "
        + "  ".join(
            f"[{b['lo']:.3f}, {b['hi']:.3f}]: {_pct(b['right'])} of {b['n']}" for b in cf["quantile_bins"] if b["n"]
        ),
    ]
    xc = t.get("crossing_confidence")
    if xc and xc["tangles"]:
        lines += [
            f"crossing confidence     ROC AUC {xc['roc_auc']}, calibration error {xc['expected_calibration_error']} "
            f"({xc['real']} of {xc['tangles']} tangles real)",
            "  real by confidence    "
            + "  ".join(
                f"[{b['lo']:.1f}, {b['hi']:.1f}]: {_pct(b['right'])} of {b['n']}" for b in xc["bins"] if b["n"]
            ),
        ]
    if t.get("strands"):
        lines.append(f"strands                 {strands_line(t['strands'])}")
    if t["failed_images"]:
        lines.append(
            f"{t['failed_images']} image(s) left out: unreadable, not the size of their truth, "
            "or their worker process died (see 'error' in the rows)"
        )
    if "review" in report:
        lines.append(
            f"failure cases: {report['review']['failures']} recordings, index in "
            f"{Path(report['review']['dir']) / 'index.md'}"
        )
    return "\n".join(lines)


def strands_line(st: dict) -> str:
    """`totals.strands` in a sentence: the strand count, identity at the matched crossings, the
    strands without a switch, the verdicts (docs/evaluation.md, strands and knots)."""
    m = st["matched_crossings"]
    text = (
        f"count right on {st['count_right']} of {st['images']} images; at {m} matched "
        f"crossing{'' if m == 1 else 's'} the right pair {st['pair_right']}, the right one on top "
        f"{st['top_right']} of {st['top_known']}; {st['end_to_end']} of {st['strands']} strands without a switch"
    )
    if "verdicts" in st:
        text += f"; verdicts right {st['verdicts_right']} of {st['verdicts']}"
    return text


# --- the totals as markdown (the text of the metrics recording) -------------------------------


def totals_markdown(report: dict, dataset: str = "") -> str:
    t = report["totals"]
    lines = [
        f"# {dataset or 'evaluation'}",
        "",
        f"method `{report['method']}`, matching radius {report['match_radius_at_640x480']:g} px at 640x480",
        "",
        "| definition | TP | TN | FP | FN | accuracy (eq. 6) | precision | recall | F1 |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for key in ("per_window", "per_crossing", "per_crossing_with_top", "per_image"):
        c = t[key]
        lines.append(
            f"| {key.replace('_', ' ')} | {c['tp']} | {c['tn']} | {c['fp']} | {c['fn']} | "
            f"{_pct(c['accuracy'])} | {_pct(c['precision'])} | {_pct(c['recall'])} | {_pct(c['f1'])} |"
        )
    ou, cf = t["over_under"], t["confidence"]
    lines += [
        "",
        f"over/under accuracy: {_pct(ou['accuracy'])} of {ou['matched_with_known_top']}",
        f"median position error: {t['position_error_px']['median']} px",
        f"time per image: mean {t['time_ms_per_image']['mean']} ms",
        "",
        f"confidence ROC AUC {cf['roc_auc']} (0.5 = says nothing), calibration error "
        f"{cf['expected_calibration_error']}",
        "",
        "| confidence bin | tangles | fraction right |",
        "|---|---:|---:|",
    ]
    lines += [f"| {b['lo']:.2f} - {b['hi']:.2f} | {b['n']} | {_pct(b['right'])} |" for b in cf["bins"]]
    if t.get("strands"):
        lines += ["", f"strands: {strands_line(t['strands'])}"]
    return "\n".join(lines) + "\n"
