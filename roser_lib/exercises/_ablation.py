"""Two-arm ablation assignments (chapters 05 and 06): train every arm x seed at a run mode's budget
into a scratch folder, then compare the arms' final returns with a bootstrap over seeds.

``ArmsRun`` is the ``run`` of an :class:`~roser_lib.exercises.Assignment`. It also states its
budget in agent steps per run mode (``work(mode)``, unit ``work_unit``), which ``bench/exercises.py`` uses to
extrapolate the ``full`` mode's cost from the measured ``book`` run. ``compare_arms`` is the part
of a check that reads the learner's results; it contains no answer, only the analysis the exercise
asks for, redone independently of the learner's code.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ._common import check_mode, config_changes, matches_study, study_finals, write_summary

ENV = "gym:Pendulum-v1"
STUDY = "pendulum_components"   # the committed study the bands come from (data/runs/)


@dataclass(frozen=True)
class Budget:
    """What one run mode trains: the config scale, agent steps per run, the seeds, the eval period."""

    scale: str
    steps: int
    seeds: tuple[int, ...]
    eval_every: int


class ArmsRun:
    """``run(mode, out_dir) -> {"results": long-format DataFrame, "configs": {arm: Config}}``.

    ``arms`` maps an arm's name (its ``run.exp_name``) to a preset name; every arm is trained for
    every seed of the mode's :class:`Budget` (all seeds in one process) into ``out_dir/<arm>/seed<k>/``
    (a rerun retrains).
    """

    def __init__(self, arms: dict[str, str], budgets: dict[str, Budget], env: str = ENV):
        missing = [m for m in ("smoke", "book", "full") if m not in budgets]
        if missing:
            raise ValueError(f"budgets lack run mode(s) {missing}")
        self.arms, self.budgets, self.env = dict(arms), dict(budgets), env

    def configs(self, mode: str) -> dict[str, Any]:
        """The arms' configs at ``mode`` (seed 0; the other seeds differ only in ``run.seed``)."""
        from ..config import preset

        b = self.budgets[check_mode(mode)]
        return {arm: preset(name, b.scale, env=self.env, seed=b.seeds[0], total_agent_steps=b.steps,
                            eval_every=b.eval_every, exp_name=arm)
                for arm, name in self.arms.items()}

    work_unit = "agent steps"

    def work(self, mode: str) -> int:
        """Agent steps trained at ``mode``, summed over arms and seeds (``bench/exercises.py`` scales
        the measured ``book`` cost by this to extrapolate ``full``)."""
        b = self.budgets[check_mode(mode)]
        return len(self.arms) * len(b.seeds) * b.steps

    def __call__(self, mode: str, out_dir: Path) -> dict[str, Any]:
        from ..trainer import train

        from ..safety import SeedsDiverged

        b, out_dir = self.budgets[check_mode(mode)], Path(out_dir)
        configs, logs, diverged = self.configs(mode), [], {}
        for arm, cfg in configs.items():   # all seeds of an arm in one process (out_dir/arm/seed<k>/)
            try:
                runs = train(cfg, out_dir / arm, resume=False, progress=False, seeds=list(b.seeds))
            except SeedsDiverged as err:  # a divergence is a result: keep the seeds that finished, say so
                runs, diverged[arm] = err.runs, {str(s): why for s, why in err.errors.items()}
                print(f"{arm}: {err} (the comparison then lacks those seeds)")
            logs += [run.log for run in runs]
        results = pd.concat(logs, ignore_index=True)
        write_summary(out_dir, {"mode": mode, "arms": self.arms, "seeds": list(b.seeds), "steps": b.steps,
                                "diverged": diverged,
                                "final_eval_return": {f"{arm} seed{seed}": v for (arm, seed), v
                                                      in final_returns(results).items()}})
        return {"results": results, "configs": configs}


def final_returns(results: pd.DataFrame, last_k: int = 1) -> pd.Series:
    """Mean of the last ``last_k`` evaluation returns per (arm, seed)."""
    ev = results[results.metric == "eval_return"].sort_values("agent_step")
    return ev.groupby(["exp_name", "seed"]).value.apply(lambda v: v.iloc[-last_k:].mean())


