"""The book's plots: one seaborn style and one fixed colour per method, in every chapter.

Why fixed colours: a reader who learns "ROSER is red" in chapter 1 should not have to re-read
legends later. Every function returns a matplotlib ``Figure`` (it never picks a backend: no
``matplotlib.use``), names its units on the axes (env steps or agent steps; return, success rate
or normalised score) and prints its bootstrap resample count in a footer. Statistics come from
``roser_lib.stats``/``roser_lib.synergy``; nothing here computes an interval itself.
"""
from __future__ import annotations

import zlib

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns
from matplotlib.patches import Rectangle

from roser_lib import stats

METHOD_COLORS = {
    "SAC": "#7f7f7f", "SAC+R": "#1f77b4", "SAC+OS": "#2ca02c", "SAC+ER": "#9467bd",
    "Naive Stack": "#ff7f0e", "ROSER": "#d62728", "SAC+OS+R": "#17becf", "SAC+OS+R★": "#8c564b",
    "ROSER(P)": "#e377c2", "SAC+R★": "#bcbd22", "SAC+ER(U2P)": "#aec7e8", "SAC+OS+ER": "#98df8a",
}
_FALLBACK = sns.color_palette("colorblind", 10).as_hex()
STEP_LABELS = {"env_step": "environment steps (simulator frames)",
               "agent_step": "agent steps (policy decisions)"}
METRIC_LABELS = {"eval_return": "evaluation return", "eval_success": "evaluation success rate",
                 "return": "return", "success_rate": "success rate",
                 "normalised": "normalised score"}


def save_figures(figs: dict, out) -> list:
    """Save ``{name: figure}`` as ``out/<name>.png``, close each figure, return the paths."""
    from pathlib import Path
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figs.items():
        path = out / f"{name}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def set_style() -> None:
    """The book's style: seaborn whitegrid, notebook context, the method palette first."""
    sns.set_theme(context="notebook", style="whitegrid",
                  palette=list(dict.fromkeys(METHOD_COLORS.values())))
    plt.rcParams.update({"figure.dpi": 100, "savefig.dpi": 120, "savefig.bbox": "tight",
                         "axes.titlesize": "medium"})


# roser_lib preset names (what train() logs as exp_name) -> the paper's method names
PRESET_NAMES = {"sac": "SAC", "sac+r": "SAC+R", "sac+os": "SAC+OS", "sac+er": "SAC+ER",
                "naive-stack": "Naive Stack", "roser": "ROSER", "sac+os+r": "SAC+OS+R",
                "sac+os+rstar": "SAC+OS+R★", "roser(p)": "ROSER(P)", "sac+rstar": "SAC+R★",
                "sac+er(u2p)": "SAC+ER(U2P)", "sac+os+er": "SAC+OS+ER", "ddpg": "DDPG",
                "ddpg+naive-stack": "DDPG+Naive Stack", "ddpg+roser": "DDPG+ROSER"}


def display_name(preset: str) -> str:
    """The paper's method name of a preset (``sac+os`` -> ``SAC+OS``); other names unchanged."""
    return PRESET_NAMES.get(preset, preset)


def method_color(name: str) -> str:
    """Fixed colour per method (paper names or preset names); DDPG variants share their SAC
    counterpart's colour."""
    name = display_name(name)
    key = name[len("DDPG+"):] if name.startswith("DDPG+") else ("SAC" if name == "DDPG" else name)
    if key in METHOD_COLORS:
        return METHOD_COLORS[key]
    return _FALLBACK[zlib.crc32(key.encode()) % len(_FALLBACK)]


def _footer(fig, text: str) -> None:
    fig.text(0.01, -0.03, text, ha="left", va="top", fontsize="small", color="0.3",
             gid="footer", wrap=True)


