"""The paper's published tables (``data/paper/``): loaders and transcription checks.

Why a module of its own: every number the book states about the paper is computed from these
files, so the loaders are the single door to them. The CSVs are transcribed by hand from
``/work/shared/paper/roser-paper.tex`` (see ``data/paper/README.md``); nothing regenerates them,
and ``python -m pytest tests/test_paper_data.py`` checks them.

Spec: book.md "Data"; algorithms.md §9 (the table's Mean/Median/IQM rows aggregate raw scores,
per-seed scores are unpublished).
"""
from __future__ import annotations

import difflib
from pathlib import Path

import numpy as np
import pandas as pd

PAPER_METHODS = ("SAC", "SAC+R", "SAC+OS", "SAC+ER", "Naive Stack", "ROSER")
CATEGORIES = ("locomotion", "manipulation")
#: metric column of environments.csv -> metric name in our long-format results tables
METRIC_NAMES = {"return": "eval_return", "success_rate": "eval_success"}

TABLES = {
    "main_results": "main_results.csv",
    "main_results_aggregates": "main_results_aggregates.csv",
    "synergy_analysis": "synergy_analysis.csv",
    "ddpg_comparison": "ddpg_comparison.csv",
    "environments": "environments.csv",
    "environment_suites": "environment_suites.csv",
    "hparams_backbone": "hparams_backbone.csv",
    "hparams_r": "hparams_r.csv",
    "hparams_os": "hparams_os.csv",
    "hparams_er": "hparams_er.csv",
    "text_claims": "text_claims.csv",
}


def repo_root() -> Path:
    """The repository root: the folder that holds ``roser_lib/`` (and ``data/``)."""
    return Path(__file__).resolve().parent.parent


def data_dir(sub: str = "paper") -> Path:
    """``<repo>/data/<sub>``; a clear error when the data folder is missing (e.g. a wheel install)."""
    path = repo_root() / "data" / sub
    if not path.is_dir():
        raise FileNotFoundError(
            f"data folder {path} not found. roser_lib looks for data/ next to the package "
            f"(roser_lib/../data); run from a checkout of the repository, not an installed copy.")
    return path


def load_table(name: str) -> pd.DataFrame:
    """Load one transcribed table by name (see ``TABLES``)."""
    if name not in TABLES:
        close = difflib.get_close_matches(name, TABLES, n=3)
        raise ValueError(f"unknown paper table {name!r}; valid: {sorted(TABLES)}"
                         + (f" (did you mean {close}?)" if close else ""))
    path = data_dir() / TABLES[name]
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing; data/paper/README.md lists the expected files")
    return pd.read_csv(path, true_values=["true"], false_values=["false"], keep_default_na=False,
                       na_values=[""])


def main_results() -> pd.DataFrame:
    """Complete Main Results (appendix_results), long: 18 tasks x 6 methods, score + 95% CI."""
    return load_table("main_results")


def main_aggregates() -> pd.DataFrame:
    """The Mean/Median/IQM rows of the same table, as printed (raw-score aggregates)."""
    return load_table("main_results_aggregates")


def synergy_analysis() -> pd.DataFrame:
    """tab_analysis: IQM [95% CI] of R vs R★ and ER(P) vs ER(U2P), in vanilla SAC and in ROSER."""
    return load_table("synergy_analysis")


def ddpg_comparison() -> pd.DataFrame:
    """tab:ddpg_comparison: Median/IQM/Mean [95% CI] per category for the DDPG variants."""
    return load_table("ddpg_comparison")


def environments() -> pd.DataFrame:
    """Per task: suite, dims, category, metric, normaliser, episode length, repeat, env steps."""
    return load_table("environments")


def environment_suites() -> pd.DataFrame:
    """The suite-level "Environment details" table (appendix:environment_detail)."""
    return load_table("environment_suites")


def hyperparameters(table: str) -> pd.DataFrame:
    """One hyperparameter table: ``"backbone"``, ``"r"``, ``"os"`` or ``"er"``."""
    return load_table(f"hparams_{table.lower()}")


def text_claims() -> pd.DataFrame:
    """Numbers the paper states in its prose (abstract "~17.60%", tab_analysis deltas, ...)."""
    return load_table("text_claims")


def claim(name: str) -> float:
    """One stated number by its ``claim`` id (e.g. ``"abstract_gain_over_naive"``)."""
    df = text_claims().set_index("claim")
    if name not in df.index:
        raise ValueError(f"unknown claim {name!r}; valid: {list(df.index)}")
    return float(df.loc[name, "value"])


