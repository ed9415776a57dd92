"""Errors the CLI turns into one line on stderr and an exit code."""


class UsageError(Exception):
    """Bad arguments, options, colours, parameters or config: exit code 2."""


class InputError(Exception):
    """One input cannot be used (missing, not an image, truncated, ...): reported per image."""
