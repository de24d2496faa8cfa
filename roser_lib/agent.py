"""The agent: SAC (or DDPG) with the ROSER components switched on and off by the config.

One gradient update (:meth:`Agent.update`) runs, in this order (spec section 2):

1. sample a batch: uniform, prioritised with the scheduled exponent, or LaBER's large batch;
2. critic target ``y = r + gamma (1 - terminated) (min_j Qbar_j(s', a') - alpha log pi(a'|s'))``
   with ``a' ~ pi(.|s')`` from the online actor (DDPG: the target actor, no entropy term);
3. per-sample critic loss (MSE while the priority exponent is 0, Huber while it is > 0 or for
   LAP), new priorities computed *before* the optimiser step and written to the buffer;
4. critic step, actor step, temperature step, Polyak averaging of the targets.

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
from .networks import DeterministicActor, GaussianActor, RSNorm, TwinCritic
from .replay import (ReplayBuffer, beta_schedule, lap_priority, laber_subsample, per_priority,
                     relo_priority, u2p_alpha)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("run.device='cuda' but torch sees no CUDA device; use 'auto' or 'cpu'")
    return torch.device(name)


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
    the default implementation's per-tensor Python loop costs more than the arithmetic."""
    return torch.optim.AdamW(params, fused=True, **kwargs)


def _frozen_copy(module: torch.nn.Module) -> torch.nn.Module:
    target = copy.deepcopy(module)
    target.requires_grad_(False)
    return target


