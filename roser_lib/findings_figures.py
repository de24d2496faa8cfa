"""The figures of ``python -m roser_lib report cpu-dmc``: what ``roser_lib.findings`` computes, drawn.

Why a module of its own: the findings (scores, contrasts, verdicts) are the pre-registered rule
and draw nothing, so ``report --no-figures`` never imports the book's plotting code
(``roser_lib.plots``, seaborn); the figures only draw the findings' tables. Each study-wide figure
is one function, so a chapter (``roser_lib.study_evidence``) shows it with the same code that
writes ``figures/*.png``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from roser_lib import plots, reference, stats
from roser_lib.findings import (FINDINGS, METRIC, SCOPES, iqm_intervals, missing_cells, run_scores,
                                score_arrays, scope_envs)


def write_figures(results: pd.DataFrame, design: dict, table: pd.DataFrame,
                  per_task: pd.DataFrame, out: Path, reps: int, seed: int = 0) -> list[Path]:
    """The chapters' figures as PNGs in ``out``: learning curves (all variants and per finding),
    score intervals, per-task dots, performance profiles, the OS x R corner matrix, the findings
    matrix and the per-task sign map. Figures that need missing cells are skipped."""
    out.mkdir(parents=True, exist_ok=True)
    runs = run_scores(results)
    envs, seeds = design["envs"], design["seeds"]
    complete = [p for p in design["presets"] if not missing_cells(runs, [p], envs, seeds)]
    ev = results[(results["metric"] == METRIC) & results["env_name"].isin(envs)]
    ev = ev.assign(exp_name=ev["exp_name"].map(plots.display_name))
    ci = stats.curve_intervals(ev, METRIC, reps=reps, seed=seed)  # one bootstrap, 8 figures
    figs = {"curves": plots.learning_curves(None, envs=envs, ci=ci)}
    if "SAC" in set(ci["exp_name"]):  # our SAC beside published SACs (the fidelity check)
        ranges = {}
        for e in envs:
            try:
                ranges[e] = [reference.published_range(e, s) for s in (50_000, 100_000)]
            except ValueError:  # a task without published curves: no overlay
                continue
        figs["sac_vs_published"] = plots.add_reference_ranges(
            plots.learning_curves(None, envs=envs, ci=ci, methods=["SAC"]), ranges)
    for f in FINDINGS:
        names = [plots.display_name(p) for p in f.weights]
        if set(names) <= set(ci["exp_name"]):
            figs[f"curves_finding{f.id}"] = plots.learning_curves(None, envs=envs, ci=ci,
                                                                  methods=names)
    if complete:
        for score, name, what in (("final", "scores_final", "last evaluation return"),
                                  ("max", "scores", "max evaluation return")):
            arrays = {plots.display_name(p): a for p, a in
                      score_arrays(runs, complete, envs, seeds, score).items()}
            agg = pd.concat([iqm_intervals(
                {m: a[:, [envs.index(e) for e in scope_envs(design, sc)]] for m, a in arrays.items()},
                reps, seed).assign(scope=sc) for sc in SCOPES])
            figs[name] = plots.interval_plot(agg, panel="scope", xlabel=f"IQM of {what} / 1000",
                                             title=f"Score = {what} / 1000, IQM over seeds x tasks")
        figs["task_dots"] = plots.task_dots_plot(arrays, envs, ylabel="max evaluation return / 1000")
        figs["profiles"] = profiles_figure(arrays, reps, seed)
        corners = corners_figure(arrays, table, reps, seed)
        if corners is not None:
            figs["os_r_corners"] = corners
    matrix = findings_matrix_figure(table)
    if matrix is not None:
        figs["findings_matrix"] = matrix
    if len(per_task):
        figs["sign_map"] = sign_map_figure(per_task, envs)
    return plots.save_figures(figs, out)


# The figures of the whole study, one function each, so that a chapter can show one of them
# (roser_lib.study_evidence) with the same code that writes figures/*.png.
def profiles_figure(arrays: dict, reps: int, seed: int = 0):
    """Performance profiles of ``{display name: array (seeds, tasks)}`` (max score)."""
    return plots.profile_plot(
        stats.performance_profile(arrays, taus=np.linspace(0, 1, 51), reps=reps, seed=seed),
        xlabel="max evaluation return / 1000 (τ)", title="Performance profiles, all tasks")


def corners_figure(arrays: dict, table: pd.DataFrame, reps: int, seed: int = 0):
    """The OS x R face of the lattice with finding 3's interaction; None while its corners
    (display names in ``arrays``) or the interaction's estimate are missing."""
    corners = ["sac", "sac+os", "sac+r", "sac+os+r"]
    inter = table[(table["finding"] == 3) & (table["scope"] == "all")].iloc[0]
    if not ({plots.display_name(p) for p in corners} <= set(arrays) and np.isfinite(inter["estimate"])):
        return None
    cells = iqm_intervals({p: arrays[plots.display_name(p)] for p in corners}, reps, seed)
    cells["OS"] = cells["method"].map(lambda m: "with OS" if "os" in m else "without OS")
    cells["R"] = cells["method"].map(lambda m: "with R" if "+r" in m else "without R")
    cells["label"] = cells["method"].map(plots.display_name)
    return plots.corner_matrix_plot(cells, row="R", col="OS", interaction=inter.to_dict(),
                                    title="The OS x R corners (IQM, all tasks)")


def findings_matrix_figure(table: pd.DataFrame):
    """Every finding's contrast by scope (rows with an estimate); None when none has one."""
    ok = table[np.isfinite(table["estimate"].astype(float))]
    if not len(ok):
        return None
    return plots.interaction_heatmap(
        ok.assign(label=ok["finding"].map({f.id: f.label for f in FINDINGS}),
                  bootstrap="runs", note=""), "label", "scope",
        title="Each finding's contrast (IQM, max score)", label="contrast (score / 1000)")


def sign_map_figure(per_task: pd.DataFrame, envs):
    """Per-task sign of each finding's contrast (rows of ``per_task_contrasts``, not empty)."""
    sm = per_task.assign(method=per_task["finding"].map({f.id: f.label for f in FINDINGS}),
                         delta=per_task["estimate"], reference="the claim's baseline")
    return plots.sign_map_plot(sm, tasks=envs, methods=[f.label for f in FINDINGS],
                               label="contrast (score / 1000)",
                               title="Per-task sign of each finding's contrast")
