"""The exercise checks of chapters 1-4: a correct answer passes, a typical wrong answer fails and says why."""
from __future__ import annotations

import dataclasses
import math

import pytest
import torch
import torch.nn.functional as F

from roser_lib import preset, train
from roser_lib.encoder import reward_bins, symexp, symlog, two_hot
from roser_lib.exercises import ch01, ch02, ch03, ch04
from roser_lib.networks import tanh_log_det_jacobian
from roser_lib.replay import u2p_alpha

ENV = "gym:Pendulum-v1"


def smoke(name, steps=200, **overrides):
    return train(preset(name, "smoke", env=ENV, seed=0, total_agent_steps=steps, **overrides), progress=False)


def fails_with(check_result, *words):
    assert not check_result.passed, check_result
    with pytest.raises(AssertionError):
        check_result.require()
    for w in words:
        assert w.lower() in check_result.message.lower(), check_result.message


# ----------------------------------------------------------------------------- chapter 1
def test_td_target_check():
    good = lambda r, v, term, trunc, g: r + g * (1 - term) * v
    assert ch01.check_td_target(good).require()
    fails_with(ch01.check_td_target(lambda r, v, term, trunc, g: r + g * (1 - torch.maximum(term, trunc)) * v),
               "truncat")
    fails_with(ch01.check_td_target(lambda r, v, term, trunc, g: r + g * v), "terminated")


def test_tanh_correction_check():
    assert ch01.check_tanh_correction(tanh_log_det_jacobian).require()
    fails_with(ch01.check_tanh_correction(lambda u: torch.log(1 - torch.tanh(u) ** 2).sum(-1)), "finite")
    fails_with(ch01.check_tanh_correction(lambda u: (2 * (math.log(2) - u - F.softplus(-2 * u)))), "shape")


def test_entropy_sign_check():
    runs = ch01.run_entropy_sign("smoke", _scratch())
    assert ch01.check_entropy_sign(**runs).require()
    fails_with(ch01.check_entropy_sign(wrong=runs["right"], right=runs["wrong"]), "positive")
    other = smoke("sac", steps=400, **{"agent.temperature_lr": 0.01, "agent.tau": 0.01,
                                       "agent.target_entropy_per_action_dim": 0.5})
    fails_with(ch01.check_entropy_sign(wrong=other, right=runs["right"]), "agent.tau")


# ----------------------------------------------------------------------------- chapter 2
def test_chan_update_check():
    def chan(mean, var, count, batch):
        n_b = batch.shape[0]
        b_mean, b_var = batch.mean(0), batch.var(0, unbiased=False)
        delta, total = b_mean - mean, count + n_b
        var = (var * count + b_var * n_b + delta ** 2 * count * n_b / total) / total
        return mean + delta * n_b / total, var, total

    def no_delta_term(mean, var, count, batch):
        n_b = batch.shape[0]
        total = count + n_b
        return (mean + (batch.mean(0) - mean) * n_b / total,
                (var * count + batch.var(0, unbiased=False) * n_b) / total, total)

    def ema(mean, var, count, batch):
        m = 0.99 * mean + 0.01 * batch.mean(0)
        return m, 0.99 * var + 0.01 * batch.var(0, unbiased=False), count + batch.shape[0]

    assert ch02.check_chan_update(chan).require()
    fails_with(ch02.check_chan_update(no_delta_term), "delta")
    fails_with(ch02.check_chan_update(ema), "moving average")


def test_rsnorm_checks():
    from roser_lib.trainer import evaluate
    from roser_lib import make_env

    on = smoke("sac+os")
    off = smoke("sac+os", **{"net.rsnorm": False})
    assert ch02.check_rsnorm_off(off, on).require()
    fails_with(ch02.check_rsnorm_off(smoke("sac"), on), "net.backbone")

    before = {k: v.clone() for k, v in on.agent.norm.state_dict().items()}
    evaluate(on.agent, make_env(ENV, seed=123), episodes=1, seed_base=123)
    after = on.agent.norm.state_dict()
    assert ch02.check_rsnorm_sources(on, before, after).require()
    on.agent.observe(torch.zeros(on.agent.obs_dim).numpy())    # one extra, non-acting observation
    fails_with(ch02.check_rsnorm_sources(on, before, on.agent.norm.state_dict()), "counted")


