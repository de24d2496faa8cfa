"""Re-analysis of the paper's published tables; ``python -m roser_lib report paper``.

Why: the paper's aggregate rows mix raw returns (up to ~7000) and success rates (<= 1), and its
per-seed scores are unpublished. This recomputes what the per-task table supports, as printed
and normalised per the paper's own environment table, and says what it cannot support.
Spec: algorithms.md §9; book.md "Data". Intervals resample tasks only (1 run per task = the
8-seed mean); see ``roser_lib.stats`` for the bootstrap.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from roser_lib import paper, stats, synergy

SCOPES = ("all", "locomotion", "manipulation")
SINGLES = {"R": "SAC+R", "OS": "SAC+OS", "ER": "SAC+ER"}
STACK = frozenset({"OS", "R", "ER"})
PAIRS = [("ROSER", "Naive Stack"), ("ROSER", "SAC"), ("Naive Stack", "SAC")]
STUDY_REPORTS = ("cpu-dmc",)  # studies whose findings roser_lib.findings reports


def _scores(normalised: bool, scope: str):
    return paper.paper_scores(normalised, None if scope == "all" else scope)


def printed_vs_recomputed() -> pd.DataFrame:
    """The table's Mean/Median/IQM rows beside the same aggregates of its 18 raw task means."""
    raw, _ = paper.paper_scores(normalised=False)
    df = paper.main_aggregates()[["aggregate", "method", "score", "ci_low", "ci_high"]]
    df = df.rename(columns={"score": "printed", "ci_low": "printed_ci_low",
                            "ci_high": "printed_ci_high"})
    df["recomputed"] = [float(stats.AGGREGATES[a](raw[m])) for a, m in zip(df["aggregate"], df["method"])]
    df["difference"] = df["recomputed"] - df["printed"]
    df["reproduced"] = df["difference"].abs() <= 0.5 + 1e-9  # printed values are integers
    return df


def analysis_interactions() -> pd.DataFrame:
    """tab_analysis as a 2x2 interaction: effect of a refinement in ROSER minus in vanilla SAC.

    Point values come from the table; the interval is a rough normal approximation from the
    paper's own CIs (SE ~ CI width / 3.92, cells independent), since per-seed data is
    unpublished: it is not a bootstrap and is labelled as such.
    """
    t = paper.synergy_analysis().set_index(["framework", "variant"])
    rows = []
    for name, new, old, claims in [("R★ vs R", "R★", "R", ("rstar_delta_vanilla", "rstar_delta_roser")),
                                   ("ER(U2P) vs ER(P)", "ER(U2P)", "ER(P)",
                                    ("u2p_delta_vanilla", "u2p_delta_roser"))]:
        cells = [t.loc[(f, v)] for f in ("Vanilla SAC", "ROSER") for v in (new, old)]
        d_van = cells[0]["iqm"] - cells[1]["iqm"]
        d_ros = cells[2]["iqm"] - cells[3]["iqm"]
        inter = d_ros - d_van
        se = np.sqrt(sum(((c["ci_high"] - c["ci_low"]) / 3.92) ** 2 for c in cells))
        rows.append(dict(refinement=name, delta_in_sac=d_van, delta_in_roser=d_ros,
                         interaction=inter, approx_ci_low=inter - 1.96 * se,
                         approx_ci_high=inter + 1.96 * se,
                         stated_delta_in_sac=paper.claim(claims[0]),
                         stated_delta_in_roser=paper.claim(claims[1]),
                         interval="rough normal approx. from the paper's CIs (not a bootstrap)"))
    df = pd.DataFrame(rows)
    df["text_matches_table"] = (np.isclose(df.delta_in_sac, df.stated_delta_in_sac)
                                & np.isclose(df.delta_in_roser, df.stated_delta_in_roser))
    return df


