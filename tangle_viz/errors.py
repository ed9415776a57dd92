"""Errors the CLI turns into one line on stderr and an exit code, and how names are shown in them."""

import os
import re


class UsageError(Exception):
    """Bad arguments, options, colours, parameters or config: exit code 2."""


class InputError(Exception):
    """One input cannot be used (missing, not an image, truncated, ...): reported per image."""


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived. A KeyboardInterrupt, so that the same cleanup runs as for
    Ctrl-C: temporary files are removed and nothing half-written is left under a final name."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


# control characters (C0, DEL, C1) and the Unicode line and paragraph separators: any of them
# in a message would break its one line, or reach the terminal as a command
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def shown(path) -> str:
    """A file name as a message shows it: as it is, or quoted with its control characters
    escaped (Python's repr) when it holds any, so that `a<newline>b.png` cannot split a
    one-line error in two (and cannot be mistaken for two names)."""
    text = os.fsdecode(path) if isinstance(path, bytes) else str(path)
    return repr(text) if _CONTROL.search(text) else text


def one_line(message: str) -> str:
    """`message` with any control character escaped: what the CLI prints is one line whatever
    a name, a value or a library's text put into it."""
    return _CONTROL.sub(lambda m: repr(m.group())[1:-1], str(message))
