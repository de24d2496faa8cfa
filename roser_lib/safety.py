"""Stopping a run loudly when it diverges, and cleanly when it is asked to stop.

* :func:`check_finite` looks at the metrics of a log step (losses, Q values, temperatures, as
  ``(K,)`` tensors for the K seeds of a run, or floats) and raises :class:`DivergedError`
  ("diverged at agent step t: critic_loss=nan (try a lower agent.critic_lr)") at the first
  non-finite value, naming the seed. One host sync per call, whatever the number of metrics.
  :func:`check_finite_array` does the same for actions and returns (numpy).
  :func:`nonfinite_members` / :func:`nonfinite_rows` return one error per member instead, which
  lets a K-seed run retire the diverged seeds and train the others on (``roser_lib.trainer``).
* :class:`StopSignals` turns SIGINT/SIGTERM (Slurm sends SIGTERM before preemption) into a flag.
  The trainer polls it at safe points (every env at an episode end), writes a checkpoint and
  raises :class:`Interrupted`, whose ``exit_code`` is 128 + the signal (130 SIGINT, 143 SIGTERM).
  A second SIGINT stops at once (KeyboardInterrupt), for a user who will not wait.
* :class:`CheckpointClock` says when a checkpoint is due: every ``run.checkpoint_every`` agent
  steps or every ``run.checkpoint_minutes`` of wall time, whichever comes first.
"""
from __future__ import annotations

import math
import signal
import threading
import time
from typing import Any, Mapping

import numpy as np

# Which learning rate to lower first when a metric stops being finite.
_HINTS = (("critic", "agent.critic_lr"), ("q", "agent.critic_lr"), ("td", "agent.critic_lr"),
          ("actor", "agent.actor_lr"), ("action", "agent.actor_lr"), ("entropy", "agent.actor_lr"),
          ("alpha", "agent.temperature_lr"), ("temperature", "agent.temperature_lr"),
          ("encoder", "rep.lr"), ("dynamics", "rep.lr"), ("reward_loss", "rep.lr"), ("terminal", "rep.lr"),
          ("rep", "rep.lr"), ("priority", "agent.critic_lr"), ("return", "agent.critic_lr"))


def hint(metric: str) -> str:
    """The config field to try first when ``metric`` diverges."""
    name = metric.lower()
    for key, field in _HINTS:
        if key in name:
            return field
    return "agent.critic_lr"


class DivergedError(RuntimeError):
    """A run produced a non-finite value. ``details``: agent_step, metric, value, seed, member.

    ``reason`` replaces ``metric=value`` in the message when no value is to blame directly (the
    simulator's PhysicsError)."""

    def __init__(self, step: int, metric: str, value: float, member: int | None = None, seed: int | None = None,
                 reason: str | None = None):
        self.details = {"agent_step": int(step), "metric": metric, "value": float(value), "member": member,
                        "seed": seed}
        who = f" (seed {seed})" if seed is not None else ""
        what = reason or f"{metric}={value}"
        super().__init__(f"diverged at agent step {step}: {what}{who} (try a lower {hint(metric)})")

    @property
    def exit_code(self) -> int:
        return 3


class SeedsDiverged(DivergedError):
    """A K-seed run retired the seeds that diverged and trained the others to the end.

    ``errors``: seed -> why it stopped (its ``failed.json`` holds the details); ``finished``: the
    seeds that finished (folders with ``manifest.json``); ``runs``: their Runs. Exit code 3, as
    for any divergence: the run as a whole did not give every seed asked for."""

    def __init__(self, errors: Mapping[int, str], finished: list[int], runs: list | None = None):
        self.errors, self.finished, self.runs = dict(errors), list(finished), list(runs or [])
        first = next(iter(self.errors))
        self.details = {"seed": first, "member": None}
        RuntimeError.__init__(self, "; ".join(f"seed {s}: {why}" for s, why in self.errors.items())
                              + f"; seeds {self.finished} finished")


def check_finite(metrics: Mapping[str, Any], step: int, seeds: list[int] | None = None) -> None:
    """Raise :class:`DivergedError` for the first non-finite entry of ``metrics``.

    Values are floats, numpy arrays or torch tensors of shape ``()`` or ``(K,)`` (member k is
    seed ``seeds[k]``). Tensors are stacked on their device and moved to the host once.
    """
    errors = nonfinite_members(metrics, step, seeds)
    if errors:
        raise errors[0]


