"""What a finished run keeps: ``agent.pt``, and the trained policy rebuilt from it.

``agent.pt`` (per seed folder) holds what acting needs and nothing else: the actor, the RSNorm
statistics and (with R) the encoder of ONE seed, the run's config, the env's dimensions and the
discount. Critics, optimisers and the replay buffer are left out: they serve only training,
which a finished run does not resume. Read with ``torch.load(weights_only=True)``.

``load_agent(run_dir)`` rebuilds a 1-seed :class:`roser_lib.agent.Agent` from it and returns a
:class:`TrainedPolicy`; ``python -m roser_lib eval RUN_DIR [--episodes N] [--video FILE.mp4]``
runs it (:func:`evaluate_policy`), rendering with MuJoCo's headless EGL (or OSMesa) backend.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config, with_overrides
from .rundir import AGENT, AGENT_FORMAT, load_checkpoint, save_checkpoint

POLICY_MODULES = ("norm", "actor", "encoder")  # the agent attributes acting uses
GL_HELP = ("rendering needs a headless OpenGL backend for MuJoCo: MUJOCO_GL=egl (Debian: apt-get install "
           "libegl1) or MUJOCO_GL=osmesa (apt-get install libosmesa6)")


def _member_slice(state: dict, k: int, n: int, what: str) -> dict:
    """Member ``k`` of an ``n``-member module's state dict (every tensor has the member axis first)."""
    out = {}
    for name, t in state.items():
        if t.dim() == 0 or t.shape[0] != n:
            raise ValueError(f"{what}.{name} has shape {tuple(t.shape)}: no member axis of size {n} to slice")
        out[name] = t[k:k + 1].detach().cpu().clone()
    return out


def save_agent(path: str | Path, agent, member: int = 0) -> None:
    """Write seed ``agent.seeds[member]``'s acting networks and config to ``path`` (``agent.pt``)."""
    n = agent.n_members
    seed = agent.seeds[member]
    modules = {}
    for name in POLICY_MODULES:
        module = getattr(agent, name, None)
        if module is not None:
            modules[name] = _member_slice(module.state_dict(), member, n, name)
    cfg = with_overrides(agent.cfg, {"run.seed": seed})
    save_checkpoint(path, {"config": cfg.to_dict(), "seed": seed, "obs_dim": agent.obs_dim, "act_dim": agent.act_dim,
                           "discount": float(agent.discount), "modules": modules}, fmt=AGENT_FORMAT)


@dataclass
class TrainedPolicy:
    """A trained seed's policy: ``act(obs)`` maps one observation to one action in [-1, 1]."""

    config: Config
    agent: object  # roser_lib.agent.Agent with one member
    path: Path

    @property
    def seed(self) -> int:
        return self.config.run.seed

    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        return self.agent.act(np.asarray(obs, dtype=np.float32), deterministic=deterministic)


def load_agent(run_dir: str | Path, device: str = "cpu") -> TrainedPolicy:
    """Rebuild the trained policy of a finished run folder (its ``agent.pt``)."""
    import torch

    from .agent import Agent

    run_dir = Path(run_dir)
    path = run_dir / AGENT if run_dir.is_dir() or not run_dir.suffix else run_dir
    if not path.exists():
        hint = (" (the folder holds seed*/ folders: pass one of them)" if any(run_dir.glob("seed*/agent.pt"))
                else "; only finished runs keep one")
        raise FileNotFoundError(f"{path} does not exist{hint}")
    data = load_checkpoint(path, fmt=AGENT_FORMAT)
    cfg = Config.from_dict(data["config"])
    agent = Agent(cfg, int(data["obs_dim"]), int(data["act_dim"]), float(data["discount"]), torch.device(device),
                  seeds=[int(data["seed"])])
    for name, state in data["modules"].items():
        getattr(agent, name).load_state_dict(state)
    return TrainedPolicy(cfg, agent, path)


def evaluate_policy(policy: TrainedPolicy, episodes: int = 1, seed: int | None = None, video: str | Path | None = None,
                    fps: int = 30, max_steps: int | None = None) -> list[float]:
    """Returns of ``episodes`` deterministic episodes; episode k is reset with seed ``seed + k``
    (default ``run.seed + 10_000``, the trainer's evaluation seeds). ``video``: an mp4 of every
    agent step (imageio with imageio-ffmpeg; software rendering costs ~0.4 s a frame on a slow
    CPU). ``max_steps`` cuts each episode after that many agent steps (a short clip)."""
    from .envs import make_env

    cfg = policy.config
    if int(episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes!r}")
    if max_steps is not None and int(max_steps) < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps!r}")
    base = cfg.run.seed + 10_000 if seed is None else int(seed)
    writer = _video_writer(video, fps) if video is not None else None
    kwargs = {"render_mode": "rgb_array"} if writer is not None else {}
    env = make_env(cfg.run.env, base, action_repeat=cfg.run.action_repeat, **kwargs)
    returns = []
    try:
        for k in range(int(episodes)):
            obs, _ = env.reset(seed=base + k)
            if writer is not None:
                writer.append_data(_frame(env))
            done, total = False, 0.0
            steps = 0
            while not done:
                obs, reward, terminated, truncated, _ = env.step(policy.act(obs))
                total += float(reward)
                steps += 1
                done = terminated or truncated or (max_steps is not None and steps >= max_steps)
                if writer is not None:
                    writer.append_data(_frame(env))
            returns.append(total)
    finally:
        if writer is not None:
            writer.close()
        env.close()
    return returns


def _frame(env) -> np.ndarray:
    try:
        frame = env.render()
    except Exception as err:  # dm_control / mujoco raise backend-specific errors without a display
        raise RuntimeError(f"{GL_HELP} (MUJOCO_GL={os.environ.get('MUJOCO_GL', 'unset')}; {type(err).__name__}: "
                           f"{err})") from err
    if frame is None:
        raise RuntimeError(f"the env rendered nothing (render_mode rgb_array unsupported?); {GL_HELP}")
    return np.asarray(frame, dtype=np.uint8)


def _video_writer(path: str | Path, fps: int):
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (imageio's mp4 backend)
    except ImportError as err:
        raise ImportError(f"--video needs imageio and imageio-ffmpeg ({err}); install with: "
                          "pip install imageio-ffmpeg==0.8.1") from err
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return imageio.get_writer(str(path), fps=int(fps), codec="libx264", macro_block_size=1)

