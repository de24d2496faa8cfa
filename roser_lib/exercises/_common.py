"""Helpers shared by the chapter check modules: run scales per run mode, log reading, study bands.

Nothing here contains an exercise's answer; it only reads runs and the committed studies.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..config import Config, diff, flatten
from ..mode import RUN_MODES as MODES
from ..provenance import REPO_ROOT

STUDY_ROOT = REPO_ROOT / "data" / "runs"
EXERCISE_COSTS = REPO_ROOT / "bench" / "results" / "exercises.json"


def check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ValueError(f"unknown run mode {mode!r}; choose one of {', '.join(MODES)}")
    return mode


def last_value(run, metric: str) -> float:
    """The last logged value of ``metric`` in a :class:`~roser_lib.trainer.Run` (error if never logged)."""
    rows = run.log[run.log.metric == metric]
    if rows.empty:
        raise ValueError(f"run {run.config.run.exp_name!r} never logged {metric!r}; "
                         f"it logged {sorted(run.log.metric.unique())}")
    return float(rows.sort_values("agent_step").value.iloc[-1])


def metric_series(run, metric: str) -> pd.Series:
    """``metric`` by agent step (one seed's run)."""
    rows = run.log[run.log.metric == metric].sort_values("agent_step")
    return pd.Series(rows.value.to_numpy(), index=rows.agent_step.to_numpy(), name=metric)


def config_changes(a: Config, b: Config, ignore=("run.exp_name", "run.seed")) -> dict[str, tuple[Any, Any]]:
    """The fields in which two configs differ, without the bookkeeping ones."""
    return {k: v for k, v in diff(a, b).items() if k not in ignore}


def study_cell_config(study: str, exp_name: str) -> dict[str, Any] | None:
    """The resolved config (flattened) of one cell of a committed study, or None if absent."""
    for path in sorted((STUDY_ROOT / study / "cells" / exp_name).glob("*/seed*/config.json")):
        sections = json.loads(path.read_text())
        return {f"{sec}.{k}": v for sec, fields in sections.items() for k, v in fields.items()}
    return None


def matches_study(cfg: Config, study: str, exp_name: str) -> bool:
    """True when ``cfg`` equals the study cell's config up to the seed and the experiment name."""
    ref = study_cell_config(study, exp_name)
    if ref is None:
        return False
    mine = {k: list(v) if isinstance(v, tuple) else v for k, v in flatten(cfg).items()}
    skip = {"run.seed", "run.exp_name", "run.device", "run.cpu_threads", "run.tensorboard",
            "run.checkpoint_every", "run.checkpoint_minutes"}
    return all(mine.get(k) == v for k, v in ref.items() if k not in skip)


def study_finals(study: str, exp_name: str, metric: str = "eval_return") -> pd.Series:
    """Final value of ``metric`` per seed for one method of a committed study (``results.csv``)."""
    path = STUDY_ROOT / study / "results.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: regenerate the study (see data/runs/README.md)")
    d = pd.read_csv(path)
    d = d[(d.exp_name == exp_name) & (d.metric == metric)]
    if d.empty:
        raise ValueError(f"{path} has no {metric!r} rows for {exp_name!r}; "
                         f"methods: {sorted(pd.read_csv(path).exp_name.unique())}")
    return d.sort_values("agent_step").groupby("seed").value.last()


def band_text(values: pd.Series, unit: str = "") -> str:
    return (f"[{values.min():.3g}, {values.max():.3g}]{unit} over {len(values)} seeds "
            f"(median {np.median(values):.3g})")


def measured_cost(label: str) -> str:
    """The measured CPU minutes of an assignment per run mode, from ``bench/results/exercises.json``
    (written by ``bench/exercises.py``), or "not measured yet". Never a typed number."""
    missing = "not measured yet (run `python bench/exercises.py`)"
    if not EXERCISE_COSTS.exists():
        return missing
    data = json.loads(EXERCISE_COSTS.read_text())
    entry = data.get("assignments", {}).get(label)
    if not isinstance(entry, dict):
        return missing
    parts = []
    for mode in MODES:
        value = entry.get(mode)
        if isinstance(value, dict) and isinstance(value.get("cpu_minutes"), (int, float)):
            note = " (extrapolated from `book`)" if value.get("extrapolated") else ""
            parts.append(f"{value['cpu_minutes']:.2g} CPU min at `{mode}`{note}")
        else:
            parts.append(f"`{mode}` not measured yet")
    if all("not measured" in p for p in parts):
        return missing
    cpus = data.get("hardware", {}).get("cpu_count") if isinstance(data.get("hardware"), dict) else None
    return "; ".join(parts) + (f" (one torch thread on a {cpus}-CPU machine, `bench/results/exercises.json`)"
                               if cpus else " (`bench/results/exercises.json`)")


def write_summary(out_dir: Path, summary: dict[str, Any]) -> Path:
    """Write an assignment's plain-number summary to ``out_dir/summary.json`` (scratch, under runs/)."""
    from ..provenance import write_json

    out_dir = Path(out_dir)
    if (REPO_ROOT / "data") in out_dir.resolve().parents:
        raise ValueError(f"exercises write to a scratch folder under runs/, never into data/: got {out_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "summary.json", summary)
    return out_dir / "summary.json"