class Agent:
    def __init__(self, cfg: Config, obs_dim: int, act_dim: int, discount: float, device: torch.device):
        self.cfg, self.device, self.discount = cfg, device, discount
        self.obs_dim, self.act_dim = obs_dim, act_dim
        a, n, r = cfg.agent, cfg.net, cfg.rep
        self.norm = RSNorm(obs_dim, enabled=n.rsnorm).to(device)
        self.uses_rep = r.kind == "mrq"
        if self.uses_rep:
            self.encoder = MRQEncoder(obs_dim, act_dim, r, backbone=n.backbone).to(device)
            self.encoder.requires_grad_(False)
            self.encoder_target = _frozen_copy(self.encoder)
            self.encoder_opt = adamw(self.encoder.parameters(), lr=r.lr, weight_decay=r.weight_decay,
                                     betas=a.adam_betas)
            self.bins = reward_bins(r.reward_bins, r.reward_range, device=device)
        actor_in = obs_dim if not self.uses_rep else r.zs_dim + (obs_dim if r.bypass else 0)
        critic_in = obs_dim + act_dim
        if self.uses_rep:
            critic_in = r.zsa_dim + (obs_dim + act_dim if r.bypass else 0) + (r.zs_dim if r.bypass_zs_in_critic else 0)
        actor_cls = GaussianActor if a.algo == "sac" else DeterministicActor
        self.actor = actor_cls(actor_in, act_dim, n.backbone, n.actor_hidden, n.actor_blocks).to(device)
        self.critic = TwinCritic(critic_in, n.backbone, n.critic_hidden, n.critic_blocks).to(device)
        self.critic_target = _frozen_copy(self.critic)
        self.actor_target = _frozen_copy(self.actor) if a.algo == "ddpg" else None
        opt = dict(betas=a.adam_betas, weight_decay=a.weight_decay)
        self.actor_opt = adamw(self.actor.parameters(), lr=a.actor_lr, **opt)
        self.critic_opt = adamw(self.critic.parameters(), lr=a.critic_lr, **opt)
        self.log_alpha = torch.tensor(float(np.log(a.initial_temperature)), device=device, requires_grad=True)
        self.alpha_opt = adamw([self.log_alpha], lr=a.temperature_lr, betas=a.adam_betas, weight_decay=0.0)
        self.target_entropy = a.target_entropy_per_action_dim * act_dim

    # ------------------------------------------------------------------ features
    def _zs(self, obs_n: torch.Tensor, target: bool = False) -> torch.Tensor | None:
        if not self.uses_rep:
            return None
        with torch.no_grad():
            return (self.encoder_target if target else self.encoder).zs(obs_n)

    def actor_input(self, obs_n: torch.Tensor, zs: torch.Tensor | None) -> torch.Tensor:
        if not self.uses_rep:
            return obs_n
        return torch.cat([zs, obs_n], -1) if self.cfg.rep.bypass else zs

    def critic_input(self, obs_n, zs, action, target: bool = False) -> torch.Tensor:
        if not self.uses_rep:
            return torch.cat([obs_n, action], -1)
        zsa = (self.encoder_target if target else self.encoder).zsa(zs, action)
        if not self.cfg.rep.bypass:
            return zsa
        parts = [zsa, obs_n, action] + ([zs] if self.cfg.rep.bypass_zs_in_critic else [])
        return torch.cat(parts, -1)

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        obs_n = self.norm(torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0))
        action, _ = self.actor(self.actor_input(obs_n, self._zs(obs_n)), deterministic=deterministic)
        if self.cfg.agent.algo == "ddpg" and not deterministic:
            action = (action + self.cfg.agent.ddpg_exploration_std * torch.randn_like(action)).clamp(-1.0, 1.0)
        return action.squeeze(0).cpu().numpy()

    def observe(self, obs: np.ndarray) -> None:
        """Update RSNorm with an observation the agent acts on in training (never replay or eval)."""
        self.norm.update(torch.as_tensor(obs, dtype=torch.float32, device=self.device))

    # ------------------------------------------------------------------ replay schedule
    def priority_alpha(self, t: int, total: int) -> float:
        if not self.cfg.prioritised:
            return 0.0
        rp = self.cfg.replay
        if rp.alpha_schedule == "u2p":
            return u2p_alpha(t, total, alpha_final=self.cfg.priority_alpha, start_frac=rp.u2p_start_frac,
                             end_frac=rp.u2p_end_frac)
        return self.cfg.priority_alpha

    def uses_huber(self, priority_alpha: float) -> bool:
        rule, loss = self.cfg.replay.rule, self.cfg.replay.critic_loss
        if loss != "auto":
            return loss == "huber"
        return rule == "lap" or priority_alpha > 0

    # ------------------------------------------------------------------ one update
    def _td(self, obs_n, next_obs_n, action, reward, terminated, holdout: bool = False):
        """Critic target ``y``, the online ``zs`` of ``s`` and, for ReLo, the target critic's Q at ``(s, a)``.

        Each network runs once per update: ``s`` and ``s'`` share one online-encoder call, and the
        target critic evaluates ``(s', a')`` and the hold-out ``(s, a)`` as one batch of 2B.
        """
        n = reward.shape[0]
        with torch.no_grad():
            zs = zs_next = zt = None
            if self.uses_rep:
                zs, zs_next = self.encoder.zs(torch.cat([obs_n, next_obs_n])).split(n)
                zt = self.encoder_target.zs(torch.cat([next_obs_n, obs_n]) if holdout else next_obs_n)
            policy = self.actor_target if self.actor_target is not None else self.actor
            next_action, next_log_prob = policy(self.actor_input(next_obs_n, zs_next))
            if holdout:
                q = self.critic_target(self.critic_input(torch.cat([next_obs_n, obs_n]), zt,
                                                         torch.cat([next_action, action]), target=True))
                q_next, q_holdout = q[:, :n].min(0).values, q[:, n:]
            else:
                q_next, q_holdout = self.critic_target(
                    self.critic_input(next_obs_n, zt, next_action, target=True)).min(0).values, None
            if self.cfg.agent.algo == "sac":
                q_next = q_next - self.log_alpha.exp() * next_log_prob
            return reward + self.discount * (1.0 - terminated) * q_next, zs, q_holdout

    def _laber_batch(self, buffer: ReplayBuffer, batch_size: int):
        """LaBER: 4B uniform draws, |delta| under the current networks, sub-sample B in proportion."""
        big = buffer.gather(buffer.sample_uniform_indices(self.cfg.replay.laber_factor * batch_size))
        obs_n = self.norm(big.obs)
        y, zs, _ = self._td(obs_n, self.norm(big.next_obs), big.action, big.reward, big.terminated)
        with torch.no_grad():
            q = self.critic(self.critic_input(obs_n, zs, big.action))
        pos, weights = laber_subsample((q - y).abs().max(0).values, batch_size)
        return big.subset(pos), y[pos], weights

    def update(self, buffer: ReplayBuffer, t: int, total: int) -> dict[str, torch.Tensor]:
        cfg, rule = self.cfg, self.cfg.replay.rule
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
        q = self.critic(critic_in)
        per_sample = loss_fn(q, y.expand_as(q), reduction="none")  # (2, B)
        summed = per_sample.sum(0)
        critic_loss = (summed * weights).mean() if weights is not None else summed.mean()

        if cfg.prioritised:  # priorities from the pre-step networks, written at every update
            with torch.no_grad():
                if relo:
                    loss_holdout = loss_fn(q_holdout, y.expand_as(q_holdout), reduction="none").mean(0)
                    prio = relo_priority(per_sample.detach().mean(0), loss_holdout, cfg.replay.relo_eps)
                else:
                    td_abs = (q.detach() - y).abs().max(0).values
                    prio = per_priority(td_abs, cfg.replay.per_eps) if rule == "per" else lap_priority(td_abs)
            buffer.update_priorities(batch.idx, prio)

        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        self.critic.requires_grad_(False)  # the actor loss needs dQ/da, not dQ/dtheta
        action, log_prob = self.actor(self.actor_input(obs_n, zs))
        q_pi = self.critic(self.critic_input(obs_n, zs, action)).min(0).values
        alpha = self.log_alpha.exp().detach()
        actor_loss = (alpha * log_prob - q_pi).mean() if cfg.agent.algo == "sac" else -q_pi.mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)

        metrics = {"critic_loss": critic_loss.detach(), "actor_loss": actor_loss.detach(), "q_mean": q.detach().mean()}
        if cfg.agent.algo == "sac":
            entropy = -log_prob.detach().mean()
            alpha_loss = self.log_alpha.exp() * (entropy - self.target_entropy)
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
            metrics["priority_alpha"] = torch.tensor(alpha_p, dtype=torch.float64)
        metrics["huber"] = torch.tensor(float(huber))
        return metrics

    # ------------------------------------------------------------------ representation
    def encoder_burst(self, buffer: ReplayBuffer, n_updates: int) -> dict[str, torch.Tensor]:
        """Hard-copy encoder -> target encoder, then ``n_updates`` encoder updates on uniform windows."""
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
        d = {k: m.state_dict() for k, m in {**self._modules(), **self._optimisers()}.items()}
        d["log_alpha"] = self.log_alpha.detach().clone()
        return d

    def load_state_dict(self, d: dict) -> None:
        for k, m in {**self._modules(), **self._optimisers()}.items():
            m.load_state_dict(d[k])
        with torch.no_grad():
            self.log_alpha.copy_(d["log_alpha"])

    def parameter_counts(self) -> dict[str, int]:
        counts = {"actor": sum(p.numel() for p in self.actor.parameters()),
                  "critic": sum(p.numel() for p in self.critic.parameters())}
        if self.uses_rep:
            counts["encoder"] = sum(p.numel() for p in self.encoder.parameters())
        return counts
