"""One config object per run, as nested dataclasses (MR.Q/SimBa style).

Every hyperparameter is a field of one section (``run``, ``agent``, ``net``, ``rep``, ``replay``)
with its one-line meaning and its valid values; :data:`FIELDS` is that table, :func:`validate`
checks a config against it (and the rules between fields), :func:`with_overrides` applies
``{'section.field': value}`` changes, and :func:`diff` says in which fields two configs differ.
The paper's variants and the scales are ``roser_lib.presets`` (re-exported here: ``preset``,
``PRESETS``, ``SCALE_OVERRIDES`` ...); a field's type and range checks are ``roser_lib.fieldspec``.
"""
from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import typing
from dataclasses import dataclass, field, fields, replace
from typing import Any

from .fieldspec import FieldSpec, parse_value, range_error, type_error
# re-exported, so that `from roser_lib.config import preset` (chapters, tests, bench) keeps working
from .presets import PRESET_ALIASES, PRESETS, SCALE_OVERRIDES, SCALES, canonical_preset, preset  # noqa: F401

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


def _f(default: Any, help: str, valid: str | tuple | None = None, *, hashed: bool = True):
    """A config field with its one-line meaning and its valid values (checked by :func:`validate`).

    ``valid`` is an interval in the usual notation (``"(0, 1]"``, ``"[1, inf)"``) or a tuple of
    choices; ``None`` passes a field only when its annotation allows None. ``hashed=False`` marks
    a field that cannot change a run's results (added after runs existed), so it is left out of
    :meth:`Config.hash` and of the finished-run comparison.
    """
    return field(default=default, metadata={"help": help, "valid": valid, "hashed": hashed})


@dataclass
class RunConfig:
    """What to run and for how long. All step counts are agent steps (policy decisions)."""

    exp_name: str = _f("sac", "name of the variant, written to every log row (the preset's name)")
    env: str = _f("dmc:cartpole-swingup", "environment name, <suite>:<id> (python -m roser_lib envs)")
    seed: int = _f(0, "seed of the run (networks, replay, env resets; evaluation uses seed + 10000)", "[0, inf)")
    total_agent_steps: int = _f(500_000, "length of the run in agent steps", "[1, inf)")
    action_repeat: int | None = _f(None, "env frames per agent step; None: the suite's default (DMC 2, Gym 1)",
                                   "[1, inf)")
    eval_every: int = _f(10_000, "agent steps between deterministic evaluations", "[1, inf)")
    eval_episodes: int = _f(10, "episodes per evaluation", "[1, inf)")
    log_every: int = _f(1_000, "agent steps between log rows (appended to log.csv at once)", "[1, inf)")
    checkpoint_every: int = _f(50_000, "agent steps between checkpoints (written at the next episode end)",
                               "[1, inf)")
    checkpoint_minutes: float = _f(30.0, "also checkpoint at the first episode end after this many minutes "
                                   "(0: off)", "[0, inf)", hashed=False)
    device: str = _f("auto", "torch device; auto: cuda when available", DEVICES)
    cpu_threads: int = _f(1, "torch threads on CPU; small RL networks run fastest single-threaded "
                          "(0: torch default)", "[0, inf)")
    tensorboard: bool = _f(False, "also log every log.csv metric to <out>/tensorboard (pip install tensorboard)",
                           hashed=False)


