"""`tangle-viz detect IMAGE [IMAGE ...]`: tangles as JSON Lines, optionally recorded to Rerun."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import detector

from .argparse_util import Parser, add_params_options
from .config import build_params
from .errors import InputError, UsageError
from .imageio import atomic_path, read_image
from .report import dumps, error_record, result_record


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
    out.add_argument("--connect", metavar="URL", help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    out.add_argument("--bind", default="127.0.0.1", help="address --serve binds (default: %(default)s)")
    return p


def main(argv) -> int:
    args = parser().parse_args(argv)
    params = build_params(args.config, args.set, args.color)
    method = args.method or detector.DEFAULT_METHOD
    if method not in detector.METHODS:
        raise UsageError(f"unknown method {method!r}: choose from {', '.join(detector.METHODS)}")
    mask = None
    if args.mask:
        try:
            mask = read_image(args.mask)
        except InputError as e:
            raise UsageError(f"--mask {e}") from None

    if args.save or args.record or args.serve or args.spawn or args.connect:
        from . import recording  # rerun is imported only when a recording is wanted

        sinks = recording.sinks_from_args(args, params, method)
    else:
        sinks = _NoRecording()
    failed = 0
    with _json_out(args.json) as out:
        for index, path in enumerate(args.images):
            rec = None
            try:
                image = read_image(path)
                rec = sinks.begin(index, path)
                trace = rec.trace if rec else None
                t0 = time.perf_counter()
                result = detector.detect(image, params, trace, method=method, mask=mask)
                elapsed = (time.perf_counter() - t0) * 1000
                record = result_record(path, result, params, elapsed)
                if rec:
                    rec.finish(result)
            except (InputError, ValueError) as e:
                msg = str(e) if str(e).startswith(str(path)) else f"{path}: {e}"
                print(f"tangle-viz detect: error: {msg}", file=sys.stderr)
                record = error_record(path, msg)
                failed += 1
                if rec:
                    rec.abandon()
            out.write(dumps(record) + "\n")
            out.flush()
    sinks.close()
    return 1 if failed else 0


class _NoRecording:
    def begin(self, index, path):
        return None

    def close(self):
        pass


class _json_out:
    """stdout, or a file that appears under its name only once every line is written."""

    def __init__(self, where: str):
        self.where = where

    def __enter__(self):
        if self.where == "-":
            return sys.stdout
        self._ctx = atomic_path(Path(self.where))
        self._tmp = self._ctx.__enter__()
        self._fh = open(self._tmp, "w")
        return self._fh

    def __exit__(self, *exc):
        if self.where == "-":
            return False
        self._fh.close()
        return self._ctx.__exit__(*exc)
