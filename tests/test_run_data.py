"""data/runs: every committed study is consistent with its manifest and with the current presets.

Consistency, not completeness: a study whose cells are still being trained (some cells unfinished)
passes, as long as every cell its manifest calls done is finished on disk, ``results.csv`` holds
exactly those cells, and their configs are what the current presets build. If a preset changes,
this fails until the study is regenerated with the command in its manifest, so the book never
shows runs of a config it no longer describes.
"""
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from roser_lib.config import preset
from roser_lib.provenance import REPO_ROOT
from roser_lib.study import Study, cell_finished, collect, load_study, process_total, safe_name, seed_state
from roser_lib.trainer import LOG_COLUMNS, load_run

RUNS = REPO_ROOT / "data" / "runs"
STUDIES = sorted(p.parent for p in RUNS.glob("*/manifest.json"))
KEYS = {"study", "command", "grid", "scale", "overrides", "cells", "runs", "collections", "git_commit", "versions",
        "hardware", "created"}


def check_study(study_dir: Path) -> dict:
    """Assert a study folder's consistency; return its manifest."""
    man = json.loads((study_dir / "manifest.json").read_text())
    assert KEYS <= set(man), f"{study_dir}/manifest.json lacks {sorted(KEYS - set(man))}"
    assert man["study"] == study_dir.name and man["command"].startswith("python -m roser_lib sweep ")
    if man.get("study_file"):
        assert load_study(REPO_ROOT / man["study_file"]).name == study_dir.name
    grid = man["grid"]
    requested = {(p, e) for p in grid["presets"] if p not in grid.get("aliases", {}) for e in grid["envs"]}
    assert {(c["preset"], c["env"]) for c in man["cells"]} == requested
    assert man["cells_done"] == sum(c["status"] == "done" for c in man["cells"])
    frames, runs = [], []
    for cell in man["cells"]:
        cell_dir = study_dir / "cells" / safe_name(cell["exp_name"]) / safe_name(cell["env"])
        assert cell["dir"] == str(cell_dir.relative_to(study_dir)) and cell["seeds"] == grid["seeds"]
        if cell["status"] != "done":
            continue
        assert {"git_commit", "versions", "hardware", "wall_time_s"} <= set(cell)
        seed_mans = [json.loads((cell_dir / f"seed{s}" / "manifest.json").read_text()) for s in cell["seeds"]]
        assert cell["cpu_time_s"] == pytest.approx(process_total(seed_mans, "cpu_time_s")), \
            f"{cell_dir}: cpu_time_s counts a process more than once; re-collect: {man['command']} --collect-only"
        for seed in cell["seeds"]:
            expected = preset(cell["preset"], man["scale"], env=cell["env"], seed=seed, **man["overrides"])
            run_dir = cell_dir / f"seed{seed}"
            assert seed_state(run_dir, expected) == "done", f"{run_dir} is not a finished run"  # hash, log length
            cfg, log = load_run(run_dir)
            assert cfg.hash() == expected.hash(), f"{run_dir} was made by an older config: regenerate with {man['command']}"
            assert cell["config_hashes"][str(seed)] == expected.hash()
            frames.append(log[LOG_COLUMNS])
            runs.append((cell["exp_name"], cell["env"], seed))
    assert [(r["exp_name"], r["env"], r["seed"]) for r in man["runs"]] == runs
    results = pd.read_csv(study_dir / "results.csv")
    assert list(results.columns) == LOG_COLUMNS
    collected = pd.concat(frames, ignore_index=True) if frames else results.iloc[:0]
    pd.testing.assert_frame_equal(results, collected, check_dtype=bool(frames))
    added = [key for entry in man["collections"] for key in entry["cells_added"]]
    assert len(added) == len(set(added)), "a cell was added by two collections"
    assert {f"{c['exp_name']}|{c['env']}" for c in man["cells"] if c["status"] == "done"} <= set(added)
    return man


def test_a_process_that_trained_several_seeds_counts_once():
    together = [{"vectorised_seeds": [0, 1, 2], "cpu_time_s": 100.0, "wall_time_s": 120.0} for _ in range(3)]
    alone = [{"vectorised_seeds": [3], "cpu_time_s": 40.0}, {"cpu_time_s": 30.0}, {"cpu_time_s": 30.0}]
    assert process_total(together, "cpu_time_s") == 100.0 and process_total(together, "wall_time_s") == 120.0
    assert process_total(alone, "cpu_time_s") == 100.0  # three processes, one seed each
    assert process_total(together + alone, "cpu_time_s") == 200.0


def test_there_is_a_study():
    assert STUDIES, "data/runs holds no study"


@pytest.mark.parametrize("study", STUDIES, ids=lambda p: p.name)
def test_committed_study_is_consistent_with_its_manifest_and_the_presets(study):
    check_study(study)


