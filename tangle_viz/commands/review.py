"""`tangle-viz review DIR`: list the failure cases `tangle-viz eval --review DIR` wrote and step
through them in the viewer, worst first (`tangle_viz.evaluation.review`)."""

from __future__ import annotations

import sys
from pathlib import Path

from tangle_viz.commands.args import Parser
from tangle_viz.evaluation.review import read_index


def main(argv) -> int:
    p = Parser(
        prog="tangle-viz review",
        description="List the failure cases 'tangle-viz eval --review DIR' wrote and step through them "
        "in the viewer, worst first.",
    )
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--list", action="store_true", help="only print the list and how to open each recording")
    p.add_argument("--start", type=int, default=1, metavar="RANK", help="first rank to show (default: 1, the worst)")
    p.add_argument("--bind", default="127.0.0.1", help="address the web viewer binds (default: %(default)s)")
    args = p.parse_args(argv)
    data = read_index(args.dir)
    failures = [e for e in data["failures"] if e.get("rank", 0) >= args.start]
    root = Path(args.dir)
    print(
        f"{len(data['failures'])} failure case(s) in {root} "
        f"(data set {data.get('dataset', '?')}, method {data.get('method', '?')})"
    )
    for e in failures:
        print(
            f"{e['rank']:4d}. {e['errors']} error(s): {e['missed']} missed, {e['false']} false, "
            f"{e['wrong_top']} wrong top  {e['image']}  ->  {root / e['recording']}"
        )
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
