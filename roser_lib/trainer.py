"""The training loop: acting, replay, updates, evaluation, logging, checkpoint and resume.

Numbered details (the book's implementation-details boxes cite these):

1. Step units. ``t`` counts agent steps (policy decisions); env steps (simulator frames) are
   summed from ``info["env_steps"]``. Every log row carries both.
2. Warm-up. The first ``agent.warmup_steps`` actions are uniform in [-1, 1]; learning starts after.
3. RSNorm sees exactly the observations the agent acts on in training (warm-up included).
4. Truncation vs termination. The buffer stores both flags; only termination stops bootstrapping,
   and a truncated transition keeps the real final observation as ``next_obs``.
5. R schedule. Every ``rep.update_every`` agent steps after warm-up: hard target copy, then a burst
   of ``rep.update_every * rep.replay_ratio`` encoder updates (the paper: 250 x 1), then
   ``agent.replay_ratio`` RL updates per step.
6. Evaluation. Deterministic policy (``tanh(mean)``) on a separate env whose episode ``k`` of
   evaluation ``i`` is reset with seed ``seed + 10_000 + i * eval_episodes + k``.
7. Resume. Checkpoints are written at the first episode end after every ``run.checkpoint_every``
   agent steps, before the next reset seed is drawn: training episodes are reset with seeds drawn
   from the run's own RNG, so a resumed run repeats the uninterrupted one exactly on CPU. A crash
   loses at most one checkpoint interval plus one episode. Wall and CPU time accumulate over the
   segments of a resumed run (``manifest.json``: ``wall_time_s``, ``cpu_time_s``, ``segments``).
"""
from __future__ import annotations

import io
import json
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from .agent import Agent, resolve_device
from .config import Config
from .envs import discount_heuristic, episode_agent_steps, make_env
from .provenance import atomic_write_bytes, atomic_write_text, manifest, write_json
from .replay import ReplayBuffer

LOG_COLUMNS = ["exp_name", "env_name", "seed", "metric", "env_step", "agent_step", "value"]
CHECKPOINT = "checkpoint.pt"


@dataclass
class Run:
    """What :func:`train` returns: the config, the long-format log and the trained agent."""

    config: Config
    log: pd.DataFrame
    agent: Agent
    out_dir: Path | None = None
    wall_time_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def metric(self, name: str) -> pd.DataFrame:
        return self.log[self.log.metric == name]


def progress_disabled() -> bool:
    """tqdm ignores TQDM_DISABLE whenever ``disable=`` is passed, so honour it here (builds set it)."""
    return os.environ.get("TQDM_DISABLE", "").strip().lower() in {"1", "true", "yes", "on"}


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _rng_state() -> dict:
    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def evaluate(agent: Agent, env, episodes: int, seed_base: int) -> dict[str, float]:
    """Deterministic evaluation: mean return and (where the task reports it) success rate."""
    returns, successes = [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed_base + k)
        done, total, success = False, 0.0, None
        while not done:
            obs, reward, terminated, truncated, info = env.step(agent.act(obs, deterministic=True))
            total += float(reward)
            if "success" in info:
                success = bool(info["success"]) or bool(success)
            done = terminated or truncated
        returns.append(total)
        if success is not None:
            successes.append(float(success))
    out = {"eval_return": float(np.mean(returns))}
    if successes:
        out["eval_success"] = float(np.mean(successes))
    return out


class _Logger:
    def __init__(self, cfg: Config, rows: list | None = None):
        self.prefix = (cfg.run.exp_name, cfg.run.env, cfg.run.seed)
        self.rows = rows if rows is not None else []

    def add(self, metric: str, env_step: int, agent_step: int, value) -> None:
        self.rows.append((*self.prefix, metric, int(env_step), int(agent_step), float(value)))

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame(self.rows, columns=LOG_COLUMNS)


