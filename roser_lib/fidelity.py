"""Is our SAC a faithful SAC? The study's SAC runs against published SAC curves.

Why: the cpu-dmc study's scale was chosen by this check (issue 9), not by whether components
help. A comparison at a size where plain SAC is far weaker than published SACs flatters every
component, so the rule is: our SAC's mean over the study's seeds of the evaluation return at 100k
env steps must lie inside the range (min..max over seeds and sources) that published SACs reach at
the same step (``roser_lib.reference.published_range``), on every locomotion task of the study.

The rule lives here once: ``bench/sac_fidelity.py`` applies it to candidate widths' run folders
(the pilot), and chapter 1 shows it on the study's own ``sac`` cells (:func:`study_sac_check`).
"""
from __future__ import annotations

import textwrap

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from roser_lib import plots, reference, stats, study_evidence
from roser_lib.findings import METRIC

ENV_STEP = 100_000  # env steps: the study's 50k agent steps at DMC's action repeat 2
OURS = "tab:blue"  # not SAC's book colour (grey), which would blend with the published curves


def compare(env: str, scores, env_step: int = ENV_STEP) -> dict:
    """Our seeds' scores at ``env_step`` against the published range there.

    ``where`` is ``inside``, ``below`` or ``above`` (the seed mean against [min, max]), or
    ``no runs``; ``inside`` is its boolean, kept for the pilot's tables. :func:`verdicts` takes
    rows of this form."""
    scores = [float(s) for s in scores]
    ref = reference.published_range(env, env_step)
    mean = float(np.mean(scores)) if scores else float("nan")
    where = ("no runs" if not scores else "below" if mean < ref["min"] else
             "above" if mean > ref["max"] else "inside")
    return {"env": env, "category": reference.TASK_CATEGORY.get(reference.task_name(env), "?"),
            "seeds": len(scores), "mean": mean, "min": min(scores, default=float("nan")),
            "max": max(scores, default=float("nan")), "published_min": ref["min"],
            "published_mean": ref["mean"], "published_max": ref["max"],
            "inside": where == "inside", "where": where}


def verdicts(summary: list[dict], locomotion: list[str], seeds: int) -> list[dict]:
    """Per candidate, the decision rule: it *passes* when its mean over ``seeds`` seeds is inside
    the published range on every locomotion task, *fails* when it is outside on one of them, and is
    *undecided* while a task lacks its ``seeds`` seeds (fewer seeds are shown, never decide)."""
    out = []
    for cand in sorted({r["candidate"] for r in summary}):
        row, decided = {"candidate": cand}, []
        for env in locomotion:
            r = next((r for r in summary if r["candidate"] == cand and r["env"] == env), None)
            if r is None or r["seeds"] < seeds:
                row[env] = f"{r['seeds'] if r else 0} of {seeds} seeds"
                continue
            row[env] = r["where"]  # as :func:`compare` placed the mean
            decided.append(r["where"] == "inside")
        row["verdict"] = ("fails" if not all(decided) else
                          "passes" if len(decided) == len(locomotion) else "undecided")
        out.append(row)
    return out


def _source_curves(env: str, until: int) -> pd.DataFrame:
    """Each published source's mean over its seeds at each logged env step up to ``until``."""
    curves = reference.load_curves()
    rows = curves[(curves["task"] == reference.task_name(env)) & (curves["env_step"] <= until)]
    return rows.groupby(["source", "env_step"])["return"].agg(["mean", "count"]).reset_index()


