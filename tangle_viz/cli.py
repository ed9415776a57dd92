"""`tangle-viz`: the command line. Each subcommand lives in its own module and takes argv."""

from __future__ import annotations

import os
import signal
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))


def _early_interrupt(signum, frame):
    """Ctrl-C before `main` runs (while the modules import): nothing is started yet, so one
    line and exit 130, not a KeyboardInterrupt traceback from inside an import."""
    os.write(2, f"tangle-viz: interrupted ({signal.Signals(signum).name})\n".encode())
    os._exit(128 + signum)


def _started_as_program() -> bool:
    """`tangle-viz ...`, `python -m tangle_viz` or `python -m tangle_viz.cli`: not an import by a caller."""
    first = os.path.abspath(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return os.path.basename(first) == "tangle-viz" or first in (
        os.path.join(_HERE, "__main__.py"),
        os.path.join(_HERE, "cli.py"),
    )


if _started_as_program():  # as early as can be: before the imports below and the command's
    signal.signal(signal.SIGINT, _early_interrupt)
    if os.environ.get("TANGLE_VIZ_TEST_EARLY_SIGINT"):  # tests: Ctrl-C at this point (tangle_viz.testhook)
        os.kill(os.getpid(), signal.SIGINT)

import contextlib  # noqa: E402
import errno  # noqa: E402
import importlib  # noqa: E402
import threading  # noqa: E402

from tangle_viz.errors import InputError, Terminated, UsageError, one_line, shown  # noqa: E402
from tangle_viz.evaluation import workers  # noqa: E402
from tangle_viz.memory import keep_freed_memory  # noqa: E402

# name -> (module, function, one-line help). Modules are imported only when used.
COMMANDS = {
    "detect": ("tangle_viz.commands.detect", "main", "find the tangles in images, write JSON Lines and recordings"),
    "view": ("tangle_viz.commands.view", "main", "open or serve a saved recording in the Rerun viewer"),
    "demo": ("tangle_viz.commands.demo", "main", "run on the built-in example and write recordings/demo.rrd"),
    "params": ("tangle_viz.commands.params", "main", "print every parameter (or --write FILE.toml)"),
    "synth": (
        "tangle_viz.commands.synth",
        "main",
        "generate a TANGLED-style synthetic data set with exact ground truth",
    ),
    "eval": (
        "tangle_viz.commands.eval",
        "main",
        "measure the detector on a labelled data set (table, JSON, recordings)",
    ),
    "review": ("tangle_viz.commands.review", "main", "step through the failure cases 'eval --review DIR' wrote"),
    "sweep": (
        "tangle_viz.commands.sweep",
        "main",
        "evaluate a grid of parameter settings on a data set, plot the trade-offs",
    ),
    "compare": (
        "tangle_viz.commands.compare",
        "main",
        "run two parameter files on one image, side by side in one recording",
    ),
    "bench": (
        "tangle_viz.commands.bench",
        "main",
        "time the detector per stage and per image on one core (--json, --batch)",
    ),
}


def version() -> str:
    """The installed package's version (pyproject.toml), or the source tree's."""
    from tangle_viz import __version__

    return __version__


def usage() -> str:
    lines = ["usage: tangle-viz [--version] COMMAND [ARGS]", "", "commands:"]
    lines += [f"  {name:<9} {help_}" for name, (_, _, help_) in COMMANDS.items()]
    lines += ["", "tangle-viz COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv=None) -> int:
    program = argv is None  # run as the program (not called by a test or a script): owns the process
    argv = list(sys.argv[1:] if argv is None else argv)
    if sys.stderr is None:  # started with stderr closed: messages must not land in the JSON on stdout
        sys.stderr = open(os.devnull, "w")
    if sys.stdout is None:  # started with stdout closed: what goes there is an error, said in one line
        sys.stdout = _ClosedStdout()
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    if argv[0] in ("-V", "--version"):
        print(f"tangle-viz {version()}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"tangle-viz: error: unknown command {name!r} (one of: {', '.join(COMMANDS)})", file=sys.stderr)
        return 2
    module, func, _ = COMMANDS[name]
    keep_freed_memory()
    try:
        with _signals_as_interrupts():
            if program and signal.getsignal(signal.SIGINT) is _early_interrupt:
                signal.signal(signal.SIGINT, signal.default_int_handler)  # from here, Ctrl-C cleans up
            if name == "eval":  # its workers import while this process does (tangle_viz.evaluation.workers)
                workers.start_early(rest)
            return int(getattr(importlib.import_module(module), func)(rest) or 0)
    except UsageError as e:
        print(f"tangle-viz {name}: error: {one_line(e)}", file=sys.stderr)
        return 2
    except InputError as e:
        print(f"tangle-viz {name}: error: {one_line(e)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        signum = e.signum if isinstance(e, Terminated) else signal.SIGINT
        if program and threading.current_thread() is threading.main_thread():
            # decided: this process exits with 128 + signum. A Ctrl-C delivered late (Python resets
            # its handlers to the default at exit) would otherwise kill it by the signal instead
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        print(f"tangle-viz {name}: interrupted ({signal.Signals(signum).name})", file=sys.stderr)
        return 128 + signum
    except BrokenPipeError:
        # the reader went away (e.g. `| head`): stop quietly, and keep Python from
        # complaining when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as e:  # the file system refused an output (disk full, read-only, ...)
        where = f"{shown(e.filename)}: " if e.filename else ""
        print(f"tangle-viz {name}: error: {one_line(where + (e.strerror or str(e)).lower())}", file=sys.stderr)
        return 1
    finally:
        workers.discard()  # early workers the command did not take (it failed, or ran in one process)


class _ClosedStdout:
    """sys.stdout when the process started without one (`>&-`): writing is an OSError (EBADF),
    which `main` reports as one line, exit 1."""

    def write(self, text):
        raise OSError(errno.EBADF, "standard output is closed")

    def flush(self):
        pass

    def isatty(self):
        return False


@contextlib.contextmanager
def _signals_as_interrupts():
    """Turn SIGTERM and SIGHUP into `Terminated` (a KeyboardInterrupt) while a command runs,
    so that `kill` cleans up like Ctrl-C does. The previous handlers come back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return

    def interrupt(signum, frame):
        raise Terminated(signum)

    wanted = [signal.SIGTERM] + ([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])
    previous = {sig: signal.signal(sig, interrupt) for sig in wanted}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
