"""Helpers shared by the bench scripts: learning-phase timing from a run's own log, Markdown tables,
partial reruns."""
from __future__ import annotations

import math
import time


def train_phases(cfg, warm: int, total: int):
    """``train(cfg)`` plus wall and CPU seconds of agent steps (warm, total] (the learning phase).

    Both come from the run's own log: ``steps_per_second`` (wall) and ``cpu_seconds`` (process
    CPU time), logged every ``run.log_every`` agent steps, so ``warm`` and ``total`` must be
    multiples of it.
    """
    from roser_lib.trainer import train

    run = train(cfg, progress=False)
    sps = dict(zip(*run.metric("steps_per_second")[["agent_step", "value"]].to_numpy().T))
    cpu = dict(zip(*run.metric("cpu_seconds")[["agent_step", "value"]].to_numpy().T))
    for step in (warm, total):
        if step not in sps:
            raise ValueError(f"agent step {step} is not a logged step (run.log_every={cfg.run.log_every})")
    wall = total / sps[total] - warm / sps[warm]
    return run, wall, cpu[total] - cpu[warm]


def md_table(rows: list[dict], columns: list[str]) -> str:
    def fmt(v):
        if v is None:
            return "-"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
        return str(v)
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def merge_rows(rows: list[dict], previous: dict, table: str, key) -> list[dict]:
    """Stamp ``rows`` with the current commit and date, then add the rows of ``previous[table]``
    whose ``key`` was not measured now, each keeping the commit and date it was measured at: a
    partial rerun (``--scales demo``, ``--chapters 01_sac``) refreshes only its part of a table."""
    from roser_lib.provenance import loaded_commit
    now, today = loaded_commit(), time.strftime("%Y-%m-%dT%H:%M:%S%z")
    for r in rows:
        r["git_commit"], r["created"] = now, today
    done = {key(r) for r in rows}
    kept = [{**r, "git_commit": r.get("git_commit") or previous.get("git_commit"),
             "created": r.get("created") or previous.get("created")}
            for r in previous.get(table, []) if key(r) not in done]
    return rows + kept
