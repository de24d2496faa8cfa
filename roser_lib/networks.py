"""Network building blocks: MLP and SimBa trunks, RSNorm, actors and twin critics.

Every layer is an *ensemble* layer: its weights carry a leading member dimension ``n`` and the
forward pass is one batched matmul. The twin critics are therefore a single module evaluated in
one call (``n = 2``), not two Python calls; actors and encoders use ``n = 1``. Inputs are shaped
``(n, B, features)``; :class:`TwinCritic` and the actors broadcast a plain ``(B, features)`` input.

Spec: algorithms.md section 2 (MLP block, heads, init) and section 3 (SimBa, RSNorm).
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

ACTIVATIONS = {"relu": nn.ReLU, "elu": nn.ELU}


def _activation(name: str) -> nn.Module:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; valid choices: {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]()


class EnsembleLinear(nn.Module):
    """``n`` independent ``Linear(in_features, out_features)`` layers applied with one ``baddbmm``."""

    def __init__(self, n: int, in_features: int, out_features: int, init: str = "orthogonal", gain: float = 1.0):
        super().__init__()
        self.n, self.in_features, self.out_features = n, in_features, out_features
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(n, 1, out_features))
        for w in self.weight.data:  # each member initialised as its own (out, in) matrix
            w_t = torch.empty(out_features, in_features)
            if init == "orthogonal":
                nn.init.orthogonal_(w_t, gain=gain)
            elif init == "he_normal":
                nn.init.kaiming_normal_(w_t, nonlinearity="relu")
            elif init == "xavier_relu":
                nn.init.xavier_uniform_(w_t, gain=nn.init.calculate_gain("relu"))
            else:
                raise ValueError(f"unknown init {init!r}; valid: orthogonal, he_normal, xavier_relu")
            w.copy_(w_t.T)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"n={self.n}, in_features={self.in_features}, out_features={self.out_features}"


class EnsembleLayerNorm(nn.Module):
    """LayerNorm over the last dimension with per-member affine parameters (or none)."""

    def __init__(self, n: int, dim: int, affine: bool = True):
        super().__init__()
        self.dim = dim
        self.weight = nn.Parameter(torch.ones(n, 1, dim)) if affine else None
        self.bias = nn.Parameter(torch.zeros(n, 1, dim)) if affine else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.weight is None:
            return F.layer_norm(x, (self.dim,))
        if self.weight.shape[0] == 1:  # one member: the fused kernel takes the affine directly
            return F.layer_norm(x, (self.dim,), self.weight.view(-1), self.bias.view(-1))
        return F.layer_norm(x, (self.dim,)) * self.weight + self.bias


class MLPBlock(nn.Module):
    """Two Linear layers, each followed by the activation; orthogonal init gain sqrt(2), zero biases."""

    def __init__(self, n: int, in_dim: int, hidden: int, activation: str = "relu"):
        super().__init__()
        self.fc1 = EnsembleLinear(n, in_dim, hidden, gain=math.sqrt(2))
        self.fc2 = EnsembleLinear(n, hidden, hidden, gain=math.sqrt(2))
        self.act = _activation(activation)
        self.out_dim = hidden

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.fc2(self.act(self.fc1(x))))


class ResidualBlock(nn.Module):
    """SimBa's pre-LN residual block: ``x + W2(act(W1(LN(x))))``, He-normal init, nothing after the sum."""

    def __init__(self, n: int, hidden: int, activation: str = "relu"):
        super().__init__()
        self.norm = EnsembleLayerNorm(n, hidden)
        self.fc1 = EnsembleLinear(n, hidden, 4 * hidden, init="he_normal")
        self.fc2 = EnsembleLinear(n, 4 * hidden, hidden, init="he_normal")
        self.act = _activation(activation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.fc2(self.act(self.fc1(self.norm(x))))


class SimbaBlock(nn.Module):
    """SimBa trunk: Linear(in -> h, orthogonal gain 1) -> ``blocks`` residual blocks -> LayerNorm."""

    def __init__(self, n: int, in_dim: int, hidden: int, blocks: int, activation: str = "relu"):
        super().__init__()
        self.fc = EnsembleLinear(n, in_dim, hidden, gain=1.0)
        self.blocks = nn.ModuleList(ResidualBlock(n, hidden, activation) for _ in range(blocks))
        self.norm = EnsembleLayerNorm(n, hidden)
        self.out_dim = hidden

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.fc(x)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)