def u2p_reversal_table() -> pd.DataFrame:
    """The U2P reversal under each of the two values tab_analysis prints for full ROSER.

    tab_analysis prints the full ROSER configuration twice: in the R★ column (Representation
    group) and in the ER(U2P) column (Experience Replay group), with different values. The
    paper's claim "U2P hurts SAC but helps ROSER" is the ER(U2P) column minus ROSER's ER(P) cell;
    with the R★ column's value instead, U2P no longer helps inside ROSER. One row per value;
    every number is read from ``data/paper/synergy_analysis.csv``.
    """
    t = paper.synergy_analysis().set_index(["framework", "variant"])["iqm"]
    sac_u2p, sac_p = t[("Vanilla SAC", "ER(U2P)")], t[("Vanilla SAC", "ER(P)")]
    roser_p = t[("ROSER", "ER(P)")]
    rows = []
    for cell, label in [("R★", "R★ column (Representation group)"),
                        ("ER(U2P)", "ER(U2P) column (Experience Replay group)")]:
        full = t[("ROSER", cell)]
        d_roser, d_sac = full - roser_p, sac_u2p - sac_p
        helps = bool(d_roser > 0)
        words = (f"U2P still helps inside ROSER ({d_roser:+.3f}); the reversal holds"
                 if helps else
                 f"U2P does not help inside ROSER ({d_roser:+.3f}); it only hurts less than in "
                 f"SAC ({d_sac:+.3f}), so 'U2P helps ROSER' does not hold")
        rows.append(dict(roser_value_from=label, roser_full=full, roser_er_p=roser_p,
                         delta_in_roser=d_roser, sac_er_u2p=sac_u2p, sac_er_p=sac_p,
                         delta_in_sac=d_sac, interaction=d_roser - d_sac,
                         u2p_helps_in_roser=helps, in_words=words))
    return pd.DataFrame(rows)


def roser_vs_naive_gains(reps: int, seed: int = 0) -> pd.DataFrame:
    """ROSER / Naive Stack - 1 under every aggregate the tables allow, beside the abstract's."""
    rows = []
    pr = paper.main_aggregates().set_index(["aggregate", "method"])["score"]
    for agg in ("Mean", "Median", "IQM"):
        rows.append(dict(source="printed (raw)", aggregate=agg, scope="all",
                         gain=pr[(agg, "ROSER")] / pr[(agg, "Naive Stack")] - 1,
                         ci_low=np.nan, ci_high=np.nan, note="point only (per-seed data needed)"))
    for source, normalised in (("recomputed raw", False), ("normalised", True)):
        for scope in (SCOPES if normalised else ("all",)):
            s, _ = _scores(normalised, scope)
            for agg in ("Mean", "Median", "IQM"):
                g = stats.ratio_gain(s, "ROSER", "Naive Stack", agg, reps=reps, seed=seed)
                rows.append(dict(source=source, aggregate=agg, scope=scope, gain=g["estimate"],
                                 ci_low=g["ci_low"], ci_high=g["ci_high"], note="task bootstrap"))
    s, _ = paper.paper_scores(normalised=False)
    x, y = s["ROSER"], s["Naive Stack"]
    if (y <= 0).any():
        raise ValueError("a Naive Stack task score is 0: per-task ratios are undefined")
    est, lo, hi = stats.bootstrap_statistic([x, y], lambda a, b: np.mean(a / b) - 1, "tasks",
                                            reps, seed)
    rows.append(dict(source="mean of per-task ratios", aggregate="Mean", scope="all",
                     gain=est[0], ci_low=lo[0], ci_high=hi[0], note="task bootstrap"))
    dd = paper.ddpg_comparison().set_index(["method", "category", "aggregate"])["value"]
    for cat in paper.CATEGORIES:
        for agg in ("Mean", "Median", "IQM"):
            rows.append(dict(source="DDPG table (printed)", aggregate=agg, scope=cat,
                             gain=dd[("DDPG+ROSER", cat, agg)] / dd[("DDPG+Naive Stack", cat, agg)] - 1,
                             ci_low=np.nan, ci_high=np.nan, note="point only (DDPG, 8 tasks)"))
    df = pd.DataFrame(rows)
    stated = paper.claim("abstract_gain_over_naive")
    df["gain_pct"] = 100 * df["gain"]
    df["minus_abstract_pp"] = df["gain_pct"] - stated
    return df


