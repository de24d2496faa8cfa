"""R: the MR.Q-style model-based representation (spec section 4).

Pieces, each a small function or module:

* the reward code: :func:`symlog`, :func:`symexp`, :func:`reward_bins`, :func:`two_hot`;
* :class:`MRQEncoder`: state encoder ``zs``, action embedding ``za``, state-action encoder ``zsa``
  and the linear model head ``[terminal | next zs | reward logits]``, with ``n`` members (one per
  seed of a seed-vectorised agent); inputs ``(n, B, features)``, or ``(B, features)`` broadcast;
* :func:`unroll_loss`: the H-step latent unroll against the *target* encoder, masked after a
  termination; one loss per member, summed.

The schedule (hard copy, then a burst of encoder updates, frozen in between) lives in the agent.
Derived from the equations in the spec and the MR.Q paper; no code copied (MR.Q is CC BY-NC).
Initialisation of the MLP encoder (xavier-uniform with ReLU gain, zero biases) follows MR.Q's
description; the SimBa encoder uses SimBa's initialisation.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import RepConfig
from .networks import EnsembleLinear, SimbaBlock, _members


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(x.abs())


def reward_bins(n_bins: int = 65, reward_range: float = 10.0, device=None) -> torch.Tensor:
    """Bin locations ``symexp(linspace(-range, range, n_bins))``: dense near 0, wide in the tails."""
    return symexp(torch.linspace(-reward_range, reward_range, n_bins, device=device))


def two_hot(r: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """Encode rewards ``(B,)`` as ``(B, n_bins)`` mass on the two neighbouring bins.

    The split is linear in reward space, so ``(two_hot(r) * bins).sum(-1) == r`` inside the range;
    rewards outside the range clamp to the end bins.
    """
    r = r.reshape(-1).clamp(bins[0], bins[-1])
    upper = torch.searchsorted(bins, r).clamp(1, bins.numel() - 1)
    lower = upper - 1
    w_upper = (r - bins[lower]) / (bins[upper] - bins[lower])
    out = torch.zeros(r.shape[0], bins.numel(), device=r.device, dtype=bins.dtype)
    out.scatter_(1, lower[:, None], (1.0 - w_upper)[:, None])
    out.scatter_add_(1, upper[:, None], w_upper[:, None])
    return out


def two_hot_decode(probs: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    return (probs * bins).sum(-1)


def _ln_elu(x: torch.Tensor) -> torch.Tensor:
    """Non-affine LayerNorm then ELU: keeps embeddings at a bounded scale."""
    return F.elu(F.layer_norm(x, (x.shape[-1],)))


class _Embedding(nn.Module):
    """One encoder body. ``mlp``: MR.Q's Linear-LN-ELU-Linear-LN-ELU-Linear.
    ``simba``: the paper's Embedding, a SimBa block (ELU inside) followed by a Linear head."""

    def __init__(self, backbone: str, in_dim: int, hidden: int, out_dim: int, blocks: int, n: int = 1,
                 generators=None):
        super().__init__()
        self.backbone, self.n = backbone, n
        if backbone == "simba":
            self.body = SimbaBlock(n, in_dim, hidden, blocks, activation="elu", generators=generators)
            self.head = EnsembleLinear(n, hidden, out_dim, gain=1.0, generators=generators)
        elif backbone == "mlp":
            self.fc1 = EnsembleLinear(n, in_dim, hidden, init="xavier_relu", generators=generators)
            self.fc2 = EnsembleLinear(n, hidden, hidden, init="xavier_relu", generators=generators)
            self.head = EnsembleLinear(n, hidden, out_dim, init="xavier_relu", generators=generators)
        else:
            raise ValueError(f"unknown backbone {backbone!r}; valid choices: mlp, simba")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = _members(x, self.n)
        if self.backbone == "simba":
            x = self.body(x)
        else:
            x = _ln_elu(self.fc2(_ln_elu(self.fc1(x))))
        return self.head(x)


