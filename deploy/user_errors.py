"""The errors people see as one line: bad command-line input (exit 2) and runs that could not be carried out (exit 1)."""


class UsageError(ValueError):
    """Bad command-line input: one line, exit code 2."""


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
