"""The paper's findings tested on our own runs: ``python -m roser_lib report cpu-dmc``.

Why: every synergy claim the book makes should rest on its own evidence, not only on the paper's
tables. This reads a study's ``results.csv`` (long format, ``data/runs/README.md``), scores every
run, computes each finding's contrast with an rliable 95% stratified bootstrap over seeds within
tasks, and gives the verdict of the rule pre-registered in ``data/runs/cpu-dmc/README.md``:

* score per run: maximum evaluation return during training / 1000 (the paper's protocol,
  Investigation section); the last evaluation / 1000 is the sensitivity column (``final_*``);
* contrast: a weighted sum of IQMs over runs (difference of two IQMs, or the 2x2 interaction);
* verdict: ``reproduced`` if the CI excludes 0 in the paper's direction, ``refuted`` if it
  excludes 0 in the other direction, ``inconclusive`` otherwise;
* a finding whose cells (preset x task x seed of the study file) are not all in the results gets
  ``inconclusive (cells missing: ...)`` and no estimate: the rule is stated for the full grid.

Contrasts and intervals come from ``roser_lib.synergy.contrast`` / ``stats.ratio_gain``; the
paper's numbers from ``roser_lib.paper`` and ``roser_lib.report.u2p_reversal_table``; the figures
are ``roser_lib.findings_figures``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from roser_lib import paper, reference, results_table, stats, synergy
from roser_lib.envs import DEFAULT_ACTION_REPEAT

SCOPES = ("all", "locomotion", "manipulation")
SCORES = {"max": "maximum evaluation return during training / 1000 (the paper's protocol)",
          "final": "last evaluation return / 1000"}
METRIC = "eval_return"
CEILING = reference.CEILING
VERDICTS = ("reproduced", "refuted", "inconclusive")


@dataclass(frozen=True)
class Finding:
    """One claim of the paper as a contrast of presets; ``direction`` is the claimed sign."""

    id: int
    claim: str
    weights: dict
    direction: int
    primary_scope: str = "all"  # the row whose verdict is the finding's (README, rule 5)

    @property
    def kind(self) -> str:
        return "pair" if len(self.weights) == 2 else "interaction"

    @property
    def label(self) -> str:
        return f"{self.id}. {self.claim}"


FINDINGS = (
    Finding(1, "OS improves SAC", {"sac+os": 1, "sac": -1}, +1),
    Finding(2, "R alone hurts", {"sac+r": 1, "sac": -1}, -1, "locomotion"),
    Finding(3, "OS x R super-additive", {"sac+os+r": 1, "sac+os": -1, "sac+r": -1, "sac": 1}, +1),
    Finding(4, "R★ beats R under OS", {"sac+os+rstar": 1, "sac+os+r": -1}, +1),
    Finding(5, "ER(P) hurts OS+R★", {"roser(p)": 1, "sac+os+rstar": -1}, -1),
    Finding(6, "U2P removes that harm", {"roser": 1, "roser(p)": -1}, +1),
    Finding(7, "ROSER beats the naive stack", {"roser": 1, "naive-stack": -1}, +1),
)
#: the paper's method names of the presets its tables use (main table, plots' palette)
PAPER_METHOD = {"sac": "SAC", "sac+os": "SAC+OS", "sac+r": "SAC+R", "sac+er": "SAC+ER",
                "naive-stack": "Naive Stack", "roser": "ROSER"}


# ---------------------------------------------------------------------------------- the study
def study_design(study_file: str | Path) -> dict:
    """Presets, envs, seeds and each env's category from a study file (``studies/NAME.toml``)."""
    path = Path(study_file)
    if not path.is_file():
        raise FileNotFoundError(f"study file {path} not found (format: data/runs/README.md)")
    spec = tomllib.loads(path.read_text())
    missing = [k for k in ("name", "presets", "envs", "seeds") if k not in spec]
    if missing:
        raise ValueError(f"{path} lacks {missing}")
    categories = {}
    for env in spec["envs"]:
        cat = reference.TASK_CATEGORY.get(reference.task_name(env))
        if cat not in ("locomotion", "manipulation"):
            raise ValueError(f"{env}: no locomotion/manipulation category; known: "
                             f"{sorted(k for k, v in reference.TASK_CATEGORY.items() if v != 'other')}")
        categories[env] = cat
    needed = sorted({p for f in FINDINGS for p in f.weights} - set(spec["presets"]))
    if needed:
        raise ValueError(f"{path}: the findings need presets {needed}, absent from the study")
    overrides = spec.get("overrides", {})
    steps = spec.get("steps", overrides.get("run.total_agent_steps"))  # None: the scale's default
    repeat = overrides.get("run.action_repeat")
    env_steps = {e: None if steps is None else int(steps) * int(
        repeat if repeat is not None else DEFAULT_ACTION_REPEAT[e.split(":", 1)[0]]) for e in spec["envs"]}
    return dict(name=spec["name"], presets=list(spec["presets"]), envs=list(spec["envs"]),
                seeds=[int(s) for s in spec["seeds"]], categories=categories, file=str(path),
                env_steps=env_steps)


