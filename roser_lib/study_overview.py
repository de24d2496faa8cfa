"""The study-wide views a chapter shows (chapters 3, 5 and 6): performance profiles, the OS x R
corners with the findings matrix and the ceiling on their interaction, the per-task sign map and
the agreement table; and :func:`pair_contrast`, a descriptive comparison of two variants outside
the findings.

Like :mod:`roser_lib.study_evidence` (which loads the study and gives each finding's evidence),
every function works on an empty, a partial and a complete study: a view is drawn from the
variants or findings whose cells are all finished, and says in words which cells it still awaits.
The figures themselves come from :mod:`roser_lib.findings_figures`, the code that writes the
report's ``figures/*.png``::

    study_overview.performance_profiles().show()
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from roser_lib import findings, findings_figures, plots, reference
from roser_lib.study_evidence import (Shown, StudyData, awaiting_cells, awaits_figure, findings_table,
                                      finding_tables, finished_figures, grid_status, load,
                                      status_sentence)


def _complete_arrays(data: StudyData, g: pd.DataFrame) -> dict:
    """``{display name: (seeds, tasks) max scores}`` of the presets with every cell finished."""
    ok = [p for p in data.design["presets"] if g[g["preset"] == p]["finished"].all()]
    arrays = findings.score_arrays(data.runs, ok, data.design["envs"], data.design["seeds"])
    return {plots.display_name(p): a for p, a in arrays.items()}


def _partial_text(what: str, g: pd.DataFrame) -> str:
    aw = awaiting_cells(g)
    return (f"{what} awaits {int((~g['finished']).sum())} of {len(g)} cells"
            + (": " + "; ".join(aw) if len(aw) <= 9 else "; the study's status table lists them")
            + ".")


def performance_profiles(name: str = "cpu-dmc", root=None, reps=None, seed: int = 0) -> Shown:
    """Performance profiles (runs, max score) of every variant whose cells are all finished."""
    data, g = load(name, root, reps, seed), grid_status(name, root)
    arrays = _complete_arrays(data, g)
    text = ("" if g["finished"].all() else _partial_text("The profile of every variant", g) + " ")
    if not arrays:
        return Shown({"awaits": awaits_figure(g, "Performance profiles: the cells they need")},
                     text + "No variant has all its cells yet, so no profile is drawn.",
                     awaiting=awaiting_cells(g))
    fig = findings_figures.profiles_figure(arrays, data.reps, data.seed)
    plt.close(fig)
    return Shown({"profiles": fig}, text + f"Profiles drawn for {', '.join(arrays)}.",
                 dict(n_variants=len(arrays)), awaiting_cells(g))


def interaction_matrix(name: str = "cpu-dmc", root=None, reps=None, seed: int = 0) -> Shown:
    """The OS x R corners with their interaction (finding 3) and every finding's contrast by
    scope (the findings matrix), each once its cells are in."""
    data, g = load(name, root, reps, seed), grid_status(name, root)
    table, _ = finding_tables(data)
    figs, parts = {}, []
    corners = findings_figures.corners_figure(_complete_arrays(data, g), table, data.reps, data.seed)
    face = g[g["preset"].isin(["sac", "sac+os", "sac+r", "sac+os+r"])]
    if corners is not None:
        figs["os_r_corners"] = corners
    else:
        figs["os_r_awaits"] = awaits_figure(face, "The OS x R corners: the cells they need")
        parts.append(_partial_text("The OS x R face", face))
    matrix = findings_figures.findings_matrix_figure(table)
    n = int(np.isfinite(table["estimate"].astype(float)).sum())
    if matrix is not None:
        figs["findings_matrix"] = matrix
    parts.append(f"{n} of {len(table)} finding x scope rows have all their cells and an estimate"
                 + ("." if n else "; the findings matrix is drawn once one has."))
    for fig in figs.values():
        plt.close(fig)
    return Shown(figs, " ".join(parts), dict(rows_estimated=n, rows_total=len(table)),
                 awaiting_cells(face))


def interaction_ceiling(name: str = "cpu-dmc", root=None, reps=None, seed: int = 0) -> pd.DataFrame:
    """I(OS, R) task by task beside the most the ceiling allows it, on every task whose four
    corners are in (finding 3's rows of ``findings_per_task.csv``: means over seeds of the best
    score, 95% intervals over seeds; a description, never a verdict).

    A score is at most 1, so S(OS+R) <= 1 and I(OS, R) <= ``bound`` = 1 - S(OS) - S(R) + S(SAC)
    = 1 + I - S(OS+R): ``forced`` where the bound is below 0 (the pair has no room to add, whatever
    OS and R do to each other); ``below`` where the interaction's interval lies below 0."""
    data = load(name, root, reps, seed)
    _, per_task = finding_tables(data)
    cols = ["task", "interaction", "bound", "below", "forced"]
    if per_task.empty:
        return pd.DataFrame(columns=cols)
    rows = per_task[per_task["finding"] == 3]
    pair = data.runs[data.runs["exp_name"] == "sac+os+r"].groupby("env_name")["max"].mean()
    interaction = rows["estimate"].astype(float).to_numpy()
    bound = 1 + interaction - pair.reindex(rows["task"]).to_numpy()
    return pd.DataFrame(dict(task=rows["task"].map(reference.task_name).to_numpy(),
                             interaction=interaction, bound=bound,
                             below=rows["ci_high"].astype(float).to_numpy() < 0,
                             forced=bound < 0), columns=cols)


