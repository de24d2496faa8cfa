"""One config object per run, as nested dataclasses (MR.Q/SimBa style).

A *preset* is the paper's name for a variant (``sac``, ``sac+os``, ``roser`` ...). Every preset is
built from the same base config at a given *scale* and differs from ``sac`` only in the fields that
define its components, so an ablation is literally a one-field diff (:func:`diff`).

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
* ``smoke``: seconds; numbers are meaningless. Used by tests, CI and nbval.
"""
from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
from dataclasses import dataclass, field, fields, replace
from typing import Any

SCALES = ("paper", "demo", "smoke")
ALGOS = ("sac", "ddpg")
BACKBONES = ("mlp", "simba")
REPRESENTATIONS = ("none", "mrq")
REPLAY_RULES = ("uniform", "per", "lap", "laber", "relo")
PRIORITISED_RULES = ("per", "lap", "relo")  # rules that store priorities in the buffer
ALPHA_SCHEDULES = ("constant", "u2p")
CRITIC_LOSSES = ("auto", "mse", "huber")
DEVICES = ("auto", "cpu", "cuda")

# The exponent each rule uses when `replay.alpha` is left as None (spec section 6).
DEFAULT_PRIORITY_ALPHA = {"uniform": 0.0, "per": 0.6, "lap": 0.4, "laber": 0.0, "relo": 0.4}


@dataclass
class RunConfig:
    """What to run and for how long. All step counts are agent steps (policy decisions)."""

    exp_name: str = "sac"
    env: str = "dmc:cartpole-swingup"
    seed: int = 0
    total_agent_steps: int = 500_000
    action_repeat: int | None = None  # None: the suite's default (DMC 2, Gym 1)
    eval_every: int = 10_000
    eval_episodes: int = 10
    log_every: int = 1_000
    checkpoint_every: int = 50_000  # a checkpoint is written at the first episode end past this
    device: str = "auto"
    cpu_threads: int = 1  # torch threads on CPU; small RL networks run fastest single-threaded (0: torch default)


@dataclass
class AgentConfig:
    """The base algorithm (paper table "Backbone")."""

    algo: str = "sac"
    discount: float | None = None  # None: TD-MPC2 heuristic from the episode length
    actor_lr: float = 1e-4
    critic_lr: float = 1e-4
    temperature_lr: float = 1e-4
    weight_decay: float = 1e-2
    adam_betas: tuple[float, float] = (0.9, 0.999)
    tau: float = 5e-3
    initial_temperature: float = 0.01
    target_entropy_per_action_dim: float = -0.5  # H* = -|A|/2 (the paper prints |A|/2)
    batch_size: int = 256
    replay_ratio: int = 2  # gradient updates per agent step
    warmup_steps: int = 5_000  # random-action agent steps before learning starts
    buffer_size: int = 1_000_000
    ddpg_exploration_std: float = 0.1


@dataclass
class NetConfig:
    """Actor/critic networks. ``backbone='simba'`` plus ``rsnorm`` is the OS component."""

    backbone: str = "mlp"
    rsnorm: bool = False
    critic_hidden: int = 512
    critic_blocks: int = 2  # residual blocks when backbone is simba
    actor_hidden: int = 128
    actor_blocks: int = 1


@dataclass
class RepConfig:
    """MR.Q-style model-based representation (R) and the R-star bypass (paper table "R")."""

    kind: str = "none"
    bypass: bool = False  # R-star: actor [zs, s], critic [zsa, s, a]
    bypass_zs_in_critic: bool = False
    zs_dim: int = 512
    za_dim: int = 256  # MR.Q's value; the paper's table prints 512 (swapped with zsa)
    zsa_dim: int = 512  # MR.Q's value; the paper's table prints 256
    hidden: int = 512
    blocks: int = 1
    horizon: int = 5
    update_every: int = 250  # agent steps between hard target copies + encoder bursts
    replay_ratio: float = 1.0  # encoder updates per agent step: a burst is update_every * replay_ratio updates
    lr: float = 1e-4
    weight_decay: float = 1e-4
    batch_size: int = 256
    dynamics_weight: float = 1.0
    reward_weight: float = 0.1
    terminal_weight: float = 0.1
    reward_bins: int = 65
    reward_range: float = 10.0  # bins at symexp(linspace(-range, range, bins))

    @property
    def burst_updates(self) -> int:
        """Encoder updates per burst: ``update_every * replay_ratio`` (paper 250, demo 125)."""
        return max(1, round(self.update_every * self.replay_ratio))


