"""Studies: presets x envs x seeds into ``data/runs/<study>/`` in long format, resumable.

Each cell is one :func:`roser_lib.trainer.train` run in ``<root>/<study>/cells/<preset>/<env>/seed<k>``;
a cell whose ``manifest.json`` exists is finished and skipped (after checking that it was made by
the same config: a preset that changed since makes the sweep stop with the cell named, rather than
mix old and new runs), an unfinished one resumes from its checkpoint. ``shard=(k, n)`` runs every n-th cell starting at k, so a cluster array job can split a
study; :func:`collect` then merges all finished cells into ``results.csv`` + ``manifest.json``.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import pandas as pd
from tqdm.auto import tqdm

from .config import preset
from .provenance import REPO_ROOT, atomic_write_text, manifest, write_json
from .trainer import LOG_COLUMNS, finished_run, load_run, progress_disabled, train

DEFAULT_ROOT = REPO_ROOT / "data" / "runs"


def _cell_dir(study_dir: Path, name: str, env: str, seed: int) -> Path:
    return study_dir / "cells" / name.replace("/", "_") / env.replace(":", "_").replace("/", "_") / f"seed{seed}"


def run_sweep(study: str, presets: list[str], envs: list[str], seeds: list[int], scale: str = "demo",
              steps: int | None = None, overrides: dict | None = None, root: str | Path | None = None,
              shard: tuple[int, int] = (0, 1), command: str | None = None) -> pd.DataFrame:
    study_dir = Path(root or DEFAULT_ROOT) / study
    extra = dict(overrides or {})
    if steps is not None:
        extra["run.total_agent_steps"] = steps
    # seed-major order: a study stopped early still has every preset for its first seeds
    cells = [(p, e, s) for s in seeds for p in presets for e in envs]
    cfgs = [preset(p, scale, env=e, seed=s, **extra) for p, e, s in cells]  # validate everything up front
    k, n = shard
    start = time.perf_counter()
    mine = list(zip(cells, cfgs))[k::n]
    for (name, env, seed), cfg in tqdm(mine, desc=f"study {study}", unit="run", disable=progress_disabled()):
        out = _cell_dir(study_dir, name, env, seed)
        if finished_run(out, cfg):  # raises for a cell of an older config
            continue
        train(cfg, out_dir=out, progress=False)
    return collect(study, root=root, command=command, wall_time_s=time.perf_counter() - start, scale=scale,
                   overrides=extra)


def collect(study: str, root: str | Path | None = None, command: str | None = None, **extra) -> pd.DataFrame:
    """Merge every finished cell of a study into ``results.csv`` and write the study manifest."""
    study_dir = Path(root or DEFAULT_ROOT) / study
    frames, cells = [], []
    for manifest_path in sorted(study_dir.glob("cells/*/*/seed*/manifest.json")):
        cfg, frame = load_run(manifest_path.parent)
        frames.append(frame)
        cell_manifest = json.loads(manifest_path.read_text())
        cells.append({"exp_name": cfg.run.exp_name, "env": cfg.run.env, "seed": cfg.run.seed,
                      "config_hash": cfg.hash(), "wall_time_s": cell_manifest.get("wall_time_s"),
                      "git_commit": cell_manifest.get("git_commit")})
    if not frames:
        raise FileNotFoundError(f"no finished runs under {study_dir}/cells")
    results = pd.concat(frames, ignore_index=True)[LOG_COLUMNS]
    atomic_write_text(study_dir / "results.csv", results.to_csv(index=False))
    write_json(study_dir / "manifest.json", manifest(command=command, study=study, cells=cells, **extra))
    return results
