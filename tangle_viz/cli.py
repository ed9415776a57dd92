"""`tangle-viz`: the command line. Each subcommand lives in its own module and takes argv."""

from __future__ import annotations

import importlib
import sys

from .errors import InputError, UsageError

# name -> (module, function, one-line help). Modules are imported only when used.
COMMANDS = {
    "detect": ("tangle_viz.detect_cmd", "main", "find the tangles in images, write JSON Lines and recordings"),
    "view": ("tangle_viz.view_cmd", "main", "open or serve a saved recording in the Rerun viewer"),
    "demo": ("tangle_viz.demo", "main", "run on the built-in example and write recordings/demo.rrd"),
    "params": ("tangle_viz.params_cmd", "main", "print every parameter (or --write FILE.toml)"),
}


def usage() -> str:
    lines = ["usage: tangle-viz COMMAND [ARGS]", "", "commands:"]
    lines += [f"  {name:<9} {help_}" for name, (_, _, help_) in COMMANDS.items()]
    lines += ["", "tangle-viz COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"tangle-viz: error: unknown command {name!r} (one of: {', '.join(COMMANDS)})", file=sys.stderr)
        return 2
    module, func, _ = COMMANDS[name]
    try:
        return int(getattr(importlib.import_module(module), func)(rest) or 0)
    except UsageError as e:
        print(f"tangle-viz {name}: error: {e}", file=sys.stderr)
        return 2
    except InputError as e:
        print(f"tangle-viz {name}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"tangle-viz {name}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    sys.exit(main())
