"""Evidence statistics on top of rliable: aggregates, profiles, improvement probabilities.

Why rliable: it is the field's standard (Agarwal et al., 2021). Everything here calls its
bootstrap classes (``StratifiedBootstrap``, ``StratifiedIndependentBootstrap``) and its metrics;
what this module adds is input checking, seeding, run-mode resample counts and a paired task
bootstrap for one-run tables. Synergy tools (interactions, Shapley values) are in
``roser_lib.synergy`` and use ``bootstrap_statistic`` from here.

Scores are rliable's format: ``{method: array (runs, tasks)}``, the same task order for every
method. Two bootstrap modes:

* ``"runs"`` (rliable's default, stratified over runs within each task): needs >= 2 runs per
  method; a method with one run would get a zero-width interval, so that is an error.
* ``"tasks"``: ``task_bootstrap=True`` in rliable, which resamples tasks (and runs within them).
  With one run per task (the paper's per-task means) it is a pure task bootstrap. Methods are
  stacked along a last axis so that every method sees the *same* resampled tasks (a paired
  bootstrap, which differences and ratios need).

``auto`` picks ``tasks`` when every method has one run and ``runs`` when all have several.
Deviation: rliable ignores ``random_state``; every call here seeds numpy's global RNG in
``seeded`` and restores it afterwards (book.md, toolchain facts).
"""
from __future__ import annotations

import contextlib
import difflib
import warnings

import numpy as np
import pandas as pd
from rliable import library as rly
from rliable import metrics as rlm

REPS_BY_MODE = {"smoke": 200, "book": 2000, "full": 50000}
AGGREGATES = {"IQM": rlm.aggregate_iqm, "Median": rlm.aggregate_median,
              "Mean": rlm.aggregate_mean, "Optimality Gap": rlm.aggregate_optimality_gap}
BOOTSTRAPS = ("auto", "runs", "tasks")
LONG_COLUMNS = ("exp_name", "env_name", "seed", "metric", "env_step", "agent_step", "value")
ONE_RUN_NOTE = ("1 run per task (per-task means): the interval resamples tasks only; "
                "run-to-run (seed) variation is not in it")


def current_mode() -> str:
    """The run mode from ``roser_lib.mode`` (the one place that reads ROSER_MODE)."""
    from roser_lib.mode import run_mode
    return run_mode()


def default_reps(reps: int | None = None) -> int:
    """Bootstrap resamples: ``reps`` if given, else smoke 200 / book 2000 / full 50000."""
    if reps is None:
        return REPS_BY_MODE[current_mode()]
    if int(reps) < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")
    return int(reps)


@contextlib.contextmanager
def seeded(seed: int):
    """Seed numpy's global RNG for one rliable call and restore the caller's state afterwards."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def aggregate_func(name: str):
    """rliable's aggregate metric by name (IQM, Median, Mean, Optimality Gap)."""
    if name not in AGGREGATES:
        raise ValueError(f"unknown aggregate {name!r}; valid: {list(AGGREGATES)}"
                         + _did_you_mean(name, AGGREGATES))
    return AGGREGATES[name]


def _did_you_mean(name, choices) -> str:
    close = difflib.get_close_matches(str(name), [str(c) for c in choices], n=3)
    return f" (did you mean {close}?)" if close else ""


def check_scores(scores: dict, bootstrap: str = "auto") -> tuple[dict[str, np.ndarray], str]:
    """Validate a score dict and resolve the bootstrap mode; clear errors instead of NaNs."""
    if bootstrap not in BOOTSTRAPS:
        raise ValueError(f"bootstrap={bootstrap!r}; valid: {list(BOOTSTRAPS)}")
    if not scores:
        raise ValueError("no scores given: expected {method: array (runs, tasks)}")
    arrays = {}
    for name, value in scores.items():
        a = np.asarray(value, dtype=float)
        if a.ndim != 2:
            raise ValueError(f"{name}: scores must be 2-D (runs, tasks), got shape {a.shape}; "
                             "wrap a per-task vector as x[None, :] (one run)")
        bad = np.argwhere(~np.isfinite(a))
        if len(bad):
            raise ValueError(f"{name}: non-finite score at (run, task) {bad[:5].tolist()}")
        arrays[name] = a
    n_tasks = {a.shape[1] for a in arrays.values()}
    if len(n_tasks) != 1:
        raise ValueError(f"methods have different task counts: "
                         f"{ {k: a.shape[1] for k, a in arrays.items()} }")
    runs = {k: a.shape[0] for k, a in arrays.items()}
    one = sorted(k for k, r in runs.items() if r == 1)
    if bootstrap == "auto":
        if len(one) == len(runs):
            return arrays, "tasks"
        if one:
            raise ValueError(f"method(s) {one} have one run while others have {runs}: a runs "
                             "bootstrap would give them a zero-width interval. Add runs, or pass "
                             "bootstrap='tasks' to resample tasks instead")
        return arrays, "runs"
    if bootstrap == "runs" and one:
        raise ValueError(f"bootstrap='runs' needs >= 2 runs per method; {one} have one. "
                         "Use bootstrap='tasks'")
    return arrays, bootstrap