def _boot_text(df_or_dict) -> str:
    get = df_or_dict.get if isinstance(df_or_dict, dict) else (
        lambda k, d=None: df_or_dict[k].iloc[0] if k in df_or_dict else d)
    reps, mode, note = get("reps"), get("bootstrap", "runs"), get("note", "")
    text = f"95% percentile CIs: rliable {mode} bootstrap, {int(reps)} resamples."
    return text + (f" {note}." if note else "")


def learning_curves(results: pd.DataFrame | None, metric: str = "eval_return",
                    step: str = "env_step", reps: int | None = None, seed: int = 0, envs=None,
                    ylabel: str | None = None, ci: pd.DataFrame | None = None, methods=None):
    """Mean over seeds per method with 95% bootstrap CI shading; one panel per env.

    ``ci``: rows of ``stats.curve_intervals`` computed once (then ``results`` may be None), so
    several figures of method subsets (``methods``) share one bootstrap.
    """
    set_style()
    if ci is None:
        reps = stats.default_reps(reps)
        ci = stats.curve_intervals(results, metric, step=step, reps=reps, seed=seed)
    else:
        reps = int(ci["reps"].iloc[0])
    if methods is not None:
        ci = ci[ci["exp_name"].isin(list(methods))]
    envs = list(envs) if envs is not None else list(dict.fromkeys(ci["env_name"]))
    fig, axes = plt.subplots(1, len(envs), figsize=(4.6 * len(envs), 3.6), squeeze=False)
    for ax, env in zip(axes[0], envs):
        for exp, d in ci[ci["env_name"] == env].groupby("exp_name", sort=False):
            n, color = int(d["n_seeds"].iloc[0]), method_color(exp)
            label = (f"{exp} (95% bootstrap CI over {n} seeds)" if n >= 2
                     else f"{exp} (1 seed, no CI)")
            ax.plot(d["step"], d["mean"], color=color, label=label, lw=1.8)
            if n >= 2:
                ax.fill_between(d["step"], d["ci_low"], d["ci_high"], color=color, alpha=0.2,
                                lw=0)
        ax.set_title(env)
        ax.set_xlabel(STEP_LABELS[step])
        ax.set_ylabel(ylabel or METRIC_LABELS.get(metric, metric))
        ax.legend(fontsize="x-small", loc="best")
    _footer(fig, f"Lines: mean over seeds. Shading: pointwise 95% bootstrap CI over seeds "
                 f"(rliable, {reps} resamples).")
    fig.tight_layout()
    return fig


def seed_scores_plot(panels: dict[str, dict], ylabel: str, method: str = "SAC"):
    """Every seed's score as a dot, the IQM as a line and its 95% CI shaded; one panel per env.

    ``panels[env]``: ``seeds`` and ``scores`` (same length), ``iqm``, ``ci_low``, ``ci_high`` and
    ``reps`` from ``stats.aggregate_estimates`` (an interval over seeds), optional ``title``.
    Dots, not only an interval, because one failed seed among many is exactly what an IQM hides.
    """
    set_style()
    color = method_color(method)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    for ax, (env, p) in zip(axes[0], panels.items()):
        if len(p["seeds"]) != len(p["scores"]):
            raise ValueError(f"{env}: {len(p['seeds'])} seeds but {len(p['scores'])} scores")
        ax.axhspan(p["ci_low"], p["ci_high"], color=color, alpha=0.2, lw=0, gid="ci",
                   label="95% bootstrap CI of the IQM over seeds")
        ax.axhline(p["iqm"], color=color, lw=1.5, gid="iqm", label="IQM over seeds")
        ax.scatter(p["seeds"], p["scores"], color="k", s=22, zorder=3, label="one seed")
        ax.set_title(p.get("title", env))
        ax.set_xlabel("seed")
        ax.set_xticks(list(p["seeds"]))
        ax.set_ylabel(ylabel)
        ax.legend(fontsize="x-small", loc="best")
    reps = {int(p["reps"]) for p in panels.values()}
    _footer(fig, f"Dots: one seed each. Line: IQM over seeds; shading: its 95% percentile bootstrap "
                 f"CI over seeds (rliable, {', '.join(map(str, sorted(reps)))} resamples).")
    fig.tight_layout()
    return fig