def reanalyse_paper(reps: int | None = None, seed: int = 0) -> dict:
    """All re-analysis tables (DataFrames), the performance profile and plain statements."""
    reps = stats.default_reps(reps)
    env = paper.environments()
    category = dict(zip(env["task_id"], env["category"]))
    s_all, tasks = paper.paper_scores(normalised=True)
    res: dict = {"meta": dict(reps=reps, seed=seed, mode=stats.current_mode(), n_tasks=len(tasks),
                              runs_per_task=1, bootstrap="tasks", note=stats.ONE_RUN_NOTE,
                              abstract_gain_pct=paper.claim("abstract_gain_over_naive"))}
    res["printed_vs_recomputed"] = printed_vs_recomputed()
    res["normalised"] = pd.concat(
        [stats.aggregate_estimates(_scores(True, sc)[0], reps=reps, seed=seed).assign(scope=sc)
         for sc in SCOPES], ignore_index=True)
    sm = synergy.sign_map(s_all, "SAC", list(SINGLES.values()), tasks=tasks)
    sm.insert(1, "category", sm["task"].map(category))
    sm.insert(2, "component", sm["method"].map({v: k for k, v in SINGLES.items()}))
    res["single_components"] = sm
    counts = sm.assign(helps=sm.sign > 0, hurts=sm.sign < 0, ties=sm.sign == 0)
    res["single_component_counts"] = pd.concat(
        [counts.groupby(["component", "category"])[["helps", "hurts", "ties"]].sum(),
         counts.groupby("component")[["helps", "hurts", "ties"]].sum()
         .assign(category="all").set_index("category", append=True)]).sort_index().reset_index()
    res["deltas"] = pd.concat([synergy.add_one_deltas(s_all, reps=reps, seed=seed),
                               synergy.leave_one_out_deltas(s_all, reps=reps, seed=seed)],
                              ignore_index=True)
    res["superadditivity"] = pd.concat(
        [synergy.stack_excess(_scores(True, sc)[0], STACK, aggregate=agg, reps=reps, seed=seed)
         .assign(scope=sc) for sc in SCOPES for agg in ("IQM", "Mean")], ignore_index=True)
    excess_w = {STACK: 1, frozenset(): 2} | {frozenset({c}): -1 for c in STACK}
    per_task = synergy.task_contrast(s_all, excess_w, tasks=tasks)
    res["superadditivity_per_task"] = per_task.assign(category=per_task["task"].map(category))
    try:
        res["os_r"] = dict(computable=True, **synergy.interaction(s_all, "OS", "R", reps=reps,
                                                                  seed=seed))
    except ValueError as err:
        res["os_r"] = dict(computable=False, reason=str(err))
    res["analysis"] = analysis_interactions()
    res["u2p_reversal"] = u2p_reversal_table()
    res["gains"] = roser_vs_naive_gains(reps, seed)
    res["poi"] = stats.probability_of_improvement(s_all, PAIRS, reps=reps, seed=seed)
    res["profile"] = stats.performance_profile(s_all, taus=np.linspace(0, 1, 51), reps=reps,
                                               seed=seed)
    x, y = s_all["ROSER"][0], s_all["Naive Stack"][0]
    res["roser_vs_naive_tasks"] = dict(wins=int((x > y).sum()), ties=int((x == y).sum()),
                                       losses=int((x < y).sum()))
    res["statements"] = statements(res)
    return res


def _ci(r, col="estimate", scale=1.0, fmt=".3f") -> str:
    return (f"{scale * r[col]:{fmt}} [{scale * r['ci_low']:{fmt}}, {scale * r['ci_high']:{fmt}}]")


def rank_flips(printed: pd.DataFrame, normalised: pd.DataFrame) -> list[tuple[str, str, str]]:
    """Pairs of methods whose order differs between printed and normalised aggregates:
    (aggregate, method ahead after normalising, method it overtakes)."""
    out = []
    for agg in ("Mean", "Median", "IQM"):
        a = printed[printed["aggregate"] == agg].set_index("method")["printed"]
        b = normalised[normalised["aggregate"] == agg].set_index("method")["estimate"]
        for x in a.index:
            for y in a.index:
                if a[x] < a[y] and b[x] > b[y]:
                    out.append((agg, x, y))
    return out


