"""Replay storage and the replay-side pieces of ER and U2P (spec §4 windows, §6 ER, §7 U2P).

Why one module: every replay scheme in the book (uniform, PER, LAP, LaBER, ReLo, ER(P), U2P) differs
only in *which priority is written* and *which exponent α is used when sampling*.  The buffer
therefore stores RAW priorities and applies the exponent at sampling time, so α may change on every
call (U2P changes it every agent step).  Sampling is exact for any α: P(i) = p_i^α / Σ_k p_k^α is
computed with a float64 cumulative sum and ``torch.searchsorted`` over the stored priorities each
time the priorities or α changed (spec §6, last bullet) -- there is no sum tree that could go stale.
The price is O(N) work per prioritised draw (``bench/components.py`` measures it against N): small
next to a paper-scale update, and a sum tree could not serve an α that changes every step anyway.
On CUDA a prioritised update waits for the device once, for the input checks of
:meth:`ReplayBuffer.update_priorities`; the running max priority stays on the device.

Seed vectorisation (issue 8, ``helpers/VECTOR_DESIGN.md``): one buffer holds the replay memories of
K training seeds ("members") side by side.  Every storage tensor has a leading member axis K;
all K environments step together, so the write pointer and size are shared scalars, while
priorities, the running max priority, truncation flags (episode ends differ per seed) and the
random streams are per member.  Each member draws from its own ``torch.Generator`` with exactly the
calls a one-member buffer makes, and every per-member computation whose rounding could depend on
its position in a larger tensor (``pow``, ``log``, ``exp``) runs on that member's own row, so member
k of a K-member buffer draws bit-for-bit what a one-member buffer with k's generator and data draws.
K = 1 is the same code path.  The cumulative sums are batched over members (a row-sequential scan
on CPU) and searched with one batched ``torch.searchsorted`` (rows = members).

Storage is preallocated torch tensors on ``device``; observations are stored raw (spec §3: RSNorm is
applied at use time with the current statistics).  The generator states are part of
:meth:`ReplayBuffer.state_dict`, so a checkpoint makes sampling reproducible across a resume.

Index vocabulary used below:
* *physical* index: a slot of the storage tensors along N (what ``Batch.idx`` holds, per member).
* *logical* index: insertion order among the stored items, 0 = oldest.  Before the buffer wraps the
  two coincide; afterwards logical i is physical (ptr + i) % capacity.
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

# The scalar schedules and priority rules live in their own module; re-exported here because the
# replay rules are taught together (chapter 4) and older code imports them from roser_lib.replay.
from .priorities import beta_schedule, lap_priority, per_priority, relo_priority, u2p_alpha

__all__ = [
    "Batch", "WindowBatch", "ReplayBuffer", "u2p_alpha", "per_priority", "lap_priority",
    "relo_priority", "laber_subsample", "beta_schedule",
]


def _rows(t: Tensor, pos: Tensor) -> Tensor:
    """``t[k, pos[k, ...]]`` for every member k: t is (K, N, ...), pos (K, ...) int64."""
    k = torch.arange(t.shape[0], device=t.device).view(-1, *([1] * (pos.dim() - 1)))
    return t[k, pos]


@dataclass
class Batch:
    """A batch of single transitions per member; all tensors on the buffer's device.

    Shapes: obs/next_obs (K, B, obs_dim), action (K, B, act_dim), reward/terminated (K, B),
    idx (K, B) int64 physical slots.  ``prob`` (K, B) is the float64 sampling probability P(i)
    under the member's α for this draw (1/N for a uniform draw from a prioritised buffer) and
    ``None`` when the buffer is not prioritised or the batch came from :meth:`ReplayBuffer.gather`
    (explicit indices have no sampling probability).
    """
    obs: Tensor
    action: Tensor
    reward: Tensor
    next_obs: Tensor
    terminated: Tensor
    idx: Tensor
    prob: Tensor | None

    def subset(self, pos: Tensor) -> "Batch":
        """Rows ``pos[k]`` of member k's batch, pos (K, m) (LaBER keeps a sub-sample)."""
        if pos.dim() != 2 or pos.shape[0] != self.idx.shape[0]:
            raise ValueError(f"pos must have shape (K={self.idx.shape[0]}, m), got {tuple(pos.shape)}")
        return Batch(*(_rows(t, pos) for t in (self.obs, self.action, self.reward, self.next_obs,
                                               self.terminated, self.idx)),
                     prob=None if self.prob is None else _rows(self.prob, pos))


