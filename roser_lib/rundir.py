"""A run folder's files, and the rules that keep one folder from mixing or losing results.

A run folder (``train(cfg, out_dir=...)``, or ``out_dir/seed<s>`` for each seed of a K-seed run)
holds:

* ``config.json`` the resolved config, written when the run starts;
* ``log.csv`` the long-format log, appended every ``run.log_every`` agent steps (each append
  rewrites the file atomically, so a reader never sees half a row);
* ``checkpoint.pt`` the resume state while the run is unfinished;
* ``manifest.json`` provenance, written last: its presence means "finished";
* ``failed.json`` instead of ``manifest.json`` when the run diverged;
* ``agent.pt`` the trained networks a finished run keeps (:mod:`roser_lib.policy`);
* ``tensorboard/`` event files when ``run.tensorboard`` is on;
* ``.lock`` while a process writes the folder (:class:`roser_lib.locks.RunLock`).

:func:`prepare_run_folder` decides what a new ``train()`` call may do with a folder: start,
resume, skip a finished run of the same config, or refuse a folder that holds a run of another
config (naming the fields that differ) unless ``force`` wipes the run's files first. Every reader
here names the file it failed on.
"""
from __future__ import annotations

import io
import json
import shutil
from pathlib import Path
from typing import Any

from .config import UNHASHED, Config, diff
from .provenance import atomic_write_bytes, atomic_write_text, manifest, write_json

LOG_COLUMNS = ["exp_name", "env_name", "seed", "metric", "env_step", "agent_step", "value"]
CONFIG, LOG, MANIFEST, FAILED = "config.json", "log.csv", "manifest.json", "failed.json"
CHECKPOINT, AGENT, TENSORBOARD = "checkpoint.pt", "agent.pt", "tensorboard"
RUN_FILES = (CONFIG, LOG, MANIFEST, FAILED, CHECKPOINT, AGENT)
CHECKPOINT_FORMAT = "roser_lib.checkpoint/2"  # /1 was the pickled format of before (weights_only=False)
AGENT_FORMAT = "roser_lib.agent/1"


class RunFolderError(ValueError):
    """A folder cannot be used for this run as it is (another config's run, a failed run)."""


# ---------------------------------------------------------------------------------- readers
def read_json(path: str | Path) -> Any:
    """``json.load`` with the file named in every error (missing, unreadable, corrupt)."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not readable JSON ({type(err).__name__}: {err}); "
                         "delete the run folder's files (or pass --force) to regenerate it") from err


def read_config(path: str | Path) -> Config:
    """A ``config.json`` as a validated :class:`Config`; the error names the file."""
    data = read_json(path)
    try:
        return Config.from_dict(data)
    except (ValueError, TypeError) as err:
        raise ValueError(f"{path}: {err}") from err


def read_log(path: str | Path):
    """A run's ``log.csv`` as a DataFrame, checked: the project's columns, complete last row."""
    import pandas as pd

    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path} does not exist") from None
    if raw and not raw.endswith(b"\n"):
        raise ValueError(f"{path} ends in a partial row (the file was cut while written)")
    try:
        frame = pd.read_csv(io.BytesIO(raw))
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not a readable CSV log ({type(err).__name__}: {err})") from err
    missing = set(LOG_COLUMNS) - set(frame.columns)
    if missing:
        raise ValueError(f"{path} is not a roser_lib log: missing columns {sorted(missing)}")
    return frame


def check_finished(folder: str | Path):
    """Read a finished run's log and check it reaches the step count its manifest records.

    Returns the log. A log cut short (a crash between the last append and the manifest, a
    hand-edited file) is an error naming both files rather than a silently shorter curve.
    """
    folder = Path(folder)
    man = read_json(folder / MANIFEST)
    frame = read_log(folder / LOG)
    steps = man.get("agent_steps") if isinstance(man, dict) else None
    last = int(frame["agent_step"].max()) if len(frame) else 0
    if steps is not None and last != int(steps):
        raise ValueError(f"{folder / LOG} ends at agent step {last}, but {folder / MANIFEST} records a finished "
                         f"run of {steps} agent steps: the log is incomplete; regenerate the run")
    return frame


# ---------------------------------------------------------------------------------- the folder
def config_differences(old: Config, new: Config) -> dict[str, tuple[Any, Any]]:
    """Fields that make two configs different runs (operational fields such as
    ``run.checkpoint_minutes`` do not count: they cannot change results)."""
    return {k: v for k, v in diff(old, new).items() if k not in UNHASHED}


def _describe(differences: dict[str, tuple[Any, Any]], limit: int = 8) -> str:
    items = [f"{k}: {a!r} there, {b!r} now" for k, (a, b) in list(differences.items())[:limit]]
    more = len(differences) - limit
    return "; ".join(items) + (f"; and {more} more" if more > 0 else "")


def folder_state(folder: str | Path, cfg: Config) -> str:
    """What ``folder`` holds for ``cfg``: ``"empty"`` (no run), ``"partial"`` (a started run of this
    config, resumable), ``"finished"`` or ``"failed"`` (of this config).

    Raises :class:`RunFolderError` when the folder holds a run of another config, naming the
    fields that differ.
    """
    folder = Path(folder)
    present = [name for name in RUN_FILES if (folder / name).exists()]
    if not present:
        return "empty"
    if present == [CHECKPOINT]:  # the checkpoint records its own config: its loader checks it
        return "partial"
    if CONFIG not in present:
        raise RunFolderError(f"{folder} holds {', '.join(present)} but no {CONFIG}, so it cannot be told whose "
                             "run they are; use another folder or --force (force=True) to overwrite")
    old = read_config(folder / CONFIG)
    differences = config_differences(old, cfg)
    if differences:
        what = "a finished run" if MANIFEST in present else "a run"
        raise RunFolderError(f"{folder} holds {what} of another config ({_describe(differences)}); "
                             "use another --out, or --force (force=True) to overwrite it")
    if MANIFEST in present:
        return "finished"
    if FAILED in present:
        return "failed"
    return "partial"


def clear_run_files(folder: str | Path) -> None:
    """Delete a run's own files (never anything else a user keeps in the folder)."""
    folder = Path(folder)
    for name in RUN_FILES:
        (folder / name).unlink(missing_ok=True)
    shutil.rmtree(folder / TENSORBOARD, ignore_errors=True)


