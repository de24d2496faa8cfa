"""What a chapter shows of a study: its status and each finding's evidence (the study-wide
views, profiles, corners, sign map and agreement table, are in :mod:`roser_lib.study_overview`).

Why: the chapters read ``data/runs/<name>/`` while the study is still running, so every function
here works on an empty, a partial and a complete study, and says in words which cells it still
awaits instead of failing or showing a figure with holes. Statistics and figures come from
``roser_lib.findings`` (the pre-registered rule, the report's own figure builders), ``stats`` and
``plots``; nothing here computes an interval itself. A chapter calls, e.g.::

    ev = study_evidence.finding_evidence(1)   # figures + verdict sentence beside the paper's number
    ev.show(); ev.glue("f1")                  # display; glue its numbers as f1_<key> for the prose
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from roser_lib import findings, paper, plots, reference, stats

SCORE_LABEL = "best evaluation return during training / 1000"
RERUN = ("python -m roser_lib sweep studies/{name}.toml", "python -m roser_lib report {name}")
# a verdict in words for the prose: how our runs stand against the paper's claim
READING = {"reproduced": "agree with the paper's sign",
           "refuted": "disagree with the paper: the interval lies on the other side of 0",
           "inconclusive": "cannot tell the sign (the interval includes 0)",
           "awaiting cells": "cannot say yet (cells missing)"}


@dataclass
class Shown:
    """Figures (closed, shown by :meth:`show`), a plain-words text, numbers for the prose and,
    where the view has one, its table."""

    figures: dict
    text: str
    values: dict = field(default_factory=dict)
    awaiting: list = field(default_factory=list)
    table: pd.DataFrame | None = None

    def show(self) -> None:
        from IPython.display import Markdown, display
        for fig in self.figures.values():
            display(fig)
        display(Markdown(self.text))

    def glue(self, prefix: str) -> None:
        """``myst_nb.glue(f"{prefix}_{key}", value)`` for every value (and the text)."""
        from myst_nb import glue
        for key, value in {**self.values, "text": self.text}.items():
            glue(f"{prefix}_{key}", value.item() if isinstance(value, np.generic) else value,
                 display=False)


# ------------------------------------------------------------------------------- the study data
@dataclass(frozen=True, eq=False)  # hashed by identity: _load caches one per file state
class StudyData:
    design: dict  # findings.study_design of studies/<name>.toml
    results: pd.DataFrame | None  # results.csv (finished cells only), None before the first
    manifest: dict | None  # the study's manifest.json, None before the first collection
    runs: pd.DataFrame  # findings.run_scores of the design's cells (may be empty)
    reps: int
    seed: int

    @property
    def name(self) -> str:
        return self.design["name"]


def _stamp(path: Path) -> float:
    return path.stat().st_mtime_ns if path.is_file() else -1


def load(name: str = "cpu-dmc", root: str | Path | None = None, reps: int | None = None,
         seed: int = 0) -> StudyData:
    """The study's design, results and manifest (``root``: a project checkout, default this one)."""
    root = Path(root) if root is not None else paper.repo_root()
    study_dir = root / "data" / "runs" / name
    files = (root / "studies" / f"{name}.toml", study_dir / "results.csv",
             study_dir / "manifest.json")
    return _load(str(root), name, stats.default_reps(reps), seed, tuple(map(_stamp, files)))


@lru_cache(maxsize=8)  # keyed by the files' modification times: a new collection is read again
def _load(root: str, name: str, reps: int, seed: int, _stamps: tuple) -> StudyData:
    root = Path(root)
    design = findings.study_design(root / "studies" / f"{name}.toml")
    study_dir = root / "data" / "runs" / name
    results = manifest = None
    if (study_dir / "results.csv").is_file():
        results = pd.read_csv(study_dir / "results.csv")
        results = results[results["exp_name"].isin(design["presets"])
                          & results["env_name"].isin(design["envs"])
                          & results["seed"].isin(design["seeds"])]
    if (study_dir / "manifest.json").is_file():
        manifest = json.loads((study_dir / "manifest.json").read_text())
    runs = pd.DataFrame(columns=["exp_name", "env_name", "seed", "max", "final"])
    if results is not None and (results["metric"] == findings.METRIC).any():
        runs = findings.run_scores(results)
    else:
        results = None
    return StudyData(design, results, manifest, runs, reps, seed)


