"""Errors the CLI turns into one line on stderr and an exit code."""


class UsageError(Exception):
    """Bad arguments, options, colours, parameters or config: exit code 2."""


class InputError(Exception):
    """One input cannot be used (missing, not an image, truncated, ...): reported per image."""


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived. A KeyboardInterrupt, so that the same cleanup runs as for
    Ctrl-C: temporary files are removed and nothing half-written is left under a final name."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
