"""Optional TensorBoard logging (``run.tensorboard=True``, ``train --tensorboard``).

Every row the trainer appends to ``log.csv`` also goes to torch's ``SummaryWriter`` in
``<run folder>/tensorboard``: the same metric names and values, with the env step (simulator
frames, the book's default x axis) as TensorBoard's step, as CleanRL and stable-baselines3 logs
use. ``tensorboard --logdir <out>`` then shows every seed of a study side by side.

``tensorboard`` is an optional dependency (extra ``tensorboard``), imported only when asked for.
"""
from __future__ import annotations

from pathlib import Path

INSTALL = "pip install 'roser_lib[tensorboard]' (or: pip install tensorboard==2.21.0)"


class TensorBoardLog:
    """``SummaryWriter`` fed with ``log.csv`` rows ``(exp_name, env_name, seed, metric, env_step,
    agent_step, value)``; use as :class:`roser_lib.rundir.LogFile`'s ``on_append``."""

    def __init__(self, log_dir: str | Path):
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as err:  # torch raises this when the tensorboard package is missing
            raise ImportError(f"run.tensorboard=True (--tensorboard) needs the tensorboard package, which is not "
                              f"importable ({err}); install it with: {INSTALL}") from err
        self.log_dir = Path(log_dir)
        self.writer = SummaryWriter(log_dir=str(self.log_dir))

    def __call__(self, rows) -> None:
        for _exp, _env, _seed, metric, env_step, _agent_step, value in rows:
            self.writer.add_scalar(metric, float(value), global_step=int(env_step))
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
