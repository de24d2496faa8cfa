"""Studies as files: a grid of presets x envs x seeds, its cells on disk, and their collection.

A study file ``studies/NAME.toml`` (parsed with :mod:`tomllib`)::

    name = "pendulum_components"   # required: folder under the results root
    scale = "demo"                 # required: paper | demo | smoke
    presets = ["sac", "sac+os"]    # required: preset names (python -m roser_lib presets)
    envs = ["gym:Pendulum-v1"]     # required: env names (python -m roser_lib envs)
    seeds = [0, 1, 2, 3, 4]        # required: ints; all seeds of a cell train in one process
    steps = 10000                  # optional: run.total_agent_steps
    description = "..."            # optional
    [overrides]                    # optional: config fields -> values, for every cell
    "agent.batch_size" = 64        # (dotted keys quoted, or nested tables [overrides.agent])
    [slurm]                        # optional: submitit parameters (see roser_lib.backends)
    timeout_min = 240

A *cell* is one (preset, env) pair; its seeds live in
``<root>/<name>/cells/<exp_name>/<env with : and / as _>/seed<k>/``. A seed is finished when its
``manifest.json`` carries the hash of the current config and its ``log.csv`` reaches the configured
step count; a cell is finished when all its seeds are. :func:`collect` writes ``results.csv``
(finished cells only) and the study ``manifest.json`` (grid, per-cell status and provenance,
and a ``collections`` history). The format is documented for users in ``data/runs/README.md``.
"""
from __future__ import annotations

import json
import math
import re
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import pandas as pd

from .config import Config
from .presets import canonical_preset, preset
from .provenance import REPO_ROOT, atomic_write_text, default_runs_root, manifest, write_json
from .trainer import LOG_COLUMNS, load_run

REQUIRED = ("name", "scale", "presets", "envs", "seeds")
OPTIONAL = ("steps", "overrides", "slurm", "description")
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


def default_root() -> Path:
    """Where studies go without ``--root``: ``data/runs`` of the project checkout the command runs
    in, ``./runs`` outside one (never next to an installed package)."""
    return default_runs_root()


def safe_name(text: str) -> str:
    """A preset or env name as one folder name (``gym:Pendulum-v1`` -> ``gym_Pendulum-v1``)."""
    return text.replace(":", "_").replace("/", "_")


def _flatten(table: dict, prefix: str = "") -> dict:
    """``{"agent": {"batch_size": 64}}`` -> ``{"agent.batch_size": 64}`` (TOML nested tables)."""
    out = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


@dataclass(frozen=True)
class Cell:
    """One (preset, env) pair of a study, with the configs of all its seeds."""

    preset: str
    env: str
    configs: tuple[Config, ...]

    @property
    def exp_name(self) -> str:
        return self.configs[0].run.exp_name

    @property
    def seeds(self) -> list[int]:
        return [c.run.seed for c in self.configs]

    @property
    def label(self) -> str:
        return f"{self.exp_name} on {self.env}"

    def dir(self, study_dir: Path) -> Path:
        return Path(study_dir) / "cells" / safe_name(self.exp_name) / safe_name(self.env)

    def seed_dir(self, study_dir: Path, seed: int) -> Path:
        return self.dir(study_dir) / f"seed{seed}"

    def with_seeds(self, seeds) -> "Cell":
        """The same cell restricted to ``seeds`` (``sweep --seeds``): its seeds train and finish as
        a group of their own, in the same folders, while the cell counts as done only with all."""
        return replace(self, configs=tuple(c for c in self.configs if c.run.seed in set(seeds)))


