"""Failure-case review: one recording per image the detector got wrong, and an index of them.

`write_review_recording` runs the detector once more with the full trace (every pass, window,
patch and decision, as `tangle-viz detect --record` writes it) and adds the ground truth
beside the result:

- ``truth/crossings``   true crossings (style.TRUTH), labelled with the strands that cross
- ``truth/match_radius`` the matching radius around each of them
- ``truth/over``        the true strand on top, a bold segment along its direction
- ``truth/under``       the strand below, a thin segment
- ``truth/unknown_top`` both strands, thin, where the labels do not say which is on top
- ``review/missed``     true crossings no tangle matched (red ring)
- ``review/false``      tangles that match no true crossing (orange ring)
- ``review/wrong_top``  matched crossings with the wrong strand on top (violet ring)
- ``review/summary``    what went wrong, as text

`write_failure_picture` saves the same as a picture (JPEG or PNG) (truth left, detector right) for the index.
`write_index` writes ``index.json`` and ``index.md`` sorted worst first (most missed + false +
wrong-top errors, then lowest F1). `review_main` is ``tangle-viz review DIR``.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from tangle_viz.errors import InputError
from tangle_viz.imageio import write_json_atomic, write_text_atomic

MISSED = (255, 60, 60)
FALSE = (255, 160, 0)
WRONG_TOP = (190, 110, 255)
INDEX_JSON = "index.json"
INDEX_MD = "index.md"


def _get(obj, name, default=None):
    return obj.get(name, default) if isinstance(obj, dict) else getattr(obj, name, default)


# --- the recording ------------------------------------------------------------------------------

def review_blueprint():
    """Truth and result side by side over the input; the detector's own layout in a second tab."""
    import rerun.blueprint as rrb

    from tangle_viz.viz.blueprint import detector_blueprint

    side_by_side = rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial2DView(name="ground truth", origin="/",
                              contents=["/input/image", "/truth/**", "/review/**"]),
            rrb.Spatial2DView(name="detector result", origin="/",
                              contents=["/input/image", "/tangles/**", "/review/**"]),
        ),
        rrb.Horizontal(
            rrb.TextDocumentView(name="what went wrong", origin="/review/summary"),
            rrb.TextLogView(name="decisions", origin="/decisions"),
        ),
        row_shares=[3, 1],
        name="truth vs result",
    )
    return rrb.Blueprint(rrb.Tabs(side_by_side, detector_blueprint().root_container),
                         rrb.TimePanel(state="expanded", timeline="step"), collapse_panels=False)


def _segment(x, y, angle_deg, half):
    a = math.radians(float(angle_deg))
    dx, dy = math.cos(a) * half, math.sin(a) * half
    return [[x - dx, y - dy], [x + dx, y + dy]]


def _circle(x, y, r, n=40):
    t = np.linspace(0, 2 * np.pi, n)
    return np.stack([x + r * np.cos(t), y + r * np.sin(t)], 1)


def _branch_angles(t) -> list[float]:
    angles = _get(t, "branch_angles_deg") or (_get(t, "over_angle_deg"), _get(t, "under_angle_deg"))
    return [float(a) for a in angles if a is not None]