def scope_envs(design: dict, scope: str) -> list[str]:
    """The design's envs in a scope (``"all"`` or a category), in the design's order."""
    return [e for e in design["envs"] if scope == "all" or design["categories"][e] == scope]


def run_scores(results: pd.DataFrame) -> pd.DataFrame:
    """One row per run: ``max`` (best evaluation) and ``final`` (last evaluation), both / 1000."""
    results_table.need_columns(results, results_table.LONG_COLUMNS, "results table")
    ev = results[results["metric"] == METRIC]
    if ev.empty:
        raise ValueError(f"no {METRIC!r} rows; metrics present: {sorted(results['metric'].unique())}")
    ev = ev.sort_values("agent_step")
    g = ev.groupby(["exp_name", "env_name", "seed"], sort=False)["value"]
    out = pd.DataFrame({"max": g.max(), "final": g.last()}) / CEILING
    return out.reset_index()


def missing_cells(runs: pd.DataFrame, presets, envs, seeds) -> list[str]:
    """``"preset/env seeds [..]"`` for every needed (preset, env) lacking some of ``seeds``."""
    have = set(zip(runs["exp_name"], runs["env_name"], runs["seed"]))
    out = []
    for p in presets:
        for e in envs:
            lack = [s for s in seeds if (p, e, s) not in have]
            if lack:
                out.append(f"{p}/{e} seeds {lack}")
    return out


def score_arrays(runs: pd.DataFrame, presets, envs, seeds, score: str = "max") -> dict:
    """``{preset: array (seeds, envs)}`` in rliable's format (complete cells only)."""
    if score not in SCORES:
        raise ValueError(f"score={score!r}; valid: {list(SCORES)}")
    idx = runs.set_index(["exp_name", "env_name", "seed"])[score]
    return {p: np.array([[idx[(p, e, s)] for e in envs] for s in seeds], float) for p in presets}


def verdict(ci_low: float, ci_high: float, direction: int) -> str:
    """The pre-registered rule: which side of 0 the 95% CI lies on, against the claimed sign."""
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction!r}")
    if not (np.isfinite(ci_low) and np.isfinite(ci_high)):
        return "inconclusive"
    if ci_low > 0 or ci_high < 0:
        return "reproduced" if np.sign(ci_low if ci_low > 0 else ci_high) == direction else "refuted"
    return "inconclusive"


# ------------------------------------------------------------------------ the paper's numbers
def paper_horizon() -> dict:
    """Where the paper's main-table numbers come from: its tasks, their suites and the env steps
    each was trained for (its environment table; the main table reports the best evaluation
    during that whole run)."""
    tasks = paper.main_results()["task"].unique()
    envs = paper.environments().set_index("task")
    steps = envs.loc[tasks, "total_env_steps"].unique()
    if len(steps) != 1:
        raise ValueError(f"the paper's main-table tasks have several lengths {sorted(steps)}")
    return dict(n_tasks=len(tasks), env_steps=int(steps[0]),
                suites=list(dict.fromkeys(envs.loc[tasks, "suite"])),
                task_ids=list(envs.loc[tasks, "task_id"]))


def _paper_iqm(method: str, scope: str) -> float:
    s, _ = paper.paper_scores(True, None if scope == "all" else scope)
    return float(stats.aggregate_func("IQM")(s[method]))


