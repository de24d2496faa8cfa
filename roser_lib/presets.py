"""The paper's variants (*presets*) and the *scales* they run at, as overrides of the base config.

A *preset* is the paper's name for a variant (``sac``, ``sac+os``, ``roser`` ...). Every preset is
built from the same base config (``roser_lib.config.Config``) at a given *scale* and differs from
``sac`` only in the fields that define its components, so an ablation is literally a one-field
diff (``roser_lib.config.diff``). This module is only that data and :func:`preset`, which applies
it; the fields, their checks and the override machinery are ``roser_lib.config``'s, which also
re-exports every name here (``from roser_lib.config import preset`` keeps working).

Scales:

* ``paper``: the paper's hyperparameter tables (Appendix "Hyperparameters").
* ``demo``: small enough that a CPU learner sees learning within minutes: hidden width 64, one
  residual block, batch 64, replay ratio 1, 2k warm-up steps, and learning rate 3e-4 (SAC's
  original value) instead of the paper's 1e-4, because demo runs are 10-100x shorter than the
  paper's 500k agent steps and at 1e-4 SAC does not learn Pendulum within 10k steps (measured:
  ``bench/sac_learning.py``). With R the encoder gets one update every other agent step
  (``rep.replay_ratio`` 0.5: bursts of 125 every 250 steps, where the paper has 250), so that a
  50k-step ``roser`` run fits in 15 minutes on one CPU core (``bench/components.py --roser-50k``).
  Every preset gets the same scale changes, so the components, the thing the book compares, are
  exactly the paper's.
* ``fidelity``: ``demo`` with the networks and batches widened to 256 (actor, critic, encoder
  hidden, zs and zsa 256, za 128, batch 256 for the RL and the encoder updates): the scale of the
  cpu-dmc study, chosen by SAC fidelity rather than by whether components help (issue 9). It is
  the smallest width tested at which our SAC's 5-seed mean at 100k env steps lies inside the
  published range on both locomotion tasks (walker-walk and cheetah-run): on walker-walk width 64
  (``demo``; 2 seeds, when issue 9 was filed) and width 128 (``studies/pilot-w128.toml``, 5 seeds)
  end below it (``roser_lib.fidelity``, ``bench/sac_fidelity.py``, ``data/runs/cpu-dmc/README.md``,
  "Pilot and scale"). Sizes only; budgets and learning rates are demo's.
* ``smoke``: seconds; numbers are meaningless. Used by tests, CI and nbval.
"""
from __future__ import annotations

import difflib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .config import Config

SCALES = ("paper", "fidelity", "demo", "smoke")

# Each preset: the component fields it sets, nothing else.
_OS = {"net.backbone": "simba", "net.rsnorm": True}
_R = {"rep.kind": "mrq"}
_RSTAR = {"rep.kind": "mrq", "rep.bypass": True}
_ER_P = {"replay.rule": "relo"}
_ER_U2P = {"replay.rule": "relo", "replay.alpha_schedule": "u2p"}
_DDPG = {"agent.algo": "ddpg"}

PRESETS: dict[str, dict[str, Any]] = {
    "sac": {},
    "sac+r": {**_R},
    "sac+os": {**_OS},
    "sac+er": {**_ER_P},
    "naive-stack": {**_OS, **_R, **_ER_P},
    "roser": {**_OS, **_RSTAR, **_ER_U2P},
    "sac+os+r": {**_OS, **_R},
    "sac+os+rstar": {**_OS, **_RSTAR},
    "roser(p)": {**_OS, **_RSTAR, **_ER_P},
    "sac+rstar": {**_RSTAR},
    "sac+er(u2p)": {**_ER_U2P},
    "sac+os+er": {**_OS, **_ER_P},
    # the replay comparison, all on SAC+OS+R-star (paper appendix "Analysis of ER"); its uniform and
    # relo members are sac+os+rstar and roser(p) (see PRESET_ALIASES)
    "sac+os+rstar+per": {**_OS, **_RSTAR, "replay.rule": "per"},
    "sac+os+rstar+lap": {**_OS, **_RSTAR, "replay.rule": "lap"},
    "sac+os+rstar+laber": {**_OS, **_RSTAR, "replay.rule": "laber"},
    "ddpg": {**_DDPG},
    "ddpg+naive-stack": {**_DDPG, **_OS, **_R, **_ER_P},
    "ddpg+roser": {**_DDPG, **_OS, **_RSTAR, **_ER_U2P},
}