@dataclass
class AgentConfig:
    """The base algorithm (paper table "Backbone")."""

    algo: str = _f("sac", "base algorithm", ALGOS)
    discount: float | None = _f(None, "discount γ; None: TD-MPC2 heuristic from the episode length", "(0, 1)")
    actor_lr: float = _f(1e-4, "actor learning rate (AdamW)", "(0, inf)")
    critic_lr: float = _f(1e-4, "critic learning rate (AdamW)", "(0, inf)")
    temperature_lr: float = _f(1e-4, "learning rate of log α (SAC temperature)", "(0, inf)")
    weight_decay: float = _f(1e-2, "AdamW weight decay of actor and critic", "[0, inf)")
    adam_betas: tuple[float, float] = _f((0.9, 0.999), "AdamW (β1, β2), each in [0, 1)", "[0, 1)")
    tau: float = _f(5e-3, "Polyak rate of the target networks: θ̄ ← (1 - τ) θ̄ + τ θ", "(0, 1]")
    initial_temperature: float = _f(0.01, "SAC's initial temperature α0", "(0, inf)")
    target_entropy_per_action_dim: float = _f(-0.5, "target entropy per action dimension: H* = value * |A| "
                                              "(the paper prints |A|/2)")
    batch_size: int = _f(256, "RL batch size", "[1, inf)")
    replay_ratio: int = _f(2, "gradient updates per agent step", "[1, inf)")
    warmup_steps: int = _f(5_000, "uniform random-action agent steps before learning starts", "[0, inf)")
    buffer_size: int = _f(1_000_000, "replay capacity in transitions (at least the batch sizes)", "[1, inf)")
    ddpg_exploration_std: float = _f(0.1, "std of DDPG's Gaussian exploration noise", "[0, inf)")


@dataclass
class NetConfig:
    """Actor/critic networks. ``backbone='simba'`` plus ``rsnorm`` is the OS component."""

    backbone: str = _f("mlp", "actor/critic trunk: mlp (paper backbone) or simba (OS)", BACKBONES)
    rsnorm: bool = _f(False, "running-statistics observation normalisation (part of OS)")
    critic_hidden: int = _f(512, "critic hidden width", "[1, inf)")
    critic_blocks: int = _f(2, "critic residual blocks (simba only)", "[1, inf)")
    actor_hidden: int = _f(128, "actor hidden width", "[1, inf)")
    actor_blocks: int = _f(1, "actor residual blocks (simba only)", "[1, inf)")


@dataclass
class RepConfig:
    """MR.Q-style model-based representation (R) and the R-star bypass (paper table "R")."""

    kind: str = _f("none", "representation: none or mrq (R)", REPRESENTATIONS)
    bypass: bool = _f(False, "R-star: actor sees [zs, s], critic [zsa, s, a]")
    bypass_zs_in_critic: bool = _f(False, "R-star variant: critic also sees zs")
    zs_dim: int = _f(512, "state embedding width", "[1, inf)")
    za_dim: int = _f(256, "action embedding width (MR.Q's value; the paper's table prints 512)", "[1, inf)")
    zsa_dim: int = _f(512, "state-action embedding width (MR.Q's value; the paper's table prints 256)",
                      "[1, inf)")
    hidden: int = _f(512, "encoder hidden width", "[1, inf)")
    blocks: int = _f(1, "encoder residual blocks (with OS)", "[1, inf)")
    horizon: int = _f(5, "encoder unroll horizon H (agent steps)", "[1, inf)")
    update_every: int = _f(250, "agent steps between hard target copies + encoder bursts", "[1, inf)")
    replay_ratio: float = _f(1.0, "encoder updates per agent step: a burst is update_every * replay_ratio "
                             "updates", "(0, inf)")
    lr: float = _f(1e-4, "encoder learning rate (AdamW)", "(0, inf)")
    weight_decay: float = _f(1e-4, "encoder AdamW weight decay", "[0, inf)")
    batch_size: int = _f(256, "encoder batch size (windows)", "[1, inf)")
    dynamics_weight: float = _f(1.0, "weight of the latent dynamics loss", "[0, inf)")
    reward_weight: float = _f(0.1, "weight of the two-hot reward loss", "[0, inf)")
    terminal_weight: float = _f(0.1, "weight of the terminal loss", "[0, inf)")
    reward_bins: int = _f(65, "two-hot reward bins", "[2, inf)")
    reward_range: float = _f(10.0, "bins at symexp(linspace(-range, range, bins))", "(0, inf)")

    @property
    def burst_updates(self) -> int:
        """Encoder updates per burst: ``update_every * replay_ratio`` (paper 250, demo 125)."""
        return max(1, round(self.update_every * self.replay_ratio))


