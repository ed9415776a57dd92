"""A fixed point for tests to signal a run at, so that no test races a process's timing.

`TANGLE_VIZ_TEST_PAUSE_AFTER=N:PATH` (never set in normal use): once the Nth image (`detect`,
`eval`) or trial (`sweep`) is done, the command writes its pid to PATH and waits there (up to a
minute) for the test's signal. `TANGLE_VIZ_TEST_EARLY_SIGINT=1`: the command line sends itself
Ctrl-C before its own imports (`tangle_viz.cli`, which cannot import this module that early)."""

from __future__ import annotations

import os
import time
from pathlib import Path

ENV = "TANGLE_VIZ_TEST_PAUSE_AFTER"


def pause_point(done: int) -> None:
    spec = os.environ.get(ENV)
    if not spec:
        return
    count, _, ready = spec.partition(":")
    if done != int(count):
        return
    Path(ready).write_text(str(os.getpid()))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # a signal's handler runs here (Ctrl-C, SIGTERM raise)
        time.sleep(0.01)
