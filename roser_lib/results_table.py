"""From a long-format results table to what the statistics take: scores per run, curve intervals.

Why a module of its own: ``roser_lib.stats`` works on rliable's score arrays (``{method: (runs,
tasks)}``); this is the step before it, on the rows every run logs (:data:`LONG_COLUMNS`, the
``log.csv`` format of ``data/runs/README.md``): normalising by a per-env table
(:func:`normalise`), final scores per run checked for equal budgets and run counts
(:func:`score_matrix`), and the mean curve with its pointwise bootstrap band
(:func:`curve_intervals`). A run with NaN or inf values is named, never silently shortened
(``nonfinite``). ``roser_lib.stats`` re-exports the public names (``stats.score_matrix`` ...).
"""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from roser_lib import stats

LONG_COLUMNS = ("exp_name", "env_name", "seed", "metric", "env_step", "agent_step", "value")


def normalise(results: pd.DataFrame, normalisers: pd.DataFrame) -> pd.DataFrame:
    """Divide ``value`` by the env's normaliser (``env_name, metric, normaliser`` table)."""
    need_columns(normalisers, ("env_name", "metric", "normaliser"), "normaliser table")
    table = normalisers.set_index(["env_name", "metric"])["normaliser"]
    keys = pd.MultiIndex.from_frame(results[["env_name", "metric"]])
    missing = sorted(set(keys) - set(table.index))
    if missing:
        envs = list(table.index.get_level_values(0))
        raise ValueError(f"no normaliser for (env, metric) {missing[:5]}; normaliser table has "
                         f"{sorted(set(table.index))[:8]}..." + stats.did_you_mean(missing[0][0], envs))
    out = results.copy()
    out["value"] = results["value"].to_numpy(float) / table.reindex(keys).to_numpy(float)
    return out


def normaliser_table(normalisers: dict, metric: str = "eval_return") -> pd.DataFrame:
    """``{env_name: factor}`` or ``{env_name: (metric, factor)}`` -> the table ``score_matrix``
    takes; for this project's own envs (the paper's tasks: ``paper.paper_normalisers()``)."""
    rows = [(e, *(v if isinstance(v, tuple) else (metric, v))) for e, v in normalisers.items()]
    return pd.DataFrame(rows, columns=["env_name", "metric", "normaliser"])


def need_columns(df: pd.DataFrame, columns, what: str) -> None:
    """A clear error when a table lacks some of ``columns`` (``what`` names the table)."""
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"{what} lacks columns {missing}; it has {list(df.columns)}")


NONFINITE = ("raise", "drop")


def _nonfinite_runs(rows: pd.DataFrame, step: str) -> pd.DataFrame:
    """One row per run (exp_name, env_name, seed) whose values include NaN or inf, with the first
    such step: the runs a curve or an aggregate would otherwise lose or turn into NaN."""
    bad = rows[~np.isfinite(rows["value"].to_numpy(float))]
    return (bad.sort_values(step).groupby(["exp_name", "env_name", "seed"], sort=False)[step].first()
            .reset_index())


def _handle_nonfinite(rows: pd.DataFrame, step: str, nonfinite: str, what: str) -> pd.DataFrame:
    """Raise naming the runs with non-finite values (``nonfinite='raise'``), or drop those whole
    runs with a warning that names them (``'drop'``); a run is never silently shortened."""
    if nonfinite not in NONFINITE:
        raise ValueError(f"nonfinite={nonfinite!r}; valid: {list(NONFINITE)}")
    bad = _nonfinite_runs(rows, step)
    if bad.empty:
        return rows
    names = ", ".join(f"{r['exp_name']}/{r['env_name']} seed {r['seed']} (from {step} {r[step]})"
                      for _, r in bad.iterrows())
    if nonfinite == "raise":
        raise ValueError(f"{what}: non-finite values (a diverged run?) in {names}; fix or remove these runs, "
                         "or pass nonfinite='drop' to leave them out with a warning")
    warnings.warn(f"{what}: dropped {len(bad)} run(s) with non-finite values: {names}", stacklevel=3)
    keys = pd.MultiIndex.from_frame(rows[["exp_name", "env_name", "seed"]])
    drop = pd.MultiIndex.from_frame(bad[["exp_name", "env_name", "seed"]])
    return rows[~keys.isin(drop)]