def grid_status(name: str = "cpu-dmc", root=None) -> pd.DataFrame:
    """One row per cell (preset x env): finished seeds (in ``results.csv``) and the manifest's
    status (done / unfinished / failed; ``not started`` before it lists the cell)."""
    d = load(name, root)
    listed = {(c["preset"], c["env"]): c["status"] for c in (d.manifest or {}).get("cells", [])}
    have = d.runs.groupby(["exp_name", "env_name"])["seed"].nunique().to_dict()
    n = len(d.design["seeds"])
    rows = [dict(preset=p, env=e, task=reference.task_name(e), category=d.design["categories"][e],
                 seeds_finished=int(have.get((p, e), 0)), seeds=n,
                 status=listed.get((p, e), "not started"))
            for p in d.design["presets"] for e in d.design["envs"]]
    out = pd.DataFrame(rows)
    out["finished"] = out["seeds_finished"] == n
    return out


def _preset_by_task(g: pd.DataFrame, values: str) -> pd.DataFrame:
    """A column of :func:`grid_status` as a preset x task table, in the study's order."""
    table = g.pivot(index="preset", columns="task", values=values)
    return table.loc[list(dict.fromkeys(g["preset"])), list(dict.fromkeys(g["task"]))]


def study_status(name: str = "cpu-dmc", root=None) -> pd.DataFrame:
    """The grid as a table: preset x task, ``finished seeds / seeds`` in each cell."""
    g = grid_status(name, root)
    text = g["seeds_finished"].astype(str) + "/" + g["seeds"].astype(str)
    return _preset_by_task(g.assign(seeds_text=text), "seeds_text")


def status_values(name: str = "cpu-dmc", root=None) -> dict:
    """Counts for the prose: cells and runs finished and in total, presets, tasks, seeds."""
    g = grid_status(name, root)
    return dict(cells_done=int(g["finished"].sum()), cells_total=len(g),
                runs_done=int(g["seeds_finished"].sum()), runs_total=int(g["seeds"].sum()),
                n_presets=g["preset"].nunique(), n_tasks=g["task"].nunique(),
                n_seeds=int(g["seeds"].iloc[0]), failed=int((g["status"] == "failed").sum()))


def status_sentence(name: str = "cpu-dmc", root=None) -> str:
    """E.g. ``"3 of 36 cells finished (15 of 180 runs: 9 variants x 4 tasks x 5 seeds)"``."""
    v = status_values(name, root)
    text = (f"{v['cells_done']} of {v['cells_total']} cells finished ({v['runs_done']} of "
            f"{v['runs_total']} runs: {v['n_presets']} variants x {v['n_tasks']} tasks x "
            f"{v['n_seeds']} seeds)")
    return text + (f"; {v['failed']} failed" if v["failed"] else "")


def status_note(name: str = "cpu-dmc", root=None) -> str:
    """The sentences a chapter puts beside the study's figures: partial or complete, how much, and
    what the paper's numbers beside ours were measured on (:func:`horizon_note`)."""
    v, s = status_values(name, root), status_sentence(name, root)
    if v["cells_done"] == v["cells_total"]:
        return f"The study is complete: {s}. " + horizon_note(name, root)
    return (f"The study is partial: {s}. Its figures show finished cells only, and a finding's "
            f"verdict waits until every cell of that finding is in. " + horizon_note(name, root))


