"""Network building blocks: MLP and SimBa trunks, RSNorm, actors and twin critics.

Every layer is an *ensemble* layer: its weights carry a leading member dimension ``n`` and the
forward pass is one batched matmul. The twin critics are therefore a single module evaluated in
one call, not two Python calls. Seeds are stacked on the same axis (seed vectorisation): an agent
training K seeds has actors with ``n = K`` and critics with ``n = 2K``, laid out member-major
``[seed0-Q1, seed0-Q2, seed1-Q1, ...]`` so that ``q.view(K, 2, B)`` gives each seed's twin pair.
Inputs are shaped ``(K, B, features)``; :class:`TwinCritic` gives each seed's input to both of its
critics, and every module broadcasts a plain ``(B, features)`` input to all members.

Initialisation: every layer takes an optional list of ``n`` ``torch.Generator`` objects, one per
member, and draws member ``i``'s initial weights from ``generators[i]``. The agent passes seed k's
generator to member k (to both of seed k's critics), so member k of a K-seed agent starts from
exactly the weights of a single-seed agent of seed k. ``None`` uses torch's global RNG.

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


INITS = ("orthogonal", "he_normal", "xavier_relu")


def _check_generators(generators: list[torch.Generator] | None, n: int) -> list[torch.Generator | None]:
    if generators is None:
        return [None] * n
    if len(generators) != n:
        raise ValueError(f"need one generator per member: got {len(generators)} for n={n}")
    return list(generators)


def _members(x: torch.Tensor, n: int) -> torch.Tensor:
    """``(B, F)`` -> ``(n, B, F)`` (the same input for every member); ``(n, B, F)`` passes through."""
    if x.dim() == 2:
        return x.unsqueeze(0).expand(n, *x.shape)
    if x.dim() != 3 or x.shape[0] != n:
        raise ValueError(f"expected input (B, F) or ({n}, B, F), got {tuple(x.shape)}")
    return x


class EnsembleLinear(nn.Module):
    """``n`` independent ``Linear(in_features, out_features)`` layers applied with one ``baddbmm``."""

    def __init__(self, n: int, in_features: int, out_features: int, init: str = "orthogonal", gain: float = 1.0,
                 generators: list[torch.Generator] | None = None):
        super().__init__()
        if init not in INITS:
            raise ValueError(f"unknown init {init!r}; valid: {', '.join(INITS)}")
        gens = _check_generators(generators, n)
        self.n, self.in_features, self.out_features = n, in_features, out_features
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(n, 1, out_features))
        for w, g in zip(self.weight.data, gens):  # each member initialised as its own (out, in) matrix
            w_t = torch.empty(out_features, in_features)
            if init == "orthogonal":
                nn.init.orthogonal_(w_t, gain=gain, generator=g)
            elif init == "he_normal":
                nn.init.kaiming_normal_(w_t, nonlinearity="relu", generator=g)
            else:  # xavier_relu
                nn.init.xavier_uniform_(w_t, gain=nn.init.calculate_gain("relu"), generator=g)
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

    def __init__(self, n: int, in_dim: int, hidden: int, activation: str = "relu", generators=None):
        super().__init__()
        self.fc1 = EnsembleLinear(n, in_dim, hidden, gain=math.sqrt(2), generators=generators)
        self.fc2 = EnsembleLinear(n, hidden, hidden, gain=math.sqrt(2), generators=generators)
        self.act = _activation(activation)
        self.out_dim = hidden

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.fc2(self.act(self.fc1(x))))


class ResidualBlock(nn.Module):
    """SimBa's pre-LN residual block: ``x + W2(act(W1(LN(x))))``, He-normal init, nothing after the sum."""

    def __init__(self, n: int, hidden: int, activation: str = "relu", generators=None):
        super().__init__()
        self.norm = EnsembleLayerNorm(n, hidden)
        self.fc1 = EnsembleLinear(n, hidden, 4 * hidden, init="he_normal", generators=generators)
        self.fc2 = EnsembleLinear(n, 4 * hidden, hidden, init="he_normal", generators=generators)
        self.act = _activation(activation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.fc2(self.act(self.fc1(self.norm(x))))


class SimbaBlock(nn.Module):
    """SimBa trunk: Linear(in -> h, orthogonal gain 1) -> ``blocks`` residual blocks -> LayerNorm."""

    def __init__(self, n: int, in_dim: int, hidden: int, blocks: int, activation: str = "relu", generators=None):
        super().__init__()
        self.fc = EnsembleLinear(n, in_dim, hidden, gain=1.0, generators=generators)
        self.blocks = nn.ModuleList(ResidualBlock(n, hidden, activation, generators) for _ in range(blocks))
        self.norm = EnsembleLayerNorm(n, hidden)
        self.out_dim = hidden

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.fc(x)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)


