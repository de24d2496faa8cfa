"""Seed vectorisation: a K-seed agent or run equals K single-seed ones; resume; every preset; checkpoints."""
import copy
import json
import math

import numpy as np
import pandas as pd
import pytest
import torch

from roser_lib.agent import Agent
from roser_lib.config import PRESETS, preset
from roser_lib.trainer import CHECKPOINT, LOG_COLUMNS, finished_run, load_checkpoint, load_run, seed_config, train

OBS, ACT = 5, 2
SEEDS = [0, 1, 2]
TIMING = {"steps_per_second", "cpu_seconds"}
# Float rounding of batched vs single-member kernels (vectorised loops and their tails round
# differently, and LayerNorm has a fused 1-member path), amplified by the updates; how much depends
# on the CPU's kernels, so the bounds keep a margin over the worst seen on any machine. Agent level
# (40 updates; worst seen 1.1e-4 relative on sac+os+rstar+lap's actor loss at update 20, on a CPU
# where CI's had passed 1e-4): losses to RTOL/ATOL, parameters to RTOL/PARAM_ATOL. Run level (200
# updates, measured worst: 1.4e-4 relative on a logged entropy, 8e-6 absolute on a parameter):
# RUN_RTOL/RUN_PARAM_ATOL. A parameter whose gradient is near zero can take a visibly different
# Adam step under rounding (worst seen: 2.1e-5 on 1 of 1024 weights, the same run), so parameters
# are held to half of one Adam step at smoke's learning rate 1e-4. A real parity bug (a member
# reading another's batch, a shared optimiser state) moves every element by many steps and the
# losses at order 1, far above these bounds.
RTOL, ATOL, PARAM_ATOL = 1e-3, 1e-6, 5e-5
# Priorities drawn from, member against its single agent, relative to the largest (worst seen in
# lockstep: 3.2e-5 on ddpg+roser, on an AVX512 CPU where ddpg+naive-stack's seed 1 drew one item of
# 16 differently at update 21 after matching to 1e-6 relative).
PRIO_RTOL = 1e-3
RUN_RTOL, RUN_PARAM_ATOL = 1e-3, 5e-5


def _deterministic(log: pd.DataFrame) -> pd.DataFrame:
    return log[~log.metric.isin(TIMING)].reset_index(drop=True)


def _transitions(seed: int, n: int):
    """Seed-specific random transitions, with episode ends, so every seed's buffer differs."""
    g = torch.Generator().manual_seed(100 + seed)
    for i in range(n):
        yield (torch.randn(OBS, generator=g), torch.rand(ACT, generator=g) * 2 - 1,
               torch.randn((), generator=g), torch.randn(OBS, generator=g), i % 40 == 39, i % 100 == 99)


def _filled(agent: Agent, n: int = 200):
    buf = agent.make_buffer(1000)
    streams = [list(_transitions(s, n)) for s in agent.seeds]
    for i in range(n):
        rows = [streams[k][i] for k in range(agent.n_members)]
        buf.add(*(torch.stack([torch.as_tensor(r[j]) for r in rows]) for j in range(6)))
    return buf


def _member_params(agent: Agent, k: int) -> dict[str, torch.Tensor]:
    """Seed k's slice of every parameter and buffer (critics: its two rows)."""
    out = {}
    for name, module in agent._modules().items():
        for key, v in module.state_dict().items():
            rows = v.shape[0] // agent.n_members if v.dim() else 0
            out[f"{name}.{key}"] = v[k * rows:(k + 1) * rows] if rows else v
    out["log_alpha"] = agent.log_alpha.detach()[k:k + 1]
    return out


def _spy_sample(buf, seen: list):
    """Record every draw: its indices and probabilities, and the priorities and generator states it
    was drawn from."""
    sample = buf.sample

    def spy(*a, **kw):
        state = (buf._priority[:, : len(buf)].clone(), [g.get_state() for g in buf.generators])
        batch = sample(*a, **kw)
        seen.append((batch.idx.clone(), batch.prob, *state))
        return batch

    buf.sample = spy