def _vec_iqm(x):
    flat = np.sort(x.reshape(-1, x.shape[-1]), axis=0)   # scipy.stats.trim_mean's cut rule
    cut = int(0.25 * flat.shape[0])
    return flat[cut:flat.shape[0] - cut].mean(axis=0)


def _vec_og(x, gamma=1.0):
    return gamma - np.minimum(x, gamma).reshape(-1, x.shape[-1]).mean(axis=0)


#: rliable's aggregates evaluated for K methods at once on a stacked (runs, tasks, K) array.
#: Same formulas as rliable.metrics (25% trimmed mean over all runs x tasks with scipy's cut
#: rule; mean/median of per-task means; gamma - mean(min(x, gamma))) for all methods in one
#: array operation: scipy's trim_mean wrapper alone costs ~1-4 ms a call here, x K methods x
#: reps. Checked against rliable's own functions on the data at every call (and in tests).
VECTORISED = {"IQM": _vec_iqm, "Median": lambda x: np.median(x.mean(axis=0), axis=0),
              "Mean": lambda x: x.mean(axis=0).mean(axis=0), "Optimality Gap": _vec_og}


def bootstrap_statistic(arrays: list[np.ndarray], func, mode: str, reps: int, seed: int = 0,
                        size: float = 0.95, stacked=None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point estimate and percentile CI of ``func(*arrays)`` (a 1-D vector) via rliable.

    ``tasks``: arrays stacked to (runs, tasks, K), ``StratifiedBootstrap(task_bootstrap=True)``,
    so all K inputs share the resampled tasks (paired). ``runs``: rliable's
    ``StratifiedIndependentBootstrap`` (tasks fixed, runs resampled per input and task).
    ``stacked``: optional faster equivalent of ``func`` taking the stacked array (tasks mode);
    it must agree with ``func`` on the data, which is checked.
    """
    point = np.atleast_1d(np.asarray(func(*arrays), dtype=float))
    if mode == "tasks":
        if len({a.shape[0] for a in arrays}) != 1:
            raise ValueError("the paired task bootstrap needs the same number of runs for every "
                             f"method; got {[a.shape[0] for a in arrays]}")
        data = np.stack(arrays, axis=-1)
        if stacked is not None:
            def f(x):
                return np.atleast_1d(np.asarray(stacked(x), dtype=float))

            if not np.allclose(f(data), point, rtol=1e-9, atol=1e-12):
                raise AssertionError(f"vectorised statistic {f(data)} != reference {point}")
        else:
            def f(x):
                return np.atleast_1d(func(*[x[..., k] for k in range(x.shape[-1])]))
        bs = rly.StratifiedBootstrap(data, task_bootstrap=True)
    elif mode == "runs":
        bs = rly.StratifiedIndependentBootstrap(*arrays)

        def f(*xs):
            return np.atleast_1d(func(*xs))
    else:
        raise ValueError(f"mode={mode!r}; valid: ['runs', 'tasks']")
    with seeded(seed), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # degenerate resamples (e.g. all ties)
        ci = bs.conf_int(f, reps=reps, method="percentile", size=size)
    return point, np.asarray(ci[0]), np.asarray(ci[1])


def aggregate_estimates(scores: dict, aggregates=("IQM", "Median", "Mean", "Optimality Gap"),
                        reps: int | None = None, seed: int = 0,
                        bootstrap: str = "auto") -> pd.DataFrame:
    """IQM / median / mean / optimality gap with 95% stratified-bootstrap CIs, one row each.

    Columns: method, aggregate, estimate, ci_low, ci_high, n_runs, n_tasks, reps, bootstrap, note.
    """
    arrays, mode = check_scores(scores, bootstrap)
    reps = default_reps(reps)
    funcs = [aggregate_func(a) for a in aggregates]
    names = list(arrays)
    if mode == "tasks" and len({a.shape[0] for a in arrays.values()}) == 1:
        est, lo, hi = bootstrap_statistic(
            [arrays[n] for n in names], lambda *xs: [f(x) for f in funcs for x in xs],
            mode, reps, seed, stacked=lambda x: np.concatenate(
                [VECTORISED[a](x) for a in aggregates]))
        shape = (len(funcs), len(names))
        est, lo, hi = est.reshape(shape).T, lo.reshape(shape).T, hi.reshape(shape).T
    else:  # rliable's own entry point, one method at a time (runs may differ per method)
        with seeded(seed):
            point, cis = rly.get_interval_estimates(
                arrays, lambda x: np.array([f(x) for f in funcs]), reps=reps,
                task_bootstrap=(mode == "tasks"))
        est = np.array([point[n] for n in names])
        lo, hi = (np.array([cis[n][i] for n in names]) for i in (0, 1))
    note = ONE_RUN_NOTE if all(a.shape[0] == 1 for a in arrays.values()) else ""
    rows = [dict(method=n, aggregate=agg, estimate=est[i, j], ci_low=lo[i, j], ci_high=hi[i, j],
                 n_runs=arrays[n].shape[0], n_tasks=arrays[n].shape[1], reps=reps, bootstrap=mode,
                 note=note)
            for i, n in enumerate(names) for j, agg in enumerate(aggregates)]
    return pd.DataFrame(rows)


def ratio_gain(scores: dict, x: str, y: str, aggregate: str = "IQM", reps: int | None = None,
               seed: int = 0, bootstrap: str = "auto") -> dict:
    """Relative gain agg(x) / agg(y) - 1 with a (paired, in task mode) bootstrap CI."""
    arrays, mode = check_scores({k: scores[k] for k in _require(scores, [x, y])}, bootstrap)
    f = aggregate_func(aggregate)
    reps = default_reps(reps)
    vec = VECTORISED[aggregate]
    est, lo, hi = bootstrap_statistic([arrays[x], arrays[y]], lambda a, b: f(a) / f(b) - 1,
                                      mode, reps, seed, stacked=lambda d: [np.divide(*vec(d)) - 1])
    return dict(x=x, y=y, aggregate=aggregate, estimate=est[0], ci_low=lo[0], ci_high=hi[0],
                reps=reps, bootstrap=mode)


def _require(scores: dict, names) -> list:
    for n in names:
        if n not in scores:
            raise ValueError(f"method {n!r} not in scores; valid: {sorted(scores)}"
                             + _did_you_mean(n, scores))
    return list(names)


def performance_profile(scores: dict, taus=None, reps: int | None = None, seed: int = 0,
                        bootstrap: str = "auto") -> dict:
    """Score distributions (fraction of runs with score > tau) with 95% CI bands, via rliable.

    Returns dict(taus, profiles {method: array}, lower, upper, reps, bootstrap, note).
    """
    arrays, mode = check_scores(scores, bootstrap)
    reps = default_reps(reps)
    if taus is None:
        top = max(1.0, max(a.max() for a in arrays.values()))
        taus = np.linspace(0.0, top, 81)
    taus = np.asarray(taus, dtype=float)
    with seeded(seed):
        profiles, cis = rly.create_performance_profile(
            arrays, taus, reps=reps, task_bootstrap=(mode == "tasks"),
            custom_profile_func=_score_distribution)
    note = ONE_RUN_NOTE if all(a.shape[0] == 1 for a in arrays.values()) else ""
    return dict(taus=taus, profiles=profiles, lower={k: v[0] for k, v in cis.items()},
                upper={k: v[1] for k, v in cis.items()}, reps=reps, bootstrap=mode, note=note)


def _score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """rliable's score distribution, mean(scores > tau), for all taus in one array operation
    (rliable's default np.vectorize loop is ~80x slower; passed through its custom hook)."""
    return (scores[..., None] > taus).mean(axis=(0, 1))


def _poi_counts(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) + 0.5 P(X = Y) per task, averaged over tasks: rliable's value, vectorised.

    Hand-written for speed only: rliable calls scipy's Mann-Whitney test per task and resample
    (~1 ms each: 2000 resamples x 18 tasks = 36 s). The U statistic / (n_x n_y) is exactly this
    count; ``probability_of_improvement`` checks it against rliable's metric on the real data.
    """
    gt = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    eq = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(gt + 0.5 * eq))


def probability_of_improvement(scores: dict, pairs, reps: int | None = None, seed: int = 0,
                               bootstrap: str = "auto") -> pd.DataFrame:
    """P(X > Y) averaged over tasks for each (X, Y) pair, with a 95% bootstrap CI."""
    rows = []
    reps = default_reps(reps)
    for x, y in pairs:
        arrays, mode = check_scores({k: scores[k] for k in _require(scores, [x, y])}, bootstrap)
        ref = rlm.probability_of_improvement(arrays[x], arrays[y])
        fast = _poi_counts(arrays[x], arrays[y])
        if not np.isclose(ref, fast):
            raise AssertionError(f"vectorised P(X>Y) {fast} != rliable's {ref}")
        est, lo, hi = bootstrap_statistic([arrays[x], arrays[y]], _poi_counts, mode, reps, seed)
        rows.append(dict(x=x, y=y, estimate=ref, ci_low=lo[0], ci_high=hi[0], reps=reps,
                         bootstrap=mode))
    return pd.DataFrame(rows)


def normalise(results: pd.DataFrame, normalisers: pd.DataFrame) -> pd.DataFrame:
    """Divide ``value`` by the env's normaliser (``env_name, metric, normaliser`` table)."""
    _need_columns(normalisers, ("env_name", "metric", "normaliser"), "normaliser table")
    table = normalisers.set_index(["env_name", "metric"])["normaliser"]
    keys = pd.MultiIndex.from_frame(results[["env_name", "metric"]])
    missing = sorted(set(keys) - set(table.index))
    if missing:
        envs = list(table.index.get_level_values(0))
        raise ValueError(f"no normaliser for (env, metric) {missing[:5]}; normaliser table has "
                         f"{sorted(set(table.index))[:8]}..." + _did_you_mean(missing[0][0], envs))
    out = results.copy()
    out["value"] = results["value"].to_numpy(float) / table.reindex(keys).to_numpy(float)
    return out


def normaliser_table(normalisers: dict, metric: str = "eval_return") -> pd.DataFrame:
    """``{env_name: factor}`` or ``{env_name: (metric, factor)}`` -> the table ``score_matrix``
    takes; for this project's own envs (the paper's tasks: ``paper.paper_normalisers()``)."""
    rows = [(e, *(v if isinstance(v, tuple) else (metric, v))) for e, v in normalisers.items()]
    return pd.DataFrame(rows, columns=["env_name", "metric", "normaliser"])


def _need_columns(df: pd.DataFrame, columns, what: str) -> None:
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
    _need_columns(results, LONG_COLUMNS, "results table")
    if step not in ("env_step", "agent_step"):
        raise ValueError(f"step={step!r}; valid: ['env_step', 'agent_step']")
    if normalisers is None:
        from roser_lib.paper import paper_normalisers
        normalisers = paper_normalisers()
    _need_columns(normalisers, ("env_name", "metric", "normaliser"), "normaliser table")
    envs = list(dict.fromkeys(results["env_name"])) if envs is None else list(envs)
    known = dict(zip(normalisers["env_name"], normalisers["metric"]))
    missing = [e for e in envs if e not in known]
    if missing:
        raise ValueError(f"env(s) {missing} have no normaliser; known: {sorted(known)}"
                         + _did_you_mean(missing[0], known))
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
    _need_columns(results, LONG_COLUMNS, "results table")
    if step not in ("env_step", "agent_step"):
        raise ValueError(f"step={step!r}; valid: ['env_step', 'agent_step']")
    rows = results[results["metric"] == metric]
    if rows.empty:
        raise ValueError(f"no rows with metric {metric!r}; present: "
                         f"{sorted(results['metric'].unique())}")
    rows = _handle_nonfinite(rows, step, nonfinite, f"curve_intervals({metric!r})")
    reps = default_reps(reps)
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
            _, lo, hi = bootstrap_statistic([x], lambda a: a.mean(axis=0), "runs", reps, seed)
        else:
            warnings.warn(f"{exp}/{env}: one seed, no confidence band", stacklevel=2)
            lo = hi = mean
        out.append(pd.DataFrame(dict(exp_name=exp, env_name=env, step=full.columns.to_numpy(),
                                     mean=mean, ci_low=lo, ci_high=hi, n_seeds=x.shape[0],
                                     reps=reps)))
    return pd.concat(out, ignore_index=True)


_SYNERGY = ("components_of", "lattice", "contrast", "interaction", "stack_excess",
            "add_one_deltas", "leave_one_out_deltas", "complete_sublattices", "shapley_values",
            "sign_map", "task_contrast")


def __getattr__(name: str):
    """Re-export the synergy tools (``roser_lib.synergy``) as ``roser_lib.stats.<name>``."""
    if name in _SYNERGY:
        from roser_lib import synergy
        return getattr(synergy, name)
    raise AttributeError(f"module 'roser_lib.stats' has no attribute {name!r}")