def test_a_partial_study_passes_and_collects_only_its_finished_cells(tmp_path):
    source = RUNS / "pendulum_components"
    man = json.loads((source / "manifest.json").read_text())
    copy = tmp_path / source.name
    shutil.copytree(source, copy)
    unfinished = man["cells"][-1]
    (copy / unfinished["dir"] / f"seed{unfinished['seeds'][0]}" / "manifest.json").unlink()  # as if still training
    grid = man["grid"]
    study = Study(man["study"], grid["scale"], tuple(grid["presets"]), tuple(grid["envs"]), tuple(grid["seeds"]),
                  grid["steps"], grid["overrides"])
    collect(study, copy, command=man["command"])
    partial = check_study(copy)
    assert partial["cells_done"] == len(man["cells"]) - 1
    statuses = {c["exp_name"]: c["status"] for c in partial["cells"]}
    assert statuses[unfinished["exp_name"]] == "unfinished"
    assert unfinished["exp_name"] not in set(pd.read_csv(copy / "results.csv").exp_name)


STAGED = REPO_ROOT / "studies" / "staged"  # scripts/publish_cells.py --stage: finished seeds of incomplete cells
STAGED_STUDIES = sorted(p for p in STAGED.glob("*") if p.is_dir())


@pytest.mark.parametrize("staged", STAGED_STUDIES or [None], ids=lambda p: p.name if p else "none")
def test_staged_seeds_are_finished_runs_of_cells_not_yet_published(staged):
    if staged is None:
        pytest.skip("studies/staged holds no study (no incomplete cell keeps finished seeds)")
    study = load_study(REPO_ROOT / "studies" / f"{staged.name}.toml")
    cells = {c.dir(staged): c for c in study.cells()}
    seed_dirs = sorted(staged.glob("cells/*/*/seed*"))
    assert seed_dirs, f"{staged} holds no seed folder; delete it"
    for seed_dir in seed_dirs:
        cell = cells.get(seed_dir.parent)
        assert cell is not None, f"{seed_dir} is no cell of {study.name}'s grid"
        seed = int(seed_dir.name.removeprefix("seed"))
        assert seed in cell.seeds, f"{seed_dir}: seed {seed} is not one of {cell.seeds}"
        assert seed_state(seed_dir, cell.configs[cell.seeds.index(seed)]) == "done", f"{seed_dir} is not finished"
        assert sorted(q.name for q in seed_dir.iterdir()) == ["config.json", "log.csv", "manifest.json"]
        assert not cell_finished(cell, RUNS / study.name), \
            f"{cell.label} is published: its staged seeds should be gone (scripts/publish_cells.py --stage removes them)"


FINDINGS = sorted(p.parent for p in RUNS.glob("*/findings.csv"))


@pytest.mark.parametrize("study", FINDINGS, ids=lambda p: p.name)
def test_committed_findings_are_those_of_the_committed_results(study):
    """A committed findings.csv is what ``report`` computes from the committed results.csv with the
    reps and seed its manifest records: a cell published without re-running the report fails here."""
    from roser_lib.findings import compute_findings, per_task_contrasts, study_design
    info = json.loads((study / "findings_manifest.json").read_text())
    assert {"command", "git_commit", "versions", "hardware", "reps", "seed"} <= set(info)
    committed = pd.read_csv(study / "findings.csv")
    design = study_design(REPO_ROOT / info["study_file"])
    fresh = compute_findings(pd.read_csv(study / "results.csv"), design, info["reps"], info["seed"])
    stale = f"{study}/findings.csv is stale: rerun {info['command']}"
    assert list(committed["verdict"]) == list(fresh["verdict"]), stale
    for col in ("estimate", "ci_low", "ci_high", "final_estimate"):
        pd.testing.assert_series_equal(committed[col].astype(float), fresh[col].astype(float), check_names=False,
                                       rtol=1e-9, obj=stale)
    fresh_tasks = per_task_contrasts(pd.read_csv(study / "results.csv"), design, info["reps"], info["seed"])
    text = (study / "findings_per_task.csv").read_text()
    committed_tasks = pd.read_csv(study / "findings_per_task.csv") if text.strip() else pd.DataFrame()
    assert committed_tasks.shape == fresh_tasks.shape, stale.replace("findings.csv", "findings_per_task.csv")
    if len(fresh_tasks):
        pd.testing.assert_frame_equal(committed_tasks[["finding", "task", "evidence"]],
                                      fresh_tasks[["finding", "task", "evidence"]], obj=stale)
        for col in ("estimate", "ci_low", "ci_high"):
            pd.testing.assert_series_equal(committed_tasks[col].astype(float), fresh_tasks[col].astype(float),
                                           check_names=False, rtol=1e-9, obj=stale)
