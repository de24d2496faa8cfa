"""The agent: SAC (or DDPG) with the ROSER components switched on and off by the config.

Seed vectorisation: one :class:`Agent` trains K seeds of one config at once. Every network
carries a leading member axis (actor and encoder ``n = K``, critics ``n = 2K`` member-major,
RSNorm statistics ``(K, dim)``, log-temperature ``(K,)``), every batch is ``(K, B, ...)`` and
every per-seed loss is a mean over its own batch; the K losses are *summed* before
``backward()``, so each seed gets exactly its single-seed gradient, and one fused AdamW per network
(elementwise) steps every seed as if it were alone. ``seeds=[s]`` (the default: ``cfg.run.seed``)
is the same code path with K = 1. Randomness is per seed (see :func:`stream_seed`): member k's
initial weights come from a CPU generator seeded from seed k (so they do not depend on the device
or on the other seeds), the actor's reparameterisation noise and DDPG's exploration noise from a
device generator of seed k (:attr:`Agent.noise_generators`), and replay sampling from seed k's
:attr:`Agent.replay_generators`, handed to the buffer by :meth:`Agent.make_buffer`.

One gradient update (:meth:`Agent.update`) runs, in this order (spec section 2), for all K seeds
at once:

1. sample a ``(K, B)`` batch: uniform, prioritised with the scheduled exponent, or LaBER's large
   batch; each seed from its own buffer row and generator;
2. critic target ``y = r + gamma (1 - terminated) (min_j Qbar_j(s', a') - alpha log pi(a'|s'))``
   with ``a' ~ pi(.|s')`` from the online actor (DDPG: the target actor, no entropy term), the min
   over each seed's own pair of target critics;
3. per-sample critic loss (MSE or Huber, :meth:`Agent.uses_huber`: Huber for LAP, and for ReLo,
   ER(P) and U2P while the priority exponent is > 0; PER keeps MSE with its IS weights), new
   priorities computed *before* the optimiser step and written to the buffer;
4. critic step, actor step, temperature step, Polyak averaging of the targets.

Schedules (:meth:`Agent.priority_alpha`): U2P counts the *learning phase* (spec section 7): its
``t`` starts at the end of the warm-up and its ``T`` is total minus warm-up, so the uniform phase
is the first ``u2p_start_frac`` of the updates. PER's beta keeps counting the whole run, as spec
section 6 says ("annealed 0.4 -> 1 over the run"); issue 9 changed only the U2P clock, and beta's
start value moves by only ``(1 - beta0) warmup / total`` (0.006 at paper scale).

Input features (spec sections 4-5): without R the networks see the (RSNorm-ed) observation;
naive R feeds the actor ``zs`` and the critic ``zsa``; R-star feeds the actor ``[zs, s]`` and the
critic ``[zsa, s, a]``. The encoder is frozen for every RL loss: its parameters have
``requires_grad=False`` except inside :meth:`Agent.encoder_burst`, so the actor's gradient flows
*through* the frozen ``zsa`` into the action and nowhere else.
"""
from __future__ import annotations

import copy
from contextlib import contextmanager

import numpy as np
import torch
import torch.nn.functional as F

from .config import Config
from .encoder import MRQEncoder, reward_bins, unroll_loss
from .networks import DeterministicActor, GaussianActor, RSNorm, TwinCritic, member_normal
from .replay import (ReplayBuffer, beta_schedule, lap_priority, laber_subsample, per_priority,
                     relo_priority, u2p_alpha)

RNG_STREAMS = ("init", "policy", "replay")


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("run.device='cuda' but torch sees no CUDA device; use 'auto' or 'cpu'")
    return torch.device(name)


def check_seeds(seeds) -> list[int]:
    """A non-empty list of distinct non-negative int seeds (a clear error otherwise)."""
    seeds = list(seeds)
    if not seeds or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0 for s in seeds):
        raise ValueError(f"seeds must be a non-empty list of non-negative ints, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct, got {seeds!r}")
    return [int(s) for s in seeds]


