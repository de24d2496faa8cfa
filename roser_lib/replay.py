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

Storage is preallocated torch tensors on ``device``; observations are stored raw (spec §3: RSNorm is
applied at use time with the current statistics).  All randomness comes from torch's global RNG on
the buffer's device, so a trainer checkpoint of the torch RNG state makes sampling reproducible.

Index vocabulary used below:
* *physical* index: a row of the storage tensors (what ``Batch.idx`` holds).
* *logical* index: insertion order among the stored items, 0 = oldest.  Before the buffer wraps the
  two coincide; afterwards logical i is physical (ptr + i) % capacity.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "Batch", "WindowBatch", "ReplayBuffer", "u2p_alpha", "per_priority", "lap_priority",
    "relo_priority", "laber_subsample", "beta_schedule",
]


@dataclass
class Batch:
    """A batch of single transitions; all tensors on the buffer's device.

    ``prob`` is the float64 sampling probability P(i) under the α used for this draw (1/N for a
    uniform draw from a prioritised buffer) and ``None`` when the buffer is not prioritised or the
    batch came from :meth:`ReplayBuffer.gather` (explicit indices have no sampling probability).
    """
    obs: Tensor
    action: Tensor
    reward: Tensor
    next_obs: Tensor
    terminated: Tensor
    idx: Tensor
    prob: Tensor | None

    def subset(self, pos: Tensor) -> "Batch":
        """Rows ``pos`` of this batch (LaBER keeps a sub-sample of its large batch)."""
        return Batch(self.obs[pos], self.action[pos], self.reward[pos], self.next_obs[pos], self.terminated[pos],
                     self.idx[pos], None if self.prob is None else self.prob[pos])


@dataclass
class WindowBatch:
    """H consecutive transitions of one episode (spec §4); never crosses a truncation."""
    obs: Tensor
    action: Tensor
    reward: Tensor
    next_obs: Tensor
    terminated: Tensor


def _to_tensor(x, dtype, device) -> Tensor:
    return torch.as_tensor(x, dtype=dtype, device=device)


def _check_positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return value