def sign_map(name: str = "cpu-dmc", root=None, reps=None, seed: int = 0) -> Shown:
    """Per-task sign of each finding's contrast, on every task where its cells are all finished
    (a task's sign is description, never a verdict: rule 4 gives verdicts to scopes only)."""
    data, g = load(name, root, reps, seed), grid_status(name, root)
    _, per_task = finding_tables(data)
    envs = data.design["envs"]
    shown = sorted(set(per_task["finding"])) if len(per_task) else []
    if not shown:
        return Shown({"awaits": awaits_figure(g, "Per-task sign map: the cells it needs")},
                     "No finding has all its cells on any task yet, so no per-task sign is drawn: "
                     f"it awaits cells ({status_sentence(name, root)}).", dict(n_findings=0, n_pairs=0),
                     awaiting_cells(g))
    pairs = len(per_task)
    text = (f"Per-task signs on {pairs} of the {len(findings.FINDINGS) * len(envs)} finding x task "
            f"pairs (findings {shown}); a blank square awaits that task's cells. A task's sign "
            "says where an effect holds; the verdict is the scope's (rule 4), not a task's.")
    fig = findings_figures.sign_map_figure(per_task, envs)
    plt.close(fig)
    return Shown({"sign_map": fig}, text, dict(n_findings=len(shown), n_pairs=pairs),
                 awaiting_cells(g))


def agreement_table(name: str = "cpu-dmc", root=None, reps=None, seed: int = 0) -> pd.DataFrame:
    """Each finding's primary row: our estimate and verdict beside the paper's number, and
    whether the two agree (``awaits cells`` until the finding's cells are in)."""
    table = findings_table(name, root, reps, seed)
    out = table[table["primary"]].copy()

    def words(r):
        if not np.isfinite(r["estimate"]):
            return "awaits cells"
        return {"reproduced": "agrees", "refuted": "disagrees"}.get(r["verdict"], "cannot tell")

    out["our runs"] = out.apply(words, axis=1)
    out["verdict"] = out["verdict"].where(out["our runs"] != "awaits cells", "awaits cells")
    return out[["finding", "claim", "scope", "estimate", "ci_low", "ci_high", "verdict", "paper",
                "our runs"]].reset_index(drop=True)


def difference_figure(table: pd.DataFrame, title: str):
    """The contrast itself, task by task: the difference of the means over seeds and its 95% CI
    on the best and on the last evaluation (rows of :func:`pair_contrast`'s table), beside 0."""
    plots.set_style()
    fig, ax = plt.subplots(figsize=(6.4, 0.6 * len(table) + 1.4))
    y = np.arange(len(table))[::-1]
    for dy, (col, label, marker) in zip((0.12, -0.12), (("best", "best evaluation", "o"),
                                                        ("final", "last evaluation", "s"))):
        lo, hi = table[f"{col}_ci_low"].to_numpy(float), table[f"{col}_ci_high"].to_numpy(float)
        mid = table[col].to_numpy(float)
        ax.errorbar(mid, y + dy, xerr=[mid - lo, hi - mid], fmt=marker, capsize=3, label=label,
                    gid=f"diff:{col}")
    ax.axvline(0, color="0.4", lw=1, ls="--")
    ax.set_yticks(y, list(table["task"]))
    ax.set_xlabel("difference of the means over seeds (score / 1000)")
    ax.set_title(title, fontsize="small")
    ax.legend(fontsize="small", loc="best")
    fig.text(0.01, -0.02, "Markers: difference of the means over seeds; bars: its 95% bootstrap "
             "CI over seeds.\nDashed line: no difference. A description, not a verdict.",
             fontsize="small", color="0.3", va="top")
    fig.tight_layout()
    plt.close(fig)
    return fig


