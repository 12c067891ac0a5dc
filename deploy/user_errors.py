"""The errors people see as one line: bad command-line input (exit 2) and runs that could not be carried out (exit 1)."""


def one_line(text: str) -> str:
    """Control characters (newlines, escapes) written as escapes: a message for people stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class UsageError(ValueError):
    """Bad command-line input: one line, exit code 2."""

    def __str__(self) -> str:  # one line even when an argument holds a newline
        return one_line(super().__str__())


class RunError(RuntimeError):
    """A run that could not be carried out (a process died at start, readiness timed out); one line, exit 1."""


class RunFailed(RunError):
    """A started run that the runtime could not complete (a process died, the world stalled, a write failed).

    `summary` is what was recorded (status "failed"), already written to summary.json when the disk allowed."""

    def __init__(self, message: str, summary: dict) -> None:
        super().__init__(message)
        self.summary = summary


class RunInterrupted(Exception):
    """SIGINT/SIGTERM stopped the run: every process was reaped, `summary` (status "interrupted") written; exit 130."""

    def __init__(self, message: str, summary: dict) -> None:
        super().__init__(message)
        self.summary = summary
