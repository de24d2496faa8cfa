"""Checks for chapter 7 (the paper's evidence): the Reach normaliser, leave-one-task-out, the U2P
reversal under the two printed values of full ROSER.

Every reference value is recomputed from the paper's transcribed tables (``data/paper/``) when a
check runs; nothing is typed here and nothing here contains an answer.

An assignment is run as ``a = ASSIGNMENTS[label]; a.check(**a.run(mode, out_dir))``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from . import Assignment, CheckResult, result
from ._common import check_mode, write_summary

REACH = "h1-reach"
AGGS = ("IQM", "Mean", "Median")
X, Y = "ROSER", "Naive Stack"


def common_return_normaliser() -> float:
    """The factor the paper divides every return task by except Reach (the most common one)."""
    from ..paper import environments

    env = environments()
    return float(env[env.metric == "return"].normaliser.mode().iloc[0])


def scores_with_reach_normaliser(factor: float) -> dict[str, np.ndarray]:
    """The paper's per-task means, normalised as the paper does except Reach divided by ``factor``."""
    from ..paper import environments, paper_scores

    raw, tasks = paper_scores(normalised=False)
    norm = environments().set_index("task_id").loc[tasks, "normaliser"].to_numpy(float)
    norm[tasks.index(REACH)] = factor
    return {m: v / norm for m, v in raw.items()}


def _point_gain(scores: dict, aggregate: str, keep=None) -> float:
    from ..stats import aggregate_func

    f = aggregate_func(aggregate)
    x, y = scores[X], scores[Y]
    if keep is not None:
        x, y = x[:, keep], y[:, keep]
    return float(f(x) / f(y) - 1)


# ----------------------------------------------------------------------------- Reach normaliser
def check_reach_normaliser(gains: dict) -> CheckResult:
    """``gains``: ``{aggregate: relative gain}`` of ROSER over the naive stack (a fraction, 0.05 =
    5%) for IQM, Mean and Median, with h1-reach divided by the common return factor.

    Passes when each gain equals the one recomputed from ``data/paper/`` (to 1e-6). The message
    says which aggregates moved relative to the paper's own normalisation, and how far each is
    from the abstract's figure.
    """
    from ..paper import claim, paper_scores

    name = "ex-evidence-normaliser"
    if not isinstance(gains, dict) or set(gains) != set(AGGS):
        return result(name, False, f"gains must be a dict with the keys {list(AGGS)}; got "
                                   f"{sorted(gains) if isinstance(gains, dict) else type(gains).__name__}")
    common = scores_with_reach_normaliser(common_return_normaliser())
    paper_norm, _ = paper_scores(normalised=True)
    lines, abstract = [], claim("abstract_gain_over_naive")
    for agg in AGGS:
        want, before = _point_gain(common, agg), _point_gain(paper_norm, agg)
        got = float(gains[agg])
        if abs(got - want) > 1e-6:
            hint = " (a percentage? give fractions)" if abs(got - 100 * want) < 1e-4 else ""
            return result(name, False, f"{agg}: you have {got:.6f}, the tables give {want:.6f}{hint}")
        moved = "unchanged" if abs(want - before) < 1e-9 else f"moved from {100 * before:.1f}%"
        lines.append(f"{agg} {100 * want:.1f}% ({moved}; abstract {abstract:g}%)")
    return result(name, True, "; ".join(lines) + ".")


class ReachNormaliserRun:
    """``run(mode, out_dir)``: the gains with the common Reach factor and their bootstrap CIs, at the
    mode's number of resamples (``work`` counts resamples)."""

    work_unit = "bootstrap resamples"

    def work(self, mode: str) -> int:
        from ..stats import REPS_BY_MODE

        return len(AGGS) * REPS_BY_MODE[check_mode(mode)]

    def __call__(self, mode: str, out_dir: Path) -> dict:
        from ..stats import REPS_BY_MODE, ratio_gain

        s = scores_with_reach_normaliser(common_return_normaliser())
        rows = {agg: ratio_gain(s, X, Y, agg, reps=REPS_BY_MODE[check_mode(mode)]) for agg in AGGS}
        write_summary(out_dir, {"mode": mode, "gains": rows})
        return {"gains": {agg: float(r["estimate"]) for agg, r in rows.items()}}


# ----------------------------------------------------------------------------- leave one task out
def check_leave_task_out(gains: pd.Series) -> CheckResult:
    """``gains``: the normalised IQM gain of ROSER over the naive stack (fraction) with each task left
    out, indexed by the left-out task id.

    Passes when every task is there and each value equals the recomputed one (to 1e-6). The message
    names the task whose removal shrinks the gain most and says whether the gain stays positive.
    """
    from ..paper import paper_scores

    name = "ex-evidence-leave-task-out"
    s, tasks = paper_scores()
    if not isinstance(gains, pd.Series):
        return result(name, False, f"gains must be a pandas Series indexed by task; got {type(gains).__name__}")
    missing = sorted(set(tasks) - set(gains.index))
    if missing:
        return result(name, False, f"tasks missing: {missing}")
    ref = pd.Series({t: _point_gain(s, "IQM", [j for j in range(len(tasks)) if j != i])
                     for i, t in enumerate(tasks)})
    gap = (gains.reindex(ref.index).astype(float) - ref).abs()
    if not (gap < 1e-6).all():
        t = gap.idxmax()
        return result(name, False, f"without {t}: you have {gains[t]:.6f}, the tables give {ref[t]:.6f}")
    full = _point_gain(s, "IQM")
    sign = "stays positive for every left-out task" if (ref > 0).all() else \
        f"turns non-positive without {sorted(ref[ref <= 0].index)}"
    return result(name, True, f"all {len(tasks)} match. Full gain {100 * full:.1f}%; the largest drop comes "
                              f"from leaving out {ref.idxmin()} ({100 * ref.min():.1f}%); the gain {sign}.")


