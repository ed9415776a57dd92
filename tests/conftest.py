"""Shared test set-up."""

import sys
from pathlib import Path

# the window-by-window implementation of the paper, the oracle the fast path is checked against
sys.path.insert(0, str(Path(__file__).parent / "detector" / "paper"))