def statements(res: dict) -> list[str]:
    """What the tables do and do not support, in words, with the computed numbers."""
    m, pv, norm = res["meta"], res["printed_vs_recomputed"], res["normalised"]
    rep = pv.groupby("aggregate")["reproduced"].agg(["sum", "size"])
    iqm = norm[(norm.scope == "all") & (norm["aggregate"] == "IQM")].set_index("method")
    flips = rank_flips(pv, norm[norm.scope == "all"])
    c = res["single_component_counts"].set_index(["component", "category"])
    sup = res["superadditivity"].set_index(["scope", "aggregate", "quantity"])
    g = res["gains"]
    sac = g[~g["source"].str.startswith("DDPG")]
    closest = sac.loc[sac["minus_abstract_pp"].abs().idxmin()]
    ddpg = g[g["source"].str.startswith("DDPG")]
    near = ddpg.loc[ddpg["minus_abstract_pp"].abs().idxmin()]
    exact = g[g["minus_abstract_pp"].abs() < 0.005]
    raw, tasks = paper.paper_scores(normalised=False)
    reach = {k: 100 * raw[k][0, tasks.index("h1-reach")] / raw[k].sum() for k in ("SAC", "ROSER")}
    poi = res["poi"].set_index(["x", "y"]).loc[("ROSER", "Naive Stack")]
    w = res["roser_vs_naive_tasks"]
    out = [
        f"Per-seed scores are unpublished: every interval resamples the {m['n_tasks']} tasks "
        f"(1 run per task = the 8-seed mean), {m['reps']} resamples; it measures sensitivity "
        "to the task set, not seed-to-seed noise.",
        "Printed aggregate rows vs the same aggregate of the 18 raw task means: "
        + ", ".join(f"{a} reproduced for {int(r['sum'])}/{int(r['size'])} methods"
                    for a, r in rep.iterrows())
        + ". A printed IQM that is not reproduced is consistent with an IQM over per-seed "
          "scores, which cannot be checked.",
        "The printed rows aggregate raw scores: h1-reach alone is "
        f"{reach['SAC']:.0f}% of the sum behind SAC's printed Mean and {reach['ROSER']:.0f}% of "
        "ROSER's, and success-rate tasks (<= 1) barely count. Normalised per the paper's "
        "environment table, the ranking changes for "
        + ("; ".join(f"{a}: {lo} overtakes {hi}" for a, lo, hi in flips) if flips else "no pair")
        + "; normalised IQM order: " + " < ".join(iqm["estimate"].sort_values().index) + ".",
        "Single components vs SAC (normalised, per task): " + "; ".join(
            f"{k} helps on {int(c.loc[(k, 'all'), 'helps'])}/18 and hurts on "
            f"{int(c.loc[(k, 'all'), 'hurts'])}/18 (hurts on "
            f"{int(c.loc[(k, 'locomotion'), 'hurts'])}/9 locomotion tasks)" for k in SINGLES) + ".",
        "Stack vs sum of singles (normalised IQM, all tasks): joint gain "
        f"{_ci(sup.loc[('all', 'IQM', 'joint gain')])} vs sum of single gains "
        f"{_ci(sup.loc[('all', 'IQM', 'sum of single gains')])}; excess "
        f"{_ci(sup.loc[('all', 'IQM', 'excess')])} "
        f"({'CI excludes 0' if sup.loc[('all', 'IQM', 'excess'), 'significant'] else 'CI includes 0'}); "
        f"the per-task excess is positive on {int((res['superadditivity_per_task'].value > 0).sum())}/18 tasks.",
        ("OS x R (the paper's '1+1>2' claim) is not computable from the tables: it "
         + res["os_r"]["reason"].split(":")[0] + " (SAC+OS+R), which appears only in figure "
         "exp_os_effect, without numbers.") if not res["os_r"]["computable"] else
        f"OS x R interaction: {_ci(res['os_r'])}.",
    ]
    for _, r in res["analysis"].iterrows():
        out.append(f"tab_analysis, {r.refinement}: {r.delta_in_sac:+.3f} in SAC, "
                   f"{r.delta_in_roser:+.3f} in ROSER, interaction {r.interaction:+.3f} "
                   f"(rough interval [{r.approx_ci_low:+.3f}, {r.approx_ci_high:+.3f}] from the "
                   "paper's CIs; per-seed data unpublished)"
                   + ("; the text's deltas match the table." if r.text_matches_table
                      else "; the text's deltas do NOT match the table."))
    u = res["u2p_reversal"]
    out.append("tab_analysis prints full ROSER twice (" + " and ".join(
        f"{r.roser_full:.3f} in the {r.roser_value_from}" for r in u.itertuples())
        + "): " + "; ".join(f"with {r.roser_full:.3f}, {r.in_words} (interaction "
                            f"{r.interaction:+.3f})" for r in u.itertuples()) + ".")
    out.append(f"The abstract's ~{m['abstract_gain_pct']:.2f}% gain over the naive stack: "
               + ("reproduced by " + ", ".join(f"{r['source']} {r['aggregate']} ({r['scope']})"
                                                 for _, r in exact.iterrows())
                  if len(exact) else "no aggregate of the tables reproduces it to the printed "
                                     "precision")
               + f"; closest in the main (SAC) table: {closest['source']} {closest['aggregate']} "
                 f"({closest['scope']}) at {closest['gain_pct']:.2f}%; closest in the DDPG table: "
                 f"{near['aggregate']} ({near['scope']}) at {near['gain_pct']:.2f}%. "
                 "Normalised IQM gain: "
               + _ci(g[(g.source == "normalised") & (g["aggregate"] == "IQM") & (g.scope == "all")]
                     .iloc[0], "gain", 100, ".1f") + " %.")
    out.append(f"ROSER beats the naive stack on {w['wins']}/18 tasks, ties on {w['ties']}, loses "
               f"on {w['losses']}; P(ROSER > Naive Stack) = {_ci(poi)}.")
    return out