@dataclass
class WindowBatch:
    """H consecutive transitions of one episode per row (spec §4), (K, B, H, ...) tensors;
    a member's window never crosses a truncation of that member."""
    obs: Tensor
    action: Tensor
    reward: Tensor
    next_obs: Tensor
    terminated: Tensor


def _check_positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return value


def _check_generators(generators, n: int, device: torch.device) -> list[torch.Generator]:
    if generators is None:
        return [torch.Generator(device=device) for _ in range(n)]
    generators = list(generators)
    if len(generators) != n:
        raise ValueError(f"need one generator per member: n_members={n}, got {len(generators)}")
    for k, g in enumerate(generators):
        if not isinstance(g, torch.Generator):
            raise ValueError(f"generators[{k}] must be a torch.Generator, got {type(g).__name__}")
        if g.device.type != device.type:
            raise ValueError(f"generators[{k}] is on {g.device}, but the buffer is on {device}")
    return generators


class ReplayBuffer:
    """Circular replay buffer for K members with exact, exponent-at-sampling-time prioritisation.

    ``generators``: one ``torch.Generator`` on ``device`` per member, the source of every random
    draw of that member; ``None`` makes fresh, default-seeded ones (so all members draw alike:
    pass seeded generators for independent streams).
    ``prioritised=False`` makes :meth:`sample` always uniform (whatever α is passed) and leaves
    ``Batch.prob`` as ``None``; priorities are still stored and updatable, so switching the flag
    never changes what the buffer remembers.
    """

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, n_members: int = 1, device="cpu",
                 prioritised: bool = False, generators: Sequence[torch.Generator] | None = None):
        self.obs_dim = _check_positive_int("obs_dim", obs_dim)
        self.act_dim = _check_positive_int("act_dim", act_dim)
        self.capacity = _check_positive_int("capacity", capacity)
        self.n_members = K = _check_positive_int("n_members", n_members)
        self.device = torch.device(device)
        self.prioritised = bool(prioritised)
        self.generators = _check_generators(generators, K, self.device)
        kw = dict(device=self.device)
        self._obs = torch.zeros(K, capacity, obs_dim, dtype=torch.float32, **kw)
        self._next_obs = torch.zeros(K, capacity, obs_dim, dtype=torch.float32, **kw)
        self._action = torch.zeros(K, capacity, act_dim, dtype=torch.float32, **kw)
        self._reward = torch.zeros(K, capacity, dtype=torch.float32, **kw)
        self._terminated = torch.zeros(K, capacity, dtype=torch.bool, **kw)
        self._truncated = torch.zeros(K, capacity, dtype=torch.bool, **kw)
        # float64 so that raw priorities keep full precision before the float64 cumulative sum
        self._priority = torch.zeros(K, capacity, dtype=torch.float64, **kw)
        self._ptr = 0          # next physical slot to write (shared: all members add together)
        self._size = 0
        # Kept on the device: new transitions copy it tensor-to-tensor, so writing and raising it
        # never waits for the GPU (spec §6: initially 1.0, then each member's running max).
        self._max_priority = torch.ones(K, dtype=torch.float64, **kw)
        self._zero_priority_written = False  # only then can a member's priorities all be 0
        self._version = 0      # bumped on every change of contents (window cache key)
        self._prio_version = 0 # bumped on every change of priorities (weights cache key)
        self._window_cache: tuple | None = None   # (version, horizon, [valid physical starts] * K)
        self._weight_cache: tuple | None = None   # (prio_version, alphas, p^α (K, N), cdf (K, N))

    # ------------------------------------------------------------------ writing
    def _member_tensor(self, name: str, x, dtype, shape: tuple) -> Tensor:
        t = torch.as_tensor(x, dtype=dtype, device=self.device)
        if tuple(t.shape) != shape:
            raise ValueError(f"{name} must have shape {shape} (n_members, ...), got {tuple(t.shape)}")
        return t

    def add(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        """Store one transition per member, overwriting the oldest slot when full.

        obs/next_obs (K, obs_dim), action (K, act_dim), reward/terminated/truncated (K,).  Each
        member's new transition gets that member's running max priority.
        """
        K, i = self.n_members, self._ptr
        self._obs[:, i] = self._member_tensor("obs", obs, torch.float32, (K, self.obs_dim))
        self._next_obs[:, i] = self._member_tensor("next_obs", next_obs, torch.float32, (K, self.obs_dim))
        self._action[:, i] = self._member_tensor("action", action, torch.float32, (K, self.act_dim))
        self._reward[:, i] = self._member_tensor("reward", reward, torch.float32, (K,))
        self._terminated[:, i] = self._member_tensor("terminated", terminated, torch.bool, (K,))
        self._truncated[:, i] = self._member_tensor("truncated", truncated, torch.bool, (K,))
        self._priority[:, i] = self._max_priority
        self._ptr = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)
        self._version += 1
        self._prio_version += 1

    def _check_idx(self, idx, what: str = "idx") -> Tensor:
        idx = torch.as_tensor(idx, dtype=torch.int64, device=self.device)
        if idx.dim() != 2 or idx.shape[0] != self.n_members:
            raise ValueError(f"{what} must have shape (n_members={self.n_members}, n), got {tuple(idx.shape)}")
        return idx

    def update_priorities(self, idx: Tensor, priorities: Tensor) -> None:
        """Write RAW priorities (no exponent) at physical ``idx`` (K, B) of each member; raises
        each member's running max.

        Duplicate indices within a member: the last written value wins (torch index assignment
        order is not guaranteed for duplicates on every device, so we deduplicate keeping the last
        occurrence).
        """
        idx = self._check_idx(idx)
        pr = torch.as_tensor(priorities, dtype=torch.float64, device=self.device).detach()
        if pr.shape != idx.shape:
            raise ValueError(f"priorities shape {tuple(pr.shape)} != idx shape {tuple(idx.shape)}")
        if idx.numel() == 0:
            return
        # every check in one device->host transfer: on CUDA each bool() would be a sync
        bad_prio, bad_idx, zero = torch.stack([~torch.isfinite(pr).all() | (pr < 0).any(),
                                               (idx < 0).any() | (idx >= self._size).any(),
                                               (pr == 0).any()]).tolist()
        if bad_prio:
            raise ValueError(f"priorities must be finite and >= 0, got min {pr.min().item()!r}, "
                             f"max {pr.max().item()!r}")
        if bad_idx:
            raise ValueError(f"idx must lie in [0, {self._size}), got range "
                             f"[{idx.min().item()}, {idx.max().item()}]")
        self._zero_priority_written |= zero
        # flat slot k*capacity + i keeps members apart; keep the last occurrence of each duplicate
        # (stable sort, O(KB log KB))
        k = torch.arange(self.n_members, device=self.device)[:, None]
        sidx, perm = torch.sort((k * self.capacity + idx).reshape(-1), stable=True)
        keep = torch.ones_like(sidx, dtype=torch.bool)
        keep[:-1] = sidx[1:] != sidx[:-1]
        self._priority.view(-1)[sidx[keep]] = pr.reshape(-1)[perm[keep]]
        torch.maximum(self._max_priority, pr.max(dim=1).values, out=self._max_priority)
        self._prio_version += 1

    # ------------------------------------------------------------------ reading
    def __len__(self) -> int:
        return self._size

    @property
    def max_priority(self) -> Tensor:
        """(K,) float64 running max of each member's written priorities, initially 1.0 (spec §6)."""
        return self._max_priority.clone()

    def _require(self, n: int, what: str) -> None:
        _check_positive_int(what, n)
        if self._size == 0:
            raise ValueError("cannot sample from an empty ReplayBuffer (len == 0)")

    def _randint(self, high: int, n: int, k: int) -> Tensor:
        return torch.randint(0, high, (n,), device=self.device, generator=self.generators[k])

    def sample_uniform_indices(self, n: int) -> Tensor:
        """(K, n) physical indices, each member's drawn uniformly with replacement (LaBER)."""
        self._require(n, "n")
        return torch.stack([self._randint(self._size, n, k) for k in range(self.n_members)])

    def _batch(self, idx: Tensor, prob: Tensor | None) -> Batch:
        return Batch(obs=_rows(self._obs, idx), action=_rows(self._action, idx),
                     reward=_rows(self._reward, idx), next_obs=_rows(self._next_obs, idx),
                     terminated=_rows(self._terminated, idx).float(), idx=idx, prob=prob)

    def gather(self, idx: Tensor) -> Batch:
        """Batch for explicit physical indices (K, n); ``prob`` is None (no sampling distribution)."""
        idx = self._check_idx(idx)
        if idx.numel() and (bool((idx < 0).any()) or bool((idx >= self._size).any())):
            raise ValueError(f"idx must lie in [0, {self._size}), got range "
                             f"[{idx.min().item()}, {idx.max().item()}]")
        return self._batch(idx, None)

    def _alphas(self, alpha) -> tuple[float, ...]:
        """α as one float per member; a scalar applies to every member."""
        if isinstance(alpha, numbers.Real):
            alphas = (float(alpha),) * self.n_members
        else:
            alphas = tuple(torch.as_tensor(alpha, dtype=torch.float64).reshape(-1).tolist())
            if len(alphas) != self.n_members:
                raise ValueError(f"alpha must be a number or one per member (n_members="
                                 f"{self.n_members}), got {len(alphas)} values")
        for a in alphas:
            if not math.isfinite(a) or a < 0:
                raise ValueError(f"alpha must be finite and >= 0, got {a!r}")
        return alphas

    def _weights(self, alphas: tuple[float, ...]) -> tuple[Tensor, Tensor]:
        """(p^α, float64 cumulative sum of p^α) over the stored items, (K, N) each, cached per
        (priorities, α).  pow runs on each member's own row (see the module docstring)."""
        c = self._weight_cache
        if c is not None and c[0] == self._prio_version and c[1] == alphas:
            return c[2], c[3]
        p = self._priority[:, : self._size]
        w = torch.empty_like(p)
        for k, a in enumerate(alphas):
            if a == 1.0:
                w[k] = p[k]
            else:
                torch.pow(p[k], a, out=w[k])
        cdf = torch.cumsum(w, 1)
        # new items get max_priority >= 1, so a total can only be 0 after zeros were written
        if self._zero_priority_written:
            dead = [k for k, (a, tot) in enumerate(zip(alphas, cdf[:, -1].tolist()))
                    if a > 0 and not tot > 0.0]
            if dead:
                raise ValueError(f"all stored priorities of member(s) {dead} are zero; cannot "
                                 f"sample with alpha={[alphas[k] for k in dead]}")
        self._weight_cache = (self._prio_version, alphas, w, cdf)
        return w, cdf

    def sample(self, batch_size: int, alpha=0.0) -> Batch:
        """Sample with replacement; exact P(i) = p_i^α / Σ_k p_k^α per member (uniform when α == 0).

        ``alpha``: one number for all members or one per member (K,).  A non-prioritised buffer
        samples uniformly for any α (interface contract) and returns ``prob=None``; a prioritised
        one returns the exact float64 P(i) of each drawn item, (K, B).
        """
        self._require(batch_size, "batch_size")
        alphas = self._alphas(alpha)
        K, n, B = self.n_members, self._size, batch_size
        prioritised = [self.prioritised and a > 0.0 for a in alphas]
        if not any(prioritised):
            idx = torch.stack([self._randint(n, B, k) for k in range(K)])
            prob = (torch.full((K, B), 1.0 / n, dtype=torch.float64, device=self.device)
                    if self.prioritised else None)
            return self._batch(idx, prob)
        w, cdf = self._weights(alphas)
        total = cdf[:, -1:]
        u = torch.stack([torch.rand(B, dtype=torch.float64, device=self.device,
                                    generator=self.generators[k]) if prio else
                         torch.zeros(B, dtype=torch.float64, device=self.device)
                         for k, prio in enumerate(prioritised)]) * total
        # right=True: first slot with cdf > u, so zero-mass items are never chosen
        idx = torch.searchsorted(cdf, u, right=True).clamp_(max=n - 1)
        prob = torch.gather(w, 1, idx) / total
        for k, prio in enumerate(prioritised):      # members at α = 0 draw uniformly
            if not prio:
                idx[k] = self._randint(n, B, k)
                prob[k] = 1.0 / n
        return self._batch(idx, prob)

    def is_weights(self, prob: Tensor, beta: float) -> Tensor:
        """PER importance weights w = (N·P(i))^−β / max_batch w per member, (K, B) float32 (spec §6)."""
        if prob is None:
            raise ValueError("prob is None: the batch was not drawn from a prioritised buffer")
        if self._size == 0:
            raise ValueError("is_weights needs a non-empty buffer (N = len(buffer) = 0)")
        beta = float(beta)
        if not math.isfinite(beta) or beta < 0:
            raise ValueError(f"beta must be finite and >= 0, got {beta!r}")
        p = torch.as_tensor(prob, dtype=torch.float64, device=self.device)
        if p.dim() != 2 or p.shape[0] != self.n_members:
            raise ValueError(f"prob must have shape (n_members={self.n_members}, B), got {tuple(p.shape)}")
        out = torch.empty(p.shape, dtype=torch.float32, device=self.device)
        for k in range(self.n_members):
            # log-space avoids overflow of (N P)^-β for tiny P; normalised by the member's max
            logw = -beta * torch.log(self._size * p[k])
            out[k] = torch.exp(logw - logw.max())
        return out

    # ------------------------------------------------------------------ windows (spec §4)
    def _valid_window_starts(self, horizon: int) -> list[Tensor]:
        """Per member, the physical indices of valid window starts; cached until the buffer changes.

        Logical start i is valid for member k iff i + H − 1 < N and none of i .. i+H−2 is a
        truncation without termination of member k.  Working in logical order means a window can
        never straddle the write head.
        """
        c = self._window_cache
        if c is not None and c[0] == self._version and c[1] == horizon:
            return c[2]
        n, full = self._size, self._size == self.capacity
        bad = self._truncated[:, :n] & ~self._terminated[:, :n]
        if full and self._ptr:
            bad = torch.cat([bad[:, self._ptr:], bad[:, : self._ptr]], 1)   # logical order
        n_starts = n - horizon + 1
        if n_starts <= 0:
            starts = [torch.empty(0, dtype=torch.int64, device=self.device)] * self.n_members
        else:
            prefix = torch.zeros(self.n_members, n + 1, dtype=torch.int64, device=self.device)
            prefix[:, 1:] = torch.cumsum(bad.long(), 1)
            i = torch.arange(n_starts, device=self.device)
            # number of bad positions in i .. i+H-2 is prefix[i+H-1] - prefix[i]
            ok = prefix[:, i + horizon - 1] == prefix[:, i]
            if full:
                i = (i + self._ptr) % self.capacity
            starts = [i[ok[k]] for k in range(self.n_members)]
        self._window_cache = (self._version, horizon, starts)
        return starts

    def sample_windows(self, batch_size: int, horizon: int) -> WindowBatch:
        """B windows of H consecutive same-episode transitions per member, uniform over that
        member's valid starts; tensors (K, B, H, ...)."""
        self._require(batch_size, "batch_size")
        _check_positive_int("horizon", horizon)
        starts = self._valid_window_starts(horizon)
        empty = [k for k, s in enumerate(starts) if s.numel() == 0]
        if empty:
            raise ValueError(f"no valid window of horizon={horizon} for member(s) {empty} among "
                             f"{self._size} stored transitions (episodes too short or too few "
                             "transitions stored)")
        pick = torch.stack([s[self._randint(s.numel(), batch_size, k)] for k, s in enumerate(starts)])
        idx = (pick[:, :, None] + torch.arange(horizon, device=self.device)) % self.capacity
        return WindowBatch(obs=_rows(self._obs, idx), action=_rows(self._action, idx),
                           reward=_rows(self._reward, idx), next_obs=_rows(self._next_obs, idx),
                           terminated=_rows(self._terminated, idx).float())

    # ------------------------------------------------------------------ bookkeeping
    def _storage(self) -> dict[str, Tensor]:
        return {"obs": self._obs, "next_obs": self._next_obs, "action": self._action,
                "reward": self._reward, "terminated": self._terminated,
                "truncated": self._truncated, "priority": self._priority}

    def memory_bytes(self) -> int:
        """Bytes of all preallocated storage tensors (all members)."""
        return sum(t.element_size() * t.numel() for t in self._storage().values())

    def state_dict(self) -> dict:
        """Filled part of every array (CPU copies, (K, size, ...)) plus ptr/size/max priorities and
        the generator states (CPU uint8 tensors), for exact resume; readable by
        ``torch.load(weights_only=True)``."""
        n = self._size
        d = {k: v[:, :n].detach().cpu().clone() for k, v in self._storage().items()}
        d.update(obs_dim=self.obs_dim, act_dim=self.act_dim, capacity=self.capacity,
                 n_members=self.n_members, prioritised=self.prioritised, ptr=self._ptr, size=n,
                 max_priority=self._max_priority.detach().cpu().clone(),
                 zero_priority_written=self._zero_priority_written,
                 generator_states=[g.get_state().cpu() for g in self.generators])
        return d

    def load_state_dict(self, d: dict) -> None:
        """Restore from :meth:`state_dict` (generators included); dims, capacity and the number
        of members must match this buffer.  Tensors may come from any device."""
        for key in ("obs_dim", "act_dim", "capacity", "n_members"):
            if d[key] != getattr(self, key):
                raise ValueError(f"state_dict {key}={d[key]!r} does not match buffer "
                                 f"{key}={getattr(self, key)!r}")
        n, ptr = int(d["size"]), int(d["ptr"])
        if not 0 <= n <= self.capacity or not 0 <= ptr < self.capacity:
            raise ValueError(f"state_dict has invalid size={n} / ptr={ptr} for "
                             f"capacity={self.capacity}")
        if len(d["generator_states"]) != self.n_members:
            raise ValueError(f"state_dict has {len(d['generator_states'])} generator states for "
                             f"n_members={self.n_members}")
        for k, v in self._storage().items():
            v.zero_()
            v[:, :n] = d[k].to(device=self.device, dtype=v.dtype)
        self._size, self._ptr = n, ptr
        self._max_priority.copy_(torch.as_tensor(d["max_priority"], dtype=torch.float64))
        self._zero_priority_written = bool(d["zero_priority_written"])
        for g, state in zip(self.generators, d["generator_states"]):
            # Generator.set_state takes a CPU byte tensor, also for a CUDA generator
            g.set_state(state.to(device="cpu", dtype=torch.uint8))
        self._version += 1
        self._prio_version += 1
        self._window_cache = self._weight_cache = None


