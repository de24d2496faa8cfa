"""R: two-hot code, unroll mask, frozen encoder between bursts, target copy at the boundary."""
import copy

import pytest
import torch

from roser_lib.agent import Agent
from roser_lib.config import preset
from roser_lib.encoder import reward_bins, symexp, symlog, two_hot, two_hot_decode, unroll_loss
from roser_lib.replay import ReplayBuffer, WindowBatch

OBS, ACT = 6, 2


def test_bins_and_symlog_round_trip():
    bins = reward_bins(65, 10.0)
    assert bins.shape == (65,) and bins[32] == 0 and torch.allclose(bins[-1], symexp(torch.tensor(10.0)))
    x = torch.linspace(-100, 100, 41)
    assert torch.allclose(symexp(symlog(x)), x, atol=1e-3)


def test_two_hot_puts_mass_on_two_neighbours_and_decodes():
    bins = reward_bins()
    r = torch.tensor([0.0, 0.37, -2.5, 13.0, bins[40].item()])
    code = two_hot(r, bins)
    assert torch.allclose(code.sum(-1), torch.ones(5))
    assert ((code > 0).sum(-1) <= 2).all()
    for row, value in zip(code, r):
        nz = row.nonzero().flatten()
        assert (nz.max() - nz.min()) <= 1  # neighbours
        assert bins[nz.min()] <= value <= bins[nz.max()] + 1e-6
    assert torch.allclose(two_hot_decode(code, bins), r, atol=1e-4)


def test_two_hot_clamps_outside_the_range():
    bins = reward_bins(65, 10.0)
    code = two_hot(torch.tensor([1e12, -1e12]), bins)
    assert code[0, -1] == 1 and code[1, 0] == 1


def _agent(name="sac+r", **kw):
    cfg = preset(name, "smoke", env="gym:Pendulum-v1", **kw)
    return Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"))


def _window(batch=4, horizon=5, term_at=None):
    torch.manual_seed(0)
    term = torch.zeros(batch, horizon)
    if term_at is not None:
        term[:, term_at] = 1.0
    return WindowBatch(obs=torch.randn(batch, horizon, OBS), action=torch.rand(batch, horizon, ACT) * 2 - 1,
                       reward=torch.randn(batch, horizon), next_obs=torch.randn(batch, horizon, OBS), terminated=term)


def test_unroll_mask_zeroes_losses_after_a_termination():
    agent = _agent()
    w = _window(term_at=1)
    loss, _ = unroll_loss(agent.encoder, agent.encoder_target, agent.norm, w, agent.cfg.rep, agent.bins)
    changed = copy.deepcopy(w)  # steps 2..4 lie in the next episode: their data must not matter
    changed.reward[:, 2:] += 100.0
    changed.next_obs[:, 2:] += 5.0
    changed.action[:, 2:] *= -1
    loss2, _ = unroll_loss(agent.encoder, agent.encoder_target, agent.norm, changed, agent.cfg.rep, agent.bins)
    assert torch.allclose(loss, loss2)
    changed.reward[:, 1] += 100.0  # the terminal step itself still counts
    loss3, _ = unroll_loss(agent.encoder, agent.encoder_target, agent.norm, changed, agent.cfg.rep, agent.bins)
    assert not torch.allclose(loss, loss3)


def _filled_buffer(n=400, prioritised=False):
    torch.manual_seed(1)
    buf = ReplayBuffer(OBS, ACT, 1000, prioritised=prioritised)
    for i in range(n):  # one member: a leading axis of 1 on every tensor
        buf.add(torch.randn(1, OBS), torch.rand(1, ACT) * 2 - 1, torch.randn(1), torch.randn(1, OBS),
                terminated=[False], truncated=[i % 100 == 99])
    return buf


@pytest.mark.parametrize("name", ["sac+r", "roser", "ddpg+naive-stack"])
def test_encoder_is_frozen_for_rl_updates_and_trained_in_bursts(name):
    agent = _agent(name)
    buf = _filled_buffer(prioritised=agent.cfg.prioritised)
    before = copy.deepcopy(agent.encoder.state_dict())
    actor_before = copy.deepcopy(agent.actor.state_dict())
    for t in range(5):
        agent.update(buf, t, 100)
    for k, v in agent.encoder.state_dict().items():
        assert torch.equal(v, before[k]), f"RL update changed encoder {k}"
    assert all(p.grad is None for p in agent.encoder.parameters())
    assert any(not torch.equal(v, actor_before[k]) for k, v in agent.actor.state_dict().items())
    agent.encoder_burst(buf, 3)
    for k, v in agent.encoder_target.state_dict().items():  # target = encoder at the boundary
        assert torch.equal(v, before[k])
    assert any(not torch.equal(v, before[k]) for k, v in agent.encoder.state_dict().items())
    assert not any(p.requires_grad for p in agent.encoder.parameters())  # frozen again


def test_unroll_loss_is_the_sum_of_the_members_losses():
    """Two members, each fed its own windows: the loss is the sum of the two 1-member losses of the
    same weights (so each member's gradient is its own), and the metrics are per member."""
    cfg = preset("sac+os+r", "smoke", env="gym:Pendulum-v1")
    pair = Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"), seeds=[0, 1])
    singles = [Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"), seeds=[s]) for s in (0, 1)]
    windows = [_window(term_at=k + 1) for k in range(2)]
    stacked = WindowBatch(*(torch.stack([getattr(w, f) for w in windows])
                            for f in ("obs", "action", "reward", "next_obs", "terminated")))
    loss, metrics = unroll_loss(pair.encoder, pair.encoder_target, pair.norm, stacked, cfg.rep, pair.bins)
    parts = [unroll_loss(a.encoder, a.encoder_target, a.norm, w, cfg.rep, a.bins) for a, w in zip(singles, windows)]
    assert torch.allclose(loss, parts[0][0] + parts[1][0], rtol=1e-5)
    assert metrics["encoder_loss"].shape == (2,)
    assert torch.allclose(metrics["dynamics_loss"], torch.cat([p[1]["dynamics_loss"] for p in parts]), rtol=1e-5)


def test_actor_gradient_flows_through_frozen_zsa_into_the_action():
    agent = _agent("sac+os+rstar")
    obs = torch.randn(8, OBS)
    zs = agent._zs(obs)
    action = torch.zeros(8, ACT, requires_grad=True)
    q = agent.critic(agent.critic_input(obs, zs, action)).min(0).values.sum()
    q.backward()
    assert action.grad.abs().sum() > 0
    assert all(p.grad is None for p in agent.encoder.parameters())


@pytest.mark.parametrize("name, width", [("sac+r", lambda r: (r.zs_dim, r.zsa_dim)),
                                         ("sac+rstar", lambda r: (r.zs_dim + OBS, r.zsa_dim + OBS + ACT))])
def test_actor_and_critic_inputs_follow_naive_r_and_the_bypass(name, width):
    agent = _agent(name)
    obs, act = torch.randn(3, OBS), torch.rand(3, ACT)
    zs = agent._zs(obs)
    assert (agent.actor_input(obs, zs).shape[-1], agent.critic_input(obs, zs, act).shape[-1]) == width(agent.cfg.rep)
