"""An ArgumentParser whose errors become UsageError (one line, exit code 2)."""

from __future__ import annotations

import argparse
import math

from tangle_viz.errors import UsageError


class Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse would print usage and exit itself
        raise UsageError(message)


def int_at_least(lo: int):
    """An argparse `type` for whole numbers of at least `lo` (counts, seeds, job numbers)."""

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be at least {lo}: {v}")
        return v

    return parse


def method_name(name: str | None) -> str:
    """The method to run: `name`, or the default; an unknown name is bad usage."""
    import detector

    method = name or detector.DEFAULT_METHOD
    if method not in detector.METHODS:
        raise UsageError(f"unknown method {method!r}: choose from {', '.join(detector.METHODS)}")
    return method


def color_help() -> str:
    """The --color help, naming every colour name the detector knows."""
    from detector.common.color import NAMED_COLORS

    return f"colour of a wire of interest: #rrggbb or one of {', '.join(NAMED_COLORS)}; repeat for several"


def method_help() -> str:
    import detector

    others = [m for m in detector.METHODS if m != detector.DEFAULT_METHOD]
    return f"detection method: {detector.DEFAULT_METHOD} (the default) or {' or '.join(others)}"


def add_params_options(p: argparse.ArgumentParser, mask_help: str | None = None) -> None:
    """The options every command that runs the detector shares."""
    import detector

    p.add_argument("--color", action="append", default=[], metavar="C", help=color_help())
    p.add_argument("--mask", metavar="FILE", help=mask_help or "binary mask image (non-zero = wire) instead of colours")
    p.add_argument("--method", default=None, metavar="{" + ",".join(detector.METHODS) + "}", help=method_help())
    p.add_argument("--config", metavar="FILE.toml", help="parameters file (see 'tangle-viz params')")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override one parameter")


def whole_number_at_least(lo: int):
    """Like `int_at_least`, but a bad value is a UsageError of its own: the message names the
    value, not the option (`tangle-viz sweep`'s)."""

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise UsageError(f"not an integer: {text!r}") from None
        if v < lo:
            raise UsageError(f"must be at least {lo}: {v}")
        return v

    return parse


def port_number(text):
    """An argparse `type` for a TCP port, 1..65535."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 < v < 65536:
        raise argparse.ArgumentTypeError(f"a port is 1..65535, got {v}")
    return v


def non_negative_float(text):
    """An argparse `type` for a finite number of at least 0 (a radius in px)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be 0 or more: {text}")
    return v
