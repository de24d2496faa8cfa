"""Checks for chapter 2 (SimBa / OS): RSNorm off, what RSNorm may see, Chan's update.

An assignment is run as ``a = ASSIGNMENTS[label]; a.check(**a.run(mode, out_dir))``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import torch

from . import Assignment, CheckResult, result
from ._common import band_text, check_mode, config_changes, last_value, matches_study, study_finals, write_summary

STUDY = "pendulum_components"
ENV = "gym:Pendulum-v1"
PRIOR_COUNT = 1e-4  # RSNorm's prior pseudo-count (networks.RSNorm)


def _counts(norm) -> np.ndarray:
    return np.atleast_1d(norm.count.detach().cpu().numpy().astype(np.float64))


# ----------------------------------------------------------------------------- RSNorm off
def check_rsnorm_off(run_off, run_on) -> CheckResult:
    """``run_off``: SAC+OS trained with ``net.rsnorm=False``; ``run_on``: the same config with RSNorm.

    Passes when the configs differ in ``net.rsnorm`` only, the ablated agent's normaliser is the
    identity and was never updated, and the normal one counted every acting observation. The
    message compares the final returns and, when ``run_on`` matches the committed study's SAC+OS
    cell, quotes the study's band of SAC+OS final returns (the study has no RSNorm-off arm, so the
    return is reported, not graded).
    """
    name = "ex-simba-rsnorm-off"
    changes = config_changes(run_on.config, run_off.config)
    if changes != {"net.rsnorm": (True, False)}:
        return result(name, False, f"the ablation is the one field net.rsnorm True -> False; the configs "
                                   f"differ in {changes or 'nothing'}")
    norm_off, norm_on = run_off.agent.norm, run_on.agent.norm
    x = torch.randn(4, norm_off.mean.shape[-1])
    if not torch.equal(norm_off(x), x):
        return result(name, False, "with net.rsnorm=False the normaliser must be the identity")
    if not np.allclose(_counts(norm_off), PRIOR_COUNT):
        return result(name, False, f"the disabled normaliser was updated (count {_counts(norm_off)})")
    steps = run_on.config.run.total_agent_steps
    if not np.allclose(_counts(norm_on), PRIOR_COUNT + steps):
        return result(name, False, f"the SAC+OS run's RSNorm should have counted {steps} observations, "
                                   f"counted {_counts(norm_on) - PRIOR_COUNT}")
    r_off, r_on = last_value(run_off, "eval_return"), last_value(run_on, "eval_return")
    msg = (f"one-field ablation; normaliser is the identity. Final evaluation return {r_off:.4g} without "
           f"RSNorm vs {r_on:.4g} with it.")
    if matches_study(run_on.config, STUDY, "sac+os"):
        msg += f" The committed study's SAC+OS final returns: {band_text(study_finals(STUDY, 'sac+os'))}."
    return result(name, True, msg)


RSNORM_BUDGET = {"smoke": ("smoke", 300), "book": ("demo", 10_000), "full": ("demo", 10_000)}  # run mode -> (config scale, agent steps per arm)


def run_rsnorm_off(mode: str, out_dir: Path) -> dict:
    from ..config import preset
    from ..trainer import train

    scale, steps = RSNORM_BUDGET[check_mode(mode)]
    runs = {arm: train(preset("sac+os", scale, env=ENV, seed=0, total_agent_steps=steps, **{"net.rsnorm": on}),
                       progress=False) for arm, on in (("run_off", False), ("run_on", True))}
    write_summary(out_dir, {arm: {"eval_return": last_value(r, "eval_return")} for arm, r in runs.items()})
    return runs


run_rsnorm_off.work = lambda mode: 2 * RSNORM_BUDGET[mode][1]   # agent steps over all arms (bench/exercises.py)
run_rsnorm_off.work_unit = "agent steps"


# ----------------------------------------------------------------------------- what RSNorm sees
def check_rsnorm_sources(run, state_before_eval: dict, state_after_eval: dict) -> CheckResult:
    """``run``: a finished SAC+OS run; ``state_before_eval`` / ``state_after_eval``: the RSNorm
    ``state_dict()`` before and after an evaluation with ``roser_lib.trainer.evaluate``.

    Passes when RSNorm counted exactly one observation per agent step (warm-up included, no replay
    rows) and evaluation left every statistic unchanged.
    """
    name = "ex-simba-rsnorm-sources"
    if not run.config.net.rsnorm:
        return result(name, False, "train with RSNorm on (sac+os) for this check")
    steps = run.config.run.total_agent_steps
    got = _counts(run.agent.norm) - PRIOR_COUNT
    if not np.allclose(got, steps):
        per_step = got / steps
        hint = (f" ({per_step.max():.3g} per step: replay rows counted?)" if per_step.max() > 1.5 else "")
        return result(name, False, f"RSNorm counted {got.tolist()} observations in {steps} agent steps{hint}")
    changed = [k for k in state_before_eval if not torch.equal(state_before_eval[k], state_after_eval[k])]
    if changed:
        return result(name, False, f"evaluation changed RSNorm's {changed}: evaluation must have no side effects")
    return result(name, True, f"{steps} agent steps, {steps} observations counted; evaluation changed nothing")


# ----------------------------------------------------------------------------- Chan's update
def check_chan_update(fn: Callable) -> CheckResult:
    """``fn(mean, var, count, batch) -> (mean, var, count)``: merge a batch ``(n, dim)`` into running
    statistics (float64 tensors ``(dim,)``, ``(dim,)`` and a scalar count).

    Passes when, fed a stream in batches of sizes 1 to 64 from the prior (mean 0, variance 1, count
    1e-4), it ends with the same statistics as the library's ``RSNorm.update`` (the exact mean and
    population variance of the stream plus the tiny prior).
    """
    name = "ex-simba-chan"
    g = torch.Generator().manual_seed(0)
    offset, spread = torch.tensor([50.0, -200.0, 1000.0], dtype=torch.float64), torch.tensor([1.0, 10.0, 100.0],
                                                                                              dtype=torch.float64)
    sizes = [1, 1, 3, 64, 1, 17, 32, 5, 1, 64] * 8
    stream = offset + spread * torch.randn(sum(sizes), 3, generator=g, dtype=torch.float64)
    mean, var, count = torch.zeros(3, dtype=torch.float64), torch.ones(3, dtype=torch.float64), \
        torch.tensor(PRIOR_COUNT, dtype=torch.float64)
    from ..networks import RSNorm

    reference = RSNorm(3)
    start = 0
    try:
        for n in sizes:
            mean, var, count = fn(mean, var, count, stream[start:start + n])
            reference.update(stream[start:start + n])
            start += n
        mean, var, count = (torch.as_tensor(v, dtype=torch.float64).reshape(-1) for v in (mean, var, count))
    except Exception as err:
        return result(name, False, f"fn raised {type(err).__name__}: {err}")
    want_mean, want_var = reference.mean.reshape(-1), reference.var.reshape(-1)
    if not torch.allclose(count, reference.count.reshape(-1)):
        return result(name, False, f"count should be the prior plus {len(stream)} observations, got {count.tolist()}")
    rel_mean = ((mean - want_mean).abs() / spread).max().item()
    rel_var = ((var - want_var).abs() / want_var).max().item()
    if rel_mean > 1e-8:
        return result(name, False, f"the mean is off by up to {rel_mean:.2g} standard deviations of the stream "
                                   "(an exponential moving average forgets early observations)")
    if rel_var > 1e-8:
        return result(name, False, f"the variance is off by a relative {rel_var:.2g}: remember the "
                                   "delta^2 * n * n_B / N term that accounts for the two means differing")
    return result(name, True, f"exact running statistics over {len(stream)} observations in {len(sizes)} batches "
                              f"(max relative error: mean {rel_mean:.1e}, variance {rel_var:.1e})")


ASSIGNMENTS = {
    "ex-simba-rsnorm-off": Assignment(
        label="ex-simba-rsnorm-off", chapter="02_simba",
        teaches="RSNorm and the SimBa backbone are separate parts of OS with separate jobs",
        change="net.rsnorm = False on sac+os (one config field)",
        predict="on Pendulum (centred, order-one observations) little change, within the spread of seeds; "
                "on observations with large offsets the trunk would first have to learn to remove them",
        run=run_rsnorm_off, check=check_rsnorm_off,
        wrong_answers=("a large gain from RSNorm on Pendulum (its observations are already normalised)",
                       "turning off the backbone too (net.backbone), which is a second field",
                       "reading one seed's difference as an effect"),
        rubric=("prediction stated before running, with a reason from the observation scales",
                "one-field config diff shown",
                "compares the result with the spread of seeds, not with one number",
                "check passes")),
}
