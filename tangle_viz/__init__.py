"""tangle-viz: the command line, evaluation and Rerun views around the `detector` package."""

from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("tangle-viz")
except metadata.PackageNotFoundError:  # a source tree on the path, not installed
    __version__ = "0.0.0+unknown"
