"""The priority rules of ER and the two schedules of prioritised replay (spec §6, §7).

Scalar functions with no state: the raw priority each rule writes (PER, LAP, ReLo), the U2P
exponent schedule and PER's importance-sampling exponent schedule. The buffer
(:mod:`roser_lib.replay`) stores the raw priorities and applies the exponent at sampling time; the
agent decides which rule and which clock (U2P counts the learning phase: the agent passes
``t - warmup`` and ``total - warmup``).
"""
from __future__ import annotations

import math
import numbers

import torch
from torch import Tensor

__all__ = ["u2p_alpha", "beta_schedule", "per_priority", "lap_priority", "relo_priority"]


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