def nonfinite_members(metrics: Mapping[str, Any], step: int, seeds: list[int] | None = None,
                      skip=()) -> list[DivergedError]:
    """One :class:`DivergedError` per member with a non-finite entry in ``metrics`` (naming its
    first bad metric), members in ``skip`` left out; ``[]`` when all is finite. An error whose
    ``details["member"]`` is None came from a value no single member owns (a scalar shared by all).
    """
    if not metrics:
        return []
    rows, tensors = [], {}
    for name in metrics:
        v = metrics[name]
        if hasattr(v, "detach"):  # torch tensor: gather on device, one transfer below
            tensors[name] = v.detach().reshape(-1).double()
        else:
            rows.append((name, np.asarray(v, dtype=float).reshape(-1)))
    if tensors:
        import torch

        width = max(t.numel() for t in tensors.values())
        stacked = torch.stack([t.expand(width) if t.numel() == 1 else t for t in tensors.values()])
        if not bool(torch.isfinite(stacked).all()):  # all finite: the one host sync of the common case
            rows += list(zip(tensors, stacked.cpu().numpy()))
    errors: dict = {}
    for name, values in rows:
        for k in np.flatnonzero(~np.isfinite(values)):
            k = int(k)
            member = k if values.size > 1 or seeds else None
            if member in skip or member in errors:
                continue
            seed = seeds[k] if seeds is not None and k < len(seeds) else None
            errors[member] = DivergedError(step, name, float(values[k]), member, seed)
    return list(errors.values())


def check_finite_array(name: str, values, step: int, seeds: list[int] | None = None) -> None:
    """:func:`check_finite` for one numpy array whose first axis is the member (actions ``(K, A)``,
    returns ``(K,)``): cheap enough to call on every action before it reaches the simulator."""
    errors = nonfinite_rows(name, values, step, seeds)
    if errors:
        raise errors[0]


def nonfinite_rows(name: str, values, step: int, seeds: list[int] | None = None, skip=()) -> list[DivergedError]:
    """:func:`nonfinite_members` for one numpy array whose first axis is the member."""
    a = np.asarray(values, dtype=float)
    if np.isfinite(a).all():
        return []
    rows = a.reshape(a.shape[0], -1) if a.ndim > 1 else a.reshape(-1, 1)
    errors = []
    for k in np.flatnonzero(~np.isfinite(rows).all(axis=1)):
        k = int(k)
        member = k if (a.ndim >= 1 and a.shape[0] > 1) or seeds else None
        if member in skip:
            continue
        value = float(rows[k][~np.isfinite(rows[k])][0])
        seed = seeds[k] if seeds is not None and k < len(seeds) else None
        errors.append(DivergedError(step, name, value, member, seed))
    return errors


# ---------------------------------------------------------------------------------- signals
class Interrupted(SystemExit):
    """The run stopped on a signal after writing a checkpoint; ``exit_code`` = 128 + signal.

    A ``SystemExit`` (code 130 or 143), so that a script or a study worker that does not catch it
    exits with the code a shell and Slurm expect, after its ``finally`` blocks (locks) have run.
    """

    def __init__(self, signum: int, step: int, out_dir=None, note: str = ""):
        self.signum, self.step, self.out_dir = int(signum), int(step), out_dir
        name = signal.Signals(self.signum).name
        where = f"; the checkpoint in {out_dir} resumes it" if out_dir is not None else ""
        super().__init__(128 + self.signum)
        self.message = f"stopped by {name} at agent step {step}{where}{note}"

    def __str__(self) -> str:
        return self.message

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class StopSignals:
    """``with StopSignals() as stop:`` SIGINT/SIGTERM set ``stop.signum`` instead of killing.

    Handlers are installed only in the main thread (elsewhere Python cannot), and the previous
    handlers come back on exit. A signal ignored when the block starts (``nohup ... &`` ignores
    SIGINT) stays ignored: whoever started the process chose that, as POSIX shells honour it. A
    second SIGINT while one is pending raises KeyboardInterrupt at once; a second SIGTERM exits at
    once with the default action.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def _handle(self, signum, frame) -> None:
        if self.signum is not None:  # asked twice: stop now
            signal.signal(signum, self._previous.get(signum, signal.SIG_DFL))
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            signal.raise_signal(signum)
            return
        self.signum = signum
        print(f"\n{signal.Signals(signum).name} received: writing a checkpoint at the next episode end, then "
              "stopping (send it again to stop at once)", flush=True)

    def __enter__(self) -> "StopSignals":
        if self.enabled and threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                if signal.getsignal(s) is not signal.SIG_IGN:
                    self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()


class CheckpointClock:
    """Due every ``every_steps`` agent steps or every ``minutes`` of wall time (0: steps only)."""

    def __init__(self, every_steps: int, minutes: float = 0.0, step: int = 0, clock=time.monotonic):
        self.every_steps, self.seconds, self.clock = int(every_steps), float(minutes) * 60.0, clock
        self.mark(step)

    def mark(self, step: int) -> None:
        """A checkpoint was written (or the run started) at ``step``."""
        self.last_step, self.last_time = int(step), self.clock()

    def due(self, step: int) -> bool:
        if step - self.last_step >= self.every_steps:
            return True
        return self.seconds > 0 and math.isfinite(self.seconds) and self.clock() - self.last_time >= self.seconds
