"""Parameter counts: measured from the built networks and predicted from the layer formulas.

``Linear(i, o)`` has ``i*o + o`` parameters, an affine ``LayerNorm(h)`` has ``2h``. The two
columns must agree; ``python -m roser_lib params`` prints both.
"""
from __future__ import annotations

import pandas as pd

from .config import Config
from .presets import preset


def _linear(i: int, o: int) -> int:
    return i * o + o


def _trunk(backbone: str, in_dim: int, hidden: int, blocks: int) -> int:
    if backbone == "mlp":
        return _linear(in_dim, hidden) + _linear(hidden, hidden)
    block = 2 * hidden + _linear(hidden, 4 * hidden) + _linear(4 * hidden, hidden)
    return _linear(in_dim, hidden) + blocks * block + 2 * hidden


def _embedding(backbone: str, in_dim: int, hidden: int, out_dim: int, blocks: int) -> int:
    if backbone == "mlp":  # MR.Q: Linear - LN - ELU - Linear - LN - ELU - Linear (non-affine LNs)
        return _linear(in_dim, hidden) + _linear(hidden, hidden) + _linear(hidden, out_dim)
    return _trunk("simba", in_dim, hidden, blocks) + _linear(hidden, out_dim)


def expected_counts(cfg: Config, obs_dim: int, act_dim: int) -> dict[str, int]:
    n, r = cfg.net, cfg.rep
    uses_rep = r.kind == "mrq"
    actor_in = obs_dim if not uses_rep else r.zs_dim + (obs_dim if r.bypass else 0)
    critic_in = obs_dim + act_dim
    if uses_rep:
        critic_in = r.zsa_dim + (obs_dim + act_dim if r.bypass else 0) + (r.zs_dim if r.bypass_zs_in_critic else 0)
    heads = 2 if cfg.agent.algo == "sac" else 1  # mean and log-std heads for SAC
    counts = {
        "actor": _trunk(n.backbone, actor_in, n.actor_hidden, n.actor_blocks) + heads * _linear(n.actor_hidden, act_dim),
        "critic": 2 * (_trunk(n.backbone, critic_in, n.critic_hidden, n.critic_blocks) + _linear(n.critic_hidden, 1)),
    }
    if uses_rep:
        counts["encoder"] = (_embedding(n.backbone, obs_dim, r.hidden, r.zs_dim, r.blocks)
                             + _linear(act_dim, r.za_dim)
                             + _embedding(n.backbone, r.zs_dim + r.za_dim, r.hidden, r.zsa_dim, r.blocks)
                             + _linear(r.zsa_dim, 1 + r.zs_dim + r.reward_bins))
    return counts


def parameter_table(presets: list[str], env: str, scale: str = "paper") -> pd.DataFrame:
    """One row per preset and network: measured count, formula count, and whether they agree."""
    import torch

    from .agent import Agent
    from .envs import make_env

    probe = make_env(env, 0)
    obs_dim, act_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
    probe.close()
    rows = []
    for name in presets:
        cfg = preset(name, scale, env=env)
        measured = Agent(cfg, obs_dim, act_dim, 0.99, torch.device("cpu")).parameter_counts()
        for net, count in expected_counts(cfg, obs_dim, act_dim).items():
            rows.append({"preset": name, "env": env, "obs_dim": obs_dim, "act_dim": act_dim, "network": net,
                         "parameters": measured[net], "formula": count, "match": measured[net] == count})
    return pd.DataFrame(rows)