def score_matrix(results: pd.DataFrame, normalisers: pd.DataFrame | None = None,
                 last_k: int = 1, step: str = "env_step", envs=None, nonfinite: str = "raise",
                 ) -> tuple[dict[str, np.ndarray], list[str]]:
    """Final scores per run from a long-format results table, as ``{exp_name: (runs, envs)}``.

    Final score = mean of the last ``last_k`` eval points of each run. The metric per env
    (``eval_return`` or ``eval_success``) comes from the normaliser table, which also scales it
    (``None`` = ``roser_lib.paper.paper_normalisers()``). Errors: missing columns, an env without
    a normaliser, runs of one env that end at different steps or log ``step`` in mixed units
    (different env_step/agent_step ratios), a method without runs on some env, a run with a
    non-finite score (named; ``nonfinite='drop'`` leaves such runs out with a warning instead).
    """
    need_columns(results, LONG_COLUMNS, "results table")
    if step not in ("env_step", "agent_step"):
        raise ValueError(f"step={step!r}; valid: ['env_step', 'agent_step']")
    if normalisers is None:
        from roser_lib.paper import paper_normalisers
        normalisers = paper_normalisers()
    need_columns(normalisers, ("env_name", "metric", "normaliser"), "normaliser table")
    envs = list(dict.fromkeys(results["env_name"])) if envs is None else list(envs)
    known = dict(zip(normalisers["env_name"], normalisers["metric"]))
    missing = [e for e in envs if e not in known]
    if missing:
        raise ValueError(f"env(s) {missing} have no normaliser; known: {sorted(known)}"
                         + stats.did_you_mean(missing[0], known))
    rows = results[results["env_name"].isin(envs)]
    rows = rows[rows["metric"] == rows["env_name"].map(known)]
    rows = normalise(rows, normalisers)
    rows = _handle_nonfinite(rows, step, nonfinite, "score_matrix")
    finals = []
    for (exp, env, seed), g in rows.groupby(["exp_name", "env_name", "seed"], sort=False):
        g = g.sort_values(step)
        ratio = (g["env_step"] / g["agent_step"].where(g["agent_step"] > 0)).dropna().unique()
        finals.append(dict(exp_name=exp, env_name=env, seed=seed, final_step=g[step].iloc[-1],
                           repeat=ratio[0] if len(ratio) else np.nan,
                           score=g["value"].iloc[-last_k:].mean()))
    finals = pd.DataFrame(finals)
    if finals.empty:
        raise ValueError(f"no rows with the normaliser's metric for envs {envs}")
    for env, g in finals.groupby("env_name"):
        if step == "agent_step" and g["repeat"].nunique() > 1:
            raise ValueError(f"{env}: mixed step units (env_step/agent_step ratios "
                             f"{sorted(g['repeat'].unique().tolist())}); use step='env_step'")
        if g["final_step"].nunique() > 1:
            raise ValueError(f"{env}: runs end at different {step}s "
                             f"{sorted(g['final_step'].unique().tolist())}; compare equal budgets")
    scores = {}
    for exp, g in finals.groupby("exp_name", sort=False):
        counts = g.groupby("env_name")["seed"].nunique().reindex(envs)
        if counts.isna().any() or counts.nunique() != 1:
            raise ValueError(f"{exp}: runs per env {counts.fillna(0).astype(int).to_dict()}; "
                             "rliable needs the same number of runs on every env")
        scores[exp] = np.stack([g[g["env_name"] == e].sort_values("seed")["score"].to_numpy()
                                for e in envs], axis=1)
        if counts.iloc[0] == 1:
            warnings.warn(f"{exp} has one run per env: intervals can only resample tasks",
                          stacklevel=2)
    return scores, envs


def curve_intervals(results: pd.DataFrame, metric: str, step: str = "env_step",
                    reps: int | None = None, seed: int = 0, nonfinite: str = "raise") -> pd.DataFrame:
    """Mean over seeds and pointwise 95% bootstrap CI (rliable, over runs) per exp/env/step.

    A run with a NaN or infinite value (a diverged seed) is an error naming it; with
    ``nonfinite='drop'`` the whole run is left out and a warning names it. Steps that some seeds
    lack are dropped with a warning naming those seeds.
    """
    need_columns(results, LONG_COLUMNS, "results table")
    if step not in ("env_step", "agent_step"):
        raise ValueError(f"step={step!r}; valid: ['env_step', 'agent_step']")
    rows = results[results["metric"] == metric]
    if rows.empty:
        raise ValueError(f"no rows with metric {metric!r}; present: "
                         f"{sorted(results['metric'].unique())}")
    rows = _handle_nonfinite(rows, step, nonfinite, f"curve_intervals({metric!r})")
    reps = stats.default_reps(reps)
    out = []
    for (exp, env), g in rows.groupby(["exp_name", "env_name"], sort=False):
        wide = g.pivot_table(index="seed", columns=step, values="value", aggfunc="mean", dropna=False)
        full = wide.dropna(axis=1)
        if full.shape[1] < wide.shape[1]:
            lacking = sorted(wide.index[wide.isna().any(axis=1)].tolist())
            warnings.warn(f"{exp}/{env}: {wide.shape[1] - full.shape[1]} {step}s lack seed(s) {lacking} "
                          "and are dropped from the curve", stacklevel=2)
        x = full.to_numpy(float)
        mean = x.mean(axis=0)
        if x.shape[0] >= 2:
            _, lo, hi = stats.bootstrap_statistic([x], lambda a: a.mean(axis=0), "runs", reps, seed)
        else:
            warnings.warn(f"{exp}/{env}: one seed, no confidence band", stacklevel=2)
            lo = hi = mean
        out.append(pd.DataFrame(dict(exp_name=exp, env_name=env, step=full.columns.to_numpy(),
                                     mean=mean, ci_low=lo, ci_high=hi, n_seeds=x.shape[0],
                                     reps=reps)))
    return pd.concat(out, ignore_index=True)