class ReplayBuffer:
    """Circular replay buffer with exact, exponent-at-sampling-time prioritisation.

    ``prioritised=False`` makes :meth:`sample` always uniform (whatever α is passed) and leaves
    ``Batch.prob`` as ``None``; priorities are still stored and updatable, so switching the flag
    never changes what the buffer remembers.
    """

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, device="cpu",
                 prioritised: bool = False):
        self.obs_dim = _check_positive_int("obs_dim", obs_dim)
        self.act_dim = _check_positive_int("act_dim", act_dim)
        self.capacity = _check_positive_int("capacity", capacity)
        self.device = torch.device(device)
        self.prioritised = bool(prioritised)
        kw = dict(device=self.device)
        self._obs = torch.zeros(capacity, obs_dim, dtype=torch.float32, **kw)
        self._next_obs = torch.zeros(capacity, obs_dim, dtype=torch.float32, **kw)
        self._action = torch.zeros(capacity, act_dim, dtype=torch.float32, **kw)
        self._reward = torch.zeros(capacity, dtype=torch.float32, **kw)
        self._terminated = torch.zeros(capacity, dtype=torch.bool, **kw)
        self._truncated = torch.zeros(capacity, dtype=torch.bool, **kw)
        # float64 so that raw priorities keep full precision before the float64 cumulative sum
        self._priority = torch.zeros(capacity, dtype=torch.float64, **kw)
        self._ptr = 0          # next physical slot to write
        self._size = 0
        # Kept on the device: new transitions copy it tensor-to-tensor, so writing and raising it
        # never waits for the GPU (spec §6: initially 1.0, then the running max).
        self._max_priority = torch.ones((), dtype=torch.float64, **kw)
        self._zero_priority_written = False  # only then can all priorities be 0 (see _cdf)
        self._version = 0      # bumped on every change of contents (window cache key)
        self._prio_version = 0 # bumped on every change of priorities (cdf cache key)
        self._window_cache: tuple | None = None   # (version, horizon, valid physical starts)
        self._cdf_cache: tuple | None = None      # (prio_version, alpha, cdf float64)

    # ------------------------------------------------------------------ writing
    def add(self, obs, action, reward, next_obs, terminated: bool, truncated: bool) -> None:
        """Store one transition, overwriting the oldest when full; its priority = max_priority."""
        o = _to_tensor(obs, torch.float32, self.device)
        no = _to_tensor(next_obs, torch.float32, self.device)
        a = _to_tensor(action, torch.float32, self.device)
        for name, t, dim in (("obs", o, self.obs_dim), ("next_obs", no, self.obs_dim),
                             ("action", a, self.act_dim)):
            if t.numel() != dim:
                raise ValueError(f"{name} must have {dim} elements, got shape {tuple(t.shape)}")
        i = self._ptr
        self._obs[i] = o.reshape(-1)
        self._next_obs[i] = no.reshape(-1)
        self._action[i] = a.reshape(-1)
        self._reward[i] = float(reward)
        self._terminated[i] = bool(terminated)
        self._truncated[i] = bool(truncated)
        self._priority[i] = self._max_priority
        self._ptr = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)
        self._version += 1
        self._prio_version += 1

    def update_priorities(self, idx: Tensor, priorities: Tensor) -> None:
        """Write RAW priorities (no exponent) at physical ``idx``; raises the running max.

        Duplicate indices: the last written value wins (torch index assignment order is not
        guaranteed for duplicates on every device, so we deduplicate keeping the last occurrence).
        """
        idx = _to_tensor(idx, torch.int64, self.device).reshape(-1)
        pr = _to_tensor(priorities, torch.float64, self.device).detach().reshape(-1)
        if idx.numel() != pr.numel():
            raise ValueError(f"idx has {idx.numel()} entries but priorities has {pr.numel()}")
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
        # keep the last occurrence of each duplicated index (stable sort, O(B log B))
        sidx, perm = torch.sort(idx, stable=True)
        keep = torch.ones_like(sidx, dtype=torch.bool)
        keep[:-1] = sidx[1:] != sidx[:-1]
        self._priority[sidx[keep]] = pr[perm[keep]]
        torch.maximum(self._max_priority, pr.max(), out=self._max_priority)
        self._prio_version += 1

    # ------------------------------------------------------------------ reading
    def __len__(self) -> int:
        return self._size

    @property
    def max_priority(self) -> float:
        """Running max of written priorities, initially 1.0 (spec §6); new transitions get it."""
        return float(self._max_priority)

    def _require(self, n: int, what: str) -> None:
        _check_positive_int(what, n)
        if self._size == 0:
            raise ValueError("cannot sample from an empty ReplayBuffer (len == 0)")

    def sample_uniform_indices(self, n: int) -> Tensor:
        """n physical indices drawn uniformly with replacement over the stored items (LaBER)."""
        self._require(n, "n")
        return torch.randint(0, self._size, (n,), device=self.device)

    def gather(self, idx: Tensor) -> Batch:
        """Batch for explicit physical indices; ``prob`` is None (no sampling distribution)."""
        idx = _to_tensor(idx, torch.int64, self.device).reshape(-1)
        if idx.numel() and (bool((idx < 0).any()) or bool((idx >= self._size).any())):
            raise ValueError(f"idx must lie in [0, {self._size}), got range "
                             f"[{idx.min().item()}, {idx.max().item()}]")
        return Batch(obs=self._obs[idx], action=self._action[idx], reward=self._reward[idx],
                     next_obs=self._next_obs[idx], terminated=self._terminated[idx].float(),
                     idx=idx, prob=None)

    def _cdf(self, alpha: float) -> Tensor:
        """float64 cumulative sum of p_i^α over the stored items, cached per (priorities, α)."""
        c = self._cdf_cache
        if c is not None and c[0] == self._prio_version and c[1] == alpha:
            return c[2]
        p = self._priority[: self._size]
        w = p if alpha == 1.0 else p.pow(alpha)
        cdf = torch.cumsum(w, 0)
        # new items get max_priority >= 1, so the total can only be 0 after zeros were written
        if self._zero_priority_written and not float(cdf[-1]) > 0.0:
            raise ValueError(f"all stored priorities are zero; cannot sample with alpha={alpha}")
        self._cdf_cache = (self._prio_version, alpha, cdf)
        return cdf

    def sample(self, batch_size: int, alpha: float = 0.0) -> Batch:
        """Sample with replacement; exact P(i) = p_i^α / Σ_k p_k^α (uniform when α == 0).

        A non-prioritised buffer samples uniformly for any α (interface contract) and returns
        ``prob=None``; a prioritised one returns the exact float64 P(i) of each drawn item.
        """
        self._require(batch_size, "batch_size")
        alpha = float(alpha)
        if not math.isfinite(alpha) or alpha < 0:
            raise ValueError(f"alpha must be finite and >= 0, got {alpha!r}")
        n = self._size
        if alpha == 0.0 or not self.prioritised:
            idx = torch.randint(0, n, (batch_size,), device=self.device)
            prob = (torch.full((batch_size,), 1.0 / n, dtype=torch.float64, device=self.device)
                    if self.prioritised else None)
        else:
            cdf = self._cdf(alpha)
            total = cdf[-1]
            u = torch.rand(batch_size, dtype=torch.float64, device=self.device) * total
            # right=True: first k with cdf[k] > u, so zero-mass items are never chosen
            idx = torch.searchsorted(cdf, u, right=True).clamp_(max=n - 1)
            p = self._priority[idx]
            prob = (p if alpha == 1.0 else p.pow(alpha)) / total
        return Batch(obs=self._obs[idx], action=self._action[idx], reward=self._reward[idx],
                     next_obs=self._next_obs[idx], terminated=self._terminated[idx].float(),
                     idx=idx, prob=prob)

    def is_weights(self, prob: Tensor, beta: float) -> Tensor:
        """PER importance weights w = (N·P(i))^−β / max_batch w, float32 (spec §6)."""
        if prob is None:
            raise ValueError("prob is None: the batch was not drawn from a prioritised buffer")
        if self._size == 0:
            raise ValueError("is_weights needs a non-empty buffer (N = len(buffer) = 0)")
        beta = float(beta)
        if not math.isfinite(beta) or beta < 0:
            raise ValueError(f"beta must be finite and >= 0, got {beta!r}")
        p = _to_tensor(prob, torch.float64, self.device)
        # log-space avoids overflow of (N P)^-β for tiny P
        logw = -beta * torch.log(self._size * p)
        return torch.exp(logw - logw.max()).float()

    # ------------------------------------------------------------------ windows (spec §4)
    def _valid_window_starts(self, horizon: int) -> Tensor:
        """Physical indices of valid window starts, cached until the buffer changes.

        Logical start i is valid iff i + H − 1 < N and none of i .. i+H−2 is a truncation without
        termination.  Working in logical order means a window can never straddle the write head.
        """
        c = self._window_cache
        if c is not None and c[0] == self._version and c[1] == horizon:
            return c[2]
        n, full = self._size, self._size == self.capacity
        bad = self._truncated[:n] & ~self._terminated[:n]
        if full and self._ptr:
            bad = torch.cat([bad[self._ptr:], bad[: self._ptr]])   # logical order
        n_starts = n - horizon + 1
        if n_starts <= 0:
            starts = torch.empty(0, dtype=torch.int64, device=self.device)
        else:
            prefix = torch.zeros(n + 1, dtype=torch.int64, device=self.device)
            prefix[1:] = torch.cumsum(bad.long(), 0)
            i = torch.arange(n_starts, device=self.device)
            # number of bad positions in i .. i+H-2 is prefix[i+H-1] - prefix[i]
            ok = prefix[i + horizon - 1] == prefix[i]
            starts = i[ok]
            if full:
                starts = (starts + self._ptr) % self.capacity
        self._window_cache = (self._version, horizon, starts)
        return starts

    def sample_windows(self, batch_size: int, horizon: int) -> WindowBatch:
        """B windows of H consecutive same-episode transitions, uniform over valid starts."""
        self._require(batch_size, "batch_size")
        _check_positive_int("horizon", horizon)
        starts = self._valid_window_starts(horizon)
        if starts.numel() == 0:
            raise ValueError(f"no valid window of horizon={horizon} among {self._size} stored "
                             "transitions (episodes too short or too few transitions stored)")
        pick = starts[torch.randint(0, starts.numel(), (batch_size,), device=self.device)]
        idx = (pick[:, None] + torch.arange(horizon, device=self.device)) % self.capacity
        return WindowBatch(obs=self._obs[idx], action=self._action[idx],
                           reward=self._reward[idx], next_obs=self._next_obs[idx],
                           terminated=self._terminated[idx].float())

    # ------------------------------------------------------------------ bookkeeping
    def _storage(self) -> dict[str, Tensor]:
        return {"obs": self._obs, "next_obs": self._next_obs, "action": self._action,
                "reward": self._reward, "terminated": self._terminated,
                "truncated": self._truncated, "priority": self._priority}

    def memory_bytes(self) -> int:
        """Bytes of all preallocated storage tensors."""
        return sum(t.element_size() * t.numel() for t in self._storage().values())

    def state_dict(self) -> dict:
        """Filled part of every array (CPU copies) plus ptr/size/max_priority, for exact resume."""
        n = self._size
        d = {k: v[:n].detach().cpu().clone() for k, v in self._storage().items()}
        d.update(obs_dim=self.obs_dim, act_dim=self.act_dim, capacity=self.capacity,
                 prioritised=self.prioritised, ptr=self._ptr, size=n,
                 max_priority=float(self._max_priority), zero_priority_written=self._zero_priority_written)
        return d

    def load_state_dict(self, d: dict) -> None:
        """Restore from :meth:`state_dict`; dims and capacity must match this buffer."""
        for key in ("obs_dim", "act_dim", "capacity"):
            if d[key] != getattr(self, key):
                raise ValueError(f"state_dict {key}={d[key]!r} does not match buffer "
                                 f"{key}={getattr(self, key)!r}")
        n, ptr = int(d["size"]), int(d["ptr"])
        if not 0 <= n <= self.capacity or not 0 <= ptr < self.capacity:
            raise ValueError(f"state_dict has invalid size={n} / ptr={ptr} for "
                             f"capacity={self.capacity}")
        for k, v in self._storage().items():
            v.zero_()
            v[:n] = d[k].to(device=self.device, dtype=v.dtype)
        self._size, self._ptr = n, ptr
        self._max_priority.fill_(float(d["max_priority"]))
        self._zero_priority_written = bool(d["zero_priority_written"])
        self._version += 1
        self._prio_version += 1
        self._window_cache = self._cdf_cache = None


