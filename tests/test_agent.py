"""Agent updates: critic target, ReLo priorities before the step, MSE/Huber switch, PER, LaBER."""
import copy

import pytest
import torch
import torch.nn.functional as F

from roser_lib.agent import Agent
from roser_lib.config import preset
from roser_lib.replay import ReplayBuffer, u2p_alpha

OBS, ACT = 5, 2


def _setup(name, n=300, **kw):
    torch.manual_seed(0)
    cfg = preset(name, "smoke", env="gym:Pendulum-v1", **kw)
    agent = Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"))
    buf = ReplayBuffer(OBS, ACT, 1000, prioritised=cfg.prioritised)
    for i in range(n):
        buf.add(torch.randn(OBS), torch.rand(ACT) * 2 - 1, float(torch.randn(())), torch.randn(OBS),
                terminated=(i % 50 == 49), truncated=False)
    return agent, buf


def _spy(agent, buf):
    seen = {}
    target, sample, update = agent._td, buf.sample, buf.update_priorities

    def spy_target(*a, **k):
        out = target(*a, **k)
        seen["y"] = out[0]
        return out

    def spy_sample(*a, **k):
        seen["batch"] = sample(*a, **k)
        return seen["batch"]

    def spy_update(idx, p):
        seen["idx"], seen["p"] = idx.clone(), p.clone()
        update(idx, p)

    agent._td, buf.sample, buf.update_priorities = spy_target, spy_sample, spy_update
    return seen


def test_critic_target_stops_bootstrapping_only_on_termination():
    agent, _ = _setup("sac")
    next_obs, reward = torch.randn(6, OBS), torch.randn(6)
    obs, action = torch.randn(6, OBS), torch.rand(6, ACT)
    y_term = agent._td(obs, next_obs, action, reward, torch.ones(6))[0]
    assert torch.allclose(y_term, reward)
    y_cont = agent._td(obs, next_obs, action, reward, torch.zeros(6))[0]
    assert not torch.allclose(y_cont, reward)


def test_relo_priority_equals_online_minus_holdout_loss_before_the_step():
    agent, buf = _setup("sac+er")
    critic0, target0 = copy.deepcopy(agent.critic), copy.deepcopy(agent.critic_target)
    with torch.no_grad():  # make the target critic differ from the online one
        for p in target0.parameters():
            p.add_(0.05 * torch.randn_like(p))
        agent.critic_target.load_state_dict(target0.state_dict())
    seen = _spy(agent, buf)
    agent.update(buf, t=10, total=100)
    b, y = seen["batch"], seen["y"]
    x = torch.cat([b.obs, b.action], -1)  # sac+er: no RSNorm, no encoder
    with torch.no_grad():
        loss_on = F.huber_loss(critic0(x), y.expand(2, -1), reduction="none").mean(0)
        loss_ho = F.huber_loss(target0(x), y.expand(2, -1), reduction="none").mean(0)
    expected = (loss_on - loss_ho).clamp(min=0) + 0.01
    assert torch.equal(seen["idx"], b.idx)
    assert torch.allclose(seen["p"].float(), expected, atol=1e-6)
    assert (expected > 0.01).any() and (expected == 0.01).any()  # both branches of the max exercised


def test_relo_priorities_are_written_while_alpha_is_zero():
    agent, buf = _setup("roser")
    seen = _spy(agent, buf)
    metrics = agent.update(buf, t=0, total=100)  # U2P: alpha(0) = 0
    assert metrics["priority_alpha"].item() == 0.0 and metrics["huber"].item() == 0.0
    assert "p" in seen and seen["p"].shape == (agent.cfg.agent.batch_size,)


def test_u2p_switches_mse_to_huber_exactly_when_alpha_becomes_positive():
    agent, buf = _setup("sac+er(u2p)")
    total = 1000
    start = int(0.2 * total)
    for t, huber in [(0, False), (start, False), (start + 1, True), (total, True)]:
        assert (u2p_alpha(t, total) > 0) == huber
        assert agent.update(buf, t=t, total=total)["huber"].item() == float(huber)


def test_lap_uses_huber_and_per_uses_is_weights():
    lap, _ = _setup("sac+os+rstar+lap")
    assert lap.uses_huber(lap.priority_alpha(0, 10)) and not lap.cfg.use_is_weights
    per, buf = _setup("sac+os+rstar+per")
    assert per.cfg.use_is_weights and not per.uses_huber(0.0)
    called = {}
    orig = buf.is_weights

    def spy(prob, beta):
        called["beta"] = beta
        return orig(prob, beta)

    buf.is_weights = spy
    per.update(buf, t=0, total=100)
    assert called["beta"] == pytest.approx(0.4)


def test_laber_trains_on_a_subsample_of_a_large_uniform_batch():
    agent, buf = _setup("sac+os+rstar+laber")
    drawn = {}
    orig = buf.sample_uniform_indices

    def spy(n):
        drawn["n"] = n
        return orig(n)

    buf.sample_uniform_indices = spy
    metrics = agent.update(buf, t=0, total=100)
    assert drawn["n"] == 4 * agent.cfg.agent.batch_size
    assert torch.isfinite(metrics["critic_loss"])


def test_temperature_moves_towards_the_target_entropy():
    agent, buf = _setup("sac")
    agent.target_entropy = 1e6  # demand far more entropy than any policy has: alpha must grow
    a0 = agent.log_alpha.item()
    agent.update(buf, 0, 100)
    assert agent.log_alpha.item() > a0


def test_ddpg_is_deterministic_in_eval_and_noisy_in_training():
    agent, _ = _setup("ddpg")
    obs = torch.randn(OBS).numpy()
    assert (agent.act(obs, deterministic=True) == agent.act(obs, deterministic=True)).all()
    noisy = [agent.act(obs) for _ in range(3)]
    assert not (noisy[0] == noisy[1]).all() and all(abs(a).max() <= 1 for a in noisy)
