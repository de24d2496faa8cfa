"""The run mode: the one place in roser_lib that reads ``ROSER_MODE``.

``smoke``  CI and nbval: every chapter executes in seconds; numbers are meaningless.
``book``   (default) what ``make book`` executes: short but real demos.
``full``   longer demos (more seeds and steps) on the reader's request; never used by CI.
"""
from __future__ import annotations

import os

RUN_MODES = ("smoke", "book", "full")


def run_mode() -> str:
    """Return the run mode named by ``ROSER_MODE`` (default ``book``)."""
    mode = os.environ.get("ROSER_MODE", "book").strip().lower() or "book"
    if mode not in RUN_MODES:
        raise ValueError(f"ROSER_MODE={mode!r} is not a run mode; valid choices: {', '.join(RUN_MODES)}")
    return mode
