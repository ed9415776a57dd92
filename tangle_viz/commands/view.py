"""`tangle-viz view RECORDING.rrd`: open a saved recording.

With a display, the native viewer opens it; on a headless machine (or with --web) the bundled
web viewer serves it on 127.0.0.1 and the URL is printed. Ctrl-C stops the server.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from tangle_viz.commands.args import Parser, port_number
from tangle_viz.errors import InputError, Terminated, UsageError


def main(argv) -> int:
    p = Parser(prog="tangle-viz view", description="Open or serve a saved recording in the Rerun viewer.")
    p.add_argument("recording", metavar="RECORDING.rrd")
    p.add_argument("--web", action="store_true", help="serve in the web viewer even where there is a display")
    p.add_argument("--native", action="store_true", help="open the native viewer (needs a display)")
    p.add_argument("--bind", default="127.0.0.1", help="address the web viewer binds (default: %(default)s)")
    p.add_argument("--port", type=port_number, help="gRPC port the recording streams from (default: a free one)")
    p.add_argument("--web-port", type=port_number, help="HTTP port of the viewer page (default: a free one)")
    args = p.parse_args(argv)
    if args.port is not None and args.port == args.web_port:
        raise UsageError(f"--port and --web-port are both {args.port}: the viewer needs two ports")
    rrd = Path(args.recording)
    if not rrd.is_file():
        raise UsageError(f"{rrd}: no such recording")
    from tangle_viz.viz import webview
    from tangle_viz.viz.rrdio import recording_problem

    try:
        problem = recording_problem(rrd)
    except OSError as e:
        problem = f"cannot read ({(e.strerror or str(e)).lower()})"
    if problem:  # the viewer would serve it and say so only in its own log
        raise InputError(f"{rrd}: {problem}")

    if args.native or (not args.web and os.environ.get("DISPLAY")):
        return subprocess.call([str(webview.rerun_executable()), str(rrd)])
    try:
        viewer = webview.serve_recording(rrd, port=args.port, web_port=args.web_port, bind=args.bind)
    except ValueError as e:
        raise UsageError(str(e)) from None
    except (RuntimeError, TimeoutError) as e:  # the viewer did not start (a port in use, ...)
        raise InputError(f"{rrd}: cannot serve ({e})") from None
    with viewer:
        print(f"serving {rrd} at {viewer.url}", flush=True)
        print("press Ctrl-C to stop", file=sys.stderr, flush=True)
        try:
            while viewer.process.poll() is None:
                time.sleep(0.5)
        except Terminated:
            raise  # SIGTERM: the exit code says so (143), as for every command
        except KeyboardInterrupt:
            pass  # Ctrl-C is how a served viewer is stopped
    return 0