def format_report(res: dict) -> str:
    """The re-analysis as text: tables (rounded) and statements."""
    m = res["meta"]
    pd_opts = dict(index=False, float_format=lambda v: f"{v:.4g}")
    g = res["gains"].drop(columns=["gain"])
    sections = [
        (f"ROSER paper re-analysis  (mode={m['mode']}, bootstrap reps={m['reps']}, seed={m['seed']}; "
         f"{m['note']})", None),
        ("Printed Mean/Median/IQM rows vs recomputed from the raw per-task table",
         res["printed_vs_recomputed"]),
        ("Normalised aggregates (return/1000, Reach/10000, success as is), task bootstrap 95% CI",
         res["normalised"].drop(columns=["note", "bootstrap"])),
        ("Single components vs SAC: tasks where each helps / hurts",
         res["single_component_counts"]),
        ("Add-one and leave-one-out deltas (normalised IQM)",
         res["deltas"][["component", "kind", "estimate", "ci_low", "ci_high", "status"]]),
        ("Stack super-additivity: S(OS+R+ER) - S(SAC) vs sum of single gains",
         res["superadditivity"][["scope", "aggregate", "quantity", "estimate", "ci_low",
                                 "ci_high", "significant"]]),
        ("tab_analysis 2x2 interactions (from the table's values)",
         res["analysis"].drop(columns=["interval"])),
        ("U2P reversal under each of the two printed values of full ROSER (0.657 vs 0.713 in "
         "tab_analysis)", res["u2p_reversal"]),
        (f"ROSER vs Naive Stack gain under each aggregate (abstract: {m['abstract_gain_pct']:.2f}%)", g),
        ("Probability of improvement (task bootstrap)", res["poi"]),
    ]
    lines = []
    for title, df in sections:
        lines += ["", "=" * len(title), title, "=" * len(title)]
        if df is not None:
            lines.append(df.to_string(**pd_opts))
    lines += ["", "What the tables support", "-----------------------"]
    lines += [f"{i}. {s}" for i, s in enumerate(res["statements"], 1)]
    return "\n".join(lines)