def prepare_run_folder(folder: str | Path, cfg: Config, force: bool = False, resume: bool = True) -> str:
    """Decide what a run of ``cfg`` does with ``folder``; returns ``"new"``, ``"resume"`` or
    ``"finished"`` (skip it: the same config already finished there).

    ``force`` deletes whatever run the folder holds first. A run of another config, or a run of
    this config that diverged before (``failed.json``: it would diverge again), is refused with
    :class:`RunFolderError` unless ``force``. ``resume=False`` restarts a partial run of this
    config from scratch.
    """
    if force:
        clear_run_files(folder)
        return "new"
    state = folder_state(folder, cfg)
    if state == "failed":
        failed = read_json(Path(folder) / FAILED)
        why = failed.get("error", "it diverged") if isinstance(failed, dict) else "it diverged"
        raise RunFolderError(f"{folder} holds a run of this config that failed ({why}); the same config fails "
                             "the same way: change the config, or pass --force (force=True) to retry")
    if state == "partial":
        if not resume:
            clear_run_files(folder)
            return "new"
        return "resume" if (Path(folder) / CHECKPOINT).exists() else "new"
    return "new" if state == "empty" else state


# ---------------------------------------------------------------------------------- writers
class LogFile:
    """``log.csv`` written as the run goes: every :meth:`append` rewrites the file atomically
    (temporary file + rename), so a watcher or a crash never sees a partial row.

    ``rows`` are the rows the file must start with: ``()`` for a new run, the checkpoint's rows on
    resume (rows appended after that checkpoint are regenerated by the resumed run, so the file is
    reset to the checkpoint's rows first).
    """

    def __init__(self, path: str | Path, rows=(), on_append=None):
        self.path, self.on_append = Path(path), on_append
        self._text = self._csv(list(rows), header=True)
        atomic_write_text(self.path, self._text)

    @staticmethod
    def _csv(rows: list, header: bool) -> str:
        import pandas as pd

        return pd.DataFrame(rows, columns=LOG_COLUMNS).to_csv(index=False, header=header)

    def append(self, rows) -> None:
        rows = list(rows)
        if not rows:
            return
        self._text += self._csv(rows, header=False)
        atomic_write_text(self.path, self._text)
        if self.on_append is not None:
            self.on_append(rows)


def write_failed(folder: str | Path, cfg: Config, error: BaseException, command: str | None = None,
                 **extra: Any) -> Path:
    """Record why a run stopped (``failed.json``: the error, the config hash, provenance) and remove
    a stale ``manifest.json``, so no reader counts the run as finished."""
    folder = Path(folder)
    path = folder / FAILED
    details = {k: (repr(v) if isinstance(v, float) else v) for k, v in getattr(error, "details", {}).items()}
    write_json(path, manifest(command=command, config_hash=cfg.hash(), error=str(error),
                              error_type=type(error).__name__, **details, **extra))
    (folder / MANIFEST).unlink(missing_ok=True)
    return path


# ---------------------------------------------------------------------------------- checkpoints
def save_checkpoint(path: str | Path, payload: dict, fmt: str = CHECKPOINT_FORMAT) -> None:
    """``torch.save`` of plain data (tensors, numbers, strings, lists, dicts) with a format tag,
    written atomically; :func:`load_checkpoint` reads it back with ``weights_only=True``."""
    import torch

    buf = io.BytesIO()
    torch.save({"format": fmt, **payload}, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | Path, fmt: str = CHECKPOINT_FORMAT) -> dict:
    """Load a file written by :func:`save_checkpoint` on the CPU, refusing anything else.

    ``weights_only=True`` unpickles tensors and plain containers only, so a file from elsewhere
    cannot run code; a file without the project's format tag (an old pickled checkpoint, another
    program's file) is refused with the file named. Tensors stay on the CPU: the caller moves them
    (torch generator states must stay CPU byte tensors).
    """
    import pickle

    import torch

    path = Path(path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path} does not exist") from None
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError, AttributeError) as err:
        raise ValueError(f"{path} is not a readable roser_lib file ({type(err).__name__}: "
                         f"{str(err).splitlines()[0] if str(err) else ''}); delete it or pass --no-resume "
                         "(resume=False)") from err
    found = data.get("format") if isinstance(data, dict) else None
    if found != fmt:
        raise ValueError(f"{path} is not a {fmt} file (format {found!r}); it was written by another program or "
                         "an older roser_lib: delete it or pass --no-resume (resume=False)")
    return data