def laber_subsample(td_abs: Tensor, batch_size: int,
                    generators: Sequence[torch.Generator]) -> tuple[Tensor, Tensor]:
    """LaBER (spec §6) per member: from member k's large-batch |δ| (row k of ``td_abs`` (K, M)),
    pick ``batch_size`` positions with replacement with probability p_i / Σp, p = |δ| + 1e-12
    (the tiny ε only keeps an all-zero batch samplable), drawing from ``generators[k]``.
    Returns (positions (K, B) int64, weights mean(p)/p_i (K, B) float32).  Exact cumsum +
    searchsorted like the buffer; mean(p) is the row's float64 total / M.
    """
    _check_positive_int("batch_size", batch_size)
    p = torch.as_tensor(td_abs).detach()
    if p.dim() != 2 or p.shape[1] == 0:
        raise ValueError(f"td_abs must have shape (n_members, M) with M > 0, got {tuple(p.shape)}")
    p = p.abs().to(torch.float64) + 1e-12
    if not bool(torch.isfinite(p).all()):
        raise ValueError("td_abs must be finite")
    generators = list(generators)
    if len(generators) != p.shape[0]:
        raise ValueError(f"need one generator per member: td_abs has {p.shape[0]} rows, got "
                         f"{len(generators)} generators")
    cdf = torch.cumsum(p, 1)
    total = cdf[:, -1:]
    u = torch.stack([torch.rand(batch_size, dtype=torch.float64, device=p.device, generator=g)
                     for g in generators]) * total
    pos = torch.searchsorted(cdf, u, right=True).clamp_(max=p.shape[1] - 1)
    w = ((total / p.shape[1]) / torch.gather(p, 1, pos)).float()
    return pos, w
