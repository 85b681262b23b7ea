"""Errors that are a user's mistake, not a bug: printed as one line, exit status 2.

In a module of its own so that every command module raises the one class `main`
catches, however `rt_target.cli` was started (`python -m rt_target.cli` loads it twice:
as __main__ and as rt_target.cli).
"""


class UsageError(Exception):
    """A user's mistake: printed as one line, exit status 2, no traceback."""


class RunError(Exception):
    """A run that could not be done for a reason outside the user's input (a full disk, a
    directory that cannot be written): printed as one line, exit status 1, no traceback."""