def paper_normalisers() -> pd.DataFrame:
    """Normaliser table in the form ``stats.score_matrix`` takes (env_name, metric, normaliser).

    From the environment table's caption: return / 1000, Reach / 10000, success rate as is.
    """
    env = environments()
    return pd.DataFrame({"env_name": env["task_id"], "metric": env["metric"].map(METRIC_NAMES),
                         "normaliser": env["normaliser"].astype(float)})


def paper_scores(normalised: bool = True, category: str | None = None,
                 methods=PAPER_METHODS) -> tuple[dict[str, np.ndarray], list[str]]:
    """The main table as rliable score matrices ``{method: array (1, n_tasks)}`` and task ids.

    The "runs" dimension is 1: the paper publishes per-task means over 8 seeds, not per-seed
    scores, so any interval computed from this can only resample tasks.
    """
    df = main_results().merge(environments()[["task_id", "normaliser"]], on="task_id",
                              validate="many_to_one")
    if category is not None:
        if category not in CATEGORIES:
            raise ValueError(f"unknown category {category!r}; valid: {list(CATEGORIES)}")
        df = df[df["category"] == category]
    tasks = list(dict.fromkeys(df["task_id"]))
    missing = sorted(set(methods) - set(df["method"]))
    if missing:
        raise ValueError(f"methods {missing} not in the main table; valid: {list(PAPER_METHODS)}")
    value = df["score"] / df["normaliser"] if normalised else df["score"]
    wide = df.assign(value=value).pivot(index="task_id", columns="method", values="value")
    wide = wide.loc[tasks]
    return {m: wide[m].to_numpy(float)[None, :] for m in methods}, tasks


def validate() -> list[str]:
    """Internal consistency checks of the transcription; returns a list of problems (empty = ok).

    Why: a mistyped cell would silently change every re-analysis; these are the checks a second
    reader would do by eye (counts, completeness, CI brackets, dims against the env table).
    """
    problems: list[str] = []
    main, env, suites = main_results(), environments(), environment_suites()
    if len(main) != 18 * len(PAPER_METHODS):
        problems.append(f"main_results has {len(main)} rows, expected {18 * len(PAPER_METHODS)}")
    per_task = main.groupby("task_id")["method"].apply(set)
    for task, got in per_task.items():
        if got != set(PAPER_METHODS):
            problems.append(f"{task}: methods {sorted(got)} != {sorted(PAPER_METHODS)}")
    for name, df, col in [("main_results", main, "score"),
                          ("main_results_aggregates", main_aggregates(), "score"),
                          ("synergy_analysis", synergy_analysis(), "iqm"),
                          ("ddpg_comparison", ddpg_comparison(), "value")]:
        bad = df[(df["ci_low"] > df[col]) | (df["ci_high"] < df[col])]
        problems += [f"{name}: CI [{r.ci_low}, {r.ci_high}] does not bracket {getattr(r, col)} "
                     f"(row {i})" for i, r in bad.iterrows()]
    if set(main["task_id"]) != set(env["task_id"]):
        problems.append("task ids differ between main_results and environments: "
                        f"{sorted(set(main['task_id']) ^ set(env['task_id']))}")
    meta = main.drop_duplicates("task_id").set_index("task_id")[["task", "suite", "category"]]
    joined = meta.join(env.set_index("task_id")[["task", "suite", "category"]], rsuffix="_env")
    for col in ("task", "suite", "category"):
        for task in joined.index[joined[col] != joined[f"{col}_env"]]:
            problems.append(f"{task}: {col} differs between main_results and environments")
    per_suite = env.merge(suites, on="suite", suffixes=("", "_suite"))
    for col in ("episode_length_min", "episode_length_max", "action_repeat", "total_env_steps",
                "metric"):
        for task in per_suite.loc[per_suite[col] != per_suite[f"{col}_suite"], "task_id"]:
            problems.append(f"{task}: {col} differs from the suite table")
    expected_norm = np.where(env["metric"] == "success_rate", 1,
                             np.where(env["task_id"] == "h1-reach", 10000, 1000))
    for task in env.loc[env["normaliser"] != expected_norm, "task_id"]:
        problems.append(f"{task}: normaliser does not follow the env-table caption")
    success = main.merge(env[["task_id", "metric"]], on="task_id")
    success = success[success["metric"] == "success_rate"]
    if ((success[["score", "ci_low", "ci_high"]] < 0) | (success[["score", "ci_low", "ci_high"]] > 1)).any().any():
        problems.append("a success-rate cell lies outside [0, 1]")
    return problems


def check() -> None:
    """Raise ``ValueError`` listing every transcription problem ``validate`` finds."""
    problems = validate()
    if problems:
        raise ValueError("paper data failed validation:\n  " + "\n  ".join(problems))