def log_truth(rec, truth, tangles, score, image_index: int = 0, step: int = 0, scale: float = 1.0) -> None:
    """The ground truth and the failures of one image, shown from the image's first step on."""
    import rerun as rr

    from tangle_viz.viz import style

    rec.reset_time()
    rec.set_time("image", sequence=image_index)
    rec.set_time("step", sequence=step)
    half = 30.0 * scale  # same length as the detector's over/under segments, scaled with the image
    c = 0.5  # pixel centres, as the detector's own entities
    if truth:
        labels = []
        for i, t in enumerate(truth):
            if _get(t, "over") is None:
                labels.append(f"truth {i + 1}: top unknown")
            elif _get(t, "over") == _get(t, "under"):
                labels.append(f"truth {i + 1}: strand {_get(t, 'over')} over itself")
            else:
                labels.append(f"truth {i + 1}: strand {_get(t, 'over')} over {_get(t, 'under')}")
        rec.log("truth/crossings", rr.Points2D([[_get(t, "x") + c, _get(t, "y") + c] for t in truth],
                                               colors=[style.TRUTH], radii=rr.Radius.ui_points(4.0), labels=labels))
        rec.log("truth/match_radius", rr.LineStrips2D(
            [_circle(_get(t, "x") + c, _get(t, "y") + c, score.radius_px) for t in truth],
            colors=[style.TRUTH], radii=rr.Radius.ui_points(0.75)))
        known = [t for t in truth if _get(t, "over") is not None and _get(t, "over_angle_deg") is not None]
        unknown = [t for t in truth if t not in known]
        if known:
            rec.log("truth/over", rr.LineStrips2D(
                [_segment(_get(t, "x") + c, _get(t, "y") + c, _get(t, "over_angle_deg"), half) for t in known],
                colors=[style.TRUTH], radii=rr.Radius.ui_points(5.0)))
            rec.log("truth/under", rr.LineStrips2D(
                [_segment(_get(t, "x") + c, _get(t, "y") + c, _get(t, "under_angle_deg"), half) for t in known],
                colors=[style.TRUTH], radii=rr.Radius.ui_points(1.5)))
        # both directions where the labels give them but not which is on top (mBEST self-crossings)
        branches = [(t, a) for t in unknown for a in _branch_angles(t)]
        if branches:
            rec.log("truth/unknown_top", rr.LineStrips2D(
                [_segment(_get(t, "x") + c, _get(t, "y") + c, a, half) for t, a in branches],
                colors=[style.TRUTH], radii=rr.Radius.ui_points(1.5)))
    ring = score.radius_px * 1.2

    def rings(path, points, color, text):
        if points:
            rec.log(path, rr.LineStrips2D([_circle(x + c, y + c, ring) for x, y in points], colors=[color],
                                          radii=rr.Radius.ui_points(2.5), labels=[text] * len(points)))

    rings("review/missed", [(_get(truth[i], "x"), _get(truth[i], "y")) for i in score.missed], MISSED, "missed")
    rings("review/false", [(tangles[j].x, tangles[j].y) for j in score.false], FALSE, "false tangle")
    rings("review/wrong_top", [(_get(truth[m.truth], "x"), _get(truth[m.truth], "y")) for m in score.wrong_top],
          WRONG_TOP, "wrong strand on top")
    rec.log("review/summary", rr.TextDocument(summary_markdown(truth, tangles, score),
                                              media_type=rr.MediaType.MARKDOWN))


def summary_markdown(truth, tangles, score) -> str:
    lines = [f"**{score.errors} error(s)**: {len(score.missed)} missed, {len(score.false)} false, "
             f"{len(score.wrong_top)} wrong strand on top; {score.n_truth} true crossings, "
             f"{score.n_tangles} tangles, matching radius {score.radius_px:.1f} px", ""]
    for i in score.missed:
        t = truth[i]
        lines.append(f"- missed truth {i + 1} at ({_get(t, 'x'):.0f}, {_get(t, 'y'):.0f})")
    for j in score.false:
        t = tangles[j]
        lines.append(f"- false tangle {j + 1} at ({t.x:.0f}, {t.y:.0f}), confidence {t.confidence:.2f}, "
                     f"pass {t.pass_name}, {len(t.passes)} passes")
    for m in score.wrong_top:
        t, d = truth[m.truth], tangles[m.tangle]
        lines.append(f"- wrong top at ({_get(t, 'x'):.0f}, {_get(t, 'y'):.0f}): true over "
                     f"{_get(t, 'over_angle_deg'):.0f} deg / under {_get(t, 'under_angle_deg'):.0f} deg, "
                     f"detector over {d.over_angle_deg:.0f} deg / under {d.under_angle_deg:.0f} deg "
                     f"(confidence {d.confidence:.2f})")
    return "\n".join(lines) + "\n"


def _bgr(rgb):
    return tuple(int(v) for v in rgb[::-1])