def paper_numbers() -> pd.DataFrame:
    """The paper's number for each finding and scope where its tables or text give one.

    ``paper``: the same contrast in the same unit (difference of normalised IQMs; the main table's
    IQM is over its per-task 8-seed means, not over runs). ``paper_relative``: a relative gain
    IQM(x)/IQM(y) - 1. ``paper_source`` says which table or sentence each comes from.
    """
    rows = []
    h = paper_horizon()
    main = (f"main table (the paper's own tasks, best evaluation within {h['env_steps']:,} env steps), "
            "normalised per the environment table; IQM over per-task means")
    for f in FINDINGS:
        for scope in SCOPES:
            row = dict(finding=f.id, scope=scope, paper=np.nan, paper_relative=np.nan,
                       paper_source="")
            if all(p in PAPER_METHOD for p in f.weights):
                x, y = (PAPER_METHOD[p] for p in f.weights)
                ix, iy = _paper_iqm(x, scope), _paper_iqm(y, scope)
                n = 18 if scope == "all" else 9
                row.update(paper=ix - iy, paper_relative=ix / iy - 1 if iy > 0 else np.nan,
                           paper_source=f"{main} ({n} tasks)")
                if f.id == 7 and scope == "all":
                    row.update(paper_relative=paper.claim("abstract_gain_over_naive") / 100,
                               paper_source=f"difference: {main} (18 tasks; relative gain "
                                            f"{ix / iy - 1:+.1%}); paper_relative: the abstract's "
                                            "headline (~17.60% over the naive stack)")
            elif f.id == 3:
                row["paper_source"] = ("not in the tables: SAC+OS+R appears only in figure "
                                       "exp_os_effect, without numbers")
            elif f.id == 4 and scope != "all":
                key = {"locomotion": "rstar_gain_loco_vs_os_r",
                       "manipulation": "rstar_gain_mani_vs_os_r"}[scope]
                row.update(paper_relative=paper.claim(key) / 100,
                           paper_source="text (figure exp_ros_effect): relative gain of "
                                        "SAC+OS+R★ over SAC+OS+R, aggregate not stated")
            elif f.id == 4:
                row["paper_source"] = "text gives locomotion and manipulation gains only"
            elif f.id == 5:
                row["paper_source"] = "figure exp_roser_effect only, without numbers"
            elif f.id == 6 and scope == "all":
                from roser_lib.report import u2p_reversal_table
                u = u2p_reversal_table()
                er, rs = u.iloc[1], u.iloc[0]
                row.update(paper=er["delta_in_roser"],
                           paper_relative=er["roser_full"] / er["roser_er_p"] - 1,
                           paper_source=f"tab_analysis (6 other tasks, 5 seeds): ROSER "
                                        f"{er['roser_full']:.3f} (ER(U2P) column) - ROSER(P) "
                                        f"{er['roser_er_p']:.3f}; with the R★ column's "
                                        f"{rs['roser_full']:.3f} it is "
                                        f"{rs['delta_in_roser']:+.3f}")
            elif f.id == 6:
                row["paper_source"] = "tab_analysis has no per-category split"
            rows.append(row)
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------- the findings
def _contrast(arrays: dict, f: Finding, reps: int, seed: int) -> dict:
    return synergy.contrast(arrays, f.weights, aggregate="IQM", reps=reps, seed=seed,
                            bootstrap="runs")


def compute_findings(results: pd.DataFrame, design: dict, reps: int | None = None,
                     seed: int = 0) -> pd.DataFrame:
    """One row per finding and scope: estimate, 95% CI, verdict, the paper's number, and the
    final-evaluation sensitivity (``final_*``). Columns in ``data/runs/cpu-dmc/README.md``."""
    return findings_of_runs(run_scores(results), design, reps, seed)


