"""Helpers shared by the bench scripts: learning-phase timing from a run's own log, Markdown tables."""
from __future__ import annotations

import math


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