def make_trunk(backbone: str, n: int, in_dim: int, hidden: int, blocks: int, activation: str = "relu",
               generators: list[torch.Generator] | None = None) -> nn.Module:
    """The body of an actor or critic: the paper's MLP block, or a SimBa block when OS is on."""
    if backbone == "mlp":
        return MLPBlock(n, in_dim, hidden, activation, generators)
    if backbone == "simba":
        return SimbaBlock(n, in_dim, hidden, blocks, activation, generators)
    raise ValueError(f"unknown backbone {backbone!r}; valid choices: mlp, simba")


class RSNorm(nn.Module):
    """Running-statistics observation normalisation (SimBa), one set of statistics per seed.

    Per-dimension running mean/variance with Chan's parallel update (initial mean 0, var 1,
    count 1e-4), kept as ``(n_members, dim)`` float64 buffers (count ``(n_members,)``): member k
    only ever sees seed k's observations. The trainer calls :meth:`update` only with observations
    seen while acting in training; replay batches and evaluation never update it. ``forward``
    normalises with the *current* statistics, so stored raw observations are normalised at use time.
    ``enabled=False`` makes it the identity (OS off, or the flag turned off).
    """

    def __init__(self, dim: int, enabled: bool = True, eps: float = 1e-8, n_members: int = 1):
        super().__init__()
        self.enabled, self.eps, self.n_members = enabled, eps, n_members
        self.register_buffer("mean", torch.zeros(n_members, dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(n_members, dim, dtype=torch.float64))
        self.register_buffer("count", torch.full((n_members,), 1e-4, dtype=torch.float64))

    def _per_member(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` as ``(n_members, rows, dim)``: a ``(K, dim)`` row per member, ``(K, ..., dim)``
        rows per member; a 1-member RSNorm also takes ``(dim,)`` or ``(rows, dim)``."""
        dim = self.mean.shape[-1]
        if self.n_members == 1 and (x.dim() == 1 or (x.dim() == 2 and x.shape[0] != 1)):
            x = x.reshape(1, -1, dim)
        if x.shape[0] != self.n_members or x.shape[-1] != dim:
            raise ValueError(f"RSNorm with {self.n_members} members and dim {dim} got shape {tuple(x.shape)}")
        return x.reshape(self.n_members, -1, dim)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        if not self.enabled:
            return
        x = self._per_member(x).to(torch.float64)
        b_count = x.shape[1]
        b_mean = x.mean(1)
        b_var = x.var(1, unbiased=False)
        delta = b_mean - self.mean
        total = (self.count + b_count)[:, None]
        count = self.count[:, None]
        m2 = self.var * count + b_var * b_count + delta.square() * count * b_count / total
        self.mean += delta * b_count / total
        self.var.copy_(m2 / total)
        self.count.copy_(total[:, 0])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise ``(K, ..., dim)`` (member k with statistics k); a 1-member RSNorm broadcasts
        over any leading shape."""
        if not self.enabled:
            return x
        if self.n_members == 1:
            mean, var = self.mean[0], self.var[0]
        else:
            if x.shape[0] != self.n_members:
                raise ValueError(f"RSNorm with {self.n_members} members got shape {tuple(x.shape)}")
            shape = (self.n_members,) + (1,) * (x.dim() - 2) + (self.mean.shape[-1],)
            mean, var = self.mean.view(shape), self.var.view(shape)
        return ((x - mean) / torch.sqrt(var + self.eps)).to(x.dtype)


class TwinCritic(nn.Module):
    """``n = 2K`` Q-networks (two per seed: clipped double Q) evaluated in one batched call.

    Input ``(K, B, F)`` (seed k's features go to its critics ``2k`` and ``2k + 1``) or ``(B, F)``
    (the same input for every critic); returns ``(n, B)``, member-major, so ``q.view(K, 2, B)``
    gives each seed's pair. ``generators``: one per seed (``n / 2`` of them), or None.
    """

    def __init__(self, in_dim: int, backbone: str, hidden: int, blocks: int, n: int = 2,
                 generators: list[torch.Generator] | None = None):
        super().__init__()
        if n % 2:
            raise ValueError(f"TwinCritic needs two critics per seed, got n={n}")
        self.n = n
        gens = None if generators is None else [g for g in _check_generators(generators, n // 2) for _ in (0, 1)]
        self.trunk = make_trunk(backbone, n, in_dim, hidden, blocks, generators=gens)
        self.head = EnsembleLinear(n, hidden, 1, gain=1.0, generators=gens)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 3 and x.shape[0] == self.n // 2 and self.n > 2:  # (K, B, F): one input per seed
            x = x.repeat_interleave(2, dim=0)
        elif x.dim() == 3 and x.shape[0] == 1:
            x = x.expand(self.n, *x.shape[1:])
        return self.head(self.trunk(_members(x, self.n))).squeeze(-1)


def squash_log_std(raw: torch.Tensor, log_std_min: float = -10.0, log_std_max: float = 2.0) -> torch.Tensor:
    """log sigma = min + (max - min) / 2 * (1 + tanh(raw)): smooth, into [-10, 2]."""
    return log_std_min + 0.5 * (log_std_max - log_std_min) * (1.0 + torch.tanh(raw))


def tanh_log_det_jacobian(u: torch.Tensor) -> torch.Tensor:
    """log(1 - tanh(u)^2) in the stable form 2 (log 2 - u - softplus(-2u)), summed over actions."""
    return (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)


def member_normal(shape: tuple[int, ...], generators: list[torch.Generator] | None, device,
                  dtype=torch.float32) -> torch.Tensor:
    """Standard normal noise of ``shape = (K, ...)``, row k drawn from ``generators[k]`` (one small
    call per member, so seed k's stream is the same whatever the other seeds do); None: global RNG."""
    if generators is None:
        return torch.randn(shape, device=device, dtype=dtype)
    if len(generators) != shape[0]:
        raise ValueError(f"need one generator per member: got {len(generators)} for shape {shape}")
    return torch.stack([torch.randn(shape[1:], generator=g, device=device, dtype=dtype) for g in generators])


class GaussianActor(nn.Module):
    """SAC's tanh-squashed diagonal Gaussian policy with separate mean and log-std heads, ``n`` members.

    Input ``(n, B, F)`` or ``(B, F)`` (broadcast); outputs ``(n, B, A)`` actions and ``(n, B)``
    log-probabilities. ``noise_generators`` (one per member) drive the reparameterisation noise.
    """

    def __init__(self, in_dim: int, act_dim: int, backbone: str, hidden: int, blocks: int, n: int = 1,
                 generators: list[torch.Generator] | None = None):
        super().__init__()
        self.n = n
        self.trunk = make_trunk(backbone, n, in_dim, hidden, blocks, generators=generators)
        self.mean = EnsembleLinear(n, hidden, act_dim, gain=1.0, generators=generators)
        self.log_std = EnsembleLinear(n, hidden, act_dim, gain=1.0, generators=generators)

    def distribution(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(_members(x, self.n))
        return self.mean(h), squash_log_std(self.log_std(h))

    def forward(self, x: torch.Tensor, deterministic: bool = False,
                noise_generators: list[torch.Generator] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``(action, log_prob)``; the sample is reparameterised, log_prob includes the tanh Jacobian."""
        mean, log_std = self.distribution(x)
        if deterministic:
            return torch.tanh(mean), torch.zeros(mean.shape[:-1], device=mean.device)
        std = log_std.exp()
        u = mean + std * member_normal(tuple(mean.shape), noise_generators, mean.device, mean.dtype)
        gauss_log_prob = (-0.5 * ((u - mean) / std).square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        return torch.tanh(u), gauss_log_prob - tanh_log_det_jacobian(u)


class DeterministicActor(nn.Module):
    """DDPG's policy: tanh of a linear head, ``n`` members; exploration noise is added by the agent."""

    def __init__(self, in_dim: int, act_dim: int, backbone: str, hidden: int, blocks: int, n: int = 1,
                 generators: list[torch.Generator] | None = None):
        super().__init__()
        self.n = n
        self.trunk = make_trunk(backbone, n, in_dim, hidden, blocks, generators=generators)
        self.mean = EnsembleLinear(n, hidden, act_dim, gain=1.0, generators=generators)

    def forward(self, x: torch.Tensor, deterministic: bool = True,
                noise_generators: list[torch.Generator] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        a = torch.tanh(self.mean(self.trunk(_members(x, self.n))))
        return a, torch.zeros(a.shape[:-1], device=a.device)
