"""Seconds per stage, for `tangle-viz bench`: `detect(..., timings={})` fills the dict."""

from __future__ import annotations

import time


class Clock:
    """Adds the time since the previous lap to timings[stage]; does nothing without a dict."""

    def __init__(self, timings: dict | None):
        self.timings = timings
        self.last = time.perf_counter() if timings is not None else 0.0

    def lap(self, stage: str) -> None:
        if self.timings is not None:
            now = time.perf_counter()
            self.timings[stage] = self.timings.get(stage, 0.0) + now - self.last
            self.last = now
