"""The errors people see as one line: bad command-line input (exit 2) and runs that could not be carried out (exit 1)."""


class UsageError(ValueError):
    """Bad command-line input: one line, exit code 2."""


class RunError(RuntimeError):
    """A run that could not be carried out (a process died at start, readiness timed out); one line, exit 1."""