# ---------------------------------------------------------------------- schedules and priorities
def u2p_alpha(t, total, alpha_final: float = 0.4, start_frac: float = 0.2,
              end_frac: float = 0.8) -> float:
    """U2P exponent (spec §7): 0 before t_start, α_F(1 − (1 − u)²) on [t_start, t_end], α_F after.

    The quadratic ease-out starts with slope 2α_F/(t_end − t_start) and reaches α_F with zero
    slope, so the switch from uniform to prioritised is continuous.  t and total in agent steps.
    """
    if not (isinstance(total, numbers.Real) and not isinstance(total, bool) and math.isfinite(total) and total > 0):
        raise ValueError(f"total must be a finite number > 0, got {total!r}")
    if not (math.isfinite(alpha_final) and alpha_final >= 0):
        raise ValueError(f"alpha_final must be finite and >= 0, got {alpha_final!r}")
    if not 0.0 <= start_frac <= 1.0:
        raise ValueError(f"start_frac must lie in [0, 1], got {start_frac!r}")
    if not 0.0 <= end_frac <= 1.0:
        raise ValueError(f"end_frac must lie in [0, 1], got {end_frac!r}")
    if start_frac >= end_frac:
        raise ValueError(f"start_frac ({start_frac!r}) must be < end_frac ({end_frac!r})")
    t_start, t_end = start_frac * total, end_frac * total
    if t < t_start:
        return 0.0
    if t > t_end:
        return float(alpha_final)
    u = (t - t_start) / (t_end - t_start)
    return float(alpha_final * (1.0 - (1.0 - u) ** 2))


