"""A one-line progress bar on stderr, for eval, sweep, synth and detect of many images.

On a terminal it redraws one line; elsewhere (a log file, a pipe) it writes a line per 10 % of
the work, or per step with `every_step`. `line(text)` prints a message above the bar.
"""

from __future__ import annotations

import sys
import time


def wanted(option: bool | None, stream=None) -> bool:
    """--progress / --no-progress (True / False), or by default only on a terminal."""
    if option is not None:
        return option
    stream = stream or sys.stderr
    return bool(getattr(stream, "isatty", lambda: False)())


class Progress:
    """A one-line progress bar on stderr; when stderr is not a terminal, a line per 10 % (or,
    with `every_step`, a line per step: sweep trials are few and slow)."""

    def __init__(
        self,
        total: int,
        enabled: bool = True,
        stream=None,
        width: int = 28,
        label: str = "eval",
        unit: str = "",
        every_step: bool = False,
    ):
        self.total, self.enabled, self.width = total, enabled, width
        self.label, self.unit, self.every_step = label, f" {unit}" if unit else "", every_step
        self.stream = stream or sys.stderr
        self.t0 = time.monotonic()
        self.tty = self.enabled and self.stream.isatty()
        self.last_decile = -1
        self.last_text = ""

    def update(self, done: int, note: str = "") -> None:
        if not self.enabled or not self.total:
            return
        elapsed = time.monotonic() - self.t0
        eta = elapsed / done * (self.total - done) if done else 0.0
        fill = int(self.width * done / self.total)
        text = (
            f"{self.label} [{'#' * fill}{'.' * (self.width - fill)}] {done}/{self.total}{self.unit} "
            f"{elapsed:.0f} s, ETA {eta:.0f} s  {note}"
        )
        self.last_text = text
        if self.tty:
            self.stream.write("\r" + text[:118].ljust(118))
            self.stream.flush()
        else:
            decile = 10 * done // self.total
            if self.every_step or decile != self.last_decile:
                self.last_decile = decile
                self.stream.write(text + "\n")
                self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()

    def line(self, text: str) -> None:
        """`text` on a line of its own, above the bar (which is drawn again under it)."""
        if self.tty and self.last_text:
            self.stream.write("\r" + text.ljust(118) + "\n" + "\r" + self.last_text[:118].ljust(118))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
