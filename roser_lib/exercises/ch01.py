"""Checks for chapter 1 (Soft Actor-Critic): the temperature's sign, the TD target, the tanh term.

Every check takes what the learner produced and returns a :class:`CheckResult`. Bands come from the
committed study ``data/runs/pendulum_components`` where the learner's config matches one of its
cells; elsewhere the checks test a mechanism that holds exactly (signs, formulas, finiteness).

An assignment is run as ``a = ASSIGNMENTS[label]; a.check(**a.run(mode, out_dir))``.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import torch

from . import Assignment, CheckResult, result
from ._common import band_text, check_mode, config_changes, last_value, matches_study, study_finals, write_summary

STUDY = "pendulum_components"
ENV = "gym:Pendulum-v1"
ENTROPY_FIELD = "agent.target_entropy_per_action_dim"


# ----------------------------------------------------------------------------- entropy sign
def check_entropy_sign(wrong, right) -> CheckResult:
    """``wrong``, ``right``: two :class:`~roser_lib.trainer.Run` of SAC that differ only in the sign of
    ``agent.target_entropy_per_action_dim`` (``wrong`` has the positive target).

    Passes when the configs differ in that one field, the wrong-sign run ends with the higher
    temperature and the more random policy (higher logged entropy). The message also says whether
    the wrong run's entropy reached its target (the temperature stops rising there) and, when
    ``right`` matches the committed study's SAC cell, where its temperature lies in the study's band.
    """
    name = "ex-sac-entropy-sign"
    changes = config_changes(right.config, wrong.config)
    if set(changes) != {ENTROPY_FIELD}:
        return result(name, False, f"the two runs must differ only in {ENTROPY_FIELD}; they differ in "
                                   f"{sorted(changes) or 'nothing'}")
    h_right, h_wrong = changes[ENTROPY_FIELD]
    if not (h_wrong > 0 > h_right):
        return result(name, False, f"`wrong` needs the positive target and `right` the negative one; got "
                                   f"wrong={h_wrong!r}, right={h_right!r}")
    t_wrong, t_right = last_value(wrong, "temperature"), last_value(right, "temperature")
    e_wrong, e_right = last_value(wrong, "entropy"), last_value(right, "entropy")
    if not t_wrong > t_right:
        return result(name, False, f"the wrong-sign run should end with the higher temperature: "
                                   f"{t_wrong:.3g} (wrong) vs {t_right:.3g} (right)")
    if not e_wrong > e_right:
        return result(name, False, f"the wrong-sign run should end with the more random policy: entropy "
                                   f"{e_wrong:.3g} (wrong) vs {e_right:.3g} (right)")
    act_dim = wrong.agent.act_dim
    target, h_max = h_wrong * act_dim, act_dim * math.log(2.0)  # uniform on [-1, 1]^|A|: |A| log 2
    reached = "reached" if e_wrong >= 0.9 * target else "not yet reached"
    msg = (f"temperature {t_wrong:.3g} (target +{h_wrong:g}|A|) vs {t_right:.3g} (target {h_right:g}|A|); "
           f"entropy {e_wrong:.3g} vs {e_right:.3g}. The wrong target {target:.3g} is {reached} "
           f"(a uniform policy on the box has entropy {h_max:.3g}); once it is reached the temperature "
           "stops rising.")
    if matches_study(right.config, STUDY, "sac"):
        band = study_finals(STUDY, "sac", "temperature")
        msg += f" The committed study's SAC temperatures: {band_text(band)}."
    return result(name, True, msg)


ENTROPY_BUDGET = {"smoke": ("smoke", 400), "book": ("demo", 10_000), "full": ("demo", 10_000)}  # run mode -> (config scale, agent steps per arm)


def run_entropy_sign(mode: str, out_dir: Path) -> dict:
    """The assignment's two arms at the scale of ``mode`` (book/full: the study's 10k-step demo runs,
    seed 0; smoke: 400 steps with a faster temperature, ``agent.temperature_lr=0.01`` in both arms,
    so that 300 updates move it visibly)."""
    from ..config import preset
    from ..trainer import train

    scale, steps = ENTROPY_BUDGET[check_mode(mode)]
    extra = {"agent.temperature_lr": 0.01} if mode == "smoke" else {}
    runs = {arm: train(preset("sac", scale, env=ENV, seed=0, total_agent_steps=steps,
                              **{ENTROPY_FIELD: sign * 0.5}, **extra), progress=False)
            for arm, sign in (("wrong", +1), ("right", -1))}
    write_summary(out_dir, {arm: {"temperature": last_value(r, "temperature"),
                                  "entropy": last_value(r, "entropy"),
                                  "eval_return": last_value(r, "eval_return")} for arm, r in runs.items()})
    return runs


run_entropy_sign.work = lambda mode: 2 * ENTROPY_BUDGET[mode][1]   # agent steps over all arms (bench/exercises.py)
run_entropy_sign.work_unit = "agent steps"


# ----------------------------------------------------------------------------- the TD target
def check_td_target(fn: Callable) -> CheckResult:
    """``fn(reward, next_value, terminated, truncated, discount) -> y``: the critic target on a batch,
    where ``next_value`` is the soft value of s' (min of the target critics minus alpha log pi).

    Passes when ``y`` bootstraps on every row that did not terminate (truncated rows included) and
    equals the reward on terminated rows.
    """
    name = "ex-sac-truncation"
    g = torch.Generator().manual_seed(0)
    n, discount = 64, 0.99
    reward, next_value = torch.randn(n, generator=g), 10.0 * torch.randn(n, generator=g)
    terminated = torch.zeros(n)
    truncated = torch.zeros(n)
    terminated[:16] = 1.0      # real terminations (a fall)
    truncated[16:32] = 1.0     # time limits
    try:
        y = torch.as_tensor(fn(reward, next_value, terminated, truncated, discount), dtype=torch.float32)
    except Exception as err:  # a learner's function may fail in any way: report it, do not crash
        return result(name, False, f"fn raised {type(err).__name__}: {err}")
    if y.shape != reward.shape:
        return result(name, False, f"fn should return one target per row, shape {tuple(reward.shape)}; "
                                   f"got {tuple(y.shape)}")
    bootstrapped = reward + discount * next_value
    if not torch.allclose(y[:16], reward[:16], atol=1e-5):
        return result(name, False, "on terminated rows the target must be the reward alone (no future)")
    if torch.allclose(y[16:32], reward[16:32], atol=1e-5):
        return result(name, False, "truncated rows lost their bootstrap: a time limit is not a termination, "
                                   "so y = r + γ·V(s') there")
    if not torch.allclose(y[16:], bootstrapped[16:], atol=1e-4):
        return result(name, False, "rows that did not terminate must get y = r + γ·V(s')")
    return result(name, True, "bootstraps on truncated and ongoing rows, stops only on termination")


# ----------------------------------------------------------------------------- the tanh term
def check_tanh_correction(fn: Callable) -> CheckResult:
    """``fn(u) -> sum_i log(1 - tanh(u_i)^2)`` over the last axis (the log-det of the tanh squash).

    Passes when it matches torch's own ``TanhTransform`` log-det (computed in float64) and stays
    finite for pre-squash values as large as the actor can produce.
    """
    name = "ex-sac-tanh"
    g = torch.Generator().manual_seed(0)
    u = torch.cat([3.0 * torch.randn(256, 2, generator=g), torch.tensor([[9.5, -12.0], [20.0, -30.0]])])
    ref = torch.distributions.transforms.TanhTransform().log_abs_det_jacobian(
        u.double(), torch.tanh(u.double())).sum(-1)
    try:
        out = torch.as_tensor(fn(u.float())).double()
    except Exception as err:
        return result(name, False, f"fn raised {type(err).__name__}: {err}")
    if out.shape != ref.shape:
        return result(name, False, f"fn should sum over the action axis: expected shape {tuple(ref.shape)}, "
                                   f"got {tuple(out.shape)}")
    if not torch.isfinite(out).all():
        bad = u[~torch.isfinite(out)].abs().max().item()
        return result(name, False, f"not finite for |u| up to {bad:g}: 1 - tanh(u)^2 underflows to 0 in "
                                   "float32; use the softplus form")
    err = (out - ref).abs().max().item()
    if err > 1e-3:
        return result(name, False, f"differs from the exact log-det by up to {err:.3g}")
    return result(name, True, f"matches the exact log-det (max error {err:.1e}) and stays finite at |u| = 30")


ASSIGNMENTS = {
    "ex-sac-entropy-sign": Assignment(
        label="ex-sac-entropy-sign", chapter="01_sac",
        teaches="what the temperature loss does, and that the target entropy of a squashed Gaussian is negative",
        change="agent.target_entropy_per_action_dim = +0.5 instead of -0.5 (one config field)",
        predict="the temperature ends higher than in the correct run and the policy more random; it stops "
                "rising once the entropy reaches the (reachable) positive target, near a uniform policy",
        run=run_entropy_sign, check=check_entropy_sign,
        wrong_answers=("the temperature grows without end (it stops once the target entropy is reached)",
                       "the temperature falls (the sign of the loss gradient is read backwards)",
                       "comparing runs that also differ in seed or steps"),
        rubric=("prediction stated before running (direction of the temperature change)",
                "one-field config diff shown",
                "explains the equilibrium: dL/dalpha = H - H* is zero at the target",
                "check passes")),
}
