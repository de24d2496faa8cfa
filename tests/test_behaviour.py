"""Behaviour the update must have, each in a test that fails when it breaks (issue 11's list):
which actor the critic target uses (SAC online, DDPG target), the Polyak value after one update,
a truncated row bootstrapping end to end through the buffer, RSNorm counting exactly the
observations acted on in training, and no encoder gradient left behind by a burst."""
import torch

from roser_lib.agent import Agent, generator_states, set_generator_states
from roser_lib.config import preset
from roser_lib.trainer import train

OBS, ACT, B = 5, 2, 16


def _agent(name, **kw):
    torch.manual_seed(0)
    cfg = preset(name, "smoke", env="gym:Pendulum-v1", **kw)
    return Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"))


def _filled(agent, n=200):
    buf = agent.make_buffer(1000)
    for i in range(n):
        buf.add(torch.randn(1, OBS), torch.rand(1, ACT) * 2 - 1, torch.randn(1), torch.randn(1, OBS),
                terminated=[False], truncated=[i % 50 == 49])
    return buf


def _target(agent, obs, next_obs, action, reward, terminated):
    """Critic target with the policy-noise generators rewound, so two calls are comparable."""
    states = generator_states(agent.noise_generators)
    y = agent._td(agent.norm(obs), agent.norm(next_obs), action, reward, terminated)[0]
    set_generator_states(agent.noise_generators, states)
    return y


def _batch():
    g = torch.Generator().manual_seed(1)
    return (torch.randn(1, B, OBS, generator=g), torch.randn(1, B, OBS, generator=g),
            torch.rand(1, B, ACT, generator=g) * 2 - 1, torch.randn(1, B, generator=g), torch.zeros(1, B))


def _shift(module, by=0.5):
    with torch.no_grad():
        for p in module.parameters():
            p.add_(by)


def test_sac_target_uses_the_online_actor():
    agent = _agent("sac")
    assert agent.actor_target is None
    before = _target(agent, *_batch())
    _shift(agent.actor)
    assert not torch.allclose(before, _target(agent, *_batch()))


def test_ddpg_target_uses_the_target_actor_not_the_online_one():
    agent = _agent("ddpg")
    before = _target(agent, *_batch())
    _shift(agent.actor)  # the online actor must not enter the target
    torch.testing.assert_close(before, _target(agent, *_batch()))
    _shift(agent.actor_target)
    assert not torch.allclose(before, _target(agent, *_batch()))


def test_polyak_targets_after_one_update():
    agent = _agent("ddpg")  # has both a target critic and a target actor
    buf = _filled(agent)
    old = {name: [p.clone() for p in getattr(agent, name).parameters()] for name in ("critic_target", "actor_target")}
    agent.update(buf, t=150, total=300)
    tau = agent.cfg.agent.tau
    for name, online in (("critic_target", agent.critic), ("actor_target", agent.actor)):
        for p_old, p_new, p_online in zip(old[name], getattr(agent, name).parameters(), online.parameters()):
            # targets move a fraction tau towards the online weights *after* their optimiser step
            torch.testing.assert_close(p_new, (1 - tau) * p_old + tau * p_online)
            assert not torch.equal(p_new, p_old)


def test_a_truncated_row_bootstraps_through_the_buffer_and_a_terminated_row_does_not():
    agent = _agent("sac")
    buf = agent.make_buffer(10)
    obs, next_obs = torch.randn(1, OBS), torch.randn(1, OBS)
    action, reward = torch.rand(1, ACT) * 2 - 1, torch.tensor([0.7])
    buf.add(obs, action, reward, next_obs, terminated=[False], truncated=[True])
    buf.add(obs, action, reward, next_obs, terminated=[True], truncated=[False])
    batch = buf.gather(torch.tensor([[0, 1]]))
    assert batch.terminated.tolist() == [[0.0, 1.0]]  # the buffer keeps the two flags apart
    torch.testing.assert_close(batch.next_obs[0, 0], next_obs[0])  # the real final observation
    y = _target(agent, batch.obs, batch.next_obs, batch.action, batch.reward, batch.terminated)[0]
    assert abs(float(y[0]) - 0.7) > 1e-4, "a truncated transition must bootstrap from s'"
    assert abs(float(y[1]) - 0.7) < 1e-6, "a terminated transition's target is its reward"


def test_rsnorm_counts_exactly_the_observations_acted_on_in_training():
    steps = 240
    cfg = preset("sac+os", "smoke", env="gym:Pendulum-v1", total_agent_steps=steps, warmup_steps=100,
                 eval_every=120)  # two evaluations: they must not be counted
    run = train(cfg, progress=False)
    count = run.agent.norm.count
    torch.testing.assert_close(count, torch.full_like(count, steps + 1e-4))


def test_an_encoder_burst_leaves_no_gradient_behind():
    agent = _agent("roser")
    buf = _filled(agent)
    agent.encoder_burst(buf, 3)
    assert all(p.grad is None for p in agent.encoder.parameters())
    assert not any(p.requires_grad for p in agent.encoder.parameters())  # frozen again