def horizon_values(name: str = "cpu-dmc", root=None) -> dict:
    """The paper's main-table setting against this study's: tasks, shared tasks, env steps."""
    design, h = load(name, root).design, findings.paper_horizon()
    ours = sorted({s for s in design["env_steps"].values() if s is not None})
    shared = sorted(set(h["task_ids"]) & {reference.task_name(e) for e in design["envs"]})
    return dict(paper_tasks=h["n_tasks"], paper_suites=", ".join(h["suites"]),
                paper_env_steps=h["env_steps"], env_steps=max(ours) if ours else None,
                ratio=h["env_steps"] / max(ours) if ours else None, shared_tasks=len(shared))


def horizon_note(name: str = "cpu-dmc", root=None) -> str:
    """Why the paper's number beside ours compares signs, not sizes: other tasks, longer runs."""
    v = horizon_values(name, root)
    if v["ratio"] is None:
        compared = "; this study runs its scale's default length"
    else:
        times = v["ratio"] if v["ratio"] >= 1 else 1 / v["ratio"]
        compared = (f", {times:.3g} times {'longer' if v['ratio'] >= 1 else 'shorter'} than this "
                    f"study's {v['env_steps']:,}")
    return (f"The paper's numbers beside ours come from its own {v['paper_tasks']} tasks "
            f"({v['paper_suites']}; this study shares {v['shared_tasks'] or 'none'} of them), each "
            f"trained for {v['paper_env_steps']:,} env steps{compared}: a verdict here says whether "
            f"the paper's sign holds at this study's length on these tasks, not whether its number "
            f"is right at its own.")


def rerun_commands(name: str = "cpu-dmc") -> str:
    return "\n".join(c.format(name=name) for c in RERUN)


def awaiting_cells(g: pd.DataFrame) -> list[str]:
    """The unfinished cells in words, one item per preset and finished-seed count:
    ``"sac on walker-walk, cheetah-run (0/5 seeds)"``."""
    todo = g[~g["finished"]]
    return [f"{p} on {', '.join(d['task'])} ({k}/{d['seeds'].iloc[0]} seeds)"
            for (p, k), d in todo.groupby(["preset", "seeds_finished"], sort=False)]


def awaits_figure(g: pd.DataFrame, title: str):
    """The cells a figure needs, coloured by finished seeds: what a figure shows until its data are in."""
    plots.set_style()
    grid = _preset_by_task(g, "seeds_finished")
    n = int(g["seeds"].iloc[0])
    fig, ax = plt.subplots(figsize=(1.7 * grid.shape[1] + 2.5, 0.45 * grid.shape[0] + 1.6))
    ax.imshow(grid.to_numpy(float), cmap="Greens", vmin=0, vmax=n, aspect="auto")
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            ax.text(j, i, f"{grid.iloc[i, j]}/{n}", ha="center", va="center", fontsize="small")
    ax.set_xticks(range(grid.shape[1]), grid.columns, fontsize="small")
    ax.set_yticks(range(grid.shape[0]), grid.index, fontsize="small")
    ax.grid(False)
    ax.set_title(title)
    fig.text(0.01, -0.03, "Each cell: finished seeds / seeds of one variant on one task (darker: "
             "more finished). Results are drawn from finished cells only.", fontsize="small",
             color="0.3", va="top")
    fig.tight_layout()
    plt.close(fig)
    return fig


