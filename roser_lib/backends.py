"""Where the cells of a study run, and the one progress bar over all of them.

* ``local``: this machine; ``-j 1`` trains the cells one after another in this process, ``-j N``
  in a pool of N spawned worker processes (one cell per worker at a time).
* ``slurm``: one Slurm job per cell through submitit, submitted as one job array
  (``executor.map_array``); a rerun submits only the cells that are still unfinished.
* ``submitit-local``: the same submitit path with its local executor (``-j`` cells per array
  chunk); the tests use it, so the cluster path runs on every CI run.

Every backend calls :func:`run_cell`, which never raises for a failing cell: it writes
``error.txt`` (cell name and traceback) into the cell folder and returns a result dict, so the
sweep goes on. A seed that diverges inside a cell is retired by the trainer and the cell's other
seeds finish first (``roser_lib.trainer``, detail 8); the cell is then failed, its finished seeds
kept. A cell stopped by SIGTERM/SIGINT after its checkpoint is unfinished, not failed: no
``error.txt``, and the signal's exit code propagates. Submitit parameters come from the study's ``[slurm]`` table and ``--slurm K=V``:
the generic names of :class:`submitit.AutoExecutor` (``timeout_min``, ``mem_gb``,
``cpus_per_task``, ``gpus_per_node``, ``nodes``, ``tasks_per_node``, ``name``) as they are, any
other name as a Slurm parameter (``partition``, ``account``, ``array_parallelism``, ...; the
``slurm_`` prefix is optional). ``timeout_min`` defaults to 1440 (submitit's own default is a few
minutes, far too short for a cell).
"""
from __future__ import annotations

import csv
import multiprocessing
import os
import signal
import socket
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from tqdm.auto import tqdm

from .locks import LockedError, RunLock
from .provenance import atomic_write_text
from .study import Cell, nonfinite_metrics, read_json, seed_state, write_cell_record
from .safety import Interrupted
from .trainer import CHECKPOINT, progress_disabled, train

BACKENDS = ("local", "submitit-local", "slurm")
GENERIC_SUBMITIT = ("timeout_min", "mem_gb", "cpus_per_task", "gpus_per_node", "nodes", "tasks_per_node", "name",
                    "stderr_to_stdout")
DEFAULT_TIMEOUT_MIN = 1440


@dataclass(frozen=True)
class CellJob:
    """What a worker needs to train one cell (picklable: sent to processes and Slurm jobs)."""

    cell: Cell
    study_dir: str
    backend: str