@dataclass(frozen=True)
class Study:
    name: str
    scale: str
    presets: tuple[str, ...]
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int | None = None
    overrides: dict = field(default_factory=dict)
    slurm: dict = field(default_factory=dict)
    description: str = ""
    source: Path | None = None  # the study file, when read from one

    def __post_init__(self):
        if not isinstance(self.name, str) or not NAME_PATTERN.match(self.name):
            raise ValueError(f"study name {self.name!r} must be letters, digits and - _ . + (it names a folder)")
        for key in ("presets", "envs", "seeds"):
            values = getattr(self, key)
            if not values:
                raise ValueError(f"study {self.name!r}: {key} is empty")
            if len(set(values)) != len(values):
                raise ValueError(f"study {self.name!r}: {key} lists a value twice: {list(values)}")
        bad = [s for s in self.seeds if not isinstance(s, int) or isinstance(s, bool)]
        if bad:
            raise ValueError(f"study {self.name!r}: seeds must be integers, got {bad}")
        if self.steps is not None and (not isinstance(self.steps, int) or self.steps <= 0):
            raise ValueError(f"study {self.name!r}: steps must be a positive integer, got {self.steps!r}")

    @property
    def config_overrides(self) -> dict:
        """What :func:`roser_lib.presets.preset` needs besides preset, scale, env and seed."""
        return {**self.overrides, **({"run.total_agent_steps": self.steps} if self.steps is not None else {})}

    def config(self, preset_name: str, env: str, seed: int) -> Config:
        return preset(preset_name, self.scale, env=env, seed=seed, **self.config_overrides)

    def aliases(self) -> dict[str, str]:
        """Listed presets that are another name for an earlier listed one (trained once)."""
        out, seen = {}, {}
        for name in self.presets:
            key = canonical_preset(name)  # raises for an unknown name, with the valid ones
            if key in seen:
                out[name] = seen[key]
            else:
                seen[key] = name
        return out

    def cells(self) -> list[Cell]:
        """Every cell of the grid with every seed's config built (and so validated), aliases once."""
        aliases = self.aliases()
        cells = []
        for name in self.presets:
            if name in aliases:
                continue
            for env in self.envs:
                cells.append(Cell(name, env, tuple(self.config(name, env, s) for s in self.seeds)))
        dirs = {}
        for cell in cells:
            other = dirs.setdefault(cell.dir(Path(".")), cell)
            if other is not cell:  # e.g. an override of run.exp_name shared by two presets
                raise ValueError(f"study {self.name!r}: cells {other.preset!r} and {cell.preset!r} on {cell.env} "
                                 f"would share the folder {cell.dir(Path('.'))}")
        return cells

    def grid(self) -> dict:
        return {"presets": list(self.presets), "envs": list(self.envs), "seeds": list(self.seeds),
                "scale": self.scale, "steps": self.steps, "overrides": dict(self.overrides),
                "aliases": self.aliases()}

    def with_changes(self, steps: int | None = None, overrides: dict | None = None,
                     slurm: dict | None = None) -> "Study":
        """The same study with command-line additions (``--steps``, ``--set``, ``--slurm``)."""
        return Study(self.name, self.scale, self.presets, self.envs, self.seeds,
                     steps if steps is not None else self.steps, {**self.overrides, **(overrides or {})},
                     {**self.slurm, **(slurm or {})}, self.description, self.source)


def load_study(path: str | Path) -> Study:
    """Read and check a study file; every error names the file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"no study file {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path} is not valid TOML: {err}") from None
    unknown = set(data) - set(REQUIRED) - set(OPTIONAL)
    missing = [k for k in REQUIRED if k not in data]
    if unknown or missing:
        raise ValueError(f"{path}: " + "; ".join(
            ([f"unknown keys {sorted(unknown)}"] if unknown else []) + ([f"missing keys {missing}"] if missing else []))
            + f" (required: {', '.join(REQUIRED)}; optional: {', '.join(OPTIONAL)})")
    for key in ("presets", "envs", "seeds"):
        if not isinstance(data[key], list):
            raise ValueError(f"{path}: {key} must be a list, got {data[key]!r}")
    for key in ("overrides", "slurm"):
        if not isinstance(data.get(key, {}), dict):
            raise ValueError(f"{path}: [{key}] must be a table, got {data[key]!r}")
    try:
        return Study(name=data["name"], scale=data["scale"], presets=tuple(data["presets"]), envs=tuple(data["envs"]),
                     seeds=tuple(data["seeds"]), steps=data.get("steps"),
                     overrides=_flatten(data.get("overrides", {})), slurm=_flatten(data.get("slurm", {})),
                     description=str(data.get("description", "")), source=path)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


# -- state of cells on disk -------------------------------------------------------------------

class StaleRunError(ValueError):
    """A finished run on disk was made by another config than the study's current one."""