def interval_plot(df: pd.DataFrame, panel: str = "aggregate", label: str = "method",
                  xlabel: str = "normalised score", title: str | None = None,
                  color: str | None = None):
    """rliable-style interval estimates: one panel per aggregate, a bar spanning each CI and a
    black tick at the point estimate. ``df``: rows of ``stats.aggregate_estimates`` (any frame
    with estimate, ci_low, ci_high, reps, bootstrap). ``color``: one colour for all bars
    (default: the method palette by label)."""
    set_style()
    panels = list(dict.fromkeys(df[panel]))
    n_rows = df.groupby(panel)[label].nunique().max()
    fig, axes = plt.subplots(1, len(panels), squeeze=False,
                             figsize=(3.3 * len(panels) + 1.5, 0.42 * n_rows + 1.6))
    for ax, p in zip(axes[0], panels):
        d = df[df[panel] == p].reset_index(drop=True)
        y = np.arange(len(d))
        ax.barh(y, d["ci_high"] - d["ci_low"], left=d["ci_low"], height=0.6, alpha=0.75,
                color=[color or method_color(m) for m in d[label]])
        for yi, est in zip(y, d["estimate"]):
            ax.plot([est, est], [yi - 0.3, yi + 0.3], color="k", lw=2)
        ax.set_yticks(y, d[label])
        ax.invert_yaxis()  # first row on top
        ax.set_title(str(p))
        ax.set_xlabel(xlabel)
    if title:
        fig.suptitle(title)
    _footer(fig, _boot_text(df))
    fig.tight_layout()
    return fig


def profile_plot(profile: dict, xlabel: str = "normalised score τ", title: str | None = None):
    """Performance profiles (``stats.performance_profile``) with their 95% CI bands."""
    set_style()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for m, prof in profile["profiles"].items():
        color = method_color(m)
        ax.plot(profile["taus"], prof, color=color, label=m, lw=1.8)
        ax.fill_between(profile["taus"], profile["lower"][m], profile["upper"][m], color=color,
                        alpha=0.15, lw=0)
    one_run = "1 run" in profile.get("note", "")
    ax.set_ylabel(f"fraction of {'tasks' if one_run else 'runs'} with score > τ")
    ax.set_xlabel(xlabel)
    ax.legend(fontsize="x-small")
    if title:
        ax.set_title(title)
    _footer(fig, _boot_text(profile))
    fig.tight_layout()
    return fig


def interaction_heatmap(df: pd.DataFrame, row: str, col: str, value: str = "estimate",
                        title: str | None = None, fmt: str = ".3f",
                        label: str = "interaction (normalised score)"):
    """Heatmap of interaction estimates with CIs; cells whose CI includes 0 are hatched and
    marked "n.s." (not significant at 95%)."""
    set_style()
    rows, cols = list(dict.fromkeys(df[row])), list(dict.fromkeys(df[col]))
    grid = df.pivot(index=row, columns=col, values=value).loc[rows, cols]
    lim = max(float(np.nanmax(np.abs(grid.to_numpy(float)))), 1e-9)
    fig, ax = plt.subplots(figsize=(1.9 * len(cols) + 2.2, 1.0 * len(rows) + 1.6))
    im = ax.imshow(grid.to_numpy(float), cmap="RdBu", vmin=-lim, vmax=lim, aspect="auto")
    fig.colorbar(im, ax=ax, label=label)
    for _, r in df.iterrows():
        i, j = rows.index(r[row]), cols.index(r[col])
        ns = not (r["ci_low"] > 0 or r["ci_high"] < 0)
        text = f"{r[value]:{fmt}}\n[{r['ci_low']:{fmt}}, {r['ci_high']:{fmt}}]" + ("\nn.s." if ns else "")
        ax.text(j, i, text, ha="center", va="center", fontsize="small", gid=f"cell:{i},{j}",
                color="white" if abs(r[value]) > 0.6 * lim else "black",
                bbox=dict(boxstyle="round", fc="white", alpha=0.6, lw=0) if ns else None)
        if ns:
            ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", lw=0,
                                   edgecolor="0.5", gid=f"ns:{i},{j}"))
    ax.set_xticks(range(len(cols)), cols)
    ax.set_yticks(range(len(rows)), rows)
    ax.grid(False)
    if title:
        ax.set_title(title)
    _footer(fig, "n.s. (hatched): 95% CI includes 0. " + _boot_text(df))
    fig.tight_layout()
    return fig


