"""Published SAC learning curves on DMC (``data/reference/``): what a faithful SAC scores.

Why: the study's scale is chosen by SAC fidelity (issue 9): our SAC's mean over seeds at 100k env
steps should fall inside the range published SACs reach. Three independent sources (TD-MPC2's
SAC baseline, SimBa's MLP SAC, Yarats & Kostrikov's pytorch_sac) are stored in one tidy CSV
(source, task, env_step, seed, return) by ``data/reference/fetch_reference.py``; see
``data/reference/README.md`` for what each source's numbers are.

Steps are **env steps** (simulator frames) in every source; DMC returns lie in [0, 1000].
Task names follow ``roser_lib.envs`` (``dmc:finger-turn_hard``); the ``dmc:`` prefix is optional.
"""
from __future__ import annotations

import difflib

import numpy as np
import pandas as pd

from roser_lib.paper import data_dir

CEILING = 1000.0  # every DMC task's maximum episode return (1000 steps x reward <= 1)
#: what each candidate task is in the study's two categories (the paper's loco / mani split;
#: "manipulation-like": a 2-link finger or arm moving a body or its tip to a target)
TASK_CATEGORY = {
    "walker-walk": "locomotion", "walker-run": "locomotion", "walker-stand": "locomotion",
    "cheetah-run": "locomotion", "hopper-hop": "locomotion", "hopper-stand": "locomotion",
    "quadruped-walk": "locomotion", "quadruped-run": "locomotion",
    "finger-turn_hard": "manipulation", "finger-turn_easy": "manipulation",
    "finger-spin": "manipulation", "reacher-hard": "manipulation",
    "reacher-easy": "manipulation", "ball_in_cup-catch": "manipulation",
    "acrobot-swingup": "other", "cartpole-swingup": "other",
}
COLUMNS = ("source", "task", "env_step", "seed", "return")


def load_curves() -> pd.DataFrame:
    """The tidy reference table (one row per source, task, env step and seed)."""
    path = data_dir("reference") / "sac_curves.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing; regenerate it with "
                                "data/reference/fetch_reference.py (see its README)")
    df = pd.read_csv(path)
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path} lacks columns {missing}; it has {list(df.columns)}")
    return df


def task_name(task: str) -> str:
    """``"dmc:walker-walk"`` or ``"walker-walk"`` -> ``"walker-walk"``."""
    return task.split(":", 1)[1] if task.startswith("dmc:") else task


def _task_rows(curves: pd.DataFrame, task: str) -> pd.DataFrame:
    name = task_name(task)
    rows = curves[curves["task"] == name]
    if rows.empty:
        known = sorted(curves["task"].unique())
        close = difflib.get_close_matches(name, known, n=3)
        raise ValueError(f"no published SAC curve for task {task!r}; valid: {known}"
                         + (f" (did you mean {close}?)" if close else ""))
    return rows


def published_range(task: str, env_step: int, tolerance: float = 0.2,
                    curves: pd.DataFrame | None = None) -> dict:
    """Min / mean / max of published SAC returns at ``env_step``, over seeds and sources.

    Each source contributes its seeds at its logged step nearest to ``env_step`` (a tie goes to
    the earlier step: less training, the conservative reference). A source whose nearest step is
    farther than ``tolerance * env_step`` away is left out (listed in ``excluded``), so a curve
    logged every 100k steps does not stand in for 50k. ``mean`` pools all seeds of all included
    sources; ``per_source`` gives each source's step, seed count and mean.
    """
    if env_step <= 0:
        raise ValueError(f"env_step must be positive, got {env_step!r}")
    rows = _task_rows(load_curves() if curves is None else curves, task)
    values, per_source, excluded = [], {}, {}
    for source, g in rows.groupby("source", sort=True):
        steps = np.sort(g["env_step"].unique())
        step = int(steps[np.argmin(np.abs(steps - env_step))])  # argmin: first (earlier) on ties
        if abs(step - env_step) > tolerance * env_step:
            excluded[source] = step
            continue
        v = g.loc[g["env_step"] == step, "return"].to_numpy(float)
        values.append(v)
        per_source[source] = dict(env_step=step, n_seeds=len(v), mean=float(v.mean()),
                                  min=float(v.min()), max=float(v.max()))
    if not values:
        raise ValueError(f"{task}: no source logs a step within {tolerance:.0%} of {env_step} "
                         f"(nearest: {excluded}); raise tolerance or pick a logged step")
    v = np.concatenate(values)
    return dict(task=task_name(task), env_step=int(env_step), min=float(v.min()),
                mean=float(v.mean()), max=float(v.max()), n_values=len(v),
                n_sources=len(per_source), per_source=per_source, excluded=excluded)


def reference_table(tasks=None, env_steps=(50_000, 100_000), tolerance: float = 0.2
                    ) -> pd.DataFrame:
    """``published_range`` for every task and step, one row each, with the headroom to the
    ceiling (1 - mean / 1000) and the task's category: the numbers the study README cites."""
    curves = load_curves()
    tasks = sorted(curves["task"].unique()) if tasks is None else [task_name(t) for t in tasks]
    rows = []
    for t in tasks:
        for s in env_steps:
            r = published_range(t, s, tolerance, curves)
            rows.append(dict(task=t, category=TASK_CATEGORY.get(t, "other"), env_step=s,
                             min=r["min"], mean=r["mean"], max=r["max"], n_values=r["n_values"],
                             sources=", ".join(f"{k}@{v['env_step'] // 1000}k: {v['mean']:.0f}"
                                               for k, v in r["per_source"].items()),
                             headroom=1 - r["mean"] / CEILING))
    return pd.DataFrame(rows)


def main(argv=None) -> None:
    """``python -m roser_lib.reference [TASK ...]``: print the table the study README quotes."""
    import sys
    tasks = list(sys.argv[1:] if argv is None else argv) or None
    with pd.option_context("display.width", 200, "display.max_colwidth", 80):
        print(reference_table(tasks).round(3).to_string(index=False))


if __name__ == "__main__":
    main()
