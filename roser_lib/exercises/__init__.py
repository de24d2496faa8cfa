"""Checks for the book's exercises: functions a learner calls on their own result.

Each chapter's checks live in their own module (``roser_lib.exercises.ch01`` ...). A check takes
what the learner produced (a run, a function they wrote, a number), compares it with an expected
band read from ``data/`` (never typed into the check), and returns a :class:`CheckResult` that says
pass or fail and why. Checks never contain or import a solution, so a student edition can ship this
package unchanged.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable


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


@dataclass(frozen=True)
class Assignment:
    """An ablation assignment: what to change, what to predict, how to run it and how to check it.

    ``run(mode, out_dir)`` trains the assignment's arms at the scale of run mode ``mode``
    (``smoke``/``book``/``full``) into the scratch folder ``out_dir`` (under ``runs/``, never
    ``data/``) and returns a dict the ``check`` accepts. ``bench/exercises.py`` times ``run`` per mode,
    so the CPU minutes the book states are measured, not guessed.
    """

    label: str            # the exercise's MyST label, e.g. "ex-sac-entropy-sign"
    chapter: str          # e.g. "01_sac"
    teaches: str          # one line
    change: str           # the one-field config change or small code change, in words
    predict: str          # the outcome to predict before running
    run: Callable[[str, Path], dict[str, Any]]
    check: Callable[..., CheckResult]
    wrong_answers: tuple[str, ...] = field(default_factory=tuple)  # common wrong answers (instructor guide)
    rubric: tuple[str, ...] = field(default_factory=tuple)         # grading rubric lines


def assignments_by_chapter(notebooks: Path | None = None) -> dict[str, dict[str, Assignment]]:
    """``{chapter stem: ASSIGNMENTS}`` of every ``roser_lib.exercises.chNN`` module that has a
    chapter ``notebooks/NN_*.md`` (chapters without a check module are skipped)."""
    folder = notebooks or Path(__file__).resolve().parents[2] / "notebooks"
    out = {}
    for path in sorted(folder.glob("[0-9][0-9]_*.md")):
        name = f"{__name__}.ch{path.stem[:2]}"
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name != name:
                raise
            continue
        out[path.stem] = getattr(module, "ASSIGNMENTS", {})
    return out
