"""`tangle-viz detect IMAGE [IMAGE ...]`: tangles as JSON Lines, optionally recorded to Rerun."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import detector
from tangle_viz import memory
from tangle_viz.commands.args import Parser, add_params_options, method_name
from tangle_viz.config import build_params
from tangle_viz.errors import InputError, UsageError
from tangle_viz.imageio import atomic_path, read_image
from tangle_viz.report import dumps, error_record, result_record

DEFAULT_BIND = "127.0.0.1"  # servers listen on this machine only unless told otherwise


def parser() -> Parser:
    p = Parser(prog="tangle-viz detect", description="Find the tangles in images (Parmar's method and beyond).")
    p.add_argument("images", nargs="+", metavar="IMAGE")
    add_params_options(p)
    p.add_argument("--json", default="-", metavar="PATH|-", help="where the JSON Lines go (default: stdout)")
    out = p.add_argument_group("recording (Rerun)")
    out.add_argument("--save", metavar="FILE.rrd", help="write one recording holding every image")
    out.add_argument("--record", action="store_true", help="write recordings/<image name>.rrd for each image")
    out.add_argument("--serve", action="store_true", help="serve live in the bundled web viewer and print the URL")
    out.add_argument("--spawn", action="store_true", help="open the native viewer (needs a display)")
    out.add_argument(
        "--connect", metavar="URL", help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy"
    )
    out.add_argument(
        "--bind",
        default=DEFAULT_BIND,
        help="address --serve binds (default: %(default)s; anything else is reachable from the network)",
    )
    return p


def main(argv) -> int:
    args = parser().parse_args(argv)
    _check_bind(args)
    params = build_params(args.config, args.set, args.color)
    method = method_name(args.method)
    mask = None
    if args.mask:
        try:
            mask = read_image(args.mask, params.max_megapixels)
        except InputError as e:
            raise UsageError(f"--mask {e}") from None
    if args.json != "-":
        _check_output(args.json, "--json")
    if args.save:
        _check_output(args.save, "--save")

    failed = 0
    sinks = _NoRecording()
    rec = None
    try:
        if args.save or args.record or args.serve or args.spawn or args.connect:
            from tangle_viz.viz import stream as recording  # rerun is imported only when a recording is wanted

            sinks = recording.sinks_from_args(args, params, method)
        with _json_out(args.json) as out:
            for index, path in enumerate(args.images):
                notes = []  # warnings about this image
                try:
                    image = read_image(path, params.max_megapixels, notes)
                    rec = sinks.begin(index, path)
                    trace = rec.trace if rec else None
                    result = detector.detect(
                        image, params, trace, method=method, mask=mask, workspace=memory.workspace()
                    )
                    record = result_record(path, result)
                    notes += _size_warnings(result, params)
                    if rec:
                        rec.finish(result)
                except (InputError, ValueError) as e:
                    msg = str(e) if str(e).startswith(str(path)) else f"{path}: {e}"
                    print(f"tangle-viz detect: error: {msg}", file=sys.stderr)
                    record = error_record(path, msg)
                    failed += 1
                    if rec:
                        rec.abandon()
                rec = None
                for note in notes:
                    print(f"tangle-viz detect: warning: {path}: {note}", file=sys.stderr)
                if notes and "error" not in record:
                    record["warnings"] = record.get("warnings", []) + notes
                out.write(dumps(record) + "\n")
                out.flush()
        sinks.close()  # the shared recording appears under its name here
    except BaseException:
        # interrupted (Ctrl-C, SIGTERM) or failed: no recording may appear half-written
        if rec:
            rec.abandon()
        sinks.discard()
        raise
    return 1 if failed else 0


def _check_bind(args) -> None:
    """Serving on anything but loopback exposes the recording: only on request, and said aloud."""
    if args.bind == DEFAULT_BIND:
        return
    if not args.serve:
        raise UsageError(f"--bind {args.bind}: only used with --serve")
    from tangle_viz.viz.webview import is_loopback

    if not is_loopback(args.bind):
        print(
            f"tangle-viz detect: warning: --bind {args.bind}: the live viewer will be reachable from "
            "other machines, not only this one",
            file=sys.stderr,
        )


def _check_output(path: str, option: str) -> None:
    """Refuse an output path that cannot be written before any work is done."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {path}: is a directory")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise UsageError(f"{option} {path}: a part of the path is a file, not a folder") from None
    except OSError as e:
        raise UsageError(f"{option} {path}: cannot create its folder ({(e.strerror or str(e)).lower()})") from None
    if not os.access(p.parent, os.W_OK):
        raise UsageError(f"{option} {path}: its folder is not writable")


def _size_warnings(result, params) -> list[str]:
    if result.width < params.window_width or result.height < params.window_height:
        return [
            f"{result.width}x{result.height} px is smaller than one {params.window_width}x"
            f"{params.window_height} window: searched as one window clipped to the image"
        ]
    return []


class _NoRecording:
    def begin(self, index, path):
        return None

    def discard(self):
        pass

    def close(self):
        pass


@contextlib.contextmanager
def _json_out(where: str):
    """stdout, or a file that appears under its name only once every line is written."""
    if where == "-":
        yield sys.stdout
        return
    with atomic_path(Path(where)) as tmp, open(tmp, "w") as fh:
        yield fh