def compare_arms(results: pd.DataFrame, treated: str, control: str, change: dict[str, tuple],
                 configs: dict | None = None, reps: int | None = None) -> tuple[str | None, dict]:
    """Validate a two-arm study and compare its arms.

    Returns ``(problem, facts)``: ``problem`` is None when the study is a fair comparison (both arms,
    the same seeds, >= 2 of them, equal budgets; with ``configs``, the arms differ exactly in
    ``change``), else a sentence saying what is wrong. ``facts`` holds the IQM of the final
    evaluation return per arm and ``treated - control`` with its 95% bootstrap CI over seeds, and
    ``verdict``: ``"better"``, ``"worse"`` or ``"indistinguishable"`` (the CI includes zero).
    """
    from .. import stats, synergy

    need = {"exp_name", "seed", "metric", "agent_step", "value", "env_name", "env_step"}
    if not isinstance(results, pd.DataFrame) or not need <= set(results.columns):
        return "results must be the long-format table a run logs (exp_name, seed, metric, ...)", {}
    if configs is not None:
        if set(configs) != {treated, control}:
            return f"configs must hold the arms {treated!r} and {control!r}; got {sorted(configs)}", {}
        got = config_changes(configs[control], configs[treated])
        if got != change:
            return (f"the arms must differ exactly in {change}; they differ in {got or 'nothing'} "
                    "(an ablation that changes more than it claims measures all of it)"), {}
    ev = results[results.metric == "eval_return"]
    seeds = {arm: set(ev[ev.exp_name == arm].seed) for arm in (treated, control)}
    for arm, s in seeds.items():
        if not s:
            return f"no eval_return rows for arm {arm!r}; arms present: {sorted(set(ev.exp_name))}", {}
    if seeds[treated] != seeds[control]:
        return f"the arms must use the same seeds; got {treated}: {sorted(seeds[treated])}, " \
               f"{control}: {sorted(seeds[control])}", {}
    if len(seeds[treated]) < 2:
        return "an interval over seeds needs at least 2 seeds per arm", {}
    two = ev[ev.exp_name.isin([treated, control])]
    try:
        scores, _ = stats.score_matrix(two, stats.normaliser_table({e: 1.0 for e in set(two.env_name)}),
                                       last_k=1, step="agent_step")
        diff = synergy.contrast(scores, {treated: 1, control: -1}, reps=reps)
    except ValueError as err:  # unequal budgets, missing runs: score_matrix says which
        return str(err), {}
    verdict = ("better" if diff["ci_low"] > 0 else "worse") if diff["significant"] else "indistinguishable"
    iqm = {arm: float(stats.aggregate_func("IQM")(scores[arm])) for arm in (treated, control)}
    return None, {"iqm": iqm, "difference": float(diff["estimate"]), "ci": (float(diff["ci_low"]),
                  float(diff["ci_high"])), "verdict": verdict, "n_seeds": len(seeds[treated]),
                  "steps": int(two.agent_step.max()), "reps": diff["reps"]}


def study_steps() -> int:
    """The agent steps every run of the committed study ends at."""
    import pandas as pd

    from ._common import STUDY_ROOT

    return int(pd.read_csv(STUDY_ROOT / STUDY / "results.csv", usecols=["agent_step"]).agent_step.max())


def study_band(configs: dict | None, arm: str, study_arm: str, values: pd.Series) -> str:
    """A sentence placing the learner's final returns of ``arm`` in the committed study's seed range
    of ``study_arm``, when the learner's config equals that study cell's (else says why not)."""
    if configs is None or arm not in configs or not matches_study(configs[arm], STUDY, study_arm):
        return (f" (The committed study data/runs/{STUDY} has a {study_arm!r} cell at another budget or scale, "
                "so its band does not apply to these runs.)")
    band = study_finals(STUDY, study_arm)
    inside = float(np.median(values)) if len(values) else float("nan")
    where = "inside" if band.min() <= inside <= band.max() else "outside"
    return (f" The committed study's {study_arm!r} cell (same config) ends at [{band.min():.0f}, {band.max():.0f}] "
            f"over {len(band)} seeds; the median of yours, {inside:.0f}, is {where} that range.")
