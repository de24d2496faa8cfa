"""Checks for chapter 3 (representation R and the R-star bypass): z_s in the critic, the paper's
z_a/z_sa dimensions, the two-hot reward code.

An assignment is run as ``a = ASSIGNMENTS[label]; a.check(**a.run(mode, out_dir))``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch

from . import Assignment, CheckResult, result
from ._common import check_mode, config_changes, last_value, write_summary

ENV = "gym:Pendulum-v1"
NETWORKS = ("actor", "critic", "encoder")


# ----------------------------------------------------------------------------- z_s in the critic
def check_zs_in_critic(base, plus, predicted_extra_critic_params: int) -> CheckResult:
    """``base``: a SAC+OS+R* run; ``plus``: the same with ``rep.bypass_zs_in_critic=True``;
    ``predicted_extra_critic_params``: your prediction of how many parameters the twin critics gain.

    Passes when the configs differ in that one field, the prediction equals the difference of the
    built networks' parameter counts, and the actor and encoder are unchanged.
    """
    name = "ex-rep-zs-in-critic"
    changes = config_changes(base.config, plus.config)
    if changes != {"rep.bypass_zs_in_critic": (False, True)}:
        return result(name, False, f"the ablation is the one field rep.bypass_zs_in_critic False -> True; "
                                   f"the configs differ in {changes or 'nothing'}")
    a, b = base.agent.parameter_counts(), plus.agent.parameter_counts()
    for net in ("actor", "encoder"):
        if a.get(net) != b.get(net):
            return result(name, False, f"the {net} changed ({a.get(net)} -> {b.get(net)}): only the critic reads z_s here")
    extra = b["critic"] - a["critic"]
    if int(predicted_extra_critic_params) != extra:
        return result(name, False, f"predicted {predicted_extra_critic_params} extra critic parameters, the built "
                                   f"networks have {extra} more (count both critics; which layer grows?)")
    r_base, r_plus = last_value(base, "eval_return"), last_value(plus, "eval_return")
    return result(name, True, f"the twin critics gain {extra} parameters, as predicted; final evaluation return "
                              f"{r_plus:.4g} with z_s in the critic vs {r_base:.4g} without (single runs)")


ZS_BUDGET = {"smoke": ("smoke", 300), "book": ("demo", 5_000), "full": ("demo", 10_000)}  # run mode -> (config scale, agent steps per arm)


def run_zs_in_critic(mode: str, out_dir: Path) -> dict:
    from ..config import preset
    from ..params import expected_counts
    from ..trainer import train

    scale, steps = ZS_BUDGET[check_mode(mode)]
    runs = {arm: train(preset("sac+os+rstar", scale, env=ENV, seed=0, total_agent_steps=steps,
                              **{"rep.bypass_zs_in_critic": on}), progress=False)
            for arm, on in (("base", False), ("plus", True))}
    obs_dim, act_dim = runs["base"].agent.obs_dim, runs["base"].agent.act_dim
    predicted = (expected_counts(runs["plus"].config, obs_dim, act_dim)["critic"]
                 - expected_counts(runs["base"].config, obs_dim, act_dim)["critic"])
    write_summary(out_dir, {arm: {"eval_return": last_value(r, "eval_return"),
                                  "parameter_counts": r.agent.parameter_counts()} for arm, r in runs.items()})
    return {**runs, "predicted_extra_critic_params": predicted}


run_zs_in_critic.work = lambda mode: 2 * ZS_BUDGET[mode][1]   # agent steps over all arms (bench/exercises.py)
run_zs_in_critic.work_unit = "agent steps"


# ----------------------------------------------------------------------------- the paper's dims
def check_dims_prediction(prediction: dict, obs_dim: int | None = None, act_dim: int | None = None) -> CheckResult:
    """``prediction``: for each of ``"rep.za_dim"`` and ``"rep.zsa_dim"``, the set of networks
    (``"actor"``, ``"critic"``, ``"encoder"``) whose parameter count changes when that one field is
    set to the paper table's value on ``sac+os+rstar`` at paper scale (default dims: the paper's task
    with the largest observation, from ``data/paper/environments.csv``).

    Passes when each set equals the networks whose counts the layer formulas
    (``roser_lib.params.expected_counts``) say change.
    """
    from ..config import preset
    from ..paper import environments, hyperparameters
    from ..params import expected_counts

    name = "ex-rep-dims"
    if obs_dim is None or act_dim is None:
        envs = environments().set_index("task_id")
        big = envs["obs_dim"].idxmax()
        obs_dim, act_dim = int(envs.loc[big, "obs_dim"]), int(envs.loc[big, "act_dim"])
    table = hyperparameters("r").set_index("hyperparameter")["value"]
    new = {"rep.za_dim": int(table["z_a dim"]), "rep.zsa_dim": int(table["z_sa dim"])}
    base = preset("sac+os+rstar", "paper")
    ref = expected_counts(base, obs_dim, act_dim)
    missing = set(new) - set(prediction)
    if missing:
        return result(name, False, f"give a set of networks for {sorted(missing)}")
    for field, value in new.items():
        counts = expected_counts(preset("sac+os+rstar", "paper", **{field: value}), obs_dim, act_dim)
        changed = {net for net in NETWORKS if counts[net] != ref[net]}
        given = set(prediction[field])
        if given - set(NETWORKS):
            return result(name, False, f"unknown network names {sorted(given - set(NETWORKS))}; use {NETWORKS}")
        if given != changed:
            return result(name, False, f"{field} = {value}: you said {sorted(given)} change; the layer formulas "
                                       f"say {sorted(changed)} (follow where z_a and z_sa are read)")
    return result(name, True, "both predictions match the layer formulas at paper scale")


# ----------------------------------------------------------------------------- two-hot
def check_two_hot(fn: Callable) -> CheckResult:
    """``fn(r, bins) -> codes``: rewards ``(B,)`` to two-hot codes ``(B, len(bins))``.

    Passes when every code is a distribution on at most two neighbouring bins whose mean
    ``sum_k p_k b_k`` is the reward inside the bin range, and rewards outside it clamp to the end bins.
    """
    from ..encoder import reward_bins

    name = "ex-rep-two-hot"
    bins = reward_bins()
    inside = torch.cat([torch.linspace(-500.0, 500.0, 2001), torch.linspace(-1.0, 1.0, 401),
                        bins[[0, 1, len(bins) // 2, -2, -1]]])
    outside = torch.tensor([bins[-1].item() * 10, bins[0].item() * 10])
    try:
        codes = torch.as_tensor(fn(inside, bins), dtype=torch.float64)
        codes_out = torch.as_tensor(fn(outside, bins), dtype=torch.float64)
    except Exception as err:
        return result(name, False, f"fn raised {type(err).__name__}: {err}")
    if codes.shape != (len(inside), len(bins)):
        return result(name, False, f"expected codes of shape {(len(inside), len(bins))}, got {tuple(codes.shape)}")
    if (codes < -1e-6).any() or not torch.allclose(codes.sum(-1), torch.ones(len(inside), dtype=torch.float64),
                                                  atol=1e-5):
        return result(name, False, "each code must be a probability vector (non-negative, summing to 1)")
    nz = codes > 1e-7
    spread = torch.stack([torch.where(row)[0].max() - torch.where(row)[0].min() for row in nz])
    if (nz.sum(-1) > 2).any() or (spread > 1).any():
        return result(name, False, "mass must sit on at most two neighbouring bins")
    decoded = (codes * bins.double()).sum(-1)
    err = ((decoded - inside.double()).abs() / inside.double().abs().clamp_min(1.0)).max().item()
    if err > 1e-4:
        return result(name, False, f"decoding sum_k p_k b_k misses the reward by up to a relative {err:.2g}: "
                                   "split the mass linearly in reward space, not in symlog space")
    ends = (codes_out * bins.double()).sum(-1)
    if not torch.allclose(ends, torch.stack([bins[-1], bins[0]]).double(), rtol=1e-5):
        return result(name, False, f"rewards outside the range should clamp to the end bins, decoded {ends.tolist()}")
    return result(name, True, f"{len(inside)} rewards encoded on neighbouring bins and decoded exactly "
                              f"(max relative error {err:.1e}); out-of-range rewards clamp")


ASSIGNMENTS = {
    "ex-rep-zs-in-critic": Assignment(
        label="ex-rep-zs-in-critic", chapter="03_representation",
        teaches="what each input of the R-star critic adds, and counting parameters from the layer shapes",
        change="rep.bypass_zs_in_critic = True on sac+os+rstar (one config field)",
        predict="the twin critics gain 2 x zs_dim x critic_hidden weights (first layer only), actor and "
                "encoder unchanged; the return changes within seed noise, since z_s is already inside z_sa",
        run=run_zs_in_critic, check=check_zs_in_critic,
        wrong_answers=("counting one critic instead of two",
                       "adding zs_dim x critic_hidden to the encoder too (the encoder does not change)",
                       "a large return change from one seed"),
        rubric=("parameter prediction written before building the networks",
                "one-field config diff shown",
                "explains why z_s adds little next to z_sa and the raw state",
                "check passes")),
}