@dataclass
class ReplayConfig:
    """Experience replay (ER) and the U2P schedule (paper table "ER")."""

    rule: str = "uniform"
    alpha_schedule: str = "constant"
    alpha: float | None = None  # None: the rule's default exponent
    u2p_start_frac: float = 0.2
    u2p_end_frac: float = 0.8
    is_weights: bool | None = None  # None: PER uses them, the others do not
    per_beta0: float = 0.4
    per_eps: float = 1e-6
    relo_eps: float = 0.01
    laber_factor: int = 4
    critic_loss: str = "auto"  # auto: Huber while alpha > 0 (or LAP), MSE otherwise


@dataclass
class Config:
    run: RunConfig = field(default_factory=RunConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    net: NetConfig = field(default_factory=NetConfig)
    rep: RepConfig = field(default_factory=RepConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)

    # -- derived values (never stored, so they cannot disagree with the fields) --
    @property
    def prioritised(self) -> bool:
        return self.replay.rule in PRIORITISED_RULES

    @property
    def priority_alpha(self) -> float:
        a = self.replay.alpha
        return DEFAULT_PRIORITY_ALPHA[self.replay.rule] if a is None else a

    @property
    def use_is_weights(self) -> bool:
        w = self.replay.is_weights
        return self.replay.rule == "per" if w is None else w

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    def hash(self) -> str:
        """Short content hash of the resolved config (recorded in every manifest)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]

    def __str__(self) -> str:
        rows = flatten(self)
        width = max(len(k) for k in rows)
        return "\n".join(f"{k:<{width}}  {v!r}" for k, v in rows.items())

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Config":
        parts = {}
        for f in fields(cls):
            sub_cls = f.default_factory  # type: ignore[misc]
            known = {g.name for g in fields(sub_cls)}
            given = d.get(f.name, {})
            unknown = set(given) - known
            if unknown:
                raise ValueError(f"unknown config fields {sorted(unknown)} in section {f.name!r}; valid: {sorted(known)}")
            vals = dict(given)
            if "adam_betas" in vals:
                vals["adam_betas"] = tuple(vals["adam_betas"])
            parts[f.name] = sub_cls(**vals)
        cfg = cls(**parts)
        validate(cfg)
        return cfg


def flatten(cfg: Config) -> dict[str, Any]:
    """``{'section.field': value}`` for every field, in declaration order."""
    out = {}
    for sec in fields(cfg):
        sub = getattr(cfg, sec.name)
        for f in fields(sub):
            out[f"{sec.name}.{f.name}"] = getattr(sub, f.name)
    return out


def diff(a: Config, b: Config) -> dict[str, tuple[Any, Any]]:
    """The fields in which two configs differ: ``{'section.field': (value_in_a, value_in_b)}``."""
    fa, fb = flatten(a), flatten(b)
    return {k: (fa[k], fb[k]) for k in fa if fa[k] != fb[k]}


def _check_choice(name: str, value: Any, choices: tuple) -> None:
    if value not in choices:
        raise ValueError(f"{name}={value!r} is not valid; choose one of {', '.join(map(repr, choices))}")


def validate(cfg: Config) -> Config:
    """Raise a ValueError naming the conflict for combinations that make no sense."""
    _check_choice("agent.algo", cfg.agent.algo, ALGOS)
    _check_choice("net.backbone", cfg.net.backbone, BACKBONES)
    _check_choice("rep.kind", cfg.rep.kind, REPRESENTATIONS)
    _check_choice("replay.rule", cfg.replay.rule, REPLAY_RULES)
    _check_choice("replay.alpha_schedule", cfg.replay.alpha_schedule, ALPHA_SCHEDULES)
    _check_choice("replay.critic_loss", cfg.replay.critic_loss, CRITIC_LOSSES)
    _check_choice("run.device", cfg.run.device, DEVICES)
    if cfg.rep.bypass and cfg.rep.kind == "none":
        raise ValueError("rep.bypass=True (R-star) needs a representation to bypass: set rep.kind='mrq'")
    if cfg.rep.bypass_zs_in_critic and not cfg.rep.bypass:
        raise ValueError("rep.bypass_zs_in_critic=True only applies to the R-star bypass: set rep.bypass=True")
    if cfg.replay.alpha_schedule == "u2p" and not cfg.prioritised:
        raise ValueError(
            f"replay.alpha_schedule='u2p' schedules a priority exponent, but replay.rule={cfg.replay.rule!r} "
            f"stores no priorities; use one of {', '.join(PRIORITISED_RULES)}"
        )
    if cfg.replay.alpha is not None and not cfg.prioritised:
        raise ValueError(f"replay.alpha is set but replay.rule={cfg.replay.rule!r} has no priority exponent")
    if cfg.replay.is_weights and not cfg.prioritised:
        raise ValueError(f"replay.is_weights=True needs prioritised sampling; replay.rule={cfg.replay.rule!r}")
    if not 0 <= cfg.replay.u2p_start_frac < cfg.replay.u2p_end_frac <= 1:
        raise ValueError(
            f"need 0 <= replay.u2p_start_frac < replay.u2p_end_frac <= 1, got "
            f"{cfg.replay.u2p_start_frac} and {cfg.replay.u2p_end_frac}"
        )
    for name in ("run.total_agent_steps", "agent.batch_size", "agent.replay_ratio", "agent.buffer_size",
                 "rep.horizon", "rep.update_every", "run.eval_every", "run.eval_episodes", "run.log_every"):
        sec, key = name.split(".")
        if getattr(getattr(cfg, sec), key) <= 0:
            raise ValueError(f"{name} must be positive, got {getattr(getattr(cfg, sec), key)}")
    if cfg.rep.replay_ratio <= 0:
        raise ValueError(f"rep.replay_ratio must be positive, got {cfg.rep.replay_ratio}")
    if cfg.agent.warmup_steps < 0:
        raise ValueError(f"agent.warmup_steps must be >= 0, got {cfg.agent.warmup_steps}")
    return cfg


# ----------------------------------------------------------------------------------- presets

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
    # the replay comparison, all on SAC+OS+R-star (paper appendix "Analysis of ER")
    "sac+os+rstar+uniform": {**_OS, **_RSTAR, "replay.rule": "uniform"},
    "sac+os+rstar+per": {**_OS, **_RSTAR, "replay.rule": "per"},
    "sac+os+rstar+lap": {**_OS, **_RSTAR, "replay.rule": "lap"},
    "sac+os+rstar+laber": {**_OS, **_RSTAR, "replay.rule": "laber"},
    "sac+os+rstar+relo": {**_OS, **_RSTAR, "replay.rule": "relo"},
    "ddpg": {**_DDPG},
    "ddpg+naive-stack": {**_DDPG, **_OS, **_R, **_ER_P},
    "ddpg+roser": {**_DDPG, **_OS, **_RSTAR, **_ER_U2P},
}

# What each scale changes relative to the paper's tables: sizes and budgets only, never methods.
SCALE_OVERRIDES: dict[str, dict[str, Any]] = {
    "paper": {},
    "demo": {
        "run.total_agent_steps": 50_000, "run.eval_every": 2_500, "run.eval_episodes": 5,
        "run.log_every": 500, "run.checkpoint_every": 10_000,
        "agent.batch_size": 64, "agent.replay_ratio": 1, "agent.warmup_steps": 2_000,
        "agent.buffer_size": 200_000, "agent.actor_lr": 3e-4, "agent.critic_lr": 3e-4,
        "agent.temperature_lr": 3e-4,
        "net.critic_hidden": 64, "net.actor_hidden": 64, "net.critic_blocks": 1,
        "rep.zs_dim": 64, "rep.za_dim": 32, "rep.zsa_dim": 64, "rep.hidden": 64,
        "rep.batch_size": 64, "rep.lr": 3e-4, "rep.replay_ratio": 0.5,
    },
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


def _leaf_index() -> dict[str, list[str]]:
    idx: dict[str, list[str]] = {}
    for key in flatten(Config()):
        idx.setdefault(key.split(".")[1], []).append(key)
    return idx


def resolve_key(key: str) -> str:
    """Map ``'batch_size'``-style or ``'agent.batch_size'``-style names to the dotted field name."""
    dotted = flatten(Config())
    if key in dotted:
        return key
    leaves = _leaf_index()
    if key in leaves:
        if len(leaves[key]) > 1:
            raise ValueError(f"config field {key!r} is ambiguous; name one of {', '.join(leaves[key])}")
        return leaves[key][0]
    close = difflib.get_close_matches(key, list(dotted) + list(leaves), n=3)
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    raise ValueError(f"unknown config field {key!r}.{hint} Run `python -m roser_lib presets --fields` for all fields.")


def _coerce(key: str, value: Any, current: Any) -> Any:
    """Parse a CLI string into the type of the field it sets."""
    if not isinstance(value, str) or isinstance(current, str):
        return value
    low = value.strip().lower()
    if low in ("none", "null"):
        return None
    if isinstance(current, bool) or low in ("true", "false"):
        if low not in ("true", "false", "1", "0"):
            raise ValueError(f"{key}={value!r}: expected true or false")
        return low in ("true", "1")
    if isinstance(current, tuple):
        return tuple(float(v) for v in value.strip("()").split(","))
    try:
        number = float(value)
    except ValueError:
        return value  # a string-valued field that currently holds None
    return int(number) if isinstance(current, int) and number.is_integer() else number


def with_overrides(cfg: Config, overrides: dict[str, Any]) -> Config:
    """Return a copy of ``cfg`` with ``{'section.field' or 'field': value}`` applied and validated."""
    sections = {f.name: getattr(cfg, f.name) for f in fields(cfg)}
    current = flatten(cfg)
    for raw_key, value in overrides.items():
        key = resolve_key(raw_key)
        sec, name = key.split(".")
        sections[sec] = replace(sections[sec], **{name: _coerce(key, value, current[key])})
    return validate(Config(**sections))


def preset(name: str, scale: str = "demo", env: str | None = None, seed: int | None = None, **overrides: Any) -> Config:
    """The config of the paper's variant ``name`` at ``scale``.

    >>> cfg = preset("roser", "smoke", env="gym:Pendulum-v1", seed=1, total_agent_steps=500)
    """
    if name not in PRESETS:
        close = difflib.get_close_matches(name, PRESETS, n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise ValueError(f"unknown preset {name!r}.{hint} Valid presets: {', '.join(PRESETS)}")
    if scale not in SCALES:
        raise ValueError(f"unknown scale {scale!r}; valid choices: {', '.join(SCALES)}")
    base = {**SCALE_OVERRIDES[scale], **PRESETS[name], "run.exp_name": name}
    if env is not None:
        base["run.env"] = env
    if seed is not None:
        base["run.seed"] = seed
    base.update(overrides)
    return with_overrides(Config(), base)