def _rounding_flip(draw_multi, draw_single, k: int) -> bool:
    """Whether member ``k`` of a K-seed draw and the single-seed draw differ only by a rounding flip.

    Prioritised sampling inverts a CDF of the priorities, and priorities (ReLo's most of all: a
    difference of two near-equal losses) carry the rounding of the batched kernels, so a random
    number that lands within rounding of a CDF boundary picks the neighbouring item; from there the
    two agents train on different batches and part ways for good. That is parity, not a bug, when
    the draw was prioritised and came from the same generator state and the same priorities up to
    rounding, and few items differ. A member reading another member's data or priorities fails these.
    """
    (idx_m, _, prio_m, gens_m), (idx_s, prob_s, prio_s, gens_s) = draw_multi, draw_single
    if torch.equal(idx_m[k], idx_s[0]):
        return False
    assert prob_s is not None and bool((prob_s[0] != prob_s[0, 0]).any()), "a draw with equal probabilities (uniform sampling) differs"
    assert torch.equal(gens_m[k], gens_s[0]), "draws from different generator states"
    scale = prio_s[0].abs().max()
    assert float((prio_m[k] - prio_s[0]).abs().max()) <= PRIO_RTOL * float(scale), "priorities differ beyond rounding"
    assert int((idx_m[k] != idx_s[0]).sum()) <= max(2, idx_s.shape[-1] // 8), "too many items differ for a rounding flip"
    return True


@pytest.mark.parametrize("name", list(PRESETS))
def test_k_seed_agent_equals_k_single_seed_agents(name):
    cfg = preset(name, "smoke", env="gym:Pendulum-v1", warmup_steps=0, **{"rep.batch_size": 8})
    multi = Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"), seeds=SEEDS)
    singles = [Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"), seeds=[s]) for s in SEEDS]
    for k, single in enumerate(singles):  # identical initial parameters, member by member
        ref = _member_params(single, 0)
        for key, v in _member_params(multi, k).items():
            assert torch.equal(v, ref[key]), f"seed {SEEDS[k]}: initial {key} differs"
    obs = torch.randn(len(SEEDS), OBS).numpy()
    first = multi.act(obs)
    for k, single in enumerate(singles):
        np.testing.assert_allclose(first[k], single.act(obs[k]), rtol=0, atol=1e-6)
    buf_multi, bufs = _filled(multi), [_filled(s) for s in singles]
    draws_multi, draws_single = [], [[] for _ in SEEDS]
    _spy_sample(buf_multi, draws_multi)
    for buf, seen in zip(bufs, draws_single):
        _spy_sample(buf, seen)
    total, lockstep = 40, set(range(len(SEEDS)))  # members still drawing the batches their single agent draws
    for t in range(total):
        if multi.uses_rep and t % 20 == 0:
            m_enc = multi.encoder_burst(buf_multi, 2)
            for k, (single, buf) in enumerate(zip(singles, bufs)):
                s_enc = single.encoder_burst(buf, 2)
                if k in lockstep:
                    torch.testing.assert_close(m_enc["encoder_loss"][k:k + 1], s_enc["encoder_loss"], rtol=RTOL, atol=ATOL)
        first_multi = len(draws_multi)
        m = multi.update(buf_multi, t, total)
        for k, (single, buf) in enumerate(zip(singles, bufs)):
            first_single = len(draws_single[k])
            s = single.update(buf, t, total)
            new = zip(draws_multi[first_multi:], draws_single[k][first_single:])
            if k in lockstep and any(_rounding_flip(dm, ds, k) for dm, ds in new):
                lockstep.discard(k)  # from here on its batches differ: nothing left to compare
            if k in lockstep:
                for key in ("critic_loss", "actor_loss", "q_mean"):
                    torch.testing.assert_close(m[key][k:k + 1], s[key], rtol=RTOL, atol=ATOL, msg=lambda m: f"{key} at update {t}: {m}")
    for k in range(len(SEEDS)):
        if draws_multi:  # LaBER gathers instead of sampling
            assert torch.equal(draws_multi[0][0][k], draws_single[k][0][0][0]), "first batch indices differ"
        if k not in lockstep:
            continue
        ref = _member_params(singles[k], 0)
        for key, v in _member_params(multi, k).items():
            torch.testing.assert_close(v, ref[key], rtol=RTOL, atol=PARAM_ATOL, msg=lambda m: f"{key}: {m}")


def _parity_cfg(name, seed=0):
    return preset(name, "smoke", env="gym:Pendulum-v1", seed=seed, total_agent_steps=250, warmup_steps=50,
                  eval_every=1000, **{"rep.update_every": 50, "rep.replay_ratio": 0.2})


@pytest.mark.parametrize("name", ["sac", "sac+os", "roser"])
def test_k_seed_run_equals_k_single_runs(name):
    runs = train(_parity_cfg(name), progress=False, seeds=SEEDS)
    assert [r.config.run.seed for r in runs] == SEEDS
    for k, run in enumerate(runs):
        single = train(_parity_cfg(name, SEEDS[k]), progress=False)
        a, b = _deterministic(run.log), _deterministic(single.log)
        pd.testing.assert_frame_equal(a.drop(columns="value"), b.drop(columns="value"))  # same rows, same seed column
        np.testing.assert_allclose(a.value, b.value, rtol=RUN_RTOL, atol=ATOL)
        assert set(a.seed) == {SEEDS[k]}
        ref = _member_params(single.agent, 0)
        for key, v in _member_params(run.agent, k).items():
            torch.testing.assert_close(v, ref[key], rtol=RTOL, atol=RUN_PARAM_ATOL, msg=lambda m: f"{key}: {m}")


def test_vectorised_run_killed_and_resumed_gives_the_uninterrupted_logs(tmp_path):
    cfg = preset("roser", "smoke", env="gym:Pendulum-v1", total_agent_steps=400, checkpoint_every=100,
                 **{"rep.replay_ratio": 0.2})
    full = train(cfg, out_dir=tmp_path / "full", progress=False, seeds=[3, 4])
    crashed = train(cfg, out_dir=tmp_path / "resumed", progress=False, seeds=[3, 4], _interrupt_at=300)
    assert all(r.extra.get("interrupted") for r in crashed) and (tmp_path / "resumed" / CHECKPOINT).exists()
    resumed = train(cfg, out_dir=tmp_path / "resumed", progress=False, seeds=[3, 4])
    for seed, a, b in zip([3, 4], full, resumed):
        pd.testing.assert_frame_equal(_deterministic(a.log), _deterministic(b.log))
        cfg_back, log_back = load_run(tmp_path / "resumed" / f"seed{seed}")
        assert cfg_back == seed_config(cfg, seed)
        pd.testing.assert_frame_equal(_deterministic(log_back), _deterministic(a.log), check_dtype=False)
        man = json.loads((tmp_path / "resumed" / f"seed{seed}" / "manifest.json").read_text())
        assert man["segments"] == 2 and man["vectorised_seeds"] == [3, 4]
    assert not (tmp_path / "resumed" / CHECKPOINT).exists()


@pytest.mark.parametrize("name", list(PRESETS))
def test_every_preset_trains_vectorised_without_nans(name):
    cfg = preset(name, "smoke", env="gym:Pendulum-v1", total_agent_steps=150, warmup_steps=100, eval_every=1000,
                 **{"rep.update_every": 25, "rep.replay_ratio": 0.2})
    runs = train(cfg, progress=False, seeds=[0, 1])
    for seed, run in zip([0, 1], runs):
        log = run.log
        assert list(log.columns) == LOG_COLUMNS and set(log.seed) == {seed}
        assert log.value.map(math.isfinite).all(), log[~log.value.map(math.isfinite)]
        assert {"eval_return", "critic_loss", "actor_loss"} <= set(log.metric)
    losses = [r.metric("critic_loss").value.to_numpy() for r in runs]
    assert not np.array_equal(losses[0], losses[1])  # the seeds are really different runs


def test_seed_folders_are_single_run_folders(tmp_path):
    cfg = preset("sac", "smoke", env="gym:Pendulum-v1", total_agent_steps=150)
    runs = train(cfg, out_dir=tmp_path, progress=False, seeds=[5, 7])
    for seed, run in zip([5, 7], runs):
        folder = tmp_path / f"seed{seed}"
        assert run.out_dir == folder and finished_run(folder, seed_config(cfg, seed))
        assert json.loads((folder / "config.json").read_text())["run"]["seed"] == seed
        assert set(pd.read_csv(folder / "log.csv").seed) == {seed}
    with pytest.raises(ValueError, match="finished run of another config"):
        finished_run(tmp_path / "seed5", seed_config(cfg, 7))


def test_resume_refuses_a_checkpoint_of_other_seeds(tmp_path):
    cfg = preset("sac", "smoke", env="gym:Pendulum-v1", total_agent_steps=400, checkpoint_every=100)
    train(cfg, out_dir=tmp_path, progress=False, seeds=[0, 1], _interrupt_at=300)
    with pytest.raises(ValueError, match=r"written for seeds \[0, 1\], not \[0, 2\].*another --root"):
        train(cfg, out_dir=tmp_path, progress=False, seeds=[0, 2])


def test_bad_seeds_get_a_clear_error():
    cfg = preset("sac", "smoke", env="gym:Pendulum-v1")
    for bad in ([], [0, 0], [-1], [1.5]):
        with pytest.raises(ValueError, match="seeds must"):
            Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"), seeds=bad)


class _RecordingGenerator:
    """Stands in for a torch.Generator of another device: records what set_state receives."""

    def __init__(self, inner):
        self.inner, self.received = inner, []

    def get_state(self):
        return self.inner.get_state()

    def set_state(self, state):
        self.received.append((state.device, state.dtype))
        self.inner.set_state(state)


def test_checkpoint_is_plain_data_loaded_on_the_cpu_and_moved_to_the_agent(tmp_path, monkeypatch):
    """The CUDA-resume bug: loading with map_location=device put RNG byte tensors on the GPU, which
    set_state rejects. The checkpoint is read with weights_only=True onto the CPU; RNG states stay
    there, every other tensor is copied to wherever the agent's tensors live."""
    cfg = preset("sac+os", "smoke", env="gym:Pendulum-v1", total_agent_steps=400, checkpoint_every=100)
    train(cfg, out_dir=tmp_path, progress=False, seeds=[0, 1], _interrupt_at=250)
    path = tmp_path / CHECKPOINT
    ckpt = torch.load(path, map_location="cpu", weights_only=True)  # plain data: no pickled code
    calls = []
    real_load = torch.load
    monkeypatch.setattr(torch, "load", lambda *a, **kw: calls.append(kw) or real_load(*a, **kw))
    configs = [seed_config(cfg, s) for s in (0, 1)]
    loaded = load_checkpoint(path, configs, [0, 1])
    assert calls == [{"map_location": "cpu", "weights_only": True}]
    states = loaded["agent"]["noise_generators"] + loaded["buffer"]["generator_states"]
    assert len(states) == 4 and all(s.device.type == "cpu" and s.dtype == torch.uint8 for s in states)
    # an agent whose tensors are not where the checkpoint's are (here float64 against float32
    # storage stands in for a device change), with generators that record what they receive
    agent = Agent(cfg, 3, 1, 0.99, torch.device("cpu"), seeds=[0, 1])
    agent.noise_generators = [_RecordingGenerator(g) for g in agent.noise_generators]
    moved = copy.deepcopy(ckpt["agent"])
    moved["actor"] = {k: v.double() for k, v in moved["actor"].items()}
    agent.load_state_dict(moved)
    assert all(p.dtype == torch.float32 for p in agent.actor.parameters())
    assert torch.equal(agent.actor.state_dict()["mean.weight"], ckpt["agent"]["actor"]["mean.weight"])
    assert [r for g in agent.noise_generators for r in g.received] == [(torch.device("cpu"), torch.uint8)] * 2
    assert torch.equal(agent.noise_generators[1].get_state(), ckpt["agent"]["noise_generators"][1])


cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (bench/gpu.sh runs these)")


@cuda
def test_cuda_agent_starts_from_the_cpu_parameters_and_trains():
    cfg = preset("roser", "smoke", env="gym:Pendulum-v1", warmup_steps=0, **{"run.device": "cuda"})
    gpu = Agent(cfg, OBS, ACT, 0.99, torch.device("cuda"), seeds=[0, 1])
    cpu = Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"), seeds=[0, 1])
    for k in range(2):  # initial weights come from CPU generators: identical on every device
        ref = _member_params(cpu, k)
        for key, v in _member_params(gpu, k).items():
            assert torch.equal(v.cpu(), ref[key]), key
    buf = _filled(gpu)
    gpu.encoder_burst(buf, 2)
    metrics = gpu.update(buf, 10, 100)
    assert all(torch.isfinite(v).all() and v.shape == (2,) for v in metrics.values())
    assert gpu.act(torch.randn(2, OBS).numpy()).shape == (2, ACT)


@cuda
def test_cuda_run_resumes_from_its_checkpoint(tmp_path):
    """The CUDA-resume bug of issue 8, end to end: a CUDA run interrupted after a checkpoint resumes."""
    cfg = preset("sac+os", "smoke", env="gym:Pendulum-v1", total_agent_steps=400, checkpoint_every=100,
                 **{"run.device": "cuda"})
    full = train(cfg, out_dir=tmp_path / "full", progress=False, seeds=[0, 1])
    train(cfg, out_dir=tmp_path / "resumed", progress=False, seeds=[0, 1], _interrupt_at=250)
    assert (tmp_path / "resumed" / CHECKPOINT).exists()
    resumed = train(cfg, out_dir=tmp_path / "resumed", progress=False, seeds=[0, 1])
    for a, b in zip(full, resumed):
        a, b = _deterministic(a.log), _deterministic(b.log)
        pd.testing.assert_frame_equal(a.drop(columns="value"), b.drop(columns="value"))
        np.testing.assert_allclose(a.value, b.value, rtol=RUN_RTOL, atol=1e-4)
    man = json.loads((tmp_path / "resumed" / "seed0" / "manifest.json").read_text())
    assert man["segments"] == 2 and man["device"].startswith("cuda")