def delta_bars(df: pd.DataFrame, ylabel: str = "Δ IQM (normalised score)",
               title: str | None = None):
    """Leave-one-out vs add-one deltas per component (rows of ``synergy.add_one_deltas`` and
    ``leave_one_out_deltas``); deltas that the results cannot compute are shown as "n/a"."""
    set_style()
    comps = sorted(dict.fromkeys(df["component"]))
    kinds = ["add-one", "leave-one-out"]
    fig, ax = plt.subplots(figsize=(1.6 * len(comps) + 2.5, 3.6))
    for k, (kind, shift, color) in enumerate(zip(kinds, (-0.2, 0.2), ("#4c72b0", "#dd8452"))):
        d = df[df["kind"] == kind].set_index("component").reindex(comps)
        ok = d["status"].eq("ok").to_numpy()
        x = np.arange(len(comps)) + shift
        h = np.where(ok, d["estimate"].to_numpy(float), 0.0)
        err = np.where(ok, [h - d["ci_low"].to_numpy(float), d["ci_high"].to_numpy(float) - h], 0.0)
        ax.bar(x, h, width=0.38, color=color, label=kind, yerr=err, capsize=3, gid=kind)
        for xi, good in zip(x, ok):
            if not good:
                ax.text(xi, 0, "n/a", ha="center", va="bottom", fontsize="small", gid="n/a")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(range(len(comps)), comps)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    ok = df[df["status"] == "ok"]
    text = "n/a: the needed corner of the lattice has no results. " if len(ok) < len(df) else ""
    _footer(fig, text + (_boot_text(ok) if len(ok) else ""))
    fig.tight_layout()
    return fig


def sign_map_plot(df: pd.DataFrame, tasks=None, title: str | None = None,
                  label: str = "Δ normalised score vs reference", methods=None):
    """Per-task sign map (``synergy.sign_map``): colour = delta, text = sign (+ / − / 0).
    ``tasks`` / ``methods``: rows and columns to draw (default: those in ``df``)."""
    set_style()
    tasks = list(tasks) if tasks is not None else list(dict.fromkeys(df["task"]))
    methods = list(methods) if methods is not None else list(dict.fromkeys(df["method"]))
    # a (task, method) pair without a row (its cells not in yet) stays a blank square
    grid = df.pivot(index="task", columns="method", values="delta").reindex(index=tasks,
                                                                            columns=methods)
    lim = max(float(np.nanmax(np.abs(grid.to_numpy(float)))), 1e-9)
    long = max(map(len, map(str, methods))) > 12  # long labels (finding names) are tilted
    two_lines = (df["evidence"] == "CI includes 0").any()  # cells with "n.s." need taller rows
    fig, ax = plt.subplots(figsize=(1.5 * len(methods) + 3.0, (0.6 if two_lines else 0.32)
                                    * len(tasks) + 1.6 + (1.4 if long else 0)))
    im = ax.imshow(grid.to_numpy(float), cmap="RdBu", vmin=-lim, vmax=lim, aspect="auto")
    fig.colorbar(im, ax=ax, label=label)
    ev = df.set_index(["task", "method"])["evidence"]
    for i, t in enumerate(tasks):
        for j, m in enumerate(methods):
            v = grid.iloc[i, j]
            if not np.isfinite(v):
                ax.text(j, i, "awaits", ha="center", va="center", fontsize="x-small",
                        color="0.5", gid=f"awaits:{t}:{m}")
                continue
            mark = "+" if v > 0 else ("−" if v < 0 else "0")
            ns = "\nn.s." if ev.get((t, m)) == "CI includes 0" else ""  # sign not resolved
            ax.text(j, i, f"{mark} {abs(v):.2f}{ns}", ha="center", va="center", fontsize="x-small",
                    color="white" if abs(v) > 0.6 * lim else "black", gid=f"sign:{t}:{m}")
    ax.set_xticks(range(len(methods)), methods, rotation=30 if long else 0,
                  ha="right" if long else "center")
    ax.set_yticks(range(len(tasks)), tasks, fontsize="small")
    ax.grid(False)
    ax.set_title(title or f"per-task effect vs {df['reference'].iloc[0]}")
    ev = sorted(set(df["evidence"]))
    _footer(fig, f"+ helps, − hurts. Evidence: {', '.join(ev)}.")
    fig.tight_layout()
    return fig