def _raise_on_sigterm() -> None:
    """Slurm sends SIGTERM before it kills a job: unwind (release the lock, write error.txt)."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        def handler(signum, frame):
            raise SystemExit(128 + signum)
        signal.signal(signal.SIGTERM, handler)


def train_cell(cell: Cell, study_dir: Path, configs: list) -> None:
    """Train the given seeds of a cell in one process (seed-vectorised); seed ``s`` writes
    ``<cell>/seed<s>/`` exactly as a single run writes its folder."""
    if configs:
        train(configs[0], out_dir=cell.dir(study_dir), seeds=[c.run.seed for c in configs], progress=False)


def _raise_unless_finished(cell: Cell, study_dir: Path) -> None:
    """Name what keeps a cell from being finished after training (a diverged or unfinished seed)."""
    problems = []
    for seed, cfg in zip(cell.seeds, cell.configs):
        run_dir = cell.seed_dir(study_dir, seed)
        state = seed_state(run_dir, cfg)
        if state == "diverged" and (run_dir / "failed.json").exists():  # retrying would diverge again
            problems.append(f"seed {seed} failed: {read_json(run_dir / 'failed.json').get('error', '?')} "
                            f"(in {run_dir / 'failed.json'}; the same config fails the same way)")
        elif state == "diverged":
            problems.append(f"seed {seed} diverged: non-finite {', '.join(nonfinite_metrics(run_dir / 'log.csv'))} "
                            f"in {run_dir / 'log.csv'}")
        elif state != "done":
            problems.append(f"seed {seed} did not finish ({run_dir} has no manifest.json)")
    if problems:
        raise RuntimeError(f"cell {cell.label}: " + "; ".join(problems))


def record_failure(cell: Cell, study_dir: Path, text: str) -> Path:
    path = cell.dir(study_dir) / "error.txt"
    atomic_write_text(path, f"cell {cell.label} ({cell.dir(study_dir)}), seeds {cell.seeds}\n{text.rstrip()}\n")
    return path


def run_cell(job: CellJob) -> dict:
    """Train every unfinished seed of one cell under the cell's lock; never raises for a failure."""
    cell, study_dir = job.cell, Path(job.study_dir)
    cell_dir = cell.dir(study_dir)
    result = {"cell": cell.label, "dir": str(cell_dir), "host": socket.gethostname()}
    start = time.perf_counter()
    try:
        with RunLock(cell_dir):
            _raise_on_sigterm()
            (cell_dir / "error.txt").unlink(missing_ok=True)
            states = {s: seed_state(cell.seed_dir(study_dir, s), c) for s, c in zip(cell.seeds, cell.configs)}
            # a seed retired from the cell's unfinished K-seed run resumes with it (as retired)
            resumable = ("absent", "started", "diverged") if (cell_dir / CHECKPOINT).exists() else ("absent", "started")
            todo = [c for c in cell.configs if states[c.run.seed] in resumable]
            train_cell(cell, study_dir, todo)
            _raise_unless_finished(cell, study_dir)
            wall = time.perf_counter() - start
            write_cell_record(cell, study_dir, [c.run.seed for c in todo], wall, job.backend, result["host"])
        return {**result, "status": "done", "wall_time_s": wall}
    except LockedError as err:  # another worker trains it: not a failure of the cell
        return {**result, "status": "locked", "message": str(err)}
    except Interrupted:  # stopped on a signal after a checkpoint: unfinished and resumable, not failed
        raise
    except (Exception, SystemExit) as err:
        path = record_failure(cell, study_dir, traceback.format_exc())
        if isinstance(err, SystemExit):
            raise
        return {**result, "status": "failed", "message": f"{type(err).__name__}: {err}", "error_file": str(path)}


# -- progress ---------------------------------------------------------------------------------

def _last_logged_step(log_path: Path) -> int:
    """The agent step of the last row of a long-format log.csv, read from its tail."""
    try:
        with open(log_path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            lines = [ln for ln in f.read().decode(errors="replace").splitlines() if ln.strip()]
        row = next(csv.reader([lines[-1]]))
        return int(float(row[5]))
    except (OSError, IndexError, ValueError, StopIteration):
        return 0


class StudyProgress:
    """One tqdm bar over every agent step of the study; a thread polls the seeds' log.csv files."""

    def __init__(self, cells: list[Cell], study_dir: Path, done: set[str], interval_s: float = 2.0,
                 desc: str = "study"):
        self.cells, self.study_dir, self.interval_s = cells, Path(study_dir), interval_s
        self.done = set(done)
        self.failed: set[str] = set()
        self.steps = {c.label: len(c.seeds) * c.configs[0].run.total_agent_steps for c in cells}
        self.total = sum(self.steps.values())
        # the bar starts at what is already logged (finished cells, resumed ones), so its rate is this
        # run's; kept here because a disabled bar counts nothing
        self.n = self.start_n = sum(self._cell_steps(c) for c in cells)
        self.bar = tqdm(total=self.total, initial=self.n, desc=desc, unit="step",
                        disable=progress_disabled(), mininterval=1.0, smoothing=0.05)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._poll_loop, daemon=True)

    def _cell_steps(self, cell: Cell) -> int:
        if cell.label in self.done or cell.label in self.failed:
            return self.steps[cell.label]
        total = cell.configs[0].run.total_agent_steps
        return sum(total if (cell.seed_dir(self.study_dir, s) / "manifest.json").exists()
                   else min(total, _last_logged_step(cell.seed_dir(self.study_dir, s) / "log.csv"))
                   for s in cell.seeds)

    def refresh(self) -> None:
        with self._lock:
            n = sum(self._cell_steps(c) for c in self.cells)
            if n > self.n:
                self.bar.update(n - self.n)
                self.n = n
            self.bar.set_postfix(cells=f"{len(self.done)}/{len(self.cells)}", failed=len(self.failed), refresh=True)

    def cell_result(self, cell: Cell, result: dict) -> None:
        (self.done if result["status"] == "done" else self.failed).add(cell.label)
        self.refresh()

    def _poll_loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.refresh()

    def __enter__(self) -> "StudyProgress":
        self.refresh()
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.bar.close()