def train(config: Config, out_dir: str | Path | None = None, resume: bool = True, progress: bool = True,
          _interrupt_at: int | None = None) -> Run:
    """Train one agent as ``config`` says and return a :class:`Run`.

    With ``out_dir`` the run writes ``log.csv``, ``config.json``, ``manifest.json`` and
    checkpoints there, and resumes from ``checkpoint.pt`` when one exists (``resume=True``).
    ``_interrupt_at`` stops the loop at that agent step without final writes; tests use it to
    simulate a crash.
    """
    cfg = config
    out = Path(out_dir) if out_dir is not None else None
    device = resolve_device(cfg.run.device)
    if device.type == "cpu" and cfg.run.cpu_threads > 0:
        torch.set_num_threads(cfg.run.cpu_threads)
    seed_everything(cfg.run.seed)
    env = make_env(cfg.run.env, cfg.run.seed, action_repeat=cfg.run.action_repeat)
    eval_env = make_env(cfg.run.env, cfg.run.seed + 10_000, action_repeat=cfg.run.action_repeat)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    discount = cfg.agent.discount if cfg.agent.discount is not None else discount_heuristic(episode_agent_steps(env))
    agent = Agent(cfg, obs_dim, act_dim, discount, device)
    total = cfg.run.total_agent_steps
    buffer = ReplayBuffer(obs_dim, act_dim, min(cfg.agent.buffer_size, total), device=device,
                          prioritised=cfg.prioritised)
    rng = np.random.default_rng(cfg.run.seed)
    log = _Logger(cfg)
    t = env_steps = eval_index = last_ckpt = 0
    prior_wall = prior_cpu = 0.0  # time spent in earlier segments of a resumed run
    segments = 1
    ep_return = 0.0
    metrics: dict = {}

    if out is not None and resume and (out / CHECKPOINT).exists():
        try:
            ckpt = torch.load(out / CHECKPOINT, map_location=device, weights_only=False)
            saved_config = ckpt["config"]
        except Exception as err:  # truncated, corrupt or foreign file: say which and what to do
            raise ValueError(f"{out / CHECKPOINT} is not a readable roser_lib checkpoint ({type(err).__name__}: "
                             f"{err}); delete it or pass resume=False / --no-resume") from err
        if saved_config != cfg.to_dict():
            raise ValueError(f"{out / CHECKPOINT} was written by a different config; use another --out or resume=False")
        agent.load_state_dict(ckpt["agent"])
        buffer.load_state_dict(ckpt["buffer"])
        rng.bit_generator.state = ckpt["trainer_rng"]
        _set_rng_state(ckpt["rng"])
        t, env_steps, eval_index, last_ckpt = ckpt["t"], ckpt["env_steps"], ckpt["eval_index"], ckpt["t"]
        log = _Logger(cfg, rows=ckpt["log_rows"])
        metrics = ckpt["metrics"]  # the latest value of every metric, in the order they first appeared
        prior_wall, prior_cpu = ckpt["elapsed_wall_s"], ckpt["elapsed_cpu_s"]
        segments = ckpt["segments"] + 1
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.json", cfg.to_json() + "\n")

    def checkpoint() -> None:
        buf = io.BytesIO()
        torch.save({"config": cfg.to_dict(), "agent": agent.state_dict(), "buffer": buffer.state_dict(),
                    "trainer_rng": rng.bit_generator.state, "rng": _rng_state(), "t": t, "env_steps": env_steps,
                    "eval_index": eval_index, "log_rows": log.rows, "metrics": metrics, "segments": segments,
                    "elapsed_wall_s": prior_wall + time.perf_counter() - start_time,
                    "elapsed_cpu_s": prior_cpu + time.process_time() - start_cpu}, buf)
        atomic_write_bytes(out / CHECKPOINT, buf.getvalue())
        atomic_write_text(out / "log.csv", log.frame().to_csv(index=False))

    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    start_time, start_cpu, start_t = time.perf_counter(), time.process_time(), t
    bar = tqdm(total=total, initial=t, desc=f"{cfg.run.exp_name} {cfg.run.env} s{cfg.run.seed}", unit="step",
               disable=not progress or progress_disabled(), mininterval=1.0)
    last_eval = float("nan")
    while t < total:
        if _interrupt_at is not None and t >= _interrupt_at:
            bar.close()
            return Run(cfg, log.frame(), agent, out, prior_wall + time.perf_counter() - start_time, {"interrupted": True})
        agent.observe(obs)
        action = rng.uniform(-1.0, 1.0, act_dim).astype(np.float32) if t < cfg.agent.warmup_steps else agent.act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        buffer.add(obs, action, reward, next_obs, terminated, truncated)
        ep_return += float(reward)
        env_steps += int(info.get("env_steps", 1))
        t += 1
        bar.update(1)

        if t >= cfg.agent.warmup_steps:
            if agent.uses_rep and (t - cfg.agent.warmup_steps) % cfg.rep.update_every == 0:
                metrics.update(agent.encoder_burst(buffer, cfg.rep.burst_updates))
            for _ in range(cfg.agent.replay_ratio):
                metrics.update(agent.update(buffer, t, total))

        if t % cfg.run.log_every == 0:
            for name, value in metrics.items():
                log.add(name, env_steps, t, value)
            sps = (t - start_t) / max(time.perf_counter() - start_time, 1e-9)
            log.add("steps_per_second", env_steps, t, sps)
            log.add("cpu_seconds", env_steps, t, prior_cpu + time.process_time() - start_cpu)  # steadier than wall on a shared machine
        if t % cfg.run.eval_every == 0 or t == total:
            result = evaluate(agent, eval_env, cfg.run.eval_episodes,
                              cfg.run.seed + 10_000 + eval_index * cfg.run.eval_episodes)
            eval_index += 1
            for name, value in result.items():
                log.add(name, env_steps, t, value)
            last_eval = result["eval_return"]
            bar.set_postfix(eval_return=f"{last_eval:.1f}", refresh=False)

        if terminated or truncated:
            log.add("train_return", env_steps, t, ep_return)
            ep_return = 0.0
            if out is not None and t - last_ckpt >= cfg.run.checkpoint_every and t < total:
                checkpoint()
                last_ckpt = t
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
        else:
            obs = next_obs
    bar.close()
    wall = prior_wall + time.perf_counter() - start_time  # all segments of a resumed run
    cpu = prior_cpu + time.process_time() - start_cpu
    frame = log.frame()
    if out is not None:
        atomic_write_text(out / "log.csv", frame.to_csv(index=False))
        write_json(out / "manifest.json", manifest(config_hash=cfg.hash(), wall_time_s=wall, cpu_time_s=cpu,
                                                   segments=segments, agent_steps=t,
                                                   env_steps=env_steps, device=str(device),
                                                   parameter_counts=agent.parameter_counts(),
                                                   buffer_bytes=buffer.memory_bytes()))
        (out / CHECKPOINT).unlink(missing_ok=True)
    return Run(cfg, frame, agent, out, wall, {"env_steps": env_steps, "discount": discount})