# ----------------------------------------------------------------------------- the U2P reversal
def check_u2p_reversal(delta_in_roser: dict, reversal_holds: dict) -> CheckResult:
    """The synergy table prints full ROSER twice (its R★ cell and its ER(U2P) cell). For each of the
    two values (keys ``"R★"`` and ``"ER(U2P)"``): ``delta_in_roser[key]`` = that value minus ROSER's
    ER(P) cell (U2P's effect inside ROSER), ``reversal_holds[key]`` = whether U2P then helps inside
    ROSER while it hurts inside vanilla SAC.

    Passes when both deltas equal the table's (to 1e-6) and both verdicts follow from them.
    """
    from ..paper import synergy_analysis

    name = "ex-evidence-u2p-reversal"
    keys = ("R★", "ER(U2P)")
    for arg, d in (("delta_in_roser", delta_in_roser), ("reversal_holds", reversal_holds)):
        if not isinstance(d, dict) or set(d) != set(keys):
            return result(name, False, f"{arg} must be a dict with the keys {list(keys)}")
    t = synergy_analysis().set_index(["framework", "variant"])["iqm"]
    d_sac = t[("Vanilla SAC", "ER(U2P)")] - t[("Vanilla SAC", "ER(P)")]
    parts = []
    for k in keys:
        want = t[("ROSER", k)] - t[("ROSER", "ER(P)")]
        if abs(float(delta_in_roser[k]) - want) > 1e-6:
            return result(name, False, f"with the {k} cell: delta {float(delta_in_roser[k]):+.3f}; the table "
                                       f"gives {t[('ROSER', k)]:.3f} - {t[('ROSER', 'ER(P)')]:.3f} = {want:+.3f}")
        holds = bool(want > 0 and d_sac < 0)
        if bool(reversal_holds[k]) != holds:
            return result(name, False, f"with the {k} cell the delta inside ROSER is {want:+.3f} and inside SAC "
                                       f"{d_sac:+.3f}: the reversal {'holds' if holds else 'does not hold'}")
        parts.append(f"{k} cell {t[('ROSER', k)]:.3f}: U2P inside ROSER {want:+.3f}, reversal "
                     f"{'holds' if holds else 'does not hold'}")
    return result(name, True, "; ".join(parts) + f" (inside vanilla SAC U2P changes the IQM by {d_sac:+.3f}).")


def expected(label: str) -> str:
    """The expected result of an assignment of this chapter, with its intervals, read from ``data/``."""
    from ..paper import claim, paper_scores
    from ..stats import ratio_gain

    if label != "ex-evidence-normaliser":
        raise KeyError(f"{label!r} is not an assignment of chapter 07; valid: {sorted(ASSIGNMENTS)}")
    common = scores_with_reach_normaliser(common_return_normaliser())
    paper_norm, _ = paper_scores(normalised=True)
    parts = []
    for agg in AGGS:
        r = ratio_gain(common, X, Y, agg, reps=2000)
        parts.append(f"{agg} {100 * r['estimate']:.1f}% [{100 * r['ci_low']:.1f}, {100 * r['ci_high']:.1f}] "
                     f"(paper's normaliser: {100 * _point_gain(paper_norm, agg):.1f}%)")
    return ("Gains of ROSER over the naive stack with the common Reach factor (95% task bootstrap, 2000 "
            f"resamples): {'; '.join(parts)}. Abstract: {claim('abstract_gain_over_naive'):g}%.")


ASSIGNMENTS = {
    "ex-evidence-normaliser": Assignment(
        label="ex-evidence-normaliser", chapter="07_evidence",
        teaches="the normaliser is part of a result: one task's factor moves the mean, not the median",
        change="h1-reach divided by the common return factor instead of its own (one value of the "
               "normaliser table)",
        predict="which of IQM, mean and median move, in which direction, and whether any reaches the "
                "abstract's gain",
        run=ReachNormaliserRun(), check=check_reach_normaliser,
        wrong_answers=("'every aggregate moves': the median's middle task is not Reach",
                       "gains given in percent where the check takes fractions",
                       "normalising the success-rate tasks too (they are already in [0, 1])"),
        rubric=("prediction (which aggregates move) written before computing",
                "the one changed normaliser value shown",
                "explains the IQM change by trimming and the mean change by Reach's weight",
                "states that no choice reproduces the abstract's number",
                "check passes")),
}
