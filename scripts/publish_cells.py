"""Copy a study's finished cells from a working root into the committed results, then collect.

A long study runs under a scratch root (``sweep studies/X.toml --root runs/work``) so that no
half-written cell is ever inside ``data/``. This copies each cell whose every seed is finished
(``roser_lib.study.cell_finished``: manifest of the current config, log at the full step count,
all values finite) into ``data/runs/<study>/cells/``: per seed ``config.json``, ``log.csv`` and
``manifest.json``, and the cell's ``cell.json`` (checkpoints and ``agent.pt`` stay behind). Each
file is written atomically. Then the study is collected there (``results.csv``, ``manifest.json``),
with the files' own commits and timings kept, and a committed ``findings.csv`` is recomputed.
Unfinished cells are listed and left alone.

    .venv/bin/python scripts/publish_cells.py studies/cpu-dmc.toml --work runs/work
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from roser_lib.provenance import atomic_write_bytes
from roser_lib.study import cell_finished, collect, default_root, load_study
from roser_lib.sweep import regenerate_command

SEED_FILES = ("config.json", "log.csv", "manifest.json")


def publish(study_file: str, work: Path, dest_root: Path) -> tuple[list[str], list[str]]:
    study = load_study(study_file)
    src, dest = work / study.name, dest_root / study.name
    copied, waiting = [], []
    for cell in study.cells():
        if not cell_finished(cell, src):
            waiting.append(cell.label)
            continue
        if cell_finished(cell, dest):
            continue
        for seed in cell.seeds:
            for name in SEED_FILES:
                atomic_write_bytes(cell.seed_dir(dest, seed) / name, (cell.seed_dir(src, seed) / name).read_bytes())
        record = cell.dir(src) / "cell.json"
        if record.exists():
            atomic_write_bytes(cell.dir(dest) / "cell.json", record.read_bytes())
        if not cell_finished(cell, dest):
            raise RuntimeError(f"{cell.label}: copied, but {cell.dir(dest)} does not read back as finished")
        copied.append(cell.label)
    if dest.exists():  # also after a hand correction of a published cell: the collection is rewritten
        collect(study, dest, command=regenerate_command(study),
                collection_command=f"python scripts/publish_cells.py {study_file} --work {work}")
        refresh_findings(study_file, dest)
    return copied, waiting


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
    p.add_argument("--work", type=Path, required=True, help="the scratch root the sweep ran under (--root)")
    p.add_argument("--dest", type=Path, default=None, help="default: the project's data/runs")
    args = p.parse_args()
    copied, waiting = publish(args.study_file, args.work, args.dest or default_root())
    for label in copied:
        print(f"published {label}")
    print(f"{len(copied)} cell(s) published; {len(waiting)} not finished in {args.work}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