class MRQEncoder(nn.Module):
    """State encoder, action embedding, state-action encoder and model head, ``n`` members.

    Every method takes ``(n, B, features)`` (member k encodes seed k's data) or ``(B, features)``
    (broadcast) and returns ``(n, B, out)``. ``generators``: one per member for the initial
    weights (see :mod:`roser_lib.networks`), or None for torch's global RNG.
    """

    def __init__(self, obs_dim: int, act_dim: int, cfg: RepConfig, backbone: str, n: int = 1, generators=None):
        super().__init__()
        self.zs_dim, self.n = cfg.zs_dim, n
        self.state = _Embedding(backbone, obs_dim, cfg.hidden, cfg.zs_dim, cfg.blocks, n, generators)
        self.action = EnsembleLinear(n, act_dim, cfg.za_dim, init="xavier_relu", generators=generators)
        self.state_action = _Embedding(backbone, cfg.zs_dim + cfg.za_dim, cfg.hidden, cfg.zsa_dim, cfg.blocks, n,
                                       generators)
        self.model = EnsembleLinear(n, cfg.zsa_dim, 1 + cfg.zs_dim + cfg.reward_bins, gain=1.0, generators=generators)

    def zs(self, obs: torch.Tensor) -> torch.Tensor:
        return _ln_elu(self.state(obs))

    def za(self, action: torch.Tensor) -> torch.Tensor:
        return F.elu(self.action(_members(action, self.n)))

    def zsa(self, zs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.state_action(torch.cat([_members(zs, self.n), self.za(action)], -1))


def unroll_loss(encoder: MRQEncoder, target: MRQEncoder, norm: nn.Module, window, cfg: RepConfig,
                bins: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The H-step model loss of spec section 4, one per member, summed over the members.

    ``window`` holds ``(K, B, H, ...)`` tensors (``(B, H, ...)`` is taken as one member). Only
    ``s_0`` is encoded by the online encoder; later latents are unrolled through ``zsa`` and the
    model head. Targets are the target encoder's ``zs`` of each next observation. The running mask
    ``m_0 = 1, m_{i+1} = m_i (1 - terminated_i)`` zeroes every loss after a termination (the window
    may run into the next episode; those steps teach nothing). Only the unroll itself is a loop;
    targets, action embeddings and the losses are computed for all H steps at once. Each member's
    loss is a mean over its own batch; summing (not averaging) them gives each member the gradient
    of its single-seed run. The metrics are ``(K,)`` tensors, one value per member.
    """
    obs, act, rew, next_obs, term = window.obs, window.action, window.reward, window.next_obs, window.terminated
    if rew.dim() == 2:  # one member without the member axis
        obs, act, rew, next_obs, term = (x.unsqueeze(0) for x in (obs, act, rew, next_obs, term))
    k, batch, horizon = rew.shape
    with torch.no_grad():
        z_target = target.zs(norm(next_obs).reshape(k, batch * horizon, -1)).reshape(k, batch, horizon, -1)
    za = encoder.za(act.reshape(k, batch * horizon, -1)).reshape(k, batch, horizon, -1)
    z = encoder.zs(norm(obs[:, :, 0]))
    outputs = []
    for i in range(horizon):
        zsa = encoder.state_action(torch.cat([z, za[:, :, i]], -1))
        out = encoder.model(zsa)  # [terminal | next zs | reward logits]
        z = out[..., 1 : 1 + encoder.zs_dim]
        outputs.append(out)
    out = torch.stack(outputs, 2)  # (K, B, H, 1 + zs + bins)
    term_pred, z_pred, reward_logits = out[..., 0], out[..., 1 : 1 + encoder.zs_dim], out[..., 1 + encoder.zs_dim :]
    mask = torch.cat([torch.ones_like(term[..., :1]), torch.cumprod(1.0 - term, -1)[..., :-1]], -1)
    dyn = (z_pred - z_target).square().mean(-1)
    rew_ce = -(two_hot(rew.reshape(-1), bins).reshape(k, batch, horizon, -1) * F.log_softmax(reward_logits, -1)).sum(-1)
    term_mse = (term_pred - term).square()
    dyn_total, rew_total, term_total = ((x * mask).mean(1).sum(-1) for x in (dyn, rew_ce, term_mse))  # (K,)
    loss = cfg.dynamics_weight * dyn_total + cfg.reward_weight * rew_total + cfg.terminal_weight * term_total
    # detached tensors, not floats: converting here would sync a GPU after every update
    return loss.sum(), {"encoder_loss": loss.detach(), "dynamics_loss": dyn_total.detach(),
                        "reward_loss": rew_total.detach(), "terminal_loss": term_total.detach()}