def stream_seed(seed: int, stream: str) -> int:
    """The 64-bit seed of one named random stream of one run seed (``numpy.random.SeedSequence``,
    so the streams of a seed are independent of each other and of the other seeds)."""
    if stream not in RNG_STREAMS:
        raise ValueError(f"unknown random stream {stream!r}; valid choices: {', '.join(RNG_STREAMS)}")
    sequence = np.random.SeedSequence(seed, spawn_key=(RNG_STREAMS.index(stream),))
    return int(sequence.generate_state(1, np.uint64)[0])


def seed_generators(seeds: list[int], stream: str, device: torch.device | str = "cpu") -> list[torch.Generator]:
    return [torch.Generator(device=device).manual_seed(stream_seed(s, stream)) for s in seeds]


def generator_states(generators: list[torch.Generator]) -> list[torch.Tensor]:
    """Generator states as uint8 CPU tensors (``get_state`` gives CPU tensors on every device)."""
    return [g.get_state() for g in generators]


def set_generator_states(generators: list[torch.Generator], states: list[torch.Tensor]) -> None:
    """Restore :func:`generator_states`. ``Generator.set_state`` takes only a CPU ByteTensor, also
    for a CUDA generator, so a state that was moved to a GPU is moved back first."""
    if len(states) != len(generators):
        raise ValueError(f"{len(states)} generator states for {len(generators)} generators")
    for g, state in zip(generators, states):
        g.set_state(torch.as_tensor(state).to(device="cpu", dtype=torch.uint8))


@contextmanager
def trainable(module: torch.nn.Module):
    """Temporarily unfreeze a module that is frozen by default (the encoder)."""
    module.requires_grad_(True)
    try:
        yield
    finally:
        module.requires_grad_(False)


def adamw(params, **kwargs) -> torch.optim.AdamW:
    """AdamW with the fused kernel: one pass over all tensors (CPU and CUDA). With small networks
    the default implementation's per-tensor Python loop costs more than the arithmetic. AdamW is
    elementwise, so the stacked members of a seed-vectorised agent step independently."""
    return torch.optim.AdamW(params, fused=True, **kwargs)


def _frozen_copy(module: torch.nn.Module) -> torch.nn.Module:
    target = copy.deepcopy(module)
    target.requires_grad_(False)
    return target


