"""Checks for the book's exercises: functions a learner calls on their own result.

Each chapter's checks live in their own module (``roser_lib.exercises.ch01`` ...). A check takes
what the learner produced (a run, a function they wrote, a number), compares it with an expected
band read from ``data/`` (never typed into the check), and returns a :class:`CheckResult` that says
pass or fail and why. Checks never contain or import a solution, so a student edition can ship this
package unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one exercise check: ``passed`` and a sentence that says why."""

    exercise: str
    passed: bool
    message: str

    def __bool__(self) -> bool:
        return self.passed

    def __str__(self) -> str:
        return f"[{'PASS' if self.passed else 'FAIL'}] {self.exercise}: {self.message}"

    def _repr_markdown_(self) -> str:  # how Jupyter shows it
        return f"**{'PASS' if self.passed else 'FAIL'}** ({self.exercise}): {self.message}"

    def require(self) -> "CheckResult":
        """Raise ``AssertionError`` with the message on failure (CI runs every solution this way)."""
        if not self.passed:
            raise AssertionError(str(self))
        return self


def result(exercise: str, passed: bool, message: str) -> CheckResult:
    return CheckResult(exercise, bool(passed), message)
