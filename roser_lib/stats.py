"""Evidence statistics on top of rliable: aggregates, profiles, improvement probabilities.

Why rliable: it is the field's standard (Agarwal et al., 2021). Everything here calls its
bootstrap classes (``StratifiedBootstrap``, ``StratifiedIndependentBootstrap``) and its metrics;
what this module adds is input checking, seeding, run-mode resample counts and a paired task
bootstrap for one-run tables. Synergy tools (interactions, Shapley values) are in
``roser_lib.synergy`` and use ``bootstrap_statistic`` from here; scores and curves from a
long-format results table are ``roser_lib.results_table``. Both are re-exported here
(``stats.contrast``, ``stats.score_matrix`` ...).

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
                         + did_you_mean(name, AGGREGATES))
    return AGGREGATES[name]


def did_you_mean(name, choices) -> str:
    """`` (did you mean [...]?)`` with the closest of ``choices``, or nothing (for error messages)."""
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
                             + did_you_mean(n, scores))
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


# re-exported lazily: synergy and results_table import this module, so it cannot import them at the top
_SYNERGY = ("components_of", "lattice", "contrast", "interaction", "stack_excess",
            "add_one_deltas", "leave_one_out_deltas", "complete_sublattices", "shapley_values",
            "sign_map", "task_contrast")

_RESULTS_TABLE = ("LONG_COLUMNS", "NONFINITE", "normalise", "normaliser_table", "score_matrix", "curve_intervals")


def __getattr__(name: str):
    """Re-export the synergy tools (``roser_lib.synergy``) and the results-table functions
    (``roser_lib.results_table``) as ``roser_lib.stats.<name>``."""
    if name in _SYNERGY:
        from roser_lib import synergy
        return getattr(synergy, name)
    if name in _RESULTS_TABLE:
        from roser_lib import results_table
        return getattr(results_table, name)
    raise AttributeError(f"module 'roser_lib.stats' has no attribute {name!r}")