def beta_schedule(t, total, beta0: float = 0.4) -> float:
    """PER IS exponent annealed linearly β0 → 1 over the run (spec §6); clamped outside [0, T]."""
    if not (isinstance(total, numbers.Real) and not isinstance(total, bool) and math.isfinite(total) and total > 0):
        raise ValueError(f"total must be a finite number > 0, got {total!r}")
    if not 0.0 <= beta0 <= 1.0:
        raise ValueError(f"beta0 must lie in [0, 1], got {beta0!r}")
    frac = min(max(t / total, 0.0), 1.0)
    return float(beta0 + (1.0 - beta0) * frac)


def _abs1d(name: str, x: Tensor) -> Tensor:
    x = torch.as_tensor(x).detach()
    if x.dim() > 1 and not (x.dim() == 2 and x.shape[1] == 1):
        raise ValueError(f"{name} must be 1-D (or (n, 1)), got shape {tuple(x.shape)}")
    return x.reshape(-1).abs()


def per_priority(td_abs: Tensor, eps: float = 1e-6) -> Tensor:
    """PER raw priority |δ| + ε (spec §6); detached, same shape as the input."""
    return torch.as_tensor(td_abs).detach().abs() + eps


def lap_priority(td_abs: Tensor) -> Tensor:
    """LAP raw priority max(|δ|, 1) (spec §6); detached."""
    return torch.as_tensor(td_abs).detach().abs().clamp(min=1.0)


