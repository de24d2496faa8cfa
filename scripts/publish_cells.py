"""Copy a study's finished cells from working roots into the committed results, then collect.

A long study runs under a scratch root (``sweep studies/X.toml --root runs/work``) so that no
half-written cell is ever inside ``data/``. This copies each cell whose every seed is finished
(``roser_lib.study.seed_state``: manifest of the current config, log at the full step count,
all values finite) into ``data/runs/<study>/cells/``: per seed ``config.json``, ``log.csv`` and
``manifest.json``, and the cell's ``cell.json`` when one root trained all its seeds (checkpoints
and ``agent.pt`` stay behind). Each file is written atomically. Then, when a cell was copied (or with
``--recollect``), the study is collected there (``results.csv``, ``manifest.json``), with the
files' own commits and timings kept, and a committed ``findings.csv`` is recomputed. Unfinished cells are listed and left alone.

A cell may be assembled from several roots (``--work A B``): each seed is taken from the first
root where it is finished, so seed groups trained side by side (``sweep --seeds 0 1 --root A``,
``--seeds 2 3 4 --root B``) or in different sittings make one cell. ``--stage DIR`` keeps the
finished seeds of cells that are not complete yet in ``DIR`` (committed, outside ``data/``, so a
machine whose scratch root does not survive loses no finished seed); give ``DIR`` again as a
``--work`` root next time, and a published cell's staged seeds are removed from it.

    .venv/bin/python scripts/publish_cells.py studies/cpu-dmc.toml --work runs/work
    .venv/bin/python scripts/publish_cells.py studies/cpu-dmc.toml --work runs/a runs/b studies/staged \
        --stage studies/staged
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from roser_lib.provenance import atomic_write_bytes
from roser_lib.study import Cell, cell_finished, collect, default_root, finished_seeds, load_study, read_json
from roser_lib.sweep import regenerate_command

SEED_FILES = ("config.json", "log.csv", "manifest.json")


def finished_sources(cell: Cell, roots: list[Path]) -> dict[int, Path]:
    """``{seed: study dir of the first root where that seed is finished}``."""
    found = {}
    for root in roots:
        for seed in finished_seeds(cell, root):
            found.setdefault(seed, root)
    return found


def _copy_seed(cell: Cell, seed: int, src: Path, dest: Path) -> None:
    for name in SEED_FILES:
        atomic_write_bytes(cell.seed_dir(dest, seed) / name, (cell.seed_dir(src, seed) / name).read_bytes())


def publish(study_file: str, work: Path | list[Path], dest_root: Path,
            stage: Path | None = None, recollect: bool = False) -> tuple[list[str], list[str]]:
    study = load_study(study_file)
    works = [work] if isinstance(work, (str, Path)) else list(work)
    roots = [Path(w) / study.name for w in works]
    dest = dest_root / study.name
    staged = Path(stage) / study.name if stage is not None else None
    copied, waiting = [], []
    for cell in study.cells():
        sources = finished_sources(cell, roots)
        if len(sources) < len(cell.seeds):
            waiting.append(cell.label)
            for seed, src in sources.items() if staged is not None else ():
                if src != staged:  # a finished seed of an incomplete cell: keep it beyond this sitting
                    _copy_seed(cell, seed, src, staged)
            continue
        if not cell_finished(cell, dest):
            for seed, src in sources.items():
                _copy_seed(cell, seed, src, dest)
            # the cell runner's record holds only when one call trained every seed (its wall clock)
            from_roots = set(sources.values())
            record = cell.dir(next(iter(from_roots))) / "cell.json"
            if len(from_roots) == 1 and record.exists() and read_json(record).get("trained_seeds") == cell.seeds:
                atomic_write_bytes(cell.dir(dest) / "cell.json", record.read_bytes())
            if not cell_finished(cell, dest):
                raise RuntimeError(f"{cell.label}: copied, but {cell.dir(dest)} does not read back as finished")
            copied.append(cell.label)
        if staged is not None and cell.dir(staged).exists():  # published: its staged seeds are done with
            shutil.rmtree(cell.dir(staged))
            _prune_empty(cell.dir(staged).parent, stop=Path(stage))
    # a sitting that publishes nothing leaves the collection alone (no empty entry in its manifest's
    # ``collections``); ``recollect`` rewrites it anyway, e.g. after a hand correction of a published cell
    if dest.exists() and (copied or recollect):
        collect(study, dest, command=regenerate_command(study),
                collection_command=(f"python scripts/publish_cells.py {study_file} --work {' '.join(map(str, works))}"
                                    + (f" --stage {stage}" if stage is not None else "")))
        refresh_findings(study_file, dest)
    return copied, waiting


def _prune_empty(folder: Path, stop: Path) -> None:
    """Remove ``folder`` and its parents below ``stop`` while they are empty, so that a stage whose
    last cell was published holds no empty study folder (git would not keep it, but this checkout
    would, and ``tests/test_run_data.py`` reads a study folder there as one with staged seeds)."""
    while folder != stop and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
        folder = folder.parent


def refresh_findings(study_file: str, study_dir: Path) -> None:
    """Recompute a committed ``findings.csv`` from the new ``results.csv``, with the reps, seed and
    figure choice its manifest records, so that findings never lag the cells they are made of
    (``tests/test_run_data.py`` checks that they do not)."""
    record = study_dir / "findings_manifest.json"
    if not record.exists():
        return
    from roser_lib.findings import main as report
    info = json.loads(record.read_text())
    argv = ["--study-file", study_file, "--results", str(study_dir / "results.csv"), "--out", str(study_dir),
            "--reps", str(info["reps"]), "--seed", str(info["seed"])]
    report(argv + ([] if info.get("figures") else ["--no-figures"]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("study_file")
    p.add_argument("--work", type=Path, nargs="+", required=True,
                   help="the scratch root(s) the sweep ran under (--root); a cell's seeds may come from several")
    p.add_argument("--stage", type=Path, default=None,
                   help="keep the finished seeds of incomplete cells here (e.g. studies/staged)")
    p.add_argument("--dest", type=Path, default=None, help="default: the project's data/runs")
    p.add_argument("--recollect", action="store_true",
                   help="rewrite results.csv, manifest.json and findings.csv even when no cell is new")
    args = p.parse_args()
    copied, waiting = publish(args.study_file, args.work, args.dest or default_root(), args.stage, args.recollect)
    for label in copied:
        print(f"published {label}")
    print(f"{len(copied)} cell(s) published; {len(waiting)} not finished in {' '.join(map(str, args.work))}"
          + (f" (their finished seeds kept in {args.stage})" if args.stage else ""), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