def findings_of_runs(runs: pd.DataFrame, design: dict, reps: int | None = None,
                     seed: int = 0) -> pd.DataFrame:
    """:func:`compute_findings` of a :func:`run_scores` table, which may lack cells or be empty
    (a study before its first results): every finding short of cells is inconclusive."""
    reps = stats.default_reps(reps)
    paper_df = paper_numbers().set_index(["finding", "scope"])
    rows = []
    for f in FINDINGS:
        for scope in SCOPES:
            envs = scope_envs(design, scope)
            row = dict(finding=f.id, claim=f.claim, scope=scope, direction=f.direction,
                       primary=scope == f.primary_scope,
                       contrast=" ".join(f"{'+' if w > 0 else '-'}{abs(w)}·S({p})"
                                         for p, w in f.weights.items()),
                       n_tasks=len(envs), n_runs=len(envs) * len(design["seeds"]),
                       score="max", reps=reps, **paper_df.loc[(f.id, scope)].to_dict())
            lack = missing_cells(runs, f.weights, envs, design["seeds"])
            if not envs or lack:
                why = "no task in this scope" if not envs else "cells missing: " + "; ".join(lack)
                row.update(estimate=np.nan, ci_low=np.nan, ci_high=np.nan,
                           verdict=f"inconclusive ({why})", final_verdict=f"inconclusive ({why})")
                rows.append(row)
                continue
            for score, prefix in (("max", ""), ("final", "final_")):
                arrays = score_arrays(runs, list(f.weights), envs, design["seeds"], score)
                c = _contrast(arrays, f, reps, seed)
                row.update({f"{prefix}estimate": c["estimate"], f"{prefix}ci_low": c["ci_low"],
                            f"{prefix}ci_high": c["ci_high"],
                            f"{prefix}verdict": verdict(c["ci_low"], c["ci_high"], f.direction)})
                if f.kind == "pair" and score == "max":
                    x, y = f.weights
                    iqm = synergy.fast_aggregate("IQM", [arrays[x], arrays[y]])
                    if iqm(arrays[y]) > 0:  # a ratio needs a positive base
                        est, lo, hi = stats.bootstrap_statistic(
                            [arrays[x], arrays[y]], lambda a, b: iqm(a) / iqm(b) - 1, "runs",
                            reps, seed)  # = stats.ratio_gain(bootstrap="runs"), fast IQM
                        row.update(relative=est[0], relative_ci_low=lo[0], relative_ci_high=hi[0])
            rows.append(row)
    cols = ["finding", "scope", "estimate", "ci_low", "ci_high", "paper", "verdict", "primary",
            "claim", "direction", "contrast", "n_runs", "n_tasks", "score", "relative", "relative_ci_low",
            "relative_ci_high", "paper_relative", "paper_relative_in_ci", "paper_source",
            "final_estimate", "final_ci_low", "final_ci_high", "final_verdict", "reps"]
    df = pd.DataFrame(rows).reindex(columns=cols)
    # is the paper's relative gain (e.g. the 17.60% headline) inside our relative-gain CI?
    known = df["paper_relative"].notna() & df["relative_ci_low"].notna()
    df["paper_relative_in_ci"] = pd.Series(pd.NA, index=df.index, dtype="boolean")
    df.loc[known, "paper_relative_in_ci"] = (
        (df.loc[known, "relative_ci_low"] <= df.loc[known, "paper_relative"])
        & (df.loc[known, "paper_relative"] <= df.loc[known, "relative_ci_high"]))
    return df


def per_task_contrasts(results: pd.DataFrame, design: dict, reps: int | None = None,
                       seed: int = 0) -> pd.DataFrame:
    """Each finding's contrast task by task (means over seeds), with a 95% CI over seeds: where
    does the effect hold? A (finding, task) row exists once that task's cells are all in."""
    return per_task_of_runs(run_scores(results), design, reps, seed)


def per_task_of_runs(runs: pd.DataFrame, design: dict, reps: int | None = None,
                     seed: int = 0, which: tuple = FINDINGS, score: str = "max") -> pd.DataFrame:
    """:func:`per_task_contrasts` of a :func:`run_scores` table (``which``: the contrasts, the
    findings by default; ``score``: a key of :data:`SCORES`).

    Each task is bootstrapped on its own (its seeds only), so a task's row does not move when
    another task's cells land. These rows describe where an effect holds; a verdict is only ever
    the scope's (rule 4), never a task's.
    """
    reps = stats.default_reps(reps)
    rows = []
    for f in which:
        w = list(f.weights.values())
        for env in design["envs"]:
            if missing_cells(runs, f.weights, [env], design["seeds"]):
                continue
            arrays = score_arrays(runs, list(f.weights), [env], design["seeds"], score)
            est, lo, hi = stats.bootstrap_statistic(
                [arrays[p] for p in f.weights],
                lambda *xs: sum(wi * x.mean(axis=0) for wi, x in zip(w, xs)), "runs", reps, seed)
            rows.append(dict(finding=f.id, claim=f.claim, task=env,
                             category=design["categories"][env], estimate=est[0], ci_low=lo[0],
                             ci_high=hi[0], sign=int(np.sign(est[0])),
                             evidence="CI excludes 0" if lo[0] > 0 or hi[0] < 0
                             else "CI includes 0", reps=reps))
    return pd.DataFrame(rows)