def failure_picture(image, truth, tangles, score, max_width: int = 1400) -> np.ndarray:
    """The input twice, side by side: left the ground truth, right the detector's tangles;
    rings mark missed (red), false (orange) and wrong-top (violet) crossings. BGR uint8."""
    import cv2

    from tangle_viz.viz import style
    from detector.common.convert import as_bgr8

    base = as_bgr8(image, 1e4)
    h, w = base.shape[:2]
    k = max(1.0, math.hypot(w, h) / 800.0)
    half, thick, thin = 30 * k, max(2, round(4 * k)), max(1, round(1.5 * k))
    left, right = (cv2.addWeighted(base, 0.75, np.zeros_like(base), 0.25, 0) for _ in range(2))

    def seg(img, x, y, a, color, width):
        (x0, y0), (x1, y1) = _segment(x, y, a, half)
        cv2.line(img, (round(x0), round(y0)), (round(x1), round(y1)), color, width, cv2.LINE_AA)

    for t in truth:
        x, y = _get(t, "x"), _get(t, "y")
        if _get(t, "over") is not None and _get(t, "over_angle_deg") is not None:
            seg(left, x, y, _get(t, "under_angle_deg"), _bgr(style.TRUTH), thin)
            seg(left, x, y, _get(t, "over_angle_deg"), _bgr(style.TRUTH), thick)
        else:
            for a in _branch_angles(t):
                seg(left, x, y, a, _bgr(style.TRUTH), thin)
        cv2.circle(left, (round(x), round(y)), round(score.radius_px), _bgr(style.TRUTH), 1, cv2.LINE_AA)
    for d in tangles:
        seg(right, d.x, d.y, d.under_angle_deg, _bgr(style.UNDER), thin)
        seg(right, d.x, d.y, d.over_angle_deg, _bgr(style.OVER), thick)
        cv2.putText(right, f"{d.confidence:.2f}", (round(d.x + 8 * k), round(d.y - 8 * k)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45 * k, _bgr(style.CROSSHAIR), max(1, round(k)), cv2.LINE_AA)
    ring = round(score.radius_px * 1.2)
    marks = ([(_get(truth[i], "x"), _get(truth[i], "y"), MISSED) for i in score.missed]
             + [(tangles[j].x, tangles[j].y, FALSE) for j in score.false]
             + [(_get(truth[m.truth], "x"), _get(truth[m.truth], "y"), WRONG_TOP) for m in score.wrong_top])
    for img in (left, right):
        for x, y, color in marks:
            cv2.circle(img, (round(x), round(y)), ring, _bgr(color), thick, cv2.LINE_AA)
    for img, text in ((left, "ground truth"), (right, "detector")):
        cv2.putText(img, text, (round(10 * k), round(28 * k)), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * k,
                    (255, 255, 255), max(1, round(2 * k)), cv2.LINE_AA)
    pair = np.hstack([left, np.full((h, max(2, round(4 * k)), 3), 255, np.uint8), right])
    if pair.shape[1] > max_width:
        f = max_width / pair.shape[1]
        pair = cv2.resize(pair, (max_width, round(pair.shape[0] * f)), interpolation=cv2.INTER_AREA)
    return pair


def write_failure_picture(path, image, truth, tangles, score) -> None:
    import cv2

    from tangle_viz.imageio import atomic_path

    suffix = Path(path).suffix.lower()
    quality = [cv2.IMWRITE_JPEG_QUALITY, 85] if suffix in (".jpg", ".jpeg") else []
    ok, data = cv2.imencode(suffix, failure_picture(image, truth, tangles, score), quality)
    if not ok:
        raise OSError(f"cannot encode {path}")
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data.tobytes())


def write_review_recording(path, image, name: str, params, method, truth, score, tangles) -> bool:
    """Write the full trace of one image plus its ground truth to `path` (atomically).

    Returns whether the traced run found the same tangles as the scored run.
    """
    import detector

    from tangle_viz.viz.stream import ImageRecording, Stream

    stream = Stream(Path(path), blueprint=review_blueprint())
    try:
        rec = ImageRecording(stream, name, params, method, own_stream=False)
        traced = detector.detect(image, params, rec.trace, method=method)
        log_truth(stream.rec, truth, tangles, score, rec.trace.image_index, rec.trace.first_step,
                  scale=math.hypot(*image.shape[:2][::-1]) / 800.0)
        stream.advance(rec.trace)
    except BaseException:
        stream.discard()
        raise
    stream.close()
    return tuple(traced.tangles) == tuple(tangles)


# --- the index ----------------------------------------------------------------------------------

def badness_key(row: dict):
    """Worst first: most errors, then lowest F1, then the image name."""
    f1 = row.get("f1")
    return (-row["errors"], 1.0 if f1 is None else f1, row["image"])


def write_index(review_dir, rows: list[dict], meta: dict) -> list[dict]:
    """index.json and index.md over the rows that have a review recording, worst first.

    Recordings listed by an earlier index but not by this one are deleted, so the folder
    holds only this run's failures.
    """
    d = Path(review_dir)
    failures = sorted((r for r in rows if r.get("review")), key=badness_key)
    entries = [{
        "rank": k + 1, "recording": r["review"], "image": r["image"], "errors": r["errors"],
        "missed": r["fn"], "false": r["fp"], "wrong_top": r["wrong_top"], "true_crossings": r["n_truth"],
        "tangles": r["n_tangles"], "f1": r["f1"], "picture": r.get("picture"),
    } for k, r in enumerate(failures)]
    old = d / INDEX_JSON
    if old.is_file():
        try:
            stale = {e.get(k) for e in json.loads(old.read_text()).get("failures", [])
                     for k in ("recording", "picture")}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            stale = set()
        for name in stale - {e.get(k) for e in entries for k in ("recording", "picture")}:
            if isinstance(name, str) and Path(name).name == name and name.endswith((".rrd", ".png", ".jpg")):
                (d / name).unlink(missing_ok=True)  # only files of our own earlier index, in the folder
    write_json_atomic(d / INDEX_JSON, {**meta, "failures": entries})
    write_text_atomic(d / INDEX_MD, index_markdown(entries, meta))
    return entries


