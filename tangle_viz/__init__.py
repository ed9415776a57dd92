"""tangle-viz: the command line, evaluation and Rerun views around the `detector` package.

`tangle_viz.log_detection(rec, image, result_or_trace)` logs a detection into a Rerun recording
of your own (`tangle_viz.viz.api`); `tangle_viz.draw_result(image, result)` draws it as a picture
(`tangle_viz.annotate`). Both are imported on first use: `import tangle_viz` stays light.
"""

from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("tangle-viz")
except metadata.PackageNotFoundError:  # a source tree on the path, not installed
    __version__ = "0.0.0+unknown"


_LAZY = {"log_detection": "tangle_viz.viz.api", "draw_result": "tangle_viz.annotate"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'tangle_viz' has no attribute {name!r}")


__all__ = ["__version__", "log_detection", "draw_result"]