def study_sac_check(name: str = "cpu-dmc", root=None, reps: int | None = None, seed: int = 0,
                    env_step: int = ENV_STEP) -> study_evidence.Shown:
    """The study's finished ``sac`` cells beside published SAC: learning curves (mean over seeds
    with its 95% bootstrap band, each seed faint) with every source's mean curve, and per task
    where our seed mean at ``env_step`` falls in the published range, with the rule's verdict.

    Works on a partial study: tasks whose ``sac`` cell is unfinished are listed as awaited."""
    data = study_evidence.load(name, root, reps, seed)
    g = study_evidence.grid_status(name, root)
    g = g[g["preset"] == "sac"]
    done = [e for e in data.design["envs"] if g.loc[g["env"] == e, "finished"].all()]
    awaiting = [f"sac on {reference.task_name(e)}" for e in data.design["envs"] if e not in done]
    n_seeds = len(data.design["seeds"])
    rows, figures = [], {}
    if done:
        ev = data.results[(data.results["metric"] == METRIC) & (data.results["exp_name"] == "sac")
                          & data.results["env_name"].isin(done)]
        ci = stats.curve_intervals(ev, METRIC, reps=data.reps, seed=data.seed)
        plots.set_style()
        fig, axes = plt.subplots(1, len(done), figsize=(max(6.0, 4.2 * len(done)), 3.6),
                                 squeeze=False)  # own y scale: returns differ by task
        for ax, env in zip(axes[0], done):
            mine = ev[ev["env_name"] == env]
            for _, run in mine.groupby("seed"):
                ax.plot(run["env_step"], run["value"], color=OURS, lw=0.6,
                        alpha=0.35)
            c = ci[ci["env_name"] == env]
            ax.plot(c["step"], c["mean"], color=OURS, lw=2,
                    label=f"our SAC: mean, 95% CI over {int(c['n_seeds'].iloc[0])} seeds")
            ax.fill_between(c["step"], c["ci_low"], c["ci_high"], color=OURS,
                            alpha=0.2, lw=0)
            for (source, s), style in zip(_source_curves(env, int(c["step"].max())).groupby("source"),
                                          ("--", ":", "-.")):
                ax.plot(s["env_step"], s["mean"], ls=style, color="0.25", marker="o", ms=3, lw=1,
                        label=f"published: {source} (mean of {int(s['count'].max())} seeds)")
            r = compare(env, mine.loc[mine["env_step"] == env_step, "value"], env_step)
            ax.errorbar([env_step], [r["published_mean"]], yerr=[[r["published_mean"] - r["published_min"]],
                        [r["published_max"] - r["published_mean"]]], fmt="none", ecolor="k",
                        capsize=5, lw=1.5, label="published range at 100k (all seeds, all sources)")
            ax.set_title(reference.task_name(env))
            ax.set_xlabel(plots.STEP_LABELS["env_step"])
            ax.xaxis.set_major_formatter(lambda x, _: f"{x / 1000:.0f}k")
            rows.append(r)
        axes[0][0].set_ylabel("evaluation return")
        fig.legend(*axes[0][0].get_legend_handles_labels(), loc="lower center", ncol=2,
                   fontsize="x-small", bbox_to_anchor=(0.5, 0.08))
        fig.tight_layout(rect=(0, 0.27, 1, 1))
        fig.text(0.01, 0.07, textwrap.fill(
            f"Thick line: our SAC's mean over seeds; shading: pointwise 95% bootstrap CI over seeds "
            f"({data.reps} resamples); thin lines: each seed. Grey: published SACs (data/reference/). "
            f"Study {name}: its sac cells (fidelity scale).", 110), fontsize="x-small", color="0.3",
            va="top")
        plt.close(fig)
        figures["sac_vs_published"] = fig
    table = pd.DataFrame(rows, columns=["env", "category", "seeds", "mean", "min", "max",
                                        "published_min", "published_mean", "published_max", "where"])
    loco = [e for e in data.design["envs"] if data.design["categories"][e] == "locomotion"]
    summary = [{**r, "candidate": "study"} for r in rows]
    verdict = verdicts(summary, loco, n_seeds)[0]["verdict"] if summary else "undecided"
    words = [f"{reference.task_name(r['env'])}: our {r['seeds']}-seed mean at {env_step:,} env steps "
             f"is {r['mean']:.0f} (seeds {r['min']:.0f} to {r['max']:.0f}), published SACs "
             f"{r['published_min']:.0f} to {r['published_max']:.0f} (mean {r['published_mean']:.0f}): "
             f"**{r['where']}**." for r in rows]
    text = " ".join(words) or "No `sac` cell of the study has finished yet."
    text += (f" By the rule (inside on every locomotion task, with all {n_seeds} seeds) our SAC "
             f"**{verdict}**" + (f"; awaiting {', '.join(awaiting)}." if awaiting else "."))
    values = {"verdict": verdict, "n_done": len(done), "n_tasks": len(data.design["envs"])}
    for r in rows:
        key = reference.task_name(r["env"]).replace("-", "_")
        values.update({f"{key}_mean": r["mean"], f"{key}_where": r["where"]})
    return study_evidence.Shown(figures, text, values, awaiting)
