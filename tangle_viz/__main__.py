"""`python -m tangle_viz COMMAND ...`: the same as `tangle-viz COMMAND ...`."""

import sys

from tangle_viz.cli import main

if __name__ == "__main__":
    sys.exit(main())
