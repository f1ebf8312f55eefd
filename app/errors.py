"""How a failure is written into a run's record: shared by workers and the CLI, with no database import."""

from __future__ import annotations


def describe_exception(error: BaseException) -> str:
    """One line for ``runs.error``: the exception type and message."""
    text = str(error).strip() or "(no message)"
    return f"{type(error).__name__}: {text}"