# Presets that are the same config as another preset under a second name (the paper names them
# in two tables). Resolved by :func:`preset`, so a sweep trains each config once.
PRESET_ALIASES: dict[str, str] = {
    "sac+os+rstar+uniform": "sac+os+rstar",
    "sac+os+rstar+relo": "roser(p)",
}


def canonical_preset(name: str) -> str:
    """The preset a name stands for: itself, or the preset an alias (:data:`PRESET_ALIASES`) names."""
    name = PRESET_ALIASES.get(name, name)
    if name not in PRESETS:
        choices = list(PRESETS) + list(PRESET_ALIASES)
        close = difflib.get_close_matches(name, choices, n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise ValueError(f"unknown preset {name!r}.{hint} Valid presets: {', '.join(choices)}")
    return name


# What each scale changes relative to the paper's tables: sizes and budgets only, never methods.
_DEMO: dict[str, Any] = {
    "run.total_agent_steps": 50_000, "run.eval_every": 2_500, "run.eval_episodes": 5,
    "run.log_every": 500, "run.checkpoint_every": 10_000,
    "agent.batch_size": 64, "agent.replay_ratio": 1, "agent.warmup_steps": 2_000,
    "agent.buffer_size": 200_000, "agent.actor_lr": 3e-4, "agent.critic_lr": 3e-4,
    "agent.temperature_lr": 3e-4,
    "net.critic_hidden": 64, "net.actor_hidden": 64, "net.critic_blocks": 1,
    "rep.zs_dim": 64, "rep.za_dim": 32, "rep.zsa_dim": 64, "rep.hidden": 64,
    "rep.batch_size": 64, "rep.lr": 3e-4, "rep.replay_ratio": 0.5,
}
SCALE_OVERRIDES: dict[str, dict[str, Any]] = {
    "paper": {},
    # demo's budgets and learning rates, sizes widened (see the module docstring)
    "fidelity": {**_DEMO, "agent.batch_size": 256, "net.critic_hidden": 256, "net.actor_hidden": 256,
                 "rep.zs_dim": 256, "rep.za_dim": 128, "rep.zsa_dim": 256, "rep.hidden": 256,
                 "rep.batch_size": 256},
    "demo": _DEMO,
    "smoke": {
        "run.total_agent_steps": 300, "run.eval_every": 150, "run.eval_episodes": 1,
        "run.log_every": 50, "run.checkpoint_every": 100,
        "agent.batch_size": 16, "agent.replay_ratio": 1, "agent.warmup_steps": 100,
        "agent.buffer_size": 10_000,
        "net.critic_hidden": 16, "net.actor_hidden": 16, "net.critic_blocks": 1,
        "rep.zs_dim": 8, "rep.za_dim": 8, "rep.zsa_dim": 8, "rep.hidden": 16,
        "rep.batch_size": 16, "rep.update_every": 50,
    },
}


def preset(name: str, scale: str = "demo", env: str | None = None, seed: int | None = None, **overrides: Any) -> Config:
    """The config of the paper's variant ``name`` (or an alias of it) at ``scale``.

    ``env`` and ``seed`` are the same as the overrides ``run.env`` and ``run.seed``; giving one
    field two different values is an error.

    >>> cfg = preset("roser", "smoke", env="gym:Pendulum-v1", seed=1, total_agent_steps=500)
    """
    # imported here, not at the top: roser_lib.config imports this module to re-export its names
    from .config import Config, coerce, resolve_key, with_overrides

    name = canonical_preset(name)
    if scale not in SCALES:
        raise ValueError(f"unknown scale {scale!r}; valid choices: {', '.join(SCALES)}")
    base = with_overrides(Config(), {**SCALE_OVERRIDES[scale], **PRESETS[name], "run.exp_name": name})
    given = dict(overrides)
    for key, value in (("run.env", env), ("run.seed", seed)):
        if value is None:
            continue
        for raw, other in overrides.items():
            if resolve_key(raw) == key and coerce(key, other) != coerce(key, value):
                raise ValueError(f"{key} is given twice: {key.split('.')[1]}={value!r} and {raw}={other!r}")
        given[key] = value
    return with_overrides(base, given)
