"""A fixed point for tests to signal a run at, so that no test races a process's timing.

`TANGLE_VIZ_TEST_PAUSE_AFTER=N:PATH` (never set in normal use): once the Nth image (`detect`,
`eval`) or trial (`sweep`) is done, the command writes its pid to PATH and waits there for the
test's signal, or until the test removes PATH (at most a minute). `eval`'s workers do the same
before their Nth image with `TANGLE_VIZ_TEST_WORKER_PAUSE`. `TANGLE_VIZ_TEST_EARLY_SIGINT=1`: the
command line sends itself Ctrl-C before its own imports (`tangle_viz.cli`, which cannot import this
module that early)."""

from __future__ import annotations

import os
import time
from pathlib import Path

ENV = "TANGLE_VIZ_TEST_PAUSE_AFTER"
WORKER_ENV = "TANGLE_VIZ_TEST_WORKER_PAUSE"


def pause_point(done: int, env: str = ENV) -> None:
    spec = os.environ.get(env)
    if not spec:
        return
    count, _, ready = spec.partition(":")
    if done != int(count):
        return
    part = Path(f"{ready}.{os.getpid()}.part")  # then renamed: a test never reads the file half written
    part.write_text(str(os.getpid()))
    os.replace(part, ready)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and os.path.exists(ready):  # signal handlers run here
        time.sleep(0.01)