def iqm_intervals(arrays: dict, reps: int, seed: int = 0) -> pd.DataFrame:
    """IQM of each method with its 95% CI over runs (rliable's stratified bootstrap), in the
    row format of ``stats.aggregate_estimates``; via ``synergy.contrast`` for its fast IQM."""
    rows = []
    for m, a in arrays.items():
        c = synergy.contrast({m: a}, {m: 1}, aggregate="IQM", reps=reps, seed=seed,
                             bootstrap="runs")
        rows.append(dict(method=m, aggregate="IQM", estimate=c["estimate"], ci_low=c["ci_low"],
                         ci_high=c["ci_high"], n_runs=a.shape[0], n_tasks=a.shape[1], reps=reps,
                         bootstrap="runs", note=""))
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    """``python -m roser_lib report cpu-dmc [--results CSV] [--out DIR] [--reps N]``."""
    root = paper.repo_root()
    ap = argparse.ArgumentParser(prog="python -m roser_lib report cpu-dmc",
                                 description="The paper's findings on the cpu-dmc study.")
    ap.add_argument("--study-file", default=str(root / "studies" / "cpu-dmc.toml"))
    ap.add_argument("--results", default=None, help="default: data/runs/<study>/results.csv")
    ap.add_argument("--out", default=None, help="default: data/runs/<study>/ (findings.csv, figures/)")
    ap.add_argument("--reps", type=int, default=None,
                    help="bootstrap resamples (default per ROSER_MODE: smoke 200, book 2000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-figures", action="store_true")
    args = ap.parse_args(argv)
    design = study_design(args.study_file)
    study_dir = root / "data" / "runs" / design["name"]
    results_path = Path(args.results) if args.results else study_dir / "results.csv"
    out = Path(args.out) if args.out else study_dir
    if not results_path.is_file():
        raise FileNotFoundError(f"{results_path} not found: run the study first "
                                f"(python -m roser_lib sweep {args.study_file})")
    results = pd.read_csv(results_path)
    reps = stats.default_reps(args.reps)
    table = compute_findings(results, design, reps, args.seed)
    per_task = per_task_contrasts(results, design, reps, args.seed)
    out.mkdir(parents=True, exist_ok=True)
    from roser_lib.provenance import atomic_write_text
    atomic_write_text(out / "findings.csv", table.to_csv(index=False))
    atomic_write_text(out / "findings_per_task.csv", per_task.to_csv(index=False))
    with pd.option_context("display.width", 220, "display.max_colwidth", 60):
        print(table[["finding", "scope", "estimate", "ci_low", "ci_high", "paper", "verdict",
                     "final_verdict"]].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    paths = []
    if not args.no_figures:
        from roser_lib.findings_figures import write_figures
        paths = write_figures(results, design, table, per_task, out / "figures", reps, args.seed)
    from roser_lib.provenance import manifest
    given = sys.argv[2:] if argv is None else list(argv)  # `python -m roser_lib report cpu-dmc ...`
    info = manifest(command="python -m roser_lib report cpu-dmc " + " ".join(given),
                    results=str(results_path.relative_to(root) if results_path.is_relative_to(root)
                                else results_path),
                    study_file=str(Path(design["file"]).relative_to(root)
                                   if Path(design["file"]).is_relative_to(root) else design["file"]),
                    reps=reps, seed=args.seed, rows=len(table),
                    verdicts=table.loc[table["primary"], ["finding", "verdict"]].to_dict("records"),
                    rule="data/runs/cpu-dmc/README.md (pre-registered verdict rule)",
                    figures=[p.name for p in paths])
    atomic_write_text(out / "findings_manifest.json", json.dumps(info, indent=2) + "\n")
    print(f"\nwrote {out / 'findings.csv'} ({len(table)} rows, {reps} bootstrap resamples)"
          + (f" and {len(paths)} figures in {out / 'figures'}" if paths else ""))
    return 0