@dataclass
class ReplayConfig:
    """Experience replay (ER) and the U2P schedule (paper table "ER")."""

    rule: str = _f("uniform", "sampling rule; per/lap/relo store priorities", REPLAY_RULES)
    alpha_schedule: str = _f("constant", "priority exponent schedule: constant or u2p (uniform to "
                             "prioritised)", ALPHA_SCHEDULES)
    alpha: float | None = _f(None, "priority exponent α (the final one under u2p); None: the rule's "
                             "default (per 0.6, lap/relo 0.4)", "[0, inf)")
    u2p_start_frac: float = _f(0.2, "U2P: fraction of the learning phase where α starts to rise", "[0, 1]")
    u2p_end_frac: float = _f(0.8, "U2P: fraction of the learning phase where α reaches its final value",
                             "[0, 1]")
    is_weights: bool | None = _f(None, "importance-sampling weights; None: PER uses them, the others do not")
    per_beta0: float = _f(0.4, "PER: initial IS exponent β, annealed to 1", "[0, 1]")
    per_eps: float = _f(1e-6, "PER: priority offset |δ| + eps", "(0, inf)")
    relo_eps: float = _f(0.01, "ReLo: priority offset max(L_on - L_ho, 0) + eps", "(0, inf)")
    laber_factor: int = _f(4, "LaBER: large batch = factor * batch_size", "[1, inf)")
    critic_loss: str = _f("auto", "critic loss; auto: Huber while α > 0 (or LAP), MSE otherwise",
                          CRITIC_LOSSES)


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
        """Short content hash of the resolved config (recorded in every manifest). Fields marked
        ``hashed=False`` (checkpoint timing, TensorBoard) cannot change results and are left out."""
        d = self.to_dict()
        for key in UNHASHED:
            sec, name = key.split(".")
            d[sec].pop(name)
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]

    def __str__(self) -> str:
        rows = flatten(self)
        width = max(len(k) for k in rows)
        return "\n".join(f"{k:<{width}}  {v!r}" for k, v in rows.items())

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Config":
        """Rebuild a config from :meth:`to_dict` output (e.g. a run's ``config.json``): unknown
        fields, wrong types and out-of-range values are errors; missing fields get defaults."""
        if not isinstance(d, dict):
            raise ValueError(f"a config must be a JSON object of sections, got {type(d).__name__}")
        sections = {f.name: f for f in fields(cls)}
        unknown = set(d) - set(sections)
        if unknown:
            raise ValueError(f"unknown config sections {sorted(unknown)}; valid: {list(sections)}")
        overrides = {}
        for name, given in d.items():
            if not isinstance(given, dict):
                raise ValueError(f"config section {name!r} must be an object, got {given!r}")
            known = {g.name for g in fields(sections[name].default_factory)}  # type: ignore[misc]
            bad = set(given) - known
            if bad:
                raise ValueError(f"unknown config fields {sorted(bad)} in section {name!r}; valid: {sorted(known)}")
            overrides.update({f"{name}.{k}": v for k, v in given.items()})
        return with_overrides(cls(), overrides)


# ------------------------------------------------------------------------- field table, checks

def _field_specs() -> dict[str, FieldSpec]:
    specs = {}
    for sec in fields(Config):
        sub = sec.default_factory  # type: ignore[misc]
        hints = typing.get_type_hints(sub)
        for f in fields(sub):
            specs[f"{sec.name}.{f.name}"] = FieldSpec(
                f"{sec.name}.{f.name}", hints[f.name], f.default, f.metadata.get("help", ""),
                f.metadata.get("valid"), f.metadata.get("hashed", True))
    return specs


FIELDS: dict[str, FieldSpec] = _field_specs()
UNHASHED = tuple(k for k, s in FIELDS.items() if not s.hashed)