# ------------------------------------------------------------------------------- the findings
@lru_cache(maxsize=8)
def finding_tables(data: StudyData) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``findings.compute_findings`` and ``per_task_contrasts`` of the study's runs (none yet:
    every row inconclusive with its missing cells, as the rule says)."""
    return (findings.findings_of_runs(data.runs, data.design, data.reps, data.seed),
            findings.per_task_of_runs(data.runs, data.design, data.reps, data.seed))


def findings_table(name: str = "cpu-dmc", root=None, reps=None, seed: int = 0) -> pd.DataFrame:
    return finding_tables(load(name, root, reps, seed))[0]


def _finding(finding_id: int) -> findings.Finding:
    by_id = {f.id: f for f in findings.FINDINGS}
    if finding_id not in by_id:
        raise ValueError(f"finding {finding_id!r} unknown; valid: {sorted(by_id)}")
    return by_id[finding_id]


def _interval(low, high, fmt: str = "+.3f") -> str:
    """A signed interval as the book prints it: ``[-0.056, +0.115]``."""
    return f"[{low:{fmt}}, {high:{fmt}}]"


def _paper_words(row) -> str:
    if np.isfinite(row["paper"]):
        rel = (f"; as a relative gain {row['paper_relative']:+.1%}"
               if np.isfinite(row["paper_relative"]) else "")
        return (f"The paper's number for the same contrast: {row['paper']:+.3f}{rel}. "
                f"Source: {row['paper_source']}.")
    if np.isfinite(row["paper_relative"]):
        return (f"The paper gives only a relative gain for it: {row['paper_relative']:+.1%} "
                f"({row['paper_source']}).")
    return f"The paper gives no number for this contrast ({row['paper_source']})."


def _verdict_words(row, f: findings.Finding) -> str:
    side = "above" if f.direction > 0 else "below"
    v = row["verdict"]
    why = {"reproduced": f"the interval lies {side} 0, the paper's side",
           "refuted": f"the interval excludes 0 on the side opposite to the paper's claim "
                      f"(which expects {side} 0)",
           "inconclusive": "the interval includes 0: this study cannot tell the sign"}[v]
    text = (f"Finding {f.id} ({f.claim}), {row['scope']} tasks: {row['contrast']} = "
            f"{row['estimate']:+.3f}, 95% CI {_interval(row['ci_low'], row['ci_high'])} "
            f"(IQM of the {SCORE_LABEL}, {int(row['n_runs'])} runs per variant, stratified "
            f"bootstrap over seeds within tasks, {int(row['reps'])} resamples): **{v}**, {why}.")
    if np.isfinite(row.get("relative", np.nan)):
        text += (f" Relative gain {row['relative']:+.1%} "
                 f"{_interval(row['relative_ci_low'], row['relative_ci_high'], '+.1%')}")
        if not pd.isna(row.get("paper_relative_in_ci")) and np.isfinite(row["paper_relative"]):
            inside = "inside" if bool(row["paper_relative_in_ci"]) else "outside"
            text += f"; the paper's {row['paper_relative']:+.1%} lies {inside} it"
        text += "."
    if np.isfinite(row.get("final_estimate", np.nan)):  # the README's sensitivity column
        text += (f" With the last evaluation instead of the best: {row['final_estimate']:+.3f} "
                 f"{_interval(row['final_ci_low'], row['final_ci_high'])}, {row['final_verdict']}.")
    return text


def _secondary_row_words(r) -> str:
    paper = float(r["paper"])
    beside = (f"against the paper's {paper:+.3f}" if np.isfinite(paper)
              else "(the paper gives no number for this scope)")
    return (f"{r['scope']} tasks {r['estimate']:+.3f} {_interval(r['ci_low'], r['ci_high'])} "
            f"{beside}, {r['verdict']}")


def _secondary_words(table: pd.DataFrame, f: findings.Finding) -> str:
    """The finding's complete non-primary rows (rule 5: where an effect holds, never the finding's
    verdict), in words; "" when none is complete."""
    rows = table[(table["finding"] == f.id) & (table["scope"] != f.primary_scope)
                 & np.isfinite(table["estimate"].astype(float))]
    if rows.empty:
        return ""
    parts = [_secondary_row_words(r) for _, r in rows.iterrows()]
    return (f"Secondary row{'s' if len(parts) > 1 else ''} of finding {f.id} with every cell in "
            f"(where the effect holds; the finding's verdict is its {f.primary_scope}-tasks "
            f"row's): " + "; ".join(parts) + ".")


def _task_table(per_task: pd.DataFrame, f: findings.Finding) -> pd.DataFrame:
    """The finding's contrast on each task whose cells are in (``findings_per_task.csv``'s rows)."""
    cols = ["task", "category", "estimate", "ci_low", "ci_high", "evidence"]
    if per_task.empty:
        return pd.DataFrame(columns=cols)
    rows = per_task[per_task["finding"] == f.id]
    return rows.assign(task=rows["task"].map(reference.task_name))[cols].reset_index(drop=True)


def task_split(tasks: pd.DataFrame) -> dict:
    """Which tasks' 95% intervals lie above 0, below 0, or include it (``tasks_above``,
    ``tasks_below``, ``tasks_unclear``: comma-joined names, "none" when empty) and ``n_tasks_in``."""
    low, high = tasks["ci_low"].astype(float), tasks["ci_high"].astype(float)
    masks = {"above": low > 0, "below": high < 0, "unclear": (low <= 0) & (high >= 0)}
    return {f"tasks_{key}": ", ".join(tasks.loc[m, "task"]) or "none" for key, m in masks.items()
            } | {"n_tasks_in": len(tasks)}


def _task_words(tasks: pd.DataFrame) -> str:
    if tasks.empty:
        return ""
    return (" Task by task, the same contrast on the means over seeds (95% CI over seeds; a "
            "description, not a verdict): " + "; ".join(
                f"{r.task} {r.estimate:+.3f} {_interval(r.ci_low, r.ci_high)}"
                for r in tasks.itertuples()) + ".")


def finished_only(df: pd.DataFrame, need: pd.DataFrame) -> pd.DataFrame:
    """Rows of ``df`` (exp_name, env_name) whose cell is finished: no half-collected cell."""
    pairs = set(zip(need.loc[need["finished"], "preset"], need.loc[need["finished"], "env"]))
    return df[[k in pairs for k in zip(df["exp_name"], df["env_name"])]]


def scores_figure(data: StudyData, runs: pd.DataFrame, presets, envs, complete: bool,
                   f: findings.Finding):
    """Per task with finished cells: every seed's score and the IQM's 95% CI over seeds; and,
    once the finding is complete, the IQM over seeds x tasks of its primary scope."""
    plots.set_style()
    panels = [(reference.task_name(e), runs[runs["env_name"] == e]) for e in envs
              if (runs["env_name"] == e).any()]
    if complete:
        scope = findings.scope_envs(data.design, f.primary_scope)
        panels.append((f"{f.primary_scope} tasks (IQM over seeds x tasks)",
                       runs[runs["env_name"].isin(scope)]))
    fig, axes = plt.subplots(1, len(panels), figsize=(2.6 * len(panels) + 1.2, 3.6),
                             squeeze=False, sharey=True)
    for ax, (title, d) in zip(axes[0], panels):
        for i, p in enumerate(presets):
            x = d[d["exp_name"] == p]
            if x.empty:
                ax.text(i, 0.5, "awaits", ha="center", va="center", rotation=90,
                        fontsize="small", color="0.4", transform=ax.get_xaxis_transform())
                continue
            name, color = plots.display_name(p), plots.method_color(p)
            arr = x.pivot(index="seed", columns="env_name", values="max").dropna().to_numpy(float)
            if arr.shape[0] >= 2:  # a CI needs two runs per task
                c = findings.iqm_intervals({name: arr}, data.reps, data.seed).iloc[0]
                ax.bar(i, c["ci_high"] - c["ci_low"], bottom=c["ci_low"], width=0.5, color=color,
                       alpha=0.3, gid=f"ci:{title}:{p}")
                ax.plot([i - 0.25, i + 0.25], [c["estimate"]] * 2, color="k", lw=2)
            ax.scatter(i + np.linspace(-0.15, 0.15, len(x)), x["max"], s=14, color=color,
                       zorder=3, gid=f"dots:{title}:{p}")
        ax.set_xlim(-0.5, len(presets) - 0.5)
        ax.set_xticks(range(len(presets)), [plots.display_name(p) for p in presets],
                      rotation=30, ha="right", fontsize="small")
        ax.set_title(title, fontsize="small")
    axes[0][0].set_ylabel(SCORE_LABEL)
    fig.text(0.01, -0.03, f"Dots: one run (seed) each. Black tick: IQM; shaded bar: its 95% "
             f"stratified-bootstrap CI over seeds ({data.reps} resamples). Only finished cells.",
             fontsize="small", color="0.3", va="top")
    fig.tight_layout()
    plt.close(fig)
    return fig


def finished_figures(data: StudyData, need: pd.DataFrame, presets, envs, complete: bool,
                     f: findings.Finding) -> dict:
    """``curves`` (seed bands) and ``scores`` (:func:`scores_figure`) of the finished cells in
    ``need`` on ``envs``, closed."""
    ev = finished_only(data.results[data.results["metric"] == findings.METRIC], need)
    ev = ev.assign(exp_name=ev["exp_name"].map(plots.display_name))
    curves = plots.learning_curves(ev, metric=findings.METRIC, step="env_step", reps=data.reps,
                                   seed=data.seed, envs=envs,
                                   ylabel="evaluation return (mean over its episodes)")
    plt.close(curves)
    return dict(curves=curves, scores=scores_figure(data, finished_only(data.runs, need), presets,
                                                    envs, complete, f))


def finding_evidence(finding_id: int, name: str = "cpu-dmc", root=None, reps=None,
                     seed: int = 0) -> Shown:
    """One finding on the study: curves with seed bands and score intervals with per-seed dots on
    every task with finished cells, and the verdict sentence (or the cells it awaits) beside the
    paper's number for the same contrast; then its complete secondary rows and, as ``table``, the
    contrast task by task on every task whose cells are in (a description, never a verdict; its
    sign task by task in ``values``, see :func:`task_split`)."""
    f, data = _finding(finding_id), load(name, root, reps, seed)
    table, per_task = finding_tables(data)
    row = table[(table["finding"] == f.id) & (table["scope"] == f.primary_scope)].iloc[0]
    g = grid_status(name, root)
    scope = findings.scope_envs(data.design, f.primary_scope)
    need = g[g["preset"].isin(f.weights) & g["env"].isin(scope)]
    presets, complete = list(f.weights), bool(need["finished"].all())
    figures = {}
    done_envs = list(dict.fromkeys(need.loc[need["finished"], "env"]))
    if done_envs:
        figures.update(finished_figures(data, need, presets, done_envs, complete, f))
    if not complete:
        figures["awaits"] = awaits_figure(need, f"Finding {f.id}: the cells it needs")
    awaiting = awaiting_cells(need)
    if complete:
        text = _verdict_words(row, f)
        verdict = row["verdict"]
    else:
        text = (f"Finding {f.id} ({f.claim}, {f.primary_scope} tasks) awaits "
                f"{int((~need['finished']).sum())} of its {len(need)} cells: "
                + "; ".join(awaiting) + ". Its verdict is withheld until they are in (the "
                "pre-registered rule is stated for the full grid).")
        verdict = "awaiting cells"
    secondary = _secondary_words(table, f)
    tasks = _task_table(per_task, f)
    text += " " + _paper_words(row) + (" " + secondary if secondary else "") + _task_words(tasks)
    values = dict(verdict=verdict, secondary=secondary, reading=READING.get(verdict, READING["inconclusive"]),
                  cells_in=int(need["finished"].sum()), cells_needed=len(need),
                  estimate=float(row["estimate"]), ci_low=float(row["ci_low"]),
                  ci_high=float(row["ci_high"]), paper=float(row["paper"]), claim=f.claim,
                  scope=f.primary_scope, **task_split(tasks))
    return Shown(figures, text, values, awaiting, tasks)