# -- backends ---------------------------------------------------------------------------------

def submitit_parameters(params: dict) -> dict:
    """``[slurm]`` keys as :class:`submitit.AutoExecutor` takes them (generic or ``slurm_``-prefixed)."""
    out = {"timeout_min": DEFAULT_TIMEOUT_MIN}
    for key, value in params.items():
        out[key if key in GENERIC_SUBMITIT or key.startswith("slurm_") else f"slurm_{key}"] = value
    return out


def _submitit_executor(backend: str, folder: Path, params: dict):
    try:
        import submitit
    except ImportError:
        raise ImportError(f"--backend {backend} needs submitit: pip install 'roser_lib[cluster]' "
                          "(or pip install submitit)") from None
    try:
        executor = submitit.AutoExecutor(folder=folder, cluster="local" if backend == "submitit-local" else "slurm")
    except RuntimeError as err:  # submitit found no srun/sbatch
        raise ValueError(f"--backend {backend}: {err} (run on a Slurm login node, or use --backend local "
                         "or submitit-local)") from None
    converted = submitit_parameters(params)
    if backend == "submitit-local":  # the local executor ignores Slurm's names; do not warn about them
        converted = {k: v for k, v in converted.items() if not k.startswith("slurm_")}
    try:
        executor.update_parameters(**converted)
    except (ValueError, TypeError, NameError) as err:
        raise ValueError(f"invalid submitit parameters {params}: {err}") from None
    return executor


def execute(jobs: list[CellJob], backend: str, workers: int = 1, params: dict | None = None,
            folder: Path | None = None, on_result: Callable[[Cell, dict], None] = lambda c, r: None,
            wait_for_jobs: bool = True) -> list[dict]:
    """Run the jobs on ``backend``; ``on_result`` is called as each cell ends."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid choices: {', '.join(BACKENDS)}")
    if workers < 1:
        raise ValueError(f"-j must be at least 1, got {workers}")
    results: list[dict] = []

    def finish(job: CellJob, result: dict) -> None:
        results.append(result)
        on_result(job.cell, result)

    if backend == "local" and (workers == 1 or len(jobs) <= 1):
        for job in jobs:
            finish(job, run_cell(job))
    elif backend == "local":
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(run_cell, job): job for job in jobs}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    finish(futures[future], _outcome(futures[future], future.result))
    else:
        executor = _submitit_executor(backend, Path(folder), params or {})
        chunk = len(jobs) if backend == "slurm" else workers  # Slurm limits concurrency itself
        for i in range(0, len(jobs), max(chunk, 1)):
            part = jobs[i:i + chunk]
            submitted = executor.map_array(run_cell, part)
            if not wait_for_jobs:
                results += [{"cell": j.cell.label, "status": "submitted", "job_id": s.job_id} for j, s in zip(part, submitted)]
                continue
            waiting = dict(zip(submitted, part))
            while waiting:
                for sub in [s for s in waiting if s.done()]:
                    job = waiting.pop(sub)
                    finish(job, _outcome(job, sub.result, f"submitit job {sub.job_id} (logs: {sub.paths.stderr})"))
                time.sleep(0.5)
    return results


def _outcome(job: CellJob, get: Callable[[], dict], where: str = "worker process") -> dict:
    """A job's result, or a failure record when the job itself died (killed, out of memory...)."""
    try:
        return get()
    except Exception as err:  # the worker never reached run_cell's own handler
        cell_dir = job.cell.dir(Path(job.study_dir))
        text = f"{where} failed: {type(err).__name__}: {err}"
        if not (cell_dir / "error.txt").exists():
            record_failure(job.cell, Path(job.study_dir), text)
        return {"cell": job.cell.label, "dir": str(cell_dir), "status": "failed", "message": text,
                "error_file": str(cell_dir / "error.txt")}
