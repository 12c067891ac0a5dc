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
