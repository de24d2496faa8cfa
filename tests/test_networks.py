"""Networks: exact parameter counts, twin critics are independent, SAC log-prob, RSNorm."""
import math

import pytest
import torch

from roser_lib.agent import Agent
from roser_lib.config import PRESETS, preset
from roser_lib.networks import (EnsembleLinear, GaussianActor, RSNorm, TwinCritic, squash_log_std,
                                tanh_log_det_jacobian)
from roser_lib.params import expected_counts, parameter_table


@pytest.mark.parametrize("name", list(PRESETS))
def test_parameter_counts_match_layer_formulas_at_paper_scale(name):
    cfg = preset(name, "paper")
    agent = Agent(cfg, obs_dim=223, act_dim=38, discount=0.99, device=torch.device("cpu"))
    assert agent.parameter_counts() == expected_counts(cfg, 223, 38)


def test_paper_scale_counts_by_hand():
    # SAC critic: 2 x [Linear(obs+act, 512) + Linear(512, 512) + Linear(512, 1)]
    obs, act = 67, 21
    counts = expected_counts(preset("sac", "paper"), obs, act)
    assert counts["critic"] == 2 * ((obs + act) * 512 + 512 + 512 * 512 + 512 + 512 + 1)
    assert counts["actor"] == obs * 128 + 128 + 128 * 128 + 128 + 2 * (128 * act + act)


def test_params_command_table_agrees():
    table = parameter_table(["sac", "roser"], "gym:Pendulum-v1", "paper")
    assert table["match"].all() and set(table.network) == {"actor", "critic", "encoder"}


def test_twin_critic_is_one_batched_call_with_independent_members():
    critic = TwinCritic(in_dim=5, backbone="simba", hidden=8, blocks=2)
    x = torch.randn(7, 5)
    q = critic(x)
    assert q.shape == (2, 7)
    assert not torch.allclose(q[0], q[1])  # independently initialised
    q[0].sum().backward()  # member 0's loss touches only member 0's weights
    assert critic.head.weight.grad[1].abs().sum() == 0 and critic.head.weight.grad[0].abs().sum() > 0


def test_ensemble_linear_equals_per_member_linear():
    layer = EnsembleLinear(3, 4, 6)
    x = torch.randn(3, 5, 4)
    ref = torch.stack([x[i] @ layer.weight[i] + layer.bias[i] for i in range(3)])
    assert torch.allclose(layer(x), ref, atol=1e-6)


def test_orthogonal_init_per_member():
    w = EnsembleLinear(2, 16, 8, gain=math.sqrt(2)).weight.detach()
    for member in w:  # (in, out) with orthonormal columns scaled by the gain
        assert torch.allclose(member.T @ member, 2.0 * torch.eye(8), atol=1e-5)


def test_log_std_squash_range_and_tanh_jacobian():
    raw = torch.tensor([-1e3, 0.0, 1e3])
    assert torch.allclose(squash_log_std(raw), torch.tensor([-10.0, -4.0, 2.0]))
    u = torch.linspace(-8, 8, 33).reshape(-1, 1)
    naive = torch.log(1 - torch.tanh(u.double()) ** 2).sum(-1)
    assert torch.allclose(tanh_log_det_jacobian(u.double()), naive, atol=1e-8)
    assert torch.isfinite(tanh_log_det_jacobian(torch.tensor([[50.0]]))).all()  # naive form gives -inf


def test_sac_log_prob_matches_change_of_variables():
    torch.manual_seed(0)
    actor = GaussianActor(3, 2, "mlp", 16, 1)
    x = torch.randn(4, 3)
    torch.manual_seed(1)
    a, logp = actor(x)
    mean, log_std = actor.distribution(x)
    base = torch.distributions.Normal(mean, log_std.exp())
    u = torch.atanh(a.clamp(-1 + 1e-6, 1 - 1e-6))
    ref = (base.log_prob(u) - torch.log(1 - a.square() + 1e-12)).sum(-1)
    assert torch.allclose(logp, ref, atol=1e-3)
    det, _ = actor(x, deterministic=True)
    assert torch.allclose(det, torch.tanh(mean))


def test_rsnorm_matches_running_moments_and_can_be_disabled():
    torch.manual_seed(0)
    data = torch.randn(500, 3) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([2.0, -1.0, 10.0])
    norm = RSNorm(3)
    for row in data:
        norm.update(row)
    assert torch.allclose(norm.mean.float(), data.mean(0), atol=1e-3)
    assert torch.allclose(norm.var.float(), data.var(0, unbiased=False), rtol=1e-2)
    z = norm(data)
    assert torch.allclose(z.mean(0), torch.zeros(3), atol=1e-2) and torch.allclose(z.std(0), torch.ones(3), atol=2e-2)
    off = RSNorm(3, enabled=False)
    off.update(data)
    assert torch.equal(off(data), data) and off.count.item() == pytest.approx(1e-4)


def test_rsnorm_keeps_one_set_of_statistics_per_member():
    torch.manual_seed(0)
    streams = torch.randn(3, 50, 4) * torch.tensor([1.0, 3.0, 0.5])[:, None, None] + torch.arange(3.0)[:, None, None]
    stacked, singles = RSNorm(4, n_members=3), [RSNorm(4) for _ in range(3)]
    for i in range(50):
        stacked.update(streams[:, i])  # one observation per member per step
        for k, single in enumerate(singles):
            single.update(streams[k, i])
    for k, single in enumerate(singles):
        assert torch.allclose(stacked.mean[k], single.mean[0]) and torch.allclose(stacked.var[k], single.var[0])
    x = torch.randn(3, 7, 4)
    assert torch.allclose(stacked(x), torch.stack([s(x[k]) for k, s in enumerate(singles)]))
    with pytest.raises(ValueError, match="3 members"):
        stacked.update(torch.randn(2, 4))


def test_critics_are_member_major_and_seed_k_initialised_from_generator_k():
    gens = [torch.Generator().manual_seed(s) for s in (10, 11)]
    critic = TwinCritic(in_dim=5, backbone="simba", hidden=8, blocks=1, n=4, generators=gens)
    alone = TwinCritic(in_dim=5, backbone="simba", hidden=8, blocks=1, n=2,
                       generators=[torch.Generator().manual_seed(11)])
    for key, v in critic.state_dict().items():  # seed 1's pair is rows 2 and 3
        assert torch.equal(v[2:4], alone.state_dict()[key]), key
    x = torch.randn(2, 6, 5)  # (K, B, F): seed k's input goes to critics 2k and 2k + 1
    q = critic(x).view(2, 2, 6)
    assert torch.allclose(q[1], alone(x[1]), atol=1e-6)
    assert not torch.allclose(q[0], alone(x[0]), atol=1e-3)
