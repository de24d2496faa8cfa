"""Agent updates: critic target, ReLo priorities before the step, MSE/Huber switch, PER, LaBER."""
import copy

import pytest
import torch
import torch.nn.functional as F

from roser_lib.agent import Agent
from roser_lib.config import preset
from roser_lib.replay import u2p_alpha

OBS, ACT = 5, 2


def _setup(name, n=300, **kw):
    torch.manual_seed(0)
    cfg = preset(name, "smoke", env="gym:Pendulum-v1", **kw)
    agent = Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"))
    buf = agent.make_buffer(1000)
    for i in range(n):  # one member: every tensor carries a leading axis of 1
        buf.add(torch.randn(1, OBS), torch.rand(1, ACT) * 2 - 1, torch.randn(1) * 3, torch.randn(1, OBS),
                terminated=[i % 50 == 49], truncated=[False])
    return agent, buf


def _spy(agent, buf):
    seen = {}
    target, sample, update, weights = agent._td, buf.sample, buf.update_priorities, buf.is_weights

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

    def spy_weights(prob, beta):
        seen["beta"], seen["w"] = beta, weights(prob, beta)
        return seen["w"]

    agent._td, buf.sample, buf.update_priorities, buf.is_weights = spy_target, spy_sample, spy_update, spy_weights
    return seen


def test_critic_target_stops_bootstrapping_only_on_termination():
    agent, _ = _setup("sac")
    next_obs, reward = torch.randn(1, 6, OBS), torch.randn(1, 6)
    obs, action = torch.randn(1, 6, OBS), torch.rand(1, 6, ACT)
    y_term = agent._td(obs, next_obs, action, reward, torch.ones(1, 6))[0]
    assert torch.allclose(y_term, reward)
    y_cont = agent._td(obs, next_obs, action, reward, torch.zeros(1, 6))[0]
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
    b, y = seen["batch"], seen["y"][0]
    x = torch.cat([b.obs[0], b.action[0]], -1)  # sac+er: no RSNorm, no encoder
    with torch.no_grad():
        loss_on = F.huber_loss(critic0(x), y.expand(2, -1), reduction="none").mean(0)
        loss_ho = F.huber_loss(target0(x), y.expand(2, -1), reduction="none").mean(0)
    expected = (loss_on - loss_ho).clamp(min=0) + 0.01
    assert torch.equal(seen["idx"], b.idx)
    assert torch.allclose(seen["p"][0].float(), expected, atol=1e-6)
    assert (expected > 0.01).any() and (expected == 0.01).any()  # both branches of the max exercised


def test_relo_priorities_are_written_while_alpha_is_zero():
    agent, buf = _setup("roser")
    seen = _spy(agent, buf)
    metrics = agent.update(buf, t=0, total=100)  # U2P: alpha = 0 before and early in the learning phase
    assert metrics["priority_alpha"].item() == 0.0 and metrics["huber"].item() == 0.0
    assert "p" in seen and seen["p"].shape == (1, agent.cfg.agent.batch_size)


def test_u2p_is_uniform_with_mse_for_the_first_start_frac_of_the_learning_phase():
    agent, buf = _setup("sac+er(u2p)", total_agent_steps=1000, warmup_steps=200)
    total, warmup = 1000, 200
    start = warmup + 0.2 * (total - warmup)  # 360: t_start counted from the end of the warm-up
    assert u2p_alpha(300, total) > 0  # counting from step 0 would already prioritise here
    for t in [warmup, warmup + 1, 300, int(start)]:
        m = agent.update(buf, t=t, total=total)
        assert m["priority_alpha"].item() == 0.0 and m["huber"].item() == 0.0, t
    for t in [int(start) + 1, int(warmup + 0.8 * (total - warmup)), total]:
        m = agent.update(buf, t=t, total=total)
        assert m["priority_alpha"].item() > 0 and m["huber"].item() == 1.0, t
    mid = warmup + 0.5 * (total - warmup)  # the spec's example values, on the learning-phase clock
    assert agent.priority_alpha(int(mid), total) == pytest.approx(0.3)
    assert agent.priority_alpha(total, total) == pytest.approx(0.4)


def test_lap_is_always_huber():
    lap, buf = _setup("sac+os+rstar+lap")
    assert not lap.cfg.use_is_weights
    assert lap.uses_huber(0.0) and lap.update(buf, t=0, total=100)["huber"].item() == 1.0


def test_per_uses_is_weighted_mse_at_positive_alpha():
    """PER keeps MSE with IS weights (spec section 6): the logged critic loss must equal the
    weighted MSE of the pre-step critics, and must differ from the weighted Huber loss."""
    per, buf = _setup("sac+os+rstar+per")
    assert per.cfg.use_is_weights and per.priority_alpha(0, 100) == pytest.approx(0.6)
    seen = _spy(per, buf)
    critic0 = copy.deepcopy(per.critic)
    m = per.update(buf, t=0, total=100)
    assert m["huber"].item() == 0.0 and seen["beta"] == pytest.approx(0.4)
    b, y, w = seen["batch"], seen["y"], seen["w"]
    with torch.no_grad():
        obs_n = per.norm(b.obs)
        q = critic0(per.critic_input(obs_n, per._zs(obs_n), b.action)).view(1, 2, -1)
    yy = y[:, None].expand_as(q)
    mse = (F.mse_loss(q, yy, reduction="none").sum(1) * w).mean()
    huber = (F.huber_loss(q, yy, reduction="none").sum(1) * w).mean()
    assert not torch.allclose(mse, huber, rtol=1e-3)  # the batch has |delta| > 1: the test can tell them apart
    assert torch.allclose(m["critic_loss"], mse.reshape(1), rtol=1e-5)
    forced, _ = _setup("sac+os+rstar+per", **{"replay.critic_loss": "huber"})
    assert forced.uses_huber(0.6)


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
    assert torch.isfinite(metrics["critic_loss"]).all() and metrics["critic_loss"].shape == (1,)


def test_temperature_moves_towards_the_target_entropy():
    agent, buf = _setup("sac")
    agent.target_entropy = 1e6  # demand far more entropy than any policy has: alpha must grow
    a0 = agent.log_alpha.item()
    agent.update(buf, 0, 100)
    assert agent.log_alpha.item() > a0


def test_ddpg_is_deterministic_in_eval_and_noisy_in_training():
    agent, _ = _setup("ddpg")
    obs = torch.randn(OBS).numpy()
    assert agent.act(obs).shape == (ACT,)  # one observation of a 1-seed agent: one action
    assert (agent.act(obs, deterministic=True) == agent.act(obs, deterministic=True)).all()
    noisy = [agent.act(obs) for _ in range(3)]
    assert not (noisy[0] == noisy[1]).all() and all(abs(a).max() <= 1 for a in noisy)


def test_act_and_observe_take_one_row_per_seed():
    cfg = preset("sac+os", "smoke", env="gym:Pendulum-v1")
    agent = Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"), seeds=[0, 1])
    obs = torch.randn(2, OBS).numpy()
    assert agent.act(obs).shape == (2, ACT)
    agent.observe(obs)
    assert torch.allclose(agent.norm.mean[1].float(), torch.as_tensor(obs[1]) * 1 / (1 + 1e-4), atol=1e-6)
    with pytest.raises(ValueError, match=r"\(2, 5\)"):
        agent.act(obs[0])
