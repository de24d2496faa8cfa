"""Deterministic evaluation of a trained agent, all of its seeds at once.

Why a module of its own: the trainer calls it every ``run.eval_every`` agent steps, and chapters
and exercises call it on a loaded agent (``roser_lib.trainer.evaluate`` re-exports it). The
trainer's numbered detail 6: the policy acts with ``tanh(mean)``, on an env of its own per seed,
and episode ``k`` of evaluation ``i`` is reset with seed ``seed + 10_000 + i * eval_episodes + k``
(the caller passes each seed's first reset seed as ``seed_bases``).
"""
from __future__ import annotations

import numpy as np

from .agent import Agent


def evaluate_members(agent: Agent, envs: list, episodes: int, seed_bases: list[int]) -> list[dict[str, float] | None]:
    """Deterministic evaluation of every seed on its own env, the K envs stepped together (one
    batched forward pass per step); a seed whose episodes are done waits. Returns one dict per
    seed: mean return and (where the task reports it) success rate. An env given as None (a seed
    retired after diverging) is not evaluated and gets None; a seed whose action is not finite stops
    there with return NaN (the trainer then retires it), before the simulator sees the action."""
    k = len(envs)
    returns, successes = [[] for _ in range(k)], [[] for _ in range(k)]
    episode = [episodes if env is None else 0 for env in envs]
    total, success = [0.0] * k, [None] * k
    live = next(i for i, env in enumerate(envs) if env is not None)
    obs = [env.reset(seed=base)[0] if env is not None else None for env, base in zip(envs, seed_bases)]
    obs = [o if o is not None else np.zeros_like(obs[live]) for o in obs]  # a retired seed's row is ignored
    while any(e < episodes for e in episode):
        actions = agent.act(np.stack(obs), deterministic=True)
        for i, env in enumerate(envs):
            if episode[i] >= episodes:
                continue
            if not np.isfinite(actions[i]).all():  # a diverged policy: NaN result, the simulator never sees it
                returns[i], successes[i], episode[i] = [float("nan")], [], episodes
                continue
            obs[i], reward, terminated, truncated, info = env.step(actions[i])
            total[i] += float(reward)
            if "success" in info:
                success[i] = bool(info["success"]) or bool(success[i])
            if terminated or truncated:
                returns[i].append(total[i])
                if success[i] is not None:
                    successes[i].append(float(success[i]))
                episode[i] += 1
                total[i], success[i] = 0.0, None
                if episode[i] < episodes:
                    obs[i], _ = env.reset(seed=seed_bases[i] + episode[i])
    out = []
    for env, r, s in zip(envs, returns, successes):
        if env is None:
            out.append(None)
            continue
        result = {"eval_return": float(np.mean(r))}
        if s:
            result["eval_success"] = float(np.mean(s))
        out.append(result)
    return out


def evaluate(agent: Agent, env, episodes: int, seed_base: int) -> dict[str, float]:
    """Deterministic evaluation of a 1-seed agent: mean return and (where reported) success rate."""
    return evaluate_members(agent, [env], episodes, [seed_base])[0]
