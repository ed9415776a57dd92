"""Failure-case review: which images the detector got wrong, and an index of them.

`summary_markdown` says what went wrong in one image (missed, false and wrong-top crossings).
`write_index` writes ``index.json`` and ``index.md`` sorted worst first (most missed + false +
wrong-top errors, then lowest F1); `read_index` reads it back. The recording and the picture of
each failure are drawn by `tangle_viz.viz.review_view`; ``tangle-viz review DIR``
(`tangle_viz.commands.review`) steps through them.
"""

from __future__ import annotations

import json
from pathlib import Path

from tangle_viz.errors import InputError, UsageError, shown
from tangle_viz.imageio import write_json_atomic, write_text_atomic

INDEX_JSON = "index.json"
INDEX_MD = "index.md"


def _get(obj, name, default=None):
    return obj.get(name, default) if isinstance(obj, dict) else getattr(obj, name, default)


# --- what went wrong -------------------------------------------------------------------------


def summary_markdown(truth, tangles, score) -> str:
    lines = [
        f"**{score.errors} error(s)**: {len(score.missed)} missed, {len(score.false)} false, "
        f"{len(score.wrong_top)} wrong strand on top; {score.n_truth} true crossings, "
        f"{score.n_tangles} tangles, matching radius {score.radius_px:.1f} px",
        "",
    ]
    for i in score.missed:
        t = truth[i]
        lines.append(f"- missed truth {i + 1} at ({_get(t, 'x'):.0f}, {_get(t, 'y'):.0f})")
    for j in score.false:
        t = tangles[j]
        lines.append(
            f"- false tangle {j + 1} at ({t.x:.0f}, {t.y:.0f}), confidence {t.confidence:.2f}, "
            f"pass {t.pass_name}, {len(t.passes)} passes"
        )
    for m in score.wrong_top:
        t, d = truth[m.truth], tangles[m.tangle]
        lines.append(
            f"- wrong top at ({_get(t, 'x'):.0f}, {_get(t, 'y'):.0f}): true over "
            f"{_get(t, 'over_angle_deg'):.0f} deg / under {_get(t, 'under_angle_deg'):.0f} deg, "
            f"detector over {d.over_angle_deg:.0f} deg / under {d.under_angle_deg:.0f} deg "
            f"(confidence {d.confidence:.2f})"
        )
    return "\n".join(lines) + "\n"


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
    entries = [
        {
            "rank": k + 1,
            "recording": r["review"],
            "image": r["image"],
            "errors": r["errors"],
            "missed": r["fn"],
            "false": r["fp"],
            "wrong_top": r["wrong_top"],
            "true_crossings": r["n_truth"],
            "tangles": r["n_tangles"],
            "f1": r["f1"],
            "picture": r.get("picture"),
        }
        for k, r in enumerate(failures)
    ]
    old = d / INDEX_JSON
    if old.is_file():
        try:
            stale = {
                e.get(k) for e in json.loads(old.read_text()).get("failures", []) for k in ("recording", "picture")
            }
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
        f"Data set `{meta.get('dataset', '?')}`, method `{meta.get('method', '?')}`"
        + (", each image's own wire labels given as the mask" if meta.get("mask_from_truth") else "")
        + f", matching radius {meta.get('match_radius_at_640x480', '?')} px at 640x480. "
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
        lines.append(
            f"| {e['rank']} | {e['errors']} | {e['missed']} | {e['false']} | {e['wrong_top']} | "
            f"{e['true_crossings']} | {e['tangles']} | {f1} | `{e['image']}` | [{e['recording']}]"
            f"({e['recording']}) |"
        )
    pictures = [e for e in entries if e.get("picture")]
    if pictures:
        lines += ["", "## Pictures (truth left, detector right)", ""]
        for e in pictures:
            lines += [
                f"### {e['rank']}. `{Path(e['image']).name}`: {e['missed']} missed, {e['false']} false, "
                f"{e['wrong_top']} wrong top",
                "",
                f"![{e['image']}]({e['picture']})",
                "",
            ]
    return "\n".join(lines) + "\n"


def read_index(review_dir) -> dict:
    path = Path(review_dir) / INDEX_JSON
    if not Path(review_dir).is_dir():  # bad usage (exit 2), as a data set that is not there
        raise UsageError(f"{review_dir}: no such folder")
    try:
        data = json.loads(path.read_text())
        failures = data["failures"]
        if not isinstance(failures, list) or not all(map(_is_entry, failures)):
            raise TypeError
    except FileNotFoundError:
        raise InputError(f"{shown(path)}: not found (write one with 'tangle-viz eval DATASET --review DIR')") from None
    except (OSError, ValueError, KeyError, TypeError, RecursionError):
        raise InputError(f"{shown(path)}: not a review index") from None
    return data


_COUNTS = ("rank", "errors", "missed", "false", "wrong_top")


def _is_entry(e) -> bool:
    """A failure case as write_index writes it: counts, the image and its recording."""
    return (
        isinstance(e, dict)
        and all(isinstance(e.get(k), int) and not isinstance(e.get(k), bool) for k in _COUNTS)
        and all(isinstance(e.get(k), str) and e.get(k) for k in ("image", "recording"))
    )
