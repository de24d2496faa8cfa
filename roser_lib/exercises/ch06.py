"""Checks for chapter 6 (our own runs): U2P on plain SAC, the missing lattice corner, final scores.

Bands and reference values are read when a check runs: the committed study
``data/runs/pendulum_components`` (``results.csv``) and the paper's synergy table
(``data/paper/synergy_analysis.csv``). Nothing here contains an answer.

An assignment is run as ``a = ASSIGNMENTS[label]; a.check(**a.run(mode, out_dir))``.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from . import Assignment, CheckResult, result
from ._ablation import STUDY, ArmsRun, Budget, compare_arms, final_returns, study_band, study_steps
from ._common import STUDY_ROOT

U2P_FIELD = "replay.alpha_schedule"
VERDICTS = ("better", "worse", "indistinguishable")
# The corners of the study, by component set (the preset names of chapter 6's lattice).
STUDY_COMPONENTS = {"sac": (), "sac+os": ("OS",), "sac+r": ("R",), "sac+er": ("ER",),
                    "naive-stack": ("OS", "R", "ER"), "roser": ("OS", "R★", "ER(U2P)")}


def study_results() -> pd.DataFrame:
    path = STUDY_ROOT / STUDY / "results.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: regenerate it with "
                                f"`python -m roser_lib sweep studies/{STUDY}.toml`")
    return pd.read_csv(path)


def _paper_sac_cells() -> str:
    from ..paper import synergy_analysis

    t = synergy_analysis().set_index(["framework", "variant"])
    cells = {v: t.loc[("Vanilla SAC", v)] for v in ("ER(P)", "ER(U2P)")}
    return ", ".join(f"{v} {c.iqm:.3f} [{c.ci_low:.3f}, {c.ci_high:.3f}]" for v, c in cells.items())


# ----------------------------------------------------------------------------- U2P on plain SAC
def check_u2p_on_sac(results: pd.DataFrame, configs: dict | None = None,
                     conclusion: str | None = None) -> CheckResult:
    """``results``: the long-format log of ``sac+er`` and ``sac+er(u2p)`` runs (same seeds, >= 2,
    equal budgets); ``configs``: ``{"sac+er": Config, "sac+er(u2p)": Config}`` (optional, checked
    to be a one-field diff); ``conclusion``: ``better``, ``worse`` or ``indistinguishable`` (U2P
    relative to the constant exponent).

    Passes when the comparison is fair and the conclusion matches the 95% bootstrap interval over
    seeds of the difference in final return. The message quotes the paper's vanilla-SAC cells and,
    at the study's budget, the committed study's ``sac+er`` band.
    """
    name = "ex-own-u2p-on-sac"
    if conclusion is not None and conclusion not in VERDICTS:
        return result(name, False, f"conclusion={conclusion!r}; choose one of {', '.join(VERDICTS)}")
    problem, f = compare_arms(results, "sac+er(u2p)", "sac+er", {U2P_FIELD: ("constant", "u2p")}, configs)
    if problem:
        return result(name, False, problem)
    lo, hi = f["ci"]
    msg = (f"{f['n_seeds']} seeds x {f['steps']} agent steps: IQM final return sac+er(u2p) "
           f"{f['iqm']['sac+er(u2p)']:.0f}, sac+er {f['iqm']['sac+er']:.0f}; U2P minus constant "
           f"{f['difference']:+.0f} (95% CI over seeds [{lo:+.0f}, {hi:+.0f}]): {f['verdict']}.")
    if conclusion is not None and conclusion != f["verdict"]:
        return result(name, False, msg + f" Your conclusion {conclusion!r} does not match the interval.")
    msg += f" The paper's vanilla SAC (normalised IQM, 6 tasks x 5 seeds): {_paper_sac_cells()}."
    msg += study_band(configs, "sac+er", "sac+er", final_returns(results).loc["sac+er"])
    return result(name, True, msg)


# ----------------------------------------------------------------------------- the missing corner
def check_missing_corner(preset_name: str) -> CheckResult:
    """``preset_name``: the preset the learner would add to the study so that the pairwise
    interaction I(OS, R) becomes computable.

    Passes when the study lacks exactly that corner of I(OS, R) = S(OS+R) - S(OS) - S(R) + S(∅)
    and the named preset has exactly its components (read from the preset's config).
    """
    from ..config import PRESETS, preset

    name = "ex-own-extend"
    if preset_name not in PRESETS:
        return result(name, False, f"{preset_name!r} is not a preset; valid: {', '.join(PRESETS)}")
    present = {frozenset(STUDY_COMPONENTS[m]) for m in set(study_results().exp_name) if m in STUDY_COMPONENTS}
    need = [frozenset(c) for c in ((), ("OS",), ("R",), ("OS", "R"))]
    missing = [c for c in need if c not in present]
    c = preset(preset_name, "demo")
    has = frozenset(x for x, on in (("OS", c.net.backbone == "simba" and c.net.rsnorm),
                                    ("R", c.rep.kind == "mrq" and not c.rep.bypass),
                                    ("R★", c.rep.kind == "mrq" and c.rep.bypass),
                                    ("ER", c.replay.rule != "uniform")) if on)
    if len(missing) != 1:
        return result(name, False, f"the study now lacks {len(missing)} corners of I(OS, R): "
                                   f"{['+'.join(sorted(m)) or '∅' for m in missing]}; this check expects one")
    want = missing[0]
    if has != want:
        return result(name, False, f"{preset_name!r} has components {sorted(has) or 'none'}; the study lacks "
                                   f"the corner {'+'.join(sorted(want))}")
    return result(name, True, f"{preset_name!r} is the missing corner {'+'.join(sorted(want))} of I(OS, R); "
                              "the other three corners are in the study already.")


# ----------------------------------------------------------------------------- final scores
def check_final_scores(table: pd.DataFrame, last_k: int = 3) -> CheckResult:
    """``table``: the learner's final score per run of the study, a DataFrame with columns
    ``exp_name, seed, score`` (score = mean of the last ``last_k`` evaluation returns).

    Passes when every (preset, seed) of the study is there and each score equals the one
    recomputed from ``results.csv`` (to 1e-6). The message names the preset with the widest
    spread of seeds, computed from the data.
    """
    name = "ex-own-seeds"
    if not isinstance(table, pd.DataFrame) or not {"exp_name", "seed", "score"} <= set(table.columns):
        return result(name, False, "table must be a DataFrame with columns exp_name, seed, score")
    ref = final_returns(study_results(), last_k=last_k)
    mine = table.set_index(["exp_name", "seed"]).score
    absent = sorted(set(ref.index) - set(mine.index))
    if absent:
        return result(name, False, f"runs missing from your table: {absent[:5]}{' ...' if len(absent) > 5 else ''}")
    gap = (mine.reindex(ref.index) - ref).abs()
    if not np.all(gap < 1e-6):
        worst = gap.idxmax()
        return result(name, False, f"score of {worst} is {mine[worst]:.3f}; the mean of its last {last_k} "
                                   f"evaluations is {ref[worst]:.3f}")
    spread = ref.groupby(level=0).agg(lambda v: v.max() - v.min()).sort_values()
    return result(name, True, f"all {len(ref)} runs match. Widest seed spread: {spread.index[-1]} "
                              f"({spread.iloc[-1]:.0f}); narrowest: {spread.index[0]} ({spread.iloc[0]:.0f}).")


def expected(label: str) -> str:
    """The expected result of an assignment of this chapter, with its intervals, read from ``data/``."""
    from ._common import band_text, study_finals

    if label != "ex-own-u2p-on-sac":
        raise KeyError(f"{label!r} is not an assignment of chapter 06; valid: {sorted(ASSIGNMENTS)}")
    return (f"Paper, vanilla SAC (normalised IQM, 6 tasks x 5 seeds): {_paper_sac_cells()}, so U2P lowers "
            "SAC's IQM there. Committed study, "
            f"sac+er at {study_steps():,} agent steps: final return {band_text(study_finals(STUDY, 'sac+er'))}.")


ASSIGNMENTS = {
    "ex-own-u2p-on-sac": Assignment(
        label="ex-own-u2p-on-sac", chapter="06_our_runs",
        teaches="a component's effect depends on what it is added to: U2P on plain SAC, where the paper "
                "finds it hurts",
        change=f"{U2P_FIELD}='u2p' instead of 'constant' on sac+er (sac+er -> sac+er(u2p), one config field)",
        predict="the sign of U2P's effect on plain SAC's final return, and whether the interval over seeds "
                "excludes zero",
        run=ArmsRun({"sac+er": "sac+er", "sac+er(u2p)": "sac+er(u2p)"}, {
            "smoke": Budget("smoke", 200, (0, 1), 100),
            "book": Budget("demo", 5_000, (0, 1, 2), 1_000),
            "full": Budget("demo", 10_000, (0, 1, 2, 3, 4), 2_500),   # the committed study's budget
        }),
        check=check_u2p_on_sac,
        wrong_answers=("'U2P helps ROSER, so it helps SAC': the paper's vanilla-SAC cells go the other way",
                       "a difference read off two learning curves without an interval",
                       "three seeds taken as settling the question on one easy task"),
        rubric=("prediction written before running, with a reason from the paper's synergy table",
                "one-field diff shown",
                "difference and its 95% CI over seeds reported, with the seed count",
                "says what one task and this budget cannot show",
                "check passes")),
}
