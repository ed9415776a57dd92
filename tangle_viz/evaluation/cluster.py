"""`--cluster tcp://HOST:PORT`: batch work on a dask.distributed cluster (`sweep`, `eval`).

The one place that imports `distributed` (the optional extra `tangle-viz[dask]`). It checks
the address, connects with a timeout, turns what can go wrong there into one-line
UsageErrors, hands out tasks and cancels the pending ones when the caller stops early
(Ctrl-C). The workers need tangle-viz installed and the data set at the same paths.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging

from tangle_viz.errors import InputError, UsageError

# A refused port is retried until this runs out, so an unreachable scheduler is reported
# only after it: long enough for a busy scheduler to answer, short enough to wait for.
CONNECT_TIMEOUT_S = 10
SCHEMES = ("tcp", "tls", "ws", "wss")
_END = object()


def check_address(address: str) -> None:
    """A UsageError unless `address` is SCHEME://HOST:PORT; nothing is contacted."""
    scheme, sep, rest = address.partition("://")
    host, colon, port = rest.rpartition(":")
    if not (sep and scheme in SCHEMES and colon and host and port.isdigit() and 0 < int(port) < 65536):
        raise UsageError(f"--cluster {address!r}: expected tcp://HOST:PORT")


def _distributed():
    try:
        import distributed
    except ImportError:
        raise UsageError("--cluster needs dask.distributed: pip install 'tangle-viz[dask]'") from None
    return distributed


def check(address: str) -> None:
    """Everything about `--cluster ADDR` that can be said before connecting."""
    check_address(address)
    _distributed()


class Cluster:
    """A client connected to the scheduler at `address`; a context manager that closes it."""

    def __init__(self, address: str):
        check(address)
        self._d = _distributed()
        self.address = address
        # it logs a lost scheduler as tracebacks; the caller says what happened in one line
        logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
        try:
            self.client = self._d.Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as e:
            raise UsageError(f"--cluster {address}: cannot connect ({' '.join(str(e).split())})") from None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        # the scheduler forgets the tasks of a client that leaves, so this also cancels
        self.client.close()

    def threads(self) -> int:
        """Worker threads on the cluster now (0 while no worker has joined)."""
        return sum(self.client.nthreads().values())

    def scatter(self, obj):
        """`obj` copied to every worker once; pass the result to `submit` instead of `obj`."""
        [future] = self.client.scatter([obj], broadcast=True, hash=False)
        return future

    def submit(self, fn, *args):
        # not pure: the same arguments may be meant to run again (timings differ)
        return self.client.submit(fn, *args, pure=False)

    def wait_first(self, futures) -> set:
        return set(self._d.wait(list(futures), return_when="FIRST_COMPLETED").done)

    def map_unordered(self, fn, items, limit: int | None = None):
        """`fn(item)` for every item as a task; yields (item, result, None) or, when the task
        raised on its worker (or the worker died), (item, None, exception), as they finish.

        At most `limit` tasks are out at once (None: all are submitted at once and the
        scheduler spreads them). Stopping early (closing the generator, Ctrl-C) cancels
        the tasks not yet done; losing the scheduler is an InputError."""
        items = iter(items)
        pending = {}
        finished = self._d.as_completed()

        def top_up():
            while limit is None or len(pending) < limit:
                item = next(items, _END)
                if item is _END:
                    return
                future = self.submit(fn, item)
                pending[future] = item
                finished.add(future)

        try:
            top_up()
            for future in finished:
                item = pending.pop(future)
                if future.status == "error":
                    yield item, None, future.exception()
                else:
                    try:
                        result = future.result()
                    except cf.CancelledError as e:  # the scheduler went away, or someone cancelled it
                        why = getattr(e, "reason", None) or "cancelled"
                        raise InputError(
                            f"--cluster {self.address}: a task was cancelled ({why}); "
                            "the scheduler stopped or lost this client?"
                        ) from None
                    yield item, result, None
                top_up()
        finally:
            if pending:
                # best effort: with the scheduler gone there is nothing left to cancel
                with contextlib.suppress(Exception):
                    self.client.cancel(list(pending), force=True)