class Agent:
    """K seeds of one config (``seeds``; default ``[cfg.run.seed]``), trained together.

    Shapes: :meth:`act` and :meth:`observe` take ``(K, obs_dim)`` (a 1-agent also takes one
    ``(obs_dim,)`` observation, and :meth:`act` then returns one ``(act_dim,)`` action);
    :meth:`update` and :meth:`encoder_burst` return ``{metric: (K,) tensor}``.
    """

    def __init__(self, cfg: Config, obs_dim: int, act_dim: int, discount: float, device: torch.device,
                 seeds: list[int] | None = None):
        self.cfg, self.device, self.discount = cfg, torch.device(device), discount
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.seeds = check_seeds([cfg.run.seed] if seeds is None else seeds)
        k = self.n_members = len(self.seeds)
        self._retired: torch.Tensor | None = None  # (K,) bool once a member is retired (:meth:`retire`)
        a, n, r = cfg.agent, cfg.net, cfg.rep
        init = seed_generators(self.seeds, "init")  # CPU: the initial weights do not depend on the device
        self.noise_generators = seed_generators(self.seeds, "policy", self.device)
        self.replay_generators = seed_generators(self.seeds, "replay", self.device)
        self.norm = RSNorm(obs_dim, enabled=n.rsnorm, n_members=k).to(self.device)
        self.uses_rep = r.kind == "mrq"
        if self.uses_rep:
            self.encoder = MRQEncoder(obs_dim, act_dim, r, backbone=n.backbone, n=k, generators=init).to(self.device)
            self.encoder.requires_grad_(False)
            self.encoder_target = _frozen_copy(self.encoder)
            self.encoder_opt = adamw(self.encoder.parameters(), lr=r.lr, weight_decay=r.weight_decay,
                                     betas=a.adam_betas)
            self.bins = reward_bins(r.reward_bins, r.reward_range, device=self.device)
        actor_in = obs_dim if not self.uses_rep else r.zs_dim + (obs_dim if r.bypass else 0)
        critic_in = obs_dim + act_dim
        if self.uses_rep:
            critic_in = r.zsa_dim + (obs_dim + act_dim if r.bypass else 0) + (r.zs_dim if r.bypass_zs_in_critic else 0)
        actor_cls = GaussianActor if a.algo == "sac" else DeterministicActor
        self.actor = actor_cls(actor_in, act_dim, n.backbone, n.actor_hidden, n.actor_blocks, n=k,
                               generators=init).to(self.device)
        self.critic = TwinCritic(critic_in, n.backbone, n.critic_hidden, n.critic_blocks, n=2 * k,
                                 generators=init).to(self.device)
        self.critic_target = _frozen_copy(self.critic)
        self.actor_target = _frozen_copy(self.actor) if a.algo == "ddpg" else None
        opt = dict(betas=a.adam_betas, weight_decay=a.weight_decay)
        self.actor_opt = adamw(self.actor.parameters(), lr=a.actor_lr, **opt)
        self.critic_opt = adamw(self.critic.parameters(), lr=a.critic_lr, **opt)
        self.log_alpha = torch.full((k,), float(np.log(a.initial_temperature)), device=self.device,
                                    requires_grad=True)
        self.alpha_opt = adamw([self.log_alpha], lr=a.temperature_lr, betas=a.adam_betas, weight_decay=0.0)
        self.target_entropy = a.target_entropy_per_action_dim * act_dim

    def make_buffer(self, capacity: int) -> ReplayBuffer:
        """The replay buffer for these seeds: ``(K, capacity)`` storage, seed k sampled with
        seed k's replay generator."""
        return ReplayBuffer(self.obs_dim, self.act_dim, capacity, n_members=self.n_members, device=self.device,
                            prioritised=self.cfg.prioritised, generators=self.replay_generators)

    # ------------------------------------------------------------------ features
    def _zs(self, obs_n: torch.Tensor, target: bool = False) -> torch.Tensor | None:
        if not self.uses_rep:
            return None
        with torch.no_grad():
            return (self.encoder_target if target else self.encoder).zs(obs_n)

    def actor_input(self, obs_n: torch.Tensor, zs: torch.Tensor | None) -> torch.Tensor:
        if not self.uses_rep:
            return obs_n
        return torch.cat([zs, obs_n.expand(*zs.shape[:-1], -1)], -1) if self.cfg.rep.bypass else zs

    def critic_input(self, obs_n, zs, action, target: bool = False) -> torch.Tensor:
        if not self.uses_rep:
            return torch.cat([obs_n, action], -1)
        zsa = (self.encoder_target if target else self.encoder).zsa(zs, action)
        if not self.cfg.rep.bypass:
            return zsa
        lead = zsa.shape[:-1]
        parts = [zsa, obs_n.expand(*lead, -1), action.expand(*lead, -1)]
        if self.cfg.rep.bypass_zs_in_critic:
            parts.append(zs.expand(*lead, -1))
        return torch.cat(parts, -1)

    # ------------------------------------------------------------------ acting
    def _member_rows(self, obs, what: str) -> tuple[torch.Tensor, bool]:
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        single = x.dim() == 1 and self.n_members == 1
        if single:
            x = x.unsqueeze(0)
        if x.shape != (self.n_members, self.obs_dim):
            raise ValueError(f"{what} takes one observation per seed, shape ({self.n_members}, {self.obs_dim})"
                             + (f" or ({self.obs_dim},)" if self.n_members == 1 else "") + f"; got {tuple(x.shape)}")
        return x, single

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """One action per seed: ``(K, obs_dim) -> (K, act_dim)``; a 1-seed agent also maps one
        ``(obs_dim,)`` observation to one ``(act_dim,)`` action."""
        x, single = self._member_rows(obs, "act")
        obs_n = self.norm(x).unsqueeze(1)  # (K, 1, obs): a batch of one per seed
        action, _ = self.actor(self.actor_input(obs_n, self._zs(obs_n)), deterministic=deterministic,
                               noise_generators=self.noise_generators)
        if self.cfg.agent.algo == "ddpg" and not deterministic:
            noise = member_normal(tuple(action.shape), self.noise_generators, self.device)
            action = (action + self.cfg.agent.ddpg_exploration_std * noise).clamp(-1.0, 1.0)
        action = action[:, 0].cpu().numpy()
        return action[0] if single else action

    def observe(self, obs: np.ndarray) -> None:
        """Update RSNorm with the observations the agent acts on in training (never replay or eval):
        one ``(K, obs_dim)`` row per seed (or one ``(obs_dim,)`` observation for a 1-seed agent)."""
        x, _ = self._member_rows(obs, "observe")
        self.norm.update(x)

    # ------------------------------------------------------------------ replay schedule
    def priority_alpha(self, t: int, total: int) -> float:
        """The priority exponent at agent step ``t`` of ``total``. U2P counts the learning phase
        (spec section 7): ``u2p_alpha(t - warmup, total - warmup)``."""
        if not self.cfg.prioritised:
            return 0.0
        rp = self.cfg.replay
        if rp.alpha_schedule == "u2p":
            warmup = self.cfg.agent.warmup_steps
            return u2p_alpha(t - warmup, max(total - warmup, 1), alpha_final=self.cfg.priority_alpha,
                             start_frac=rp.u2p_start_frac, end_frac=rp.u2p_end_frac)
        return self.cfg.priority_alpha

    def uses_huber(self, priority_alpha: float) -> bool:
        """Huber or MSE critic loss (spec sections 6-7): LAP always Huber; ReLo, ER(P) and U2P Huber
        while the exponent is > 0; PER (and uniform, LaBER) MSE; ``replay.critic_loss`` overrides."""
        rule, loss = self.cfg.replay.rule, self.cfg.replay.critic_loss
        if loss != "auto":
            return loss == "huber"
        if rule == "lap":
            return True
        if rule == "per":
            return False
        return priority_alpha > 0

    # ------------------------------------------------------------------ one update
    def _pairs(self, q: torch.Tensor) -> torch.Tensor:
        """Critic output ``(2K, B)`` as ``(K, 2, B)``: each seed's twin pair."""
        return q.view(self.n_members, 2, -1)

    def _td(self, obs_n, next_obs_n, action, reward, terminated, holdout: bool = False):
        """Critic target ``y`` ``(K, B)``, the online ``zs`` of ``s`` and, for ReLo, the target
        critics' Q at ``(s, a)`` ``(K, 2, B)``.

        Each network runs once per update: ``s`` and ``s'`` share one online-encoder call, and the
        target critic evaluates ``(s', a')`` and the hold-out ``(s, a)`` as one batch of 2B.
        """
        n = reward.shape[-1]
        with torch.no_grad():
            zs = zs_next = zt = None
            if self.uses_rep:
                zs, zs_next = self.encoder.zs(torch.cat([obs_n, next_obs_n], -2)).split(n, -2)
                zt = self.encoder_target.zs(torch.cat([next_obs_n, obs_n], -2) if holdout else next_obs_n)
            policy = self.actor_target if self.actor_target is not None else self.actor
            next_action, next_log_prob = policy(self.actor_input(next_obs_n, zs_next),
                                                noise_generators=self.noise_generators)
            if holdout:
                q = self._pairs(self.critic_target(self.critic_input(
                    torch.cat([next_obs_n, obs_n], -2), zt, torch.cat([next_action, action], -2), target=True)))
                q_next, q_holdout = q[..., :n].min(1).values, q[..., n:]
            else:
                q_next, q_holdout = self._pairs(self.critic_target(
                    self.critic_input(next_obs_n, zt, next_action, target=True))).min(1).values, None
            if self.cfg.agent.algo == "sac":
                q_next = q_next - self.log_alpha.exp()[:, None] * next_log_prob
            return reward + self.discount * (1.0 - terminated) * q_next, zs, q_holdout

    def _laber_batch(self, buffer: ReplayBuffer, batch_size: int):
        """LaBER: 4B uniform draws per seed, |delta| under the current networks, sub-sample B in proportion."""
        big = buffer.gather(buffer.sample_uniform_indices(self.cfg.replay.laber_factor * batch_size))
        obs_n = self.norm(big.obs)
        y, zs, _ = self._td(obs_n, self.norm(big.next_obs), big.action, big.reward, big.terminated)
        with torch.no_grad():
            q = self._pairs(self.critic(self.critic_input(obs_n, zs, big.action)))
        pos, weights = laber_subsample(self.finite_for_retired((q - y[:, None]).abs().max(1).values), batch_size,
                                       getattr(buffer, "generators", None) or self.replay_generators)
        return big.subset(pos), y.gather(1, pos), weights

    def retire(self, member: int) -> None:
        """Member ``member`` diverged and the trainer retired it. It goes on computing (its NaNs reach
        no other member: members share no state), but what it hands to the replay buffer's checks
        (priorities, LaBER's |delta|) is 1 from now on, so those checks keep guarding the others."""
        if self._retired is None:
            self._retired = torch.zeros(self.n_members, dtype=torch.bool, device=self.device)
        self._retired[member] = True

    def finite_for_retired(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` ``(K, ...)`` with every retired member's row set to 1 (``x`` itself when none is)."""
        if self._retired is None:
            return x
        return x.masked_fill(self._retired.view(-1, *([1] * (x.dim() - 1))), 1.0)

    def update(self, buffer: ReplayBuffer, t: int, total: int) -> dict[str, torch.Tensor]:
        """One gradient update of every seed (the numbered order in the module docstring); returns
        ``{metric: (K,) tensor}`` (detached, on the device: no host sync)."""
        cfg, rule, k = self.cfg, self.cfg.replay.rule, self.n_members
        alpha_p = self.priority_alpha(t, total)
        relo = rule == "relo"
        weights, q_holdout = None, None
        if rule == "laber":
            batch, y, weights = self._laber_batch(buffer, cfg.agent.batch_size)
            obs_n = self.norm(batch.obs)
            zs = self._zs(obs_n)
        else:
            batch = buffer.sample(cfg.agent.batch_size, alpha=alpha_p)
            obs_n = self.norm(batch.obs)
            y, zs, q_holdout = self._td(obs_n, self.norm(batch.next_obs), batch.action, batch.reward,
                                        batch.terminated, holdout=relo)
            if cfg.use_is_weights and alpha_p > 0:
                weights = buffer.is_weights(batch.prob, beta_schedule(t, total, cfg.replay.per_beta0))
        huber = self.uses_huber(alpha_p)
        loss_fn = F.huber_loss if huber else F.mse_loss

        with torch.no_grad():
            critic_in = self.critic_input(obs_n, zs, batch.action)
        q = self._pairs(self.critic(critic_in))  # (K, 2, B)
        per_sample = loss_fn(q, y[:, None].expand_as(q), reduction="none")
        summed = per_sample.sum(1)  # over each seed's two critics: (K, B)
        critic_losses = (summed * weights).mean(1) if weights is not None else summed.mean(1)

        if cfg.prioritised:  # priorities from the pre-step networks, written at every update
            with torch.no_grad():
                if relo:
                    loss_holdout = loss_fn(q_holdout, y[:, None].expand_as(q_holdout), reduction="none").mean(1)
                    prio = relo_priority(per_sample.detach().mean(1), loss_holdout, cfg.replay.relo_eps)
                else:
                    td_abs = (q.detach() - y[:, None]).abs().max(1).values
                    prio = per_priority(td_abs, cfg.replay.per_eps) if rule == "per" else lap_priority(td_abs)
            buffer.update_priorities(batch.idx, self.finite_for_retired(prio))

        self.critic_opt.zero_grad(set_to_none=True)
        critic_losses.sum().backward()  # summed: each seed's gradient is its own loss's
        self.critic_opt.step()

        self.critic.requires_grad_(False)  # the actor loss needs dQ/da, not dQ/dtheta
        action, log_prob = self.actor(self.actor_input(obs_n, zs), noise_generators=self.noise_generators)
        q_pi = self._pairs(self.critic(self.critic_input(obs_n, zs, action))).min(1).values
        alpha = self.log_alpha.exp().detach()
        if cfg.agent.algo == "sac":
            actor_losses = (alpha[:, None] * log_prob - q_pi).mean(1)
        else:
            actor_losses = -q_pi.mean(1)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_losses.sum().backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)

        metrics = {"critic_loss": critic_losses.detach(), "actor_loss": actor_losses.detach(),
                   "q_mean": q.detach().mean((1, 2))}
        if cfg.agent.algo == "sac":
            entropy = -log_prob.detach().mean(1)
            alpha_loss = (self.log_alpha.exp() * (entropy - self.target_entropy)).sum()
            self.alpha_opt.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_opt.step()
            metrics.update(temperature=alpha, entropy=entropy)

        with torch.no_grad():
            tau = cfg.agent.tau
            torch._foreach_lerp_(list(self.critic_target.parameters()), list(self.critic.parameters()), tau)
            if self.actor_target is not None:
                torch._foreach_lerp_(list(self.actor_target.parameters()), list(self.actor.parameters()), tau)
        if cfg.prioritised:
            metrics["priority_alpha"] = torch.full((k,), alpha_p, dtype=torch.float64)
        metrics["huber"] = torch.full((k,), float(huber))
        return metrics

    # ------------------------------------------------------------------ representation
    def encoder_burst(self, buffer: ReplayBuffer, n_updates: int) -> dict[str, torch.Tensor]:
        """Hard-copy encoder -> target encoder, then ``n_updates`` encoder updates on uniform
        windows (every seed its own); returns ``{metric: (K,) tensor}`` of the last update."""
        self.encoder_target.load_state_dict(self.encoder.state_dict())
        r = self.cfg.rep
        metrics: dict[str, torch.Tensor] = {}
        with trainable(self.encoder):
            for _ in range(n_updates):
                window = buffer.sample_windows(r.batch_size, r.horizon)
                loss, metrics = unroll_loss(self.encoder, self.encoder_target, self.norm, window, r, self.bins)
                self.encoder_opt.zero_grad(set_to_none=True)
                loss.backward()
                self.encoder_opt.step()
        # the frozen encoder between bursts carries no stale gradient (a later unfreeze, or a
        # gradient-norm log, must not see the last burst's)
        self.encoder_opt.zero_grad(set_to_none=True)
        return metrics

    # ------------------------------------------------------------------ checkpointing
    def _modules(self) -> dict[str, torch.nn.Module]:
        mods = {"norm": self.norm, "actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}
        if self.actor_target is not None:
            mods["actor_target"] = self.actor_target
        if self.uses_rep:
            mods.update(encoder=self.encoder, encoder_target=self.encoder_target)
        return mods

    def _optimisers(self) -> dict[str, torch.optim.Optimizer]:
        opts = {"actor_opt": self.actor_opt, "critic_opt": self.critic_opt, "alpha_opt": self.alpha_opt}
        if self.uses_rep:
            opts["encoder_opt"] = self.encoder_opt
        return opts

    def state_dict(self) -> dict:
        """Plain data only (tensors, numbers, lists, dicts), so ``torch.load(weights_only=True)``
        reads it; the generator states are uint8 CPU tensors."""
        d = {k: m.state_dict() for k, m in {**self._modules(), **self._optimisers()}.items()}
        d["log_alpha"] = self.log_alpha.detach().clone()
        d["seeds"] = list(self.seeds)
        d["noise_generators"] = generator_states(self.noise_generators)
        return d

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict`, wherever its tensors are (e.g. loaded with
        ``map_location='cpu'``): module and optimiser tensors are copied to this agent's device,
        generator states stay on the CPU."""
        if list(d["seeds"]) != self.seeds:
            raise ValueError(f"agent state of seeds {list(d['seeds'])} cannot be loaded into an agent of seeds {self.seeds}")
        for k, m in {**self._modules(), **self._optimisers()}.items():
            m.load_state_dict(d[k])
        with torch.no_grad():
            self.log_alpha.copy_(d["log_alpha"])
        set_generator_states(self.noise_generators, d["noise_generators"])

    def parameter_counts(self) -> dict[str, int]:
        """Parameters of ONE seed's networks (all members have the same shapes)."""
        k = self.n_members
        counts = {"actor": sum(p.numel() for p in self.actor.parameters()) // k,
                  "critic": sum(p.numel() for p in self.critic.parameters()) // k}
        if self.uses_rep:
            counts["encoder"] = sum(p.numel() for p in self.encoder.parameters()) // k
        return counts