def make_trunk(backbone: str, n: int, in_dim: int, hidden: int, blocks: int, activation: str = "relu") -> nn.Module:
    """The body of an actor or critic: the paper's MLP block, or a SimBa block when OS is on."""
    if backbone == "mlp":
        return MLPBlock(n, in_dim, hidden, activation)
    if backbone == "simba":
        return SimbaBlock(n, in_dim, hidden, blocks, activation)
    raise ValueError(f"unknown backbone {backbone!r}; valid choices: mlp, simba")


class RSNorm(nn.Module):
    """Running-statistics observation normalisation (SimBa).

    Per-dimension running mean/variance with Chan's parallel update (initial mean 0, var 1,
    count 1e-4). The trainer calls :meth:`update` only with observations seen while acting in
    training; replay batches and evaluation never update it. ``forward`` normalises with the
    *current* statistics, so stored raw observations are normalised at use time.
    ``enabled=False`` makes it the identity (OS off, or the flag turned off).
    """

    def __init__(self, dim: int, enabled: bool = True, eps: float = 1e-8):
        super().__init__()
        self.enabled, self.eps = enabled, eps
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        if not self.enabled:
            return
        x = x.reshape(-1, self.mean.numel()).to(torch.float64)
        b_count = x.shape[0]
        b_mean = x.mean(0)
        b_var = x.var(0, unbiased=False)
        delta = b_mean - self.mean
        total = self.count + b_count
        m2 = self.var * self.count + b_var * b_count + delta.square() * self.count * b_count / total
        self.mean += delta * b_count / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.enabled:
            return x
        return ((x - self.mean) / torch.sqrt(self.var + self.eps)).to(x.dtype)


def _member_input(x: torch.Tensor, n: int) -> torch.Tensor:
    return x.unsqueeze(0).expand(n, *x.shape) if x.dim() == 2 else x


class TwinCritic(nn.Module):
    """``n`` Q-networks (2 = clipped double Q) evaluated in one batched call; returns ``(n, B)``."""

    def __init__(self, in_dim: int, backbone: str, hidden: int, blocks: int, n: int = 2):
        super().__init__()
        self.n = n
        self.trunk = make_trunk(backbone, n, in_dim, hidden, blocks)
        self.head = EnsembleLinear(n, hidden, 1, gain=1.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(_member_input(x, self.n))).squeeze(-1)


def squash_log_std(raw: torch.Tensor, log_std_min: float = -10.0, log_std_max: float = 2.0) -> torch.Tensor:
    """log sigma = min + (max - min) / 2 * (1 + tanh(raw)): smooth, into [-10, 2]."""
    return log_std_min + 0.5 * (log_std_max - log_std_min) * (1.0 + torch.tanh(raw))


def tanh_log_det_jacobian(u: torch.Tensor) -> torch.Tensor:
    """log(1 - tanh(u)^2) in the stable form 2 (log 2 - u - softplus(-2u)), summed over actions."""
    return (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)


class GaussianActor(nn.Module):
    """SAC's tanh-squashed diagonal Gaussian policy with separate mean and log-std heads."""

    def __init__(self, in_dim: int, act_dim: int, backbone: str, hidden: int, blocks: int):
        super().__init__()
        self.trunk = make_trunk(backbone, 1, in_dim, hidden, blocks)
        self.mean = EnsembleLinear(1, hidden, act_dim, gain=1.0)
        self.log_std = EnsembleLinear(1, hidden, act_dim, gain=1.0)

    def distribution(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(x.unsqueeze(0))
        return self.mean(h).squeeze(0), squash_log_std(self.log_std(h).squeeze(0))

    def forward(self, x: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``(action, log_prob)``; the sample is reparameterised, log_prob includes the tanh Jacobian."""
        mean, log_std = self.distribution(x)
        if deterministic:
            return torch.tanh(mean), torch.zeros(mean.shape[0], device=mean.device)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        gauss_log_prob = (-0.5 * ((u - mean) / std).square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        return torch.tanh(u), gauss_log_prob - tanh_log_det_jacobian(u)


class DeterministicActor(nn.Module):
    """DDPG's policy: tanh of a linear head; exploration noise is added by the agent."""

    def __init__(self, in_dim: int, act_dim: int, backbone: str, hidden: int, blocks: int):
        super().__init__()
        self.trunk = make_trunk(backbone, 1, in_dim, hidden, blocks)
        self.mean = EnsembleLinear(1, hidden, act_dim, gain=1.0)

    def forward(self, x: torch.Tensor, deterministic: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        a = torch.tanh(self.mean(self.trunk(x.unsqueeze(0))).squeeze(0))
        return a, torch.zeros(a.shape[0], device=a.device)