def finished_run(out_dir: str | Path, cfg: Config) -> bool:
    """True when ``out_dir`` holds a finished run of ``cfg``; a finished run of another config is an
    error (reusing it would mix old and new results), an unfinished or absent one is False."""
    path = Path(out_dir) / "manifest.json"
    if not path.exists():
        return False
    done = json.loads(path.read_text()).get("config_hash")
    if done != cfg.hash():
        raise ValueError(f"{out_dir} holds a finished run of another config (hash {done}, now {cfg.hash()}); "
                         f"delete it to regenerate it, or write elsewhere")
    return True


def load_run(out_dir: str | Path) -> tuple[Config, pd.DataFrame]:
    """Read a finished run's config and log back (with a clear error for a foreign folder)."""
    out = Path(out_dir)
    cfg_path, log_path = out / "config.json", out / "log.csv"
    if not cfg_path.exists() or not log_path.exists():
        raise FileNotFoundError(f"{out} is not a roser_lib run folder (needs config.json and log.csv)")
    frame = pd.read_csv(log_path)
    missing = set(LOG_COLUMNS) - set(frame.columns)
    if missing:
        raise ValueError(f"{log_path} is not a roser_lib log: missing columns {sorted(missing)}")
    return Config.from_dict(json.loads(cfg_path.read_text())), frame
