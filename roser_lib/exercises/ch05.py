"""Checks for chapter 5 (ROSER): the U2P ablation, the bypass ablation as a config, ROSER on DDPG.

Every check takes what the learner produced and returns a :class:`CheckResult`. The expected bands
are read when the check runs: the paper's synergy table (``data/paper/synergy_analysis.csv``) and
the committed study ``data/runs/pendulum_components``. Nothing here contains an answer.

An assignment is run as ``a = ASSIGNMENTS[label]; a.check(**a.run(mode, out_dir))``.
"""
from __future__ import annotations

import pandas as pd

from . import Assignment, CheckResult, result
from ._ablation import ArmsRun, Budget, compare_arms, final_returns, study_band, study_steps
from ._common import config_changes

U2P_FIELD = "replay.alpha_schedule"
BYPASS_FIELD = "rep.bypass"
VERDICTS = ("better", "worse", "indistinguishable")


def _synergy_cell(framework: str, variant: str) -> pd.Series:
    from ..paper import synergy_analysis

    t = synergy_analysis().set_index(["framework", "variant"])
    return t.loc[(framework, variant)]


def _cell_text(framework: str, variant: str) -> str:
    c = _synergy_cell(framework, variant)
    return f"{c.iqm:.3f} [{c.ci_low:.3f}, {c.ci_high:.3f}]"


# ----------------------------------------------------------------------------- U2P ablation
def check_u2p_ablation(results: pd.DataFrame, configs: dict | None = None,
                       conclusion: str | None = None) -> CheckResult:
    """``results``: the long-format log of ``roser`` and ``roser(p)`` runs (the same seeds, >= 2,
    equal budgets); ``configs``: ``{"roser": Config, "roser(p)": Config}`` (optional; checked to be
    a one-field diff); ``conclusion``: the learner's reading of the data, one of ``better``,
    ``worse``, ``indistinguishable`` (U2P relative to the constant exponent).

    Passes when the study is a fair two-arm comparison and the conclusion matches the 95% bootstrap
    interval over seeds of the difference in final return (IQM). The message places the result
    beside the paper's ROSER cells and, at the study's budget, beside the committed study.
    """
    name = "ex-roser-ablation"
    if conclusion is not None and conclusion not in VERDICTS:
        return result(name, False, f"conclusion={conclusion!r}; choose one of {', '.join(VERDICTS)}")
    problem, f = compare_arms(results, "roser", "roser(p)", {U2P_FIELD: ("constant", "u2p")}, configs)
    if problem:
        return result(name, False, problem)
    lo, hi = f["ci"]
    msg = (f"{f['n_seeds']} seeds x {f['steps']} agent steps: IQM final return roser {f['iqm']['roser']:.0f}, "
           f"roser(p) {f['iqm']['roser(p)']:.0f}; U2P minus constant {f['difference']:+.0f} "
           f"(95% CI over seeds [{lo:+.0f}, {hi:+.0f}], {f['reps']} resamples): {f['verdict']}.")
    if conclusion is not None and conclusion != f["verdict"]:
        return result(name, False, msg + f" Your conclusion {conclusion!r} does not match the interval.")
    msg += (f" The paper's synergy table, inside ROSER: ER(P) {_cell_text('ROSER', 'ER(P)')}, ER(U2P) "
            f"{_cell_text('ROSER', 'ER(U2P)')}, and the same full ROSER printed as {_cell_text('ROSER', 'R★')} "
            "in its R★ column (normalised IQM, 6 tasks x 5 seeds).")
    msg += study_band(configs, "roser", "roser", final_returns(results).loc["roser"])
    return result(name, True, msg)


# ----------------------------------------------------------------------------- bypass ablation
def check_no_bypass(config, scale: str = "demo") -> CheckResult:
    """``config``: the learner's config of ROSER without the R★ bypass; ``scale``: the scale it was
    built at (``preset("roser", scale)`` is the reference).

    Passes when its agent (every field outside ``run.``) differs from ROSER's in ``rep.bypass``
    alone. The message quotes the paper's ROSER cells for R and R★.
    """
    from ..config import Config, preset

    name = "ex-roser-bypass"
    if not isinstance(config, Config):
        return result(name, False, f"expected a roser_lib Config, got {type(config).__name__}")
    changes = {k: v for k, v in config_changes(preset("roser", scale), config).items()
               if not k.startswith("run.")}
    if changes != {BYPASS_FIELD: (True, False)}:
        return result(name, False, f"ROSER without the bypass is the one-field change {BYPASS_FIELD}=False; "
                                   f"your config differs from roser at scale {scale!r} in {changes or 'nothing'}")
    return result(name, True, f"one-field diff {BYPASS_FIELD}: True -> False. No preset equals it: "
                              "naive-stack also drops U2P. The paper's ROSER with R instead of R★: "
                              f"{_cell_text('ROSER', 'R')} vs {_cell_text('ROSER', 'R★')} with R★.")