def index_markdown(entries, meta) -> str:
    lines = [
        "# Failure cases",
        "",
        f"Data set `{meta.get('dataset', '?')}`, method `{meta.get('method', '?')}`, "
        f"matching radius {meta.get('match_radius_at_640x480', '?')} px at 640x480. "
        f"{len(entries)} of {meta.get('images', '?')} images have a missed crossing, a false tangle or a "
        "wrong strand on top; the worst come first.",
        "",
        "Open one with `tangle-viz view RECORDING`, or step through them all with `tangle-viz review DIR`.",
        "In each recording the tab *truth vs result* shows the ground truth (blue; bold = strand on top) "
        "beside the detector's tangles (green = on top); rings mark missed (red), false (orange) and "
        "wrong-top (violet) crossings. The second tab is the detector's full trace.",
        "",
        "| rank | errors | missed | false | wrong top | truth | tangles | F1 | image | recording |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for e in entries:
        f1 = "-" if e["f1"] is None else f"{e['f1']:.2f}"
        lines.append(f"| {e['rank']} | {e['errors']} | {e['missed']} | {e['false']} | {e['wrong_top']} | "
                     f"{e['true_crossings']} | {e['tangles']} | {f1} | `{e['image']}` | [{e['recording']}]"
                     f"({e['recording']}) |")
    pictures = [e for e in entries if e.get("picture")]
    if pictures:
        lines += ["", "## Pictures (truth left, detector right)", ""]
        for e in pictures:
            lines += [f"### {e['rank']}. `{Path(e['image']).name}`: {e['missed']} missed, {e['false']} false, "
                      f"{e['wrong_top']} wrong top", "", f"![{e['image']}]({e['picture']})", ""]
    return "\n".join(lines) + "\n"


def read_index(review_dir) -> dict:
    path = Path(review_dir) / INDEX_JSON
    if not Path(review_dir).is_dir():
        raise InputError(f"{review_dir}: no such folder")
    try:
        data = json.loads(path.read_text())
        failures = data["failures"]
        if not isinstance(failures, list):
            raise TypeError
    except FileNotFoundError:
        raise InputError(f"{path}: not found (write one with 'tangle-viz eval DATASET --review DIR')") from None
    except (OSError, ValueError, KeyError, TypeError):
        raise InputError(f"{path}: not a review index") from None
    return data


# --- tangle-viz review DIR ------------------------------------------------------------------------

def review_main(argv) -> int:
    from tangle_viz.commands.args import Parser

    p = Parser(prog="tangle-viz review",
               description="List the failure cases 'tangle-viz eval --review DIR' wrote and step through them "
                           "in the viewer, worst first.")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--list", action="store_true", help="only print the list and how to open each recording")
    p.add_argument("--start", type=int, default=1, metavar="RANK", help="first rank to show (default: 1, the worst)")
    p.add_argument("--bind", default="127.0.0.1", help="address the web viewer binds (default: %(default)s)")
    args = p.parse_args(argv)
    data = read_index(args.dir)
    failures = [e for e in data["failures"] if e.get("rank", 0) >= args.start]
    root = Path(args.dir)
    print(f"{len(data['failures'])} failure case(s) in {root} "
          f"(data set {data.get('dataset', '?')}, method {data.get('method', '?')})")
    for e in failures:
        print(f"{e['rank']:4d}. {e['errors']} error(s): {e['missed']} missed, {e['false']} false, "
              f"{e['wrong_top']} wrong top  {e['image']}  ->  {root / e['recording']}")
    if not failures:
        return 0
    interactive = sys.stdin.isatty() and sys.stdout.isatty()
    try:
        from tangle_viz.viz import webview
    except ImportError:
        webview = None
    if args.list or not interactive or webview is None or not hasattr(webview, "serve_recording"):
        print(f"open one with: tangle-viz view {root / failures[0]['recording']}")
        return 0
    for k, e in enumerate(failures):
        path = root / e["recording"]
        if not path.is_file():
            print(f"missing recording {path}, skipped", file=sys.stderr)
            continue
        with webview.serve_recording(path, bind=args.bind) as viewer:
            print(f"[{e['rank']}/{len(data['failures'])}] {e['image']}: {viewer.url}", flush=True)
            last = k == len(failures) - 1
            try:
                answer = input("Enter: stop > " if last else "Enter: next, q: quit > ")
            except EOFError:
                answer = "q"
        if answer.strip().lower().startswith("q"):
            break
    return 0