def before_after_plot(printed: pd.DataFrame, normalised: pd.DataFrame,
                      title: str | None = None):
    """Paper-printed raw-score aggregates (left) beside normalised ones with CIs (right).

    ``printed``: method, aggregate, score. ``normalised``: rows of ``aggregate_estimates``.
    """
    set_style()
    aggs = [a for a in ("Mean", "Median", "IQM") if a in set(printed["aggregate"])]
    methods = list(dict.fromkeys(printed["method"]))
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    width = 0.8 / len(methods)
    for ax, data, col, ylabel in [
            (axes[0], printed, "score", "raw score as printed\n(returns and success rates mixed)"),
            (axes[1], normalised, "estimate", "normalised score (paper's env table)")]:
        for k, m in enumerate(methods):
            d = data[data["method"] == m].set_index("aggregate").reindex(aggs)
            x = np.arange(len(aggs)) + (k - (len(methods) - 1) / 2) * width
            err = None
            if "ci_low" in d and col == "estimate":
                err = [d[col] - d["ci_low"], d["ci_high"] - d[col]]
            ax.bar(x, d[col], width=width, color=method_color(m), label=m, yerr=err, capsize=2,
                   gid=f"{col}:{m}")
        ax.set_xticks(range(len(aggs)), aggs)
        ax.set_ylabel(ylabel)
    axes[0].set_title("as printed in the paper")
    axes[1].set_title("recomputed from per-task means, normalised")
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(methods), fontsize="small",
               bbox_to_anchor=(0.5, 1.0), frameon=False)
    if title:
        fig.suptitle(title, y=1.08)
    _footer(fig, "Right: " + _boot_text(normalised[normalised["aggregate"].isin(aggs)]))
    fig.tight_layout()
    return fig


def task_dots_plot(scores: dict, tasks, ylabel: str = "score", title: str | None = None):
    """Every run as a dot, per task and method, with the mean over seeds as a black tick.

    ``scores``: rliable format ``{method: array (runs, tasks)}``. One panel per task, because an
    aggregate over tasks can hide a method that fails on one of them.
    """
    set_style()
    tasks, methods = list(tasks), list(scores)
    fig, axes = plt.subplots(1, len(tasks), figsize=(0.55 * len(methods) * len(tasks) + 2, 3.8),
                             squeeze=False, sharey=True)
    for j, (ax, task) in enumerate(zip(axes[0], tasks)):
        for i, m in enumerate(methods):
            y = np.asarray(scores[m], float)[:, j]
            x = i + np.linspace(-0.18, 0.18, len(y)) if len(y) > 1 else np.full(1, float(i))
            ax.scatter(x, y, s=16, color=method_color(m), zorder=3, gid=f"dots:{task}:{m}")
            ax.plot([i - 0.3, i + 0.3], [y.mean()] * 2, color="k", lw=1.5, gid=f"mean:{task}:{m}")
        ax.set_xticks(range(len(methods)), methods, rotation=60, ha="right", fontsize="small")
        ax.set_title(task)
        if j == 0:
            ax.set_ylabel(ylabel)
    if title:
        fig.suptitle(title)
    n = {np.asarray(a).shape[0] for a in scores.values()}
    _footer(fig, f"Dots: one run (seed) each ({', '.join(map(str, sorted(n)))} per method and "
                 "task); black tick: mean over seeds.")
    fig.tight_layout()
    return fig