# ----------------------------------------------------------------------------- DDPG
def check_ddpg_metrics(sac_log: pd.DataFrame, ddpg_log: pd.DataFrame, missing: set | None = None) -> CheckResult:
    """``sac_log``, ``ddpg_log``: the long-format logs of a SAC-based and a DDPG-based run;
    ``missing``: the learner's set of metrics that SAC logs and DDPG does not (optional).

    Passes when the DDPG run logs no temperature and no entropy, the SAC run logs both, and (if
    given) ``missing`` equals the set difference of the two logs' metrics.
    """
    name = "ex-roser-ddpg"
    for arg, log in (("sac_log", sac_log), ("ddpg_log", ddpg_log)):
        if not isinstance(log, pd.DataFrame) or "metric" not in log.columns:
            return result(name, False, f"{arg} must be a run's long-format log (Run.log)")
    sac, ddpg = set(sac_log.metric), set(ddpg_log.metric)
    entropy_terms = {"temperature", "entropy"}
    if not entropy_terms <= sac:
        return result(name, False, f"sac_log should come from a SAC run (it logs {sorted(sac)})")
    if entropy_terms & ddpg:
        return result(name, False, f"ddpg_log logs {sorted(entropy_terms & ddpg)}: is it really a DDPG run?")
    if missing is not None and set(missing) != sac - ddpg:
        return result(name, False, f"metrics SAC logs and DDPG does not: {sorted(sac - ddpg)}; you said "
                                   f"{sorted(missing)}")
    return result(name, True, f"DDPG logs no {sorted(sac - ddpg)}: a deterministic actor has no policy entropy "
                              "and no temperature; exploration comes from Gaussian action noise.")


def expected(label: str) -> str:
    """The expected result of an assignment of this chapter, with its intervals, read from ``data/``."""
    from ._common import band_text, study_finals

    if label != "ex-roser-ablation":
        raise KeyError(f"{label!r} is not an assignment of chapter 05; valid: {sorted(ASSIGNMENTS)}")
    p, u2p, rstar = (_synergy_cell("ROSER", v) for v in ("ER(P)", "ER(U2P)", "R★"))
    overlap = "overlap" if p.ci_high >= u2p.ci_low and u2p.ci_high >= p.ci_low else "do not overlap"
    return (f"Paper, synergy table (normalised IQM, 6 tasks x 5 seeds): ROSER(P) {_cell_text('ROSER', 'ER(P)')} "
            f"vs ROSER {_cell_text('ROSER', 'ER(U2P)')} (ER(U2P) cell; the intervals {overlap}) or "
            f"{_cell_text('ROSER', 'R★')} (R★ cell). "
            f"Committed study, roser at {study_steps():,} agent steps: final return "
            f"{band_text(study_finals('pendulum_components', 'roser'))}.")


ASSIGNMENTS = {
    "ex-roser-ablation": Assignment(
        label="ex-roser-ablation", chapter="05_roser",
        teaches="an ablation is a one-field diff, and an effect is only a finding when its interval over "
                "seeds excludes zero",
        change=f"{U2P_FIELD}='constant' instead of 'u2p' (roser -> roser(p), one config field)",
        predict="whether U2P's effect on the final return is distinguishable from seed noise on Pendulum "
                "at this budget, and its sign",
        run=ArmsRun({"roser": "roser", "roser(p)": "roser(p)"}, {
            "smoke": Budget("smoke", 200, (0, 1), 100),
            "book": Budget("demo", 4_000, (0, 1), 1_000),
            "full": Budget("demo", 10_000, (0, 1, 2, 3, 4), 2_500),   # the committed study's budget
        }),
        check=check_u2p_ablation,
        wrong_answers=("reading two overlapping per-arm intervals as 'no difference' instead of the paired "
                       "difference's interval",
                       "ablating with naive-stack, which also removes the bypass (a two-field diff)",
                       "taking the paper's ER(U2P) cell as the only value for full ROSER (its R★ column "
                       "prints another)",
                       "comparing runs of different lengths (U2P's schedule follows the run's own budget)"),
        rubric=("prediction (sign and distinguishability) written before running",
                "one-field diff shown with `diff`",
                "difference with its 95% CI over seeds, and the seed count, reported",
                "conclusion matches the interval; the paper's two ROSER values are both named",
                "check passes")),
}