def read_json(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON ({err}); delete it (and rerun the cell) or restore it") from None


def _config_hash(path: Path) -> str:
    try:
        return Config.from_dict(read_json(path)).hash()
    except (TypeError, ValueError) as err:
        raise ValueError(f"{path} is not a config of this roser_lib ({err})") from None


def _last_agent_step(log_path: Path) -> int:
    frame = pd.read_csv(log_path, usecols=["agent_step"])
    return int(frame.agent_step.max()) if len(frame) else 0


def nonfinite_metrics(log_path: Path) -> list[str]:
    """The metrics of a log with a NaN or infinite value (a diverged run)."""
    values = pd.read_csv(log_path, usecols=["metric", "value"])
    return sorted(set(values.metric[~values.value.map(math.isfinite)]))


def seed_state(run_dir: Path, cfg: Config) -> str:
    """``"done"``, ``"diverged"`` (``failed.json``, or a log with non-finite values), ``"started"``
    or ``"absent"``.

    Raises :class:`StaleRunError` for a finished run of another config and ValueError, naming the
    file, for a corrupt manifest or a missing or truncated log of a finished run.
    """
    run_dir = Path(run_dir)
    man_path, log_path = run_dir / "manifest.json", run_dir / "log.csv"
    if not man_path.exists():
        failed, cfg_path = run_dir / "failed.json", run_dir / "config.json"
        if failed.exists():  # the trainer stopped it as diverged
            if read_json(failed).get("config_hash") != cfg.hash():
                raise StaleRunError(f"{run_dir} holds a failed run of another config ({failed}); delete it to "
                                    f"train the current config there")
            return "diverged"
        if cfg_path.exists() and _config_hash(cfg_path) != cfg.hash():
            raise StaleRunError(f"{run_dir} holds a started run of another config ({cfg_path}); delete it to "
                                f"train the current config there")
        return "started" if run_dir.exists() and any(run_dir.iterdir()) else "absent"
    man = read_json(man_path)
    if man.get("config_hash") != cfg.hash():
        raise StaleRunError(f"{run_dir} holds a finished run of another config (hash {man.get('config_hash')}, "
                            f"now {cfg.hash()}); delete it to regenerate it, or write elsewhere")
    if not log_path.exists():
        raise ValueError(f"{log_path} is missing but {man_path} says the run finished")
    last, total = _last_agent_step(log_path), cfg.run.total_agent_steps
    claimed = man.get("agent_steps", total)
    if last < claimed or last < total:
        raise ValueError(f"{log_path} is truncated: it ends at agent step {last}, but {man_path} says {claimed} "
                         f"and the config {total}; delete the seed folder to retrain it")
    return "diverged" if nonfinite_metrics(log_path) else "done"


def finished_seeds(cell: Cell, study_dir: Path) -> list[int]:
    """The cell's seeds whose runs under ``study_dir`` are finished (:func:`seed_state` ``"done"``)."""
    return [s for s, c in zip(cell.seeds, cell.configs) if seed_state(cell.seed_dir(study_dir, s), c) == "done"]


def cell_finished(cell: Cell, study_dir: Path) -> bool:
    return finished_seeds(cell, study_dir) == cell.seeds


def _one(values: list):
    """One value if all seeds agree (the usual case), else the distinct values in order."""
    distinct = []
    for v in values:
        if v not in distinct:
            distinct.append(v)
    return distinct[0] if len(distinct) == 1 else distinct


def _cell_entry(cell: Cell, study_dir: Path, status: str, seed_manifests: list[dict]) -> dict:
    entry = {"exp_name": cell.exp_name, "preset": cell.preset, "env": cell.env, "seeds": cell.seeds,
             "dir": str(cell.dir(study_dir).relative_to(study_dir)), "status": status}
    error = cell.dir(study_dir) / "error.txt"
    if status == "failed":
        entry["error"] = error.read_text().strip().splitlines()[-1]
    if status != "done":
        return entry
    record_path = cell.dir(study_dir) / "cell.json"
    record = read_json(record_path) if record_path.exists() else {}
    entry.update({
        "git_commit": _one([m.get("git_commit") for m in seed_manifests]),
        "versions": _one([m.get("versions") for m in seed_manifests]),
        "hardware": _one([m.get("hardware") for m in seed_manifests]),
        "device": _one([m.get("device") for m in seed_manifests]),
        "config_hashes": {str(s): m.get("config_hash") for s, m in zip(cell.seeds, seed_manifests)},
        # the cell runner's own clock when it trained every seed itself, else its processes' sum
        "wall_time_s": (record.get("wall_time_s") if record.get("trained_seeds") == cell.seeds
                        else process_total(seed_manifests, "wall_time_s")),
        "cpu_time_s": process_total(seed_manifests, "cpu_time_s"),
        "finished": max(m.get("created", "") for m in seed_manifests),
    })
    return entry


def process_total(seed_manifests: list[dict], key: str) -> float:
    """Sum of ``key`` (``cpu_time_s``, ``wall_time_s``) over the processes that trained these seeds.

    Seeds trained together in one process (``vectorised_seeds`` in each manifest) all record that
    process's time, so each such group counts once; a seed trained alone counts for itself.
    """
    per_process: dict = {}
    for i, m in enumerate(seed_manifests):
        group = tuple(m.get("vectorised_seeds") or ()) or ("alone", i)
        per_process[group] = max(per_process.get(group, 0.0), m.get(key) or 0.0)
    return sum(per_process.values())


def collect(study: Study, study_dir: Path, command: str, collection_command: str | None = None) -> dict:
    """Write ``results.csv`` (finished cells only) and ``manifest.json``; return the manifest.

    A previous manifest's provenance is kept when no cell was added; every call appends to
    ``collections``.
    """
    study_dir = Path(study_dir)
    frames, cells, runs = [], [], []
    for cell in study.cells():
        done = cell_finished(cell, study_dir)
        status = "done" if done else ("failed" if (cell.dir(study_dir) / "error.txt").exists() else "unfinished")
        seed_manifests = []
        if done:
            for seed, cfg in zip(cell.seeds, cell.configs):
                run_dir = cell.seed_dir(study_dir, seed)
                saved_cfg, frame = load_run(run_dir)
                if saved_cfg.hash() != cfg.hash():
                    raise StaleRunError(f"{run_dir / 'config.json'} differs from the study's config for this seed")
                man = read_json(run_dir / "manifest.json")
                seed_manifests.append(man)
                frames.append(frame[LOG_COLUMNS])
                runs.append({"exp_name": cell.exp_name, "env": cell.env, "seed": seed, "config_hash": cfg.hash(),
                             "git_commit": man.get("git_commit"), "wall_time_s": man.get("wall_time_s"),
                             "cpu_time_s": man.get("cpu_time_s"), "device": man.get("device")})
        cells.append(_cell_entry(cell, study_dir, status, seed_manifests))
    results = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=LOG_COLUMNS)
    atomic_write_text(study_dir / "results.csv", results.to_csv(index=False))

    done_now = [f"{c['exp_name']}|{c['env']}" for c in cells if c["status"] == "done"]
    fresh = manifest(command=command)
    previous_path = study_dir / "manifest.json"
    previous = read_json(previous_path) if previous_path.exists() else None
    collections = list(previous.get("collections", [])) if previous else []
    if previous and not collections:  # a manifest of the flag-based sweep: its one collection
        old = {f"{c['exp_name']}|{c['env']}" for c in previous.get("cells", [])}
        collections = [{"time": previous.get("created"), "command": previous.get("command"),
                        "git_commit": previous.get("git_commit"), "cells_added": sorted(old)}]
    before = {key for entry in collections for key in entry.get("cells_added", [])}
    added = [key for key in done_now if key not in before]
    collections.append({"time": fresh["created"], "command": collection_command or command,
                        "git_commit": fresh["git_commit"], "cells_added": added})
    keep = previous if previous and not added and "git_commit" in previous else fresh
    out = {"study": study.name, "study_file": _display_path(study.source) if study.source else None,
           "description": study.description, "command": command, "grid": study.grid(), "scale": study.scale,
           "overrides": study.config_overrides, "cells": cells, "runs": runs,
           "cells_done": len(done_now), "cells_total": len(cells), "collections": collections,
           **{k: keep.get(k) for k in ("git_commit", "versions", "hardware", "created")}}
    write_json(previous_path, out)
    return out


def _display_path(path: Path) -> str:
    """A path as a command line should show it: relative to the project when inside it."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


def write_cell_record(cell: Cell, study_dir: Path, trained: list[int], wall_time_s: float, backend: str,
                      host: str) -> None:
    """The cell runner's record: which seeds it trained in this call and how long that took."""
    write_json(cell.dir(study_dir) / "cell.json", {
        "exp_name": cell.exp_name, "preset": cell.preset, "env": cell.env, "seeds": cell.seeds,
        "trained_seeds": trained,
        "config_hashes": {str(s): c.hash() for s, c in zip(cell.seeds, cell.configs)},
        "wall_time_s": wall_time_s, "backend": backend, "host": host,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
