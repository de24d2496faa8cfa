"""Where a study stands, cell by cell, without training anything: ``sweep STUDY --status``.

A long study runs across interruptions and machines; this answers "what is done, what is running,
how far is each partial cell and what is left of it" from the files alone. Per cell: its state,
the agent steps its slowest seed has logged, the CPU time its process has spent (the run's own
``cpu_seconds`` log, which accumulates over resumed segments) and, for an unfinished cell, the CPU
time left at the rate of its own learning phase so far (warm-up steps are cheap, so they are left
out of the rate), and the wall-clock hours left at the agent steps per second of its latest
segment (the logged ``steps_per_second``: that segment's average since it began, evaluation
included, on the machine and under the load it had: the number a session plan needs). A segment
that began in warm-up averages some fast warm-up steps in, so early in learning the wall-clock
figure is optimistic and the CPU figure is the one to plan by; a cell still in warm-up has no
learning rate yet (both left columns are blank). A cell that has not started has no rate of
its own: ``bench/study_budget.py`` estimates those.
"""
from __future__ import annotations

import math
import socket
from pathlib import Path

import pandas as pd

from .locks import LOCK_NAME, _pid_alive, read_lock
from .study import Cell, StaleRunError, Study, cell_finished

COLUMNS = ["preset", "env", "state", "steps", "total", "cpu_h", "cpu_h_left", "wall_h_left"]


def _read_log(log_path: Path) -> pd.DataFrame:
    """A run's log (metric, agent_step, value), read once; empty when there is no log."""
    try:
        return pd.read_csv(log_path, usecols=["metric", "agent_step", "value"])
    except (FileNotFoundError, ValueError, pd.errors.EmptyDataError):
        return pd.DataFrame(columns=["metric", "agent_step", "value"])


def _metric_rows(log: pd.DataFrame, metric: str) -> pd.DataFrame:
    """The ``metric`` rows of a log from :func:`_read_log` (agent_step, value)."""
    return log[log.metric == metric][["agent_step", "value"]]


def _running(cell_dir: Path) -> str | None:
    """``"running"`` (a live process on this host holds the cell's lock), ``"running elsewhere"``
    (a lock from another host), None (no lock, or a stale one)."""
    holder = read_lock(cell_dir / LOCK_NAME)
    if holder is None:
        return None
    if holder.get("host") not in (None, socket.gethostname()):
        return "running elsewhere"
    return "running" if holder.get("pid") and _pid_alive(int(holder["pid"])) else None


def cell_status(cell: Cell, study_dir: Path) -> dict:
    """One row of :func:`study_status` for ``cell``."""
    cfg = cell.configs[0]
    total, warmup = cfg.run.total_agent_steps, cfg.agent.warmup_steps
    cell_dir = cell.dir(study_dir)
    try:
        finished = cell_finished(cell, study_dir)
    except (StaleRunError, ValueError) as err:
        return {"preset": cell.preset, "env": cell.env, "state": f"cannot be reused: {err}", "steps": 0,
                "total": total, "cpu_h": math.nan, "cpu_h_left": math.nan, "wall_h_left": math.nan}
    full = [_read_log(cell.seed_dir(study_dir, s) / "log.csv") for s in cell.seeds]
    logs = [_metric_rows(log, "cpu_seconds") for log in full]
    steps = min((int(log.agent_step.max()) if len(log) else 0) for log in logs)
    cpu = max((float(log.value.iloc[-1]) if len(log) else 0.0) for log in logs)
    if finished:
        state, steps, left, wall_left = "done", total, 0.0, 0.0
    else:
        sps = _metric_rows(full[0], "steps_per_second")
        sps = sps[sps.agent_step > warmup]  # warm-up runs several times faster than learning
        rate = float(sps.value.iloc[-1]) if len(sps) else math.nan  # the latest segment's steps/s
        wall_left = (total - steps) / rate / 3600.0 if rate > 0 else math.nan
        state = _running(cell_dir) or ("failed" if (cell_dir / "error.txt").exists() else
                                       "partial" if any(len(log) for log in logs) else "absent")
        learning = logs[0][logs[0].agent_step > warmup] if len(logs[0]) else logs[0]
        if len(learning) >= 2:  # the cell's own rate since learning began
            first, last = learning.iloc[0], learning.iloc[-1]
            rate = (last.value - first.value) / max(last.agent_step - first.agent_step, 1)
            left = rate * (total - steps) / 3600.0
        else:
            left = math.nan
        if state == "failed":
            left = wall_left = math.nan
    return {"preset": cell.preset, "env": cell.env, "state": state, "steps": steps, "total": total,
            "cpu_h": cpu / 3600.0, "cpu_h_left": left, "wall_h_left": wall_left}


def study_status(study: Study, study_dir: str | Path, seeds: list[int] | None = None) -> pd.DataFrame:
    """One row per cell of the grid (:data:`COLUMNS`), in the study's order; with ``seeds`` (a
    seed group's root, ``sweep --seeds``), of those seeds of each cell only."""
    cells = [c.with_seeds(seeds) if seeds else c for c in study.cells()]
    return pd.DataFrame([cell_status(c, Path(study_dir)) for c in cells], columns=COLUMNS)


def format_status(study: Study, frame: pd.DataFrame) -> str:
    """The table and a summary line, as ``sweep --status`` prints them."""
    shown = frame.assign(steps=[f"{s}/{t}" for s, t in zip(frame.steps, frame.total)]).drop(columns="total")
    counts = frame.state.value_counts()
    started = frame[frame.state.isin(["running", "running elsewhere", "partial"])]
    no_rate = int(started.wall_h_left.isna().sum())  # still in warm-up: no learning rate yet
    summary = (f"study {study.name}: {counts.get('done', 0)} of {len(frame)} cells done, "
               f"{counts.get('running', 0) + counts.get('running elsewhere', 0)} running, "
               f"{counts.get('partial', 0)} partial, {counts.get('failed', 0)} failed, "
               f"{counts.get('absent', 0)} not started; the started cells need about "
               f"{started.cpu_h_left.sum():.1f} CPU-hours more at their own rates, the longest "
               f"{started.wall_h_left.max() if started.wall_h_left.notna().any() else 0.0:.1f} "
               f"wall-hours at its latest segment's speed"
               + (f", {no_rate} of them still in warm-up, with no rate yet" if no_rate else "")
               + " (steps: agent steps of the slowest seed; not-started cells: bench/study_budget.py)")
    table = shown.to_string(index=False, float_format=lambda v: f"{v:.2f}", na_rep="-")
    return f"{table}\n{summary}"
