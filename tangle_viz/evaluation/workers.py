"""The worker processes of `eval --jobs N` and `sweep --jobs N`, and starting eval's before this
process's imports.

A fresh worker takes about 0.25 s of a core to start: an interpreter importing numpy, OpenCV
and the detector. The command line (`tangle_viz.cli`) starts them first thing (`start_early`),
so that they import while this process imports the same and loads the data set, rather than
after; `evaluate._map` then takes them (`claim`). This module imports nothing heavy itself.

Each worker has a pipe of its own to this process: tasks (a function and its arguments) go one
way, (True, value) or (False, exception) come back the other, and nothing is shared between
workers. eval keeps each worker two images ahead (`AHEAD`), so that none waits while the parent
runs an image of its own; sweep gives each one trial at a time. The parent knows which tasks a
worker holds: a worker that dies (killed, out of memory, a crash in native code) closes its
pipe, the parent sees it at once, and the task it was on fails (`WorkerDied`: eval's image or
sweep's trial is an error row) while the others it held go back to be run. With one queue
shared by all, a worker killed while it waited on the queue held the queue's lock for ever,
and eval hung; with multiprocessing's Pool, a dead worker's task never ended, and sweep hung.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing import connection as mp_connection

# One thread per worker: N workers that each start a BLAS and an OpenCV thread per core
# oversubscribe the machine, and spinning BLAS threads then slow everything down many-fold.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_QUIET_TRACKER = "ignore::UserWarning:multiprocessing.resource_tracker"


AHEAD = 2  # eval's jobs a worker holds: the one it runs and the next, sent while it runs
STOP_WAIT_S = 10.0  # s: how long `Workers.stop` waits for a worker to end before it kills it


class WorkerDied(RuntimeError):
    """A worker process ended while it ran a task."""


@dataclass
class Worker:
    process: object  # multiprocessing Process
    conn: object  # this end of the worker's pipe
    held: deque = field(default_factory=deque)  # the tags of the tasks sent, the one it runs first

    def give(self, tag, fn, *args) -> bool:
        """Send the worker `fn(*args)` to run, known here by `tag`; False if it could not take it
        (it died)."""
        try:
            self.conn.send((fn, args))
        except OSError:
            return False
        self.held.append(tag)
        return True

    def ended(self) -> str:
        """How the process ended, in words ("killed by signal 9 (SIGKILL)", "exit code 1")."""
        self.process.join(5)
        code = self.process.exitcode
        if code is None:
            return "no answer"
        if code < 0:
            return f"killed by signal {-code} ({signal.Signals(-code).name})"
        return f"exit code {code}"


@dataclass
class Workers:
    workers: list  # Worker
    initializer: object  # what each runs before its first task (a module-level function)

    @property
    def count(self) -> int:
        return len(self.workers)

    def add(self) -> Worker:
        """One more fresh worker (sweep replaces one that died with it)."""
        w = _spawn(self.initializer)
        self.workers.append(w)
        return w

    def results(self, timeout: float | None):
        """(worker, tag, value, error) for each task done within `timeout` seconds (None: until
        one is): error is the task's exception, or `WorkerDied` for the task a worker was running
        when it died. The tasks a dead worker held but had not started come back as (None, tag,
        None, None), to be given again; the worker is left out from then on."""
        busy = {w.conn: w for w in self.workers if w.held}
        for conn in mp_connection.wait(list(busy), timeout):
            w = busy[conn]
            try:
                ok, value = conn.recv()
            except (EOFError, OSError):
                self.workers.remove(w)
                w.conn.close()
                lost, *rest = w.held
                yield w, lost, None, WorkerDied(f"its worker process died ({w.ended()})")
                for tag in rest:
                    yield None, tag, None, None
                continue
            yield (w, w.held.popleft(), value, None) if ok else (w, w.held.popleft(), None, value)

    def busy(self) -> bool:
        return any(w.held for w in self.workers)

    def stop(self) -> None:
        """End the workers at once: idle ones exit, busy ones are interrupted. Each pipe is closed
        first, so that an idle worker's read ends: SIGTERM alone does not wake it where the kernel
        hands the signal to another of its threads (OpenCV's), and the join waited for ever (seen
        once in a full test run). A worker still there after `STOP_WAIT_S` is killed."""
        for w in self.workers:
            w.conn.close()
            if w.process.is_alive():
                w.process.terminate()
        for w in self.workers:
            w.process.join(STOP_WAIT_S)
            if w.process.is_alive():
                w.process.kill()
                w.process.join()


def start(count: int, initializer=None) -> Workers:
    """`count` fresh worker processes, each waiting on its own pipe for tasks; `initializer`
    (default: eval's, which imports the detector) runs in each first."""
    init = _init_eval if initializer is None else initializer
    return Workers([_spawn(init) for _ in range(count)], init)


def _spawn(initializer) -> Worker:
    """A fresh process ("spawn": a forked child would inherit rerun's threads, locks half-held)."""
    ctx = mp.get_context("spawn")
    _quiet_tracker()  # before the pipes: the tracker starts with the first process
    here, there = ctx.Pipe()
    with _born_quiet():
        process = ctx.Process(target=_serve, args=(os.getpid(), there, initializer), daemon=True)
        process.start()
    there.close()  # the worker's end lives in the worker: its death closes the pipe
    return Worker(process, here)


@contextmanager
def _born_quiet():
    """Processes started inside are born with one BLAS thread and ignoring Ctrl-C: Ctrl-C is
    the parent's to handle, and a worker born with SIGINT ignored keeps it ignored (Python then
    installs no handler), so one still importing prints no traceback."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS if saved[k] is None})
    main_thread = threading.current_thread() is threading.main_thread()
    sigint = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
    try:
        yield
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, sigint)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)


def _quiet_tracker() -> None:
    """Children get this process's -W options: after a `kill -9` of this process, its resource
    tracker cleans up the semaphores it left, and need not warn about them on stderr."""
    if _QUIET_TRACKER not in sys.warnoptions:
        sys.warnoptions.append(_QUIET_TRACKER)


def die_with_parent(parent_pid: int) -> None:
    """In a worker: end (SIGTERM) when the parent process ends, however it ends, even by SIGKILL:
    an orphan would hold the job queue's pipe, the resource tracker and its memory (after
    `kill -9` of eval, one was alive 12 minutes later). Linux prctl(PR_SET_PDEATHSIG); elsewhere nothing."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
            return
    except (OSError, AttributeError):
        return
    if os.getppid() != parent_pid:  # the parent ended before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def init_trial_worker() -> None:
    """The initializer of `sweep --jobs N`'s workers."""
    from tangle_viz.memory import keep_freed_memory

    keep_freed_memory()