def relo_priority(loss_online: Tensor, loss_holdout: Tensor, eps: float = 0.01) -> Tensor:
    """ReLo raw priority max(L_on − L_ho, 0) + ε (spec §6), per sample; detached.

    L_on / L_ho are per-sample critic losses of the online and target ("hold-out") critics
    against the same target y, both computed before the optimiser step.
    """
    lo, lh = torch.as_tensor(loss_online).detach(), torch.as_tensor(loss_holdout).detach()
    if lo.shape != lh.shape:
        raise ValueError(f"loss_online shape {tuple(lo.shape)} != loss_holdout shape "
                         f"{tuple(lh.shape)}")
    return (lo - lh).clamp(min=0.0) + eps


def laber_subsample(td_abs: Tensor, batch_size: int,
                    generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """LaBER (spec §6): from the large batch's |δ|, pick ``batch_size`` positions with replacement
    with probability p_i / Σp, p = |δ| + 1e-12 (the tiny ε only keeps an all-zero batch samplable);
    return (positions, weights mean(p)/p_i as float32).  Uses cumsum + searchsorted (exact, like
    the buffer) with ``generator`` or torch's global RNG on the input's device.
    """
    _check_positive_int("batch_size", batch_size)
    p = _abs1d("td_abs", td_abs).to(torch.float64) + 1e-12
    if p.numel() == 0 or not bool(torch.isfinite(p).all()):
        raise ValueError(f"td_abs must be non-empty and finite, got {p.numel()} values")
    cdf = torch.cumsum(p, 0)
    u = torch.rand(batch_size, dtype=torch.float64, device=p.device, generator=generator) * cdf[-1]
    pos = torch.searchsorted(cdf, u, right=True).clamp_(max=p.numel() - 1)
    w = (p.mean() / p[pos]).float()
    return pos, w