# ----------------------------------------------------------------------------- chapter 3
def test_two_hot_check():
    assert ch03.check_two_hot(two_hot).require()

    def symlog_split(r, bins):   # splits the mass linearly in symlog space: decodes to the wrong reward
        r = r.clamp(bins[0], bins[-1])
        sb, sr = symlog(bins), symlog(r)
        upper = torch.searchsorted(sb, sr).clamp(1, len(bins) - 1)
        w = (sr - sb[upper - 1]) / (sb[upper] - sb[upper - 1])
        out = torch.zeros(len(r), len(bins))
        out.scatter_(1, (upper - 1)[:, None], (1 - w)[:, None])
        out.scatter_add_(1, upper[:, None], w[:, None])
        return out

    fails_with(ch03.check_two_hot(symlog_split), "symlog")
    fails_with(ch03.check_two_hot(lambda r, bins: F.one_hot(torch.searchsorted(bins, r.clamp(bins[0], bins[-1])),
                                                            len(bins)).float()), "decod")
    assert torch.allclose(symexp(symlog(reward_bins())), reward_bins(), rtol=1e-5)


def test_dims_prediction_check():
    right = {"rep.za_dim": {"encoder"}, "rep.zsa_dim": {"critic", "encoder"}}
    assert ch03.check_dims_prediction(right).require()
    fails_with(ch03.check_dims_prediction({"rep.za_dim": {"encoder", "critic"}, "rep.zsa_dim": {"critic"}}),
               "rep.za_dim")


def test_zs_in_critic_check():
    base, plus = smoke("sac+os+rstar", steps=150), smoke("sac+os+rstar", steps=150, bypass_zs_in_critic=True)
    cfg = base.config
    one_critic = cfg.rep.zs_dim * cfg.net.critic_hidden
    assert ch03.check_zs_in_critic(base, plus, 2 * one_critic).require()
    fails_with(ch03.check_zs_in_critic(base, plus, one_critic), "both critics")
    fails_with(ch03.check_zs_in_critic(base, base, 0), "rep.bypass_zs_in_critic")


# ----------------------------------------------------------------------------- chapter 4
def test_u2p_schedule_check():
    assert ch04.check_u2p_schedule(lambda t, total, warmup: u2p_alpha(t - warmup, total - warmup)).require()
    fails_with(ch04.check_u2p_schedule(lambda t, total, warmup: u2p_alpha(t, total)), "learning phase")


def test_u2p_run_check():
    run = smoke("sac+er(u2p)", steps=300)
    assert ch04.check_u2p_run(run).require()
    fails_with(ch04.check_u2p_run(smoke("sac+er")), "u2p")


def test_is_weights_check():
    assert ch04.check_is_weights(lambda p, n, beta: (n * p) ** -beta / ((n * p) ** -beta).max()).require()
    fails_with(ch04.check_is_weights(lambda p, n, beta: (n * p) ** -beta), "maximum")
    fails_with(ch04.check_is_weights(lambda p, n, beta: (n * p) ** beta / ((n * p) ** beta).max()), "proportional")


def test_u2p_rejected_check():
    try:
        preset("sac", "smoke", alpha_schedule="u2p")
    except ValueError as err:
        assert ch04.check_u2p_rejected(err).require()
    else:
        raise AssertionError("the config should refuse U2P without priorities")
    fails_with(ch04.check_u2p_rejected(None), "nothing")
    fails_with(ch04.check_u2p_rejected(KeyError("u2p")), "ValueError")


def test_replay_rules_check():
    # the check reads logs only, so plain SAC with 50 updates per rule exercises it (the assignment
    # itself runs sac+os+rstar; bench/exercises.py and the solution test run that)
    runs = {rule: smoke("sac", steps=150, rule=rule) for rule in ch04.RULES}
    assert ch04.check_replay_rules(runs).require()
    per = runs["per"]        # an agent that used Huber for PER: the same run with its huber log set to 1
    runs["per"] = dataclasses.replace(per, log=per.log.assign(
        value=per.log.value.where(per.log.metric != "huber", 1.0)))
    fails_with(ch04.check_replay_rules(runs), "per", "MSE")
    runs["per"] = smoke("sac", steps=150, rule="per", critic_loss="huber")
    fails_with(ch04.check_replay_rules(runs), "replay.critic_loss")


def test_assignments_declared():
    for module in (ch01, ch02, ch03, ch04):
        assert module.ASSIGNMENTS
        for label, a in module.ASSIGNMENTS.items():
            assert a.label == label and a.change and a.predict and a.rubric and a.wrong_answers


def test_summary_refuses_data_folder(tmp_path):
    from roser_lib.exercises._common import write_summary
    from roser_lib.provenance import REPO_ROOT

    with pytest.raises(ValueError, match="never into data"):
        write_summary(REPO_ROOT / "data" / "runs" / "x", {})
    assert write_summary(tmp_path / "a", {"x": 1}).exists()


def _scratch():
    from roser_lib.provenance import REPO_ROOT
    import tempfile
    from pathlib import Path

    (REPO_ROOT / "runs").mkdir(exist_ok=True)
    return Path(tempfile.mkdtemp(prefix="test_ex_", dir=REPO_ROOT / "runs"))