def cores() -> int:
    """The cores this process may run on (its affinity, which a container or `taskset` narrows)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def capped(jobs: int | None, command: str) -> int | None:
    """`--jobs` at most the cores: more processes than cores only share them (and each costs
    its memory); a one-line note on stderr says so."""
    n = cores()
    if jobs is None or jobs <= n:
        return jobs
    print(f"tangle-viz {command}: --jobs {jobs} capped at {n}, the cores this process may use", file=sys.stderr)
    return n


_early: Workers | None = None


def start_early(argv: list[str]) -> None:
    """Start `eval`'s workers now if its arguments ask for two or more processes (`--jobs N`,
    no `--cluster`) and the data set, the first argument, exists: workers are not started for
    arguments that are certainly wrong. Anything unclear is left to the command's own parser,
    without workers; the count is capped at the cores as the command caps it (`capped`)."""
    global _early
    jobs = _jobs_option(argv)
    if jobs is None or not argv or argv[0].startswith("-") or not os.path.exists(argv[0]):
        return
    if min(jobs, cores()) >= 2 and not any(a == "--cluster" or a.startswith("--cluster=") for a in argv):
        _early = start(min(jobs, cores()) - 1)


def _jobs_option(argv: list[str]) -> int | None:
    value = None
    for i, a in enumerate(argv):
        if a == "--":
            break
        if a == "--jobs" and i + 1 < len(argv):
            value = argv[i + 1]
        elif a.startswith("--jobs="):
            value = a.split("=", 1)[1]
    try:
        return int(value) if value is not None else None
    except ValueError:
        return None


def claim(count: int) -> Workers | None:
    """The early workers if there are `count` of them (else they are stopped): at most once."""
    global _early
    early, _early = _early, None
    if early is not None and early.count != count:
        early.stop()
        early = None
    return early


def discard() -> None:
    """Stop early workers nobody claimed (the command failed, or ran in one process)."""
    global _early
    early, _early = _early, None
    if early is not None:
        early.stop()


# --- in a worker ---------------------------------------------------------------------------------

_busy = False  # a worker is running a job


def _serve(parent_pid, conn, initializer):
    """A worker's whole life: the next task from its pipe, (True, its value) or (False, its
    exception) back, until the pipe closes. Ctrl-C is the parent's to handle. The parent's
    `terminate` (SIGTERM), or its end, unwinds a busy worker like an interrupt, so a review
    recording it was writing is discarded, not left behind; an idle worker just exits."""
    global _busy
    die_with_parent(parent_pid)  # first: an orphan still importing ends too
    from tangle_viz import testhook

    initializer()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_terminate)
    taken = 0
    while True:
        try:
            fn, args = conn.recv()
        except (EOFError, OSError):
            return
        taken += 1
        testhook.pause_point(taken, testhook.WORKER_ENV)  # tests only
        _busy = True
        try:
            answer = True, fn(*args)
        except KeyboardInterrupt:
            os._exit(1)  # cleaned up on the way here; the parent is stopping the workers
        except Exception as e:
            answer = False, e
        finally:
            _busy = False
        try:
            conn.send(answer)
        except OSError:  # the parent closed the pipe: it is stopping the workers
            return
        except Exception as e:  # a value that does not pickle
            conn.send((False, RuntimeError(f"the worker could not send its answer back ({type(e).__name__}: {e})")))


def _init_eval():
    """eval's workers: the heavy imports, here in the worker (this is the start they overlap);
    one thread for OpenCV."""
    import cv2

    from tangle_viz.evaluation import evaluate  # noqa: F401  (numpy, OpenCV, the detector: ready for the first job)
    from tangle_viz.memory import keep_freed_memory

    cv2.setNumThreads(1)
    keep_freed_memory()


def _on_terminate(signum, frame):
    if _busy:
        raise KeyboardInterrupt
    os._exit(1)