def corner_matrix_plot(cells: pd.DataFrame, row: str, col: str, interaction: dict,
                       title: str | None = None, value_label: str = "IQM (score / 1000)"):
    """A 2x2 lattice face: the score of each corner (IQM with its CI) and the interaction
    I = S(A+B) - S(A) - S(B) + S(base) with its CI in the title line.

    ``cells``: one row per corner with ``row``/``col`` labels, ``label`` (method name),
    ``estimate``, ``ci_low``, ``ci_high``, ``reps``. ``interaction``: estimate, ci_low, ci_high.
    """
    set_style()
    rows, cols = sorted(dict.fromkeys(cells[row]), reverse=True), sorted(dict.fromkeys(cells[col]),
                                                                         reverse=True)
    grid = cells.pivot(index=row, columns=col, values="estimate").loc[rows, cols]
    fig, ax = plt.subplots(figsize=(2.2 * len(cols) + 2.4, 1.3 * len(rows) + 1.8))
    im = ax.imshow(grid.to_numpy(float), cmap="viridis", aspect="auto")
    fig.colorbar(im, ax=ax, label=value_label)
    for _, r in cells.iterrows():
        i, j = rows.index(r[row]), cols.index(r[col])
        ax.text(j, i, f"{r['label']}\n{r['estimate']:.3f}\n[{r['ci_low']:.3f}, {r['ci_high']:.3f}]",
                ha="center", va="center", fontsize="small", gid=f"corner:{i},{j}",
                bbox=dict(boxstyle="round", fc="white", alpha=0.75, lw=0))
    ax.set_xticks(range(len(cols)), cols)
    ax.set_yticks(range(len(rows)), rows)
    ax.grid(False)
    lo, hi = interaction["ci_low"], interaction["ci_high"]
    sig = "CI excludes 0" if lo > 0 or hi < 0 else "CI includes 0"
    ax.set_title((title + "\n" if title else "")
                 + f"interaction I = {interaction['estimate']:+.3f} [{lo:+.3f}, {hi:+.3f}] ({sig})",
                 gid="interaction")
    _footer(fig, "Cells: IQM over runs of each corner; I = S(A+B) - S(A) - S(B) + S(base) > 0 "
                 "means super-additive. " + _boot_text(cells))
    fig.tight_layout()
    return fig


def add_reference_ranges(fig, ranges: dict, label: str = "published SAC (min-max over seeds "
                         "and sources, dot: mean)"):
    """Overlay published ranges on ``learning_curves`` panels (matched by panel title = env).

    ``ranges[env]``: list of ``roser_lib.reference.published_range`` dicts (env_step, min, mean,
    max). Why: "is our SAC a faithful SAC?" is read off the same axes as our curves.
    """
    for ax in fig.axes:
        rs = ranges.get(ax.get_title(), [])
        for k, r in enumerate(rs):
            ax.errorbar([r["env_step"]], [r["mean"]], yerr=[[r["mean"] - r["min"]],
                        [r["max"] - r["mean"]]], fmt="o", color="k", ms=4, capsize=4, lw=1.2,
                        label=label if k == 0 else None, gid=f"reference:{r['env_step']}")
        if rs:
            ax.legend(fontsize="x-small", loc="best")
    return fig
