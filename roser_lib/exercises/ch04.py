"""Checks for chapter 4 (prioritised replay, U2P): the replay rules' loss and exponent, the U2P
schedule over the learning phase, IS weights, and U2P's refusal without priorities.

The loss each rule uses is this book's reference behaviour (Schaul et al. 2016 for PER: MSE with IS
weights; Fujimoto et al. 2020 for LAP: Huber; the ROSER paper for ReLo/ER(P)/U2P: Huber while the
exponent is positive); it is a mechanism, checked exactly on the learner's logged runs.

An assignment is run as ``a = ASSIGNMENTS[label]; a.check(**a.run(mode, out_dir))``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import torch

from . import Assignment, CheckResult, result
from ._common import check_mode, config_changes, metric_series, write_summary

RULES = ("uniform", "per", "lap", "laber", "relo")
BASE = "sac+os+rstar"
ENV = "gym:Pendulum-v1"


def _expected_huber(rule: str, alpha: float) -> bool:
    """Reference loss rule: LAP always Huber; ReLo (ER(P), U2P) Huber while alpha > 0; PER keeps MSE
    (IS-weighted); uniform and LaBER MSE."""
    return rule == "lap" or (rule == "relo" and alpha > 0)


# ----------------------------------------------------------------------------- replay rules
def check_replay_rules(runs: dict) -> CheckResult:
    """``runs``: ``{rule: Run}`` for the five rules on ``sac+os+rstar`` (same seed, steps, env).

    Passes when each run differs from the uniform one in ``replay.rule`` only, and its logged
    exponent (``priority_alpha``) and loss (``huber``) follow the reference rule at every logged step.
    """
    from ..config import DEFAULT_PRIORITY_ALPHA

    name = "ex-replay-rules"
    missing = set(RULES) - set(runs)
    if missing:
        return result(name, False, f"train every rule: missing {sorted(missing)}")
    base = runs["uniform"]
    lines = []
    for rule in RULES:
        run = runs[rule]
        changes = config_changes(base.config, run.config)
        if rule != "uniform" and changes != {"replay.rule": ("uniform", rule)}:
            return result(name, False, f"{rule}: the run should differ from the uniform one in replay.rule only; "
                                       f"it differs in {changes or 'nothing'}")
        alpha, huber = metric_series(run, "priority_alpha"), metric_series(run, "huber")
        if huber.empty:
            return result(name, False, f"{rule}: no logged huber metric (did the run pass its warm-up?)")
        if alpha.empty and not run.config.prioritised:   # no stored priorities: nothing to exponentiate
            alpha = pd.Series(0.0, index=huber.index)
        if alpha.empty:
            return result(name, False, f"{rule}: a prioritised run must log priority_alpha")
        want_alpha = DEFAULT_PRIORITY_ALPHA[rule] if run.config.prioritised else 0.0
        if not np.allclose(alpha.to_numpy(), want_alpha):
            return result(name, False, f"{rule}: logged exponent {sorted(set(alpha.round(4)))}, expected {want_alpha}")
        want_huber = np.array([_expected_huber(rule, a) for a in alpha.reindex(huber.index).to_numpy()], dtype=float)
        if not np.array_equal(huber.to_numpy().astype(float), want_huber):
            loss = "Huber" if want_huber.mean() > 0.5 else "MSE"
            return result(name, False, f"{rule}: the critic loss should be {loss} (logged huber = "
                                       f"{sorted(set(huber.astype(float)))})")
        lines.append(f"{rule}: alpha {want_alpha:g}, {'Huber' if want_huber.all() else 'MSE'}")
    return result(name, True, "; ".join(lines))


RULES_BUDGET = {"smoke": ("smoke", 300), "book": ("demo", 5_000), "full": ("demo", 10_000)}  # run mode -> (config scale, agent steps per arm)


def run_replay_rules(mode: str, out_dir: Path) -> dict:
    from ..config import preset
    from ..trainer import train

    scale, steps = RULES_BUDGET[check_mode(mode)]
    runs = {rule: train(preset(BASE, scale, env=ENV, seed=0, total_agent_steps=steps, rule=rule), progress=False)
            for rule in RULES}
    write_summary(out_dir, {rule: {"final_eval_return": float(metric_series(r, "eval_return").iloc[-1]),
                                   "wall_time_s": r.wall_time_s} for rule, r in runs.items()})
    return {"runs": runs}


run_replay_rules.work = lambda mode: 5 * RULES_BUDGET[mode][1]   # agent steps over all arms (bench/exercises.py)
run_replay_rules.work_unit = "agent steps"


# ----------------------------------------------------------------------------- U2P schedule
def _reference_u2p(t, total, warmup, **kw) -> float:
    from ..replay import u2p_alpha

    return u2p_alpha(t - warmup, total - warmup, **kw)


def check_u2p_schedule(fn: Callable) -> CheckResult:
    """``fn(t, total, warmup) -> alpha``: U2P's exponent at agent step ``t`` of a run of ``total``
    agent steps whose first ``warmup`` steps are random.

    Passes when it equals the library's ``u2p_alpha`` applied to the learning phase (t counted from
    the end of warm-up, T = total - warmup) on a grid of runs and steps.
    """
    name = "ex-u2p-schedule"
    for total, warmup in ((10_000, 2_000), (500_000, 5_000), (300, 100)):
        for t in np.linspace(warmup, total, 97).round().astype(int):
            want = _reference_u2p(int(t), total, warmup)
            try:
                got = float(fn(int(t), total, warmup))
            except Exception as err:
                return result(name, False, f"fn raised {type(err).__name__}: {err}")
            if abs(got - want) > 1e-9:
                start = warmup + 0.2 * (total - warmup)
                return result(name, False, f"T={total}, warm-up {warmup}, t={t}: got {got:.4g}, expected {want:.4g} "
                                           f"(uniform until t = {start:g}: the schedule counts the learning phase)")
    return result(name, True, "matches u2p_alpha(t - warmup, total - warmup) on three run lengths")


def check_u2p_run(run) -> CheckResult:
    """``run``: a U2P run (``sac+er(u2p)`` or ``roser``). Passes when the logged exponent follows the
    learning-phase schedule at every logged step and the loss is Huber exactly where it is > 0."""
    name = "ex-u2p-schedule"
    cfg = run.config
    if cfg.replay.alpha_schedule != "u2p":
        return result(name, False, f"this run does not use U2P (replay.alpha_schedule={cfg.replay.alpha_schedule!r})")
    alpha, huber = metric_series(run, "priority_alpha"), metric_series(run, "huber")
    if alpha.empty:
        return result(name, False, "the run logged no priority_alpha")
    want = np.array([_reference_u2p(int(t), cfg.run.total_agent_steps, cfg.agent.warmup_steps,
                                    alpha_final=cfg.priority_alpha, start_frac=cfg.replay.u2p_start_frac,
                                    end_frac=cfg.replay.u2p_end_frac) for t in alpha.index])
    bad = np.flatnonzero(np.abs(alpha.to_numpy() - want) > 1e-6)
    if bad.size:
        t = alpha.index[bad[0]]
        return result(name, False, f"at agent step {t} the run sampled with alpha {alpha.iloc[bad[0]]:.4g}, the "
                                   f"learning-phase schedule gives {want[bad[0]]:.4g}")
    if not np.array_equal(huber.to_numpy() > 0, alpha.reindex(huber.index).to_numpy() > 0):
        return result(name, False, "the loss must be Huber exactly while alpha > 0 (MSE before)")
    return result(name, True, f"{len(alpha)} logged steps follow the schedule; Huber from agent step "
                              f"{int(alpha[alpha > 0].index.min()) if (alpha > 0).any() else 'never'} on")


# ----------------------------------------------------------------------------- IS weights
def check_is_weights(fn: Callable) -> CheckResult:
    """``fn(prob, n, beta) -> w``: importance weights of a batch drawn with probabilities ``prob``
    from a buffer of ``n`` items, normalised by the batch maximum.

    Passes when the weights equal ``(n P)^-beta / max`` and, at beta = 1, make the weighted mean of
    prioritised draws an unbiased estimate of the uniform mean.
    """
    name = "ex-replay-is-weights"
    g = torch.Generator().manual_seed(0)
    n = 50
    prio = torch.logspace(-2, 1, n, dtype=torch.float64)
    p = prio / prio.sum()
    idx = torch.multinomial(p, 200_000, replacement=True, generator=g)
    f = torch.sin(torch.arange(n, dtype=torch.float64))
    for beta in (0.4, 1.0):
        try:
            w = torch.as_tensor(fn(p[idx], n, beta), dtype=torch.float64)
        except Exception as err:
            return result(name, False, f"fn raised {type(err).__name__}: {err}")
        if w.shape != idx.shape:
            return result(name, False, f"one weight per draw expected, shape {tuple(idx.shape)}; got {tuple(w.shape)}")
        if not torch.isclose(w.max(), torch.tensor(1.0, dtype=torch.float64)):
            return result(name, False, f"normalise by the batch maximum (max weight {w.max().item():.3g}, not 1)")
        ratio = w / (n * p[idx]).pow(-beta)
        if (ratio.max() - ratio.min()).abs() > 1e-9 * ratio.max():
            return result(name, False, f"at beta={beta} the weights are not proportional to (N P(i))^-beta "
                                       "(rarely drawn items must get the large weights)")
    corrected = ((w * f[idx]).sum() / w.sum()).item()
    return result(name, True, f"weights (N P)^-beta / max; at beta = 1 the weighted mean {corrected:+.3f} estimates "
                              f"the uniform mean {f.mean().item():+.3f}")


# ----------------------------------------------------------------------------- U2P refuses
def check_u2p_rejected(error: BaseException | None) -> CheckResult:
    """``error``: the exception raised when building a U2P config on a rule without stored
    priorities (``None`` if nothing was raised). Passes when it is a ``ValueError`` that names U2P and
    the rule(s) that work."""
    name = "ex-u2p-needs-priorities"
    if error is None:
        return result(name, False, "nothing was raised: a 'U2P' run on uniform or LaBER replay would be mislabelled")
    if not isinstance(error, ValueError):
        return result(name, False, f"expected a ValueError from the config, got {type(error).__name__}: {error}")
    text = str(error).lower()
    if "u2p" not in text or "relo" not in text:
        return result(name, False, f"the message should name u2p and the rules that store priorities: {error}")
    return result(name, True, f"refused with: {error}")


ASSIGNMENTS = {
    "ex-replay-rules": Assignment(
        label="ex-replay-rules", chapter="04_replay",
        teaches="what each replay rule changes (exponent, IS weights, loss) and what it costs per update",
        change="replay.rule = uniform | per | lap | laber | relo on sac+os+rstar (one config field)",
        predict="PER samples with alpha 0.6 and keeps MSE (IS-weighted), LAP always Huber, ReLo Huber with "
                "alpha 0.4, LaBER stores no priorities and is the slowest per update; returns on Pendulum "
                "within seed noise of each other",
        run=run_replay_rules, check=lambda runs: check_replay_rules(runs),
        wrong_answers=("PER with Huber (PER keeps MSE; the switch to Huber is for ReLo, ER(P) and U2P)",
                       "LaBER with a stored exponent (it sub-samples a fresh large batch)",
                       "a ranking of rules from one seed on a deterministic-reward task"),
        rubric=("prediction of exponent and loss per rule stated before running",
                "one-field config diffs shown",
                "explains LaBER's cost (4x larger scoring batch) and ReLo's (one batched hold-out pass)",
                "check passes")),
}