def pair_contrast(preset: str, base: str, name: str = "cpu-dmc", root=None, reps=None,
                  seed: int = 0) -> Shown:
    """``preset`` minus ``base`` task by task, on every task where both cells are finished: curves
    with seed bands, every seed's score, the difference panel (:func:`difference_figure`), and the difference of the means over seeds with its 95%
    CI over seeds, on the best (``best*`` columns) and on the last evaluation (``final*``) of ``table``, one
    row per task.

    Why: the grid holds corners that no pre-registered finding contrasts (``sac+er`` against
    ``sac``, say), and a chapter may describe them. A description gets no verdict: the verdict
    rule was fixed for the seven findings only, before any run, and a contrast chosen after
    seeing the cells could not be held to it.
    """
    data, g = load(name, root, reps, seed), grid_status(name, root)
    for p in (preset, base):
        if p not in data.design["presets"]:
            raise ValueError(f"preset {p!r} is not in study {name!r}; valid: {data.design['presets']}")
    need = g[g["preset"].isin([preset, base])]
    done = [e for e in data.design["envs"] if need[need["env"] == e]["finished"].all()]
    contrast = findings.Finding(0, f"{preset} vs {base}", {preset: 1, base: -1}, +1)
    rows = {s: findings.per_task_of_runs(data.runs, data.design, data.reps, data.seed,
                                         which=(contrast,), score=s) for s in findings.SCORES}
    table = pd.DataFrame(columns=["task", "category", "best", "best_ci_low", "best_ci_high",
                                  "final", "final_ci_low", "final_ci_high"])
    if done:
        best, last = (rows[s].set_index("task") for s in ("max", "final"))
        table = pd.DataFrame(dict(
            task=[reference.task_name(e) for e in done], category=best.loc[done, "category"].values,
            best=best.loc[done, "estimate"].values, best_ci_low=best.loc[done, "ci_low"].values,
            best_ci_high=best.loc[done, "ci_high"].values, final=last.loc[done, "estimate"].values,
            final_ci_low=last.loc[done, "ci_low"].values, final_ci_high=last.loc[done, "ci_high"].values))
    figs = {}
    if done:
        figs.update(finished_figures(data, need, [preset, base], done, False, contrast))
        figs["difference"] = difference_figure(
            table, f"{plots.display_name(preset)} minus {plots.display_name(base)}, task by task")
    if len(done) < len(data.design["envs"]):
        figs["awaits"] = awaits_figure(need, f"{plots.display_name(preset)} vs "
                                             f"{plots.display_name(base)}: the cells it needs")
    for fig in figs.values():
        plt.close(fig)

    def side(lo, hi):
        return "above 0" if lo > 0 else "below 0" if hi < 0 else "includes 0"

    parts = [f"{r.task}: {r.best:+.3f} [{r.best_ci_low:+.3f}, {r.best_ci_high:+.3f}] on the best "
             f"evaluation (CI {side(r.best_ci_low, r.best_ci_high)}), {r.final:+.3f} "
             f"[{r.final_ci_low:+.3f}, {r.final_ci_high:+.3f}] on the last "
             f"(CI {side(r.final_ci_low, r.final_ci_high)})" for r in table.itertuples()]
    text = (f"{plots.display_name(preset)} minus {plots.display_name(base)}, difference of the means "
            f"over seeds of the score / 1000, 95% bootstrap CI over seeds ({data.reps} resamples), "
            "task by task; a description, not a pre-registered finding, so no verdict. "
            + ("; ".join(parts) + "." if parts else "No task has both cells yet.")
            + (" " + _partial_text("The comparison", need) if len(done) < len(data.design["envs"])
               else ""))
    values = dict(n_tasks=len(done), n_best_below=int((table["best_ci_high"] < 0).sum()),
                  n_best_above=int((table["best_ci_low"] > 0).sum()),
                  n_final_below=int((table["final_ci_high"] < 0).sum()),
                  n_final_above=int((table["final_ci_low"] > 0).sum()))
    return Shown(figs, text, values, awaiting_cells(need), table)