def write_figures(res: dict, out: Path) -> list[Path]:
    """Render the report's figures as PNGs into ``out``; returns the paths."""
    from roser_lib import plots
    out.mkdir(parents=True, exist_ok=True)
    reps = res["meta"]["reps"]
    pv = res["printed_vs_recomputed"].rename(columns={"printed": "score"})
    norm = res["normalised"]
    gains = res["gains"].dropna(subset=["ci_low"])
    gains = gains.drop(columns=["note"]).assign(
                         panel="ROSER vs Naive Stack (dashed: abstract)",
                         label=gains["source"] + ": " + gains["aggregate"] + " (" + gains["scope"] + ")",
                         estimate=100 * gains["gain"], ci_low=100 * gains["ci_low"],
                         ci_high=100 * gains["ci_high"], reps=reps, bootstrap="tasks")
    figs = {
        "before_after": plots.before_after_plot(pv, norm[norm.scope == "all"]),
        "aggregates": plots.interval_plot(norm[norm.scope == "all"],
                                          title="Normalised aggregates, 18 tasks"),
        "profiles": plots.profile_plot(res["profile"], title="Performance profiles, 18 tasks"),
        "sign_map": plots.sign_map_plot(res["single_components"],
                                        title="Single components vs SAC, per task"),
        "deltas": plots.delta_bars(res["deltas"]),
        "superadditivity": plots.interaction_heatmap(
            res["superadditivity"][res["superadditivity"].quantity == "excess"], "aggregate",
            "scope", title="Stack excess over the sum of single gains",
            label="excess (normalised score)"),
        "gains": plots.interval_plot(gains, panel="panel", label="label", color="#4c72b0",
                                     xlabel="ROSER / Naive Stack - 1 (%)"),
    }
    figs["gains"].axes[0].axvline(res["meta"]["abstract_gain_pct"], color="k", ls="--", lw=1)
    return plots.save_figures(figs, out)


def main(argv: list[str] | None = None) -> int:
    """``python -m roser_lib report paper [--out DIR] [--reps N] [--seed S]``;
    ``report cpu-dmc [...]``: the study's findings (``roser_lib.findings.main``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in STUDY_REPORTS:
        from roser_lib import findings
        try:
            return findings.main(argv[1:])
        except (ValueError, FileNotFoundError) as err:  # bad input: one clear line, no traceback
            print(f"error: {err}", file=sys.stderr)
            return 2
    ap = argparse.ArgumentParser(prog="python -m roser_lib report",
                                 description="Re-analyse the paper's published tables, or report "
                                             "a study's findings (report cpu-dmc --help).")
    ap.add_argument("what", choices=["paper", *STUDY_REPORTS], help="what to report on")
    ap.add_argument("--out", default="figures/report_paper", help="folder for figures and tables")
    ap.add_argument("--reps", type=int, default=None,
                    help="bootstrap resamples (default per ROSER_MODE: smoke 200, book 2000, "
                         "full 50000)")
    ap.add_argument("--seed", type=int, default=0, help="seed for numpy's global RNG")
    args = ap.parse_args(argv)
    res = reanalyse_paper(args.reps, args.seed)
    print(format_report(res))
    out = Path(args.out)
    paths = write_figures(res, out)
    for key in ("printed_vs_recomputed", "normalised", "single_components", "deltas",
                "superadditivity", "analysis", "u2p_reversal", "gains", "poi"):
        res[key].to_csv(out / f"{key}.csv", index=False)
    command = "python -m roser_lib report " + " ".join(argv)
    try:
        from roser_lib.provenance import manifest
        info = manifest(command=command)
    except ImportError:
        info = {"command": command}
    info.update(reps=res["meta"]["reps"], seed=args.seed, source="data/paper (see its README)")
    (out / "manifest.json").write_text(json.dumps(info, indent=2, default=str) + "\n")
    print(f"\nFigures ({res['meta']['reps']} bootstrap resamples each) and tables written to "
          f"{out}: " + ", ".join(p.name for p in paths))
    return 0