def field_help() -> str:
    """Every field as ``section.field  type  default  valid  meaning`` (the ``--set`` help)."""
    rows = [(s.key, s.type_name, repr(s.default), s.valid_text, s.help) for s in FIELDS.values()]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join(f"  {k:<{widths[0]}}  {t:<{widths[1]}}  {d:<{widths[2]}}  {h}" + (f" (valid: {v})" if v else "")
                     for k, t, d, v, h in rows)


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


def validate(cfg: Config) -> Config:
    """Check every field's type and range (:data:`FIELDS`) and the cross-field rules; raise a
    ValueError naming the field, the value and what is valid. :func:`train` calls it first."""
    for key, value in flatten(cfg).items():
        spec = FIELDS[key]
        err = type_error(spec, value) or range_error(spec, value)
        if err:
            raise ValueError(err)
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
    if not cfg.replay.u2p_start_frac < cfg.replay.u2p_end_frac:
        raise ValueError(
            f"need 0 <= replay.u2p_start_frac < replay.u2p_end_frac <= 1, got "
            f"{cfg.replay.u2p_start_frac} and {cfg.replay.u2p_end_frac}"
        )
    batches = {"agent.batch_size": cfg.agent.batch_size}
    if cfg.rep.kind != "none":
        batches["rep.batch_size"] = cfg.rep.batch_size
    for name, size in batches.items():
        if cfg.agent.buffer_size < size:
            raise ValueError(f"agent.buffer_size={cfg.agent.buffer_size} is smaller than {name}={size}: "
                             "a batch could never be drawn from it")
    return cfg


def _leaf_index() -> dict[str, list[str]]:
    idx: dict[str, list[str]] = {}
    for key in FIELDS:
        idx.setdefault(key.split(".")[1], []).append(key)
    return idx


def resolve_key(key: str) -> str:
    """Map ``'batch_size'``-style or ``'agent.batch_size'``-style names to the dotted field name."""
    if key in FIELDS:
        return key
    leaves = _leaf_index()
    if key in leaves:
        if len(leaves[key]) > 1:
            raise ValueError(f"config field {key!r} is ambiguous; name one of {', '.join(leaves[key])}")
        return leaves[key][0]
    close = difflib.get_close_matches(key, list(FIELDS) + list(leaves), n=3)
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    raise ValueError(f"unknown config field {key!r}.{hint} Run `python -m roser_lib presets --fields` for all fields.")


def coerce(key: str, value: Any) -> Any:
    """Convert ``value`` (a CLI string, a JSON value, a Python value) to field ``key``'s type.

    Strings are parsed ("1e5" into an int field is 100000, "none" is None where allowed); an
    integral float into an int field becomes an int, an int into a float field a float, a list
    into a tuple field a tuple. Anything that does not fit raises a ValueError naming the field,
    the value and the expected type (``agent.batch_size='abc': expected int``).
    """
    return parse_value(FIELDS[resolve_key(key)], value)


def with_overrides(cfg: Config, overrides: dict[str, Any]) -> Config:
    """Return a copy of ``cfg`` with ``{'section.field' or 'field': value}`` applied and validated.

    Every value is converted by :func:`coerce`; naming one field twice (``seed`` and ``run.seed``)
    with different values is an error rather than a silent choice.
    """
    resolved: dict[str, tuple[str, Any]] = {}
    for raw_key, value in overrides.items():
        key = resolve_key(raw_key)
        value = coerce(key, value)
        if key in resolved and resolved[key][1] != value:
            first, before = resolved[key]
            raise ValueError(f"{key} is given twice: {first}={before!r} and {raw_key}={value!r}")
        resolved[key] = (raw_key, value)
    sections = {f.name: getattr(cfg, f.name) for f in fields(cfg)}
    by_section: dict[str, dict[str, Any]] = {}
    for key, (_, value) in resolved.items():
        sec, name = key.split(".")
        by_section.setdefault(sec, {})[name] = value
    for sec, values in by_section.items():
        sections[sec] = replace(sections[sec], **values)
    return validate(Config(**sections))
