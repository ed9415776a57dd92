"""tangle-viz: the command line, evaluation and Rerun views around the `detector` package.

`tangle_viz.log_detection(rec, image, result_or_trace)` logs a detection into a Rerun recording
of your own (`tangle_viz.viz.api`); `tangle_viz.draw_result(image, result)` draws it as a picture
(`tangle_viz.annotate`). Both are imported on first use: `import tangle_viz` stays light.
"""

from __future__ import annotations

_LAZY = {"log_detection": "tangle_viz.viz.api", "draw_result": "tangle_viz.annotate"}


def _version() -> str:
    from importlib import metadata  # not at import: the command line starts with as little as it can

    try:
        return metadata.version("tangle-viz")
    except metadata.PackageNotFoundError:  # a source tree on the path, not installed
        return "0.0.0+unknown"


def __getattr__(name: str):
    if name == "__version__":
        globals()["__version__"] = version = _version()
        return version
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'tangle_viz' has no attribute {name!r}")


__all__ = ["__version__", "log_detection", "draw_result"]
