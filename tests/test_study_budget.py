"""bench/study_budget.py's calibration: a finished cell's CPU time split into evaluation and learning."""
import json
import sys
from pathlib import Path

import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from study_budget import cell_split  # noqa: E402

WARMUP, LOG, EVAL, STEPS = 2000, 500, 5000, 20_000


def write_cell(root: Path, eval_cost: float, after_log: bool = True, groups=((0, 1),)) -> float:
    """A cell of seeds trained in ``groups`` (one process each; default: both seeds vectorised)
    whose log windows cost 0.1 s in warm-up and 1 s while learning, and each
    evaluation ``eval_cost`` more, in the window after its step (``after_log``) or the one ending
    at it; the final evaluation comes after the last log row. Returns one process's CPU time."""
    rows, cpu = [], 0.0
    evals = list(range(EVAL, STEPS + 1, EVAL))
    for step in range(LOG, STEPS + 1, LOG):
        cpu += 0.1 if step <= WARMUP else 1.0
        if any(step == s + LOG if after_log else step == s for s in evals if s < STEPS):
            cpu += eval_cost
        rows.append(dict(metric="cpu_seconds", agent_step=step, value=cpu))
    rows += [dict(metric="eval_return", agent_step=s, value=1.0) for s in evals]
    total = cpu + eval_cost  # the final evaluation
    for group in groups:
        for seed in group:
            d = root / "cells" / "sac" / "dmc_walker-walk" / f"seed{seed}"
            d.mkdir(parents=True)
            pd.DataFrame(rows).to_csv(d / "log.csv", index=False)
            (d / "manifest.json").write_text(json.dumps({"cpu_time_s": total,
                                                         "vectorised_seeds": list(group)}))
    return total


@pytest.mark.parametrize("after_log", [True, False])
def test_evaluation_and_learning_are_told_apart(tmp_path, after_log):
    total = write_cell(tmp_path, eval_cost=5.0, after_log=after_log)
    got = cell_split(tmp_path, "sac", "dmc:walker-walk", WARMUP)
    assert got["eval_share"] == pytest.approx(5.0 * len(range(EVAL, STEPS + 1, EVAL)) / total)
    assert got["learning_cpu_s_per_agent_step"] == pytest.approx(1.0 / LOG)


def test_a_cell_run_as_seed_groups_sums_its_processes(tmp_path):
    """Three processes (seeds 0-1 together, 2 alone, 3 alone), each logging its own CPU time: the
    cell learns at the sum of their rates, and the evaluation share is the same in each."""
    total = write_cell(tmp_path, eval_cost=5.0, groups=((0, 1), (2,), (3,)))
    got = cell_split(tmp_path, "sac", "dmc:walker-walk", WARMUP)
    assert got["learning_cpu_s_per_agent_step"] == pytest.approx(3 * 1.0 / LOG)
    assert got["eval_share"] == pytest.approx(5.0 * len(range(EVAL, STEPS + 1, EVAL)) / total)


def test_a_cell_without_evaluation_cost_has_no_eval_share(tmp_path):
    write_cell(tmp_path, eval_cost=0.0)
    assert cell_split(tmp_path, "sac", "dmc:walker-walk", WARMUP)["eval_share"] == pytest.approx(0.0, abs=1e-12)


def test_the_verdict_plan_counts_a_shared_cell_once(tmp_path):
    from study_budget import verdict_plan
    from roser_lib.provenance import REPO_ROOT
    from roser_lib.study import load_study
    study = load_study(REPO_ROOT / "studies" / "cpu-dmc.toml")
    per_cell = {p: 1.0 for p in study.presets}
    plan = verdict_plan(per_cell, study, tmp_path)  # no results: every cell missing
    assert [r["finding"] for r in plan][:2] == [2, 1]  # 4 locomotion cells, then 8 minus the 2 sac ones shared
    assert [r["cpu_hours_next"] for r in plan][:2] == [4.0, 6.0]
    used = {p for p in study.presets if p != "sac+er"}  # sac+er enters no finding
    assert plan[-1]["cpu_hours_cumulative"] == len(used) * len(study.envs)
    assert sorted(r["finding"] for r in plan) == list(range(1, 8))


def finish_seeds(study, study_dir: Path, preset: str, env: str, seeds, cpu_s: float = 0.0, group=None) -> None:
    """Seeds of one cell written as finished runs under ``study_dir`` (a study folder or a stage's
    ``<root>/<study>``), each recording ``cpu_s`` CPU seconds, trained alone or as ``group``."""
    (cell,) = [c for c in study.cells() if (c.preset, c.env) == (preset, env)]
    for seed, cfg in zip(cell.seeds, cell.configs):
        if seed not in seeds:
            continue
        d = cell.seed_dir(study_dir, seed)
        d.mkdir(parents=True)
        total = cfg.run.total_agent_steps
        pd.DataFrame([dict(exp_name=preset, env_name=env, seed=seed, metric="eval_return",
                           env_step=2 * total, agent_step=total, value=1.0)]).to_csv(d / "log.csv", index=False)
        (d / "manifest.json").write_text(json.dumps({"config_hash": cfg.hash(), "agent_steps": total,
                                                     "cpu_time_s": cpu_s, "vectorised_seeds": group or [seed]}))


def test_the_route_prices_a_variant_at_what_its_finished_seeds_cost(tmp_path):
    """A complete cell trained as one 5-seed process (its time recorded by every seed, counted
    once) and two staged seeds trained alone give the per-seed mean; a variant with no finished
    seed keeps the estimate, and says so."""
    from study_budget import route_prices
    from roser_lib.provenance import REPO_ROOT
    from roser_lib.study import load_study
    study = load_study(REPO_ROOT / "studies" / "cpu-dmc.toml")
    seeds = list(study.seeds)
    finish_seeds(study, tmp_path / "study", "sac+os+r", "dmc:walker-walk", seeds, cpu_s=5 * 3600.0, group=seeds)
    finish_seeds(study, tmp_path / "staged" / study.name, "sac+os+r", "dmc:cheetah-run", seeds[:2], cpu_s=3 * 3600.0)
    estimate = {p: 20.0 for p in study.presets}
    prices = route_prices(estimate, study, tmp_path / "study", tmp_path / "staged")
    per_seed = (5 + 2 * 3) / (len(seeds) + 2)  # CPU-hours: one 5-seed process, two single seeds
    assert prices["sac+os+r"] == (pytest.approx(per_seed * len(seeds)), "measured: 1 finished cell + 2 staged seeds")
    assert prices["roser"] == (20.0, "estimate (no finished seed)")
    unstaged = route_prices(estimate, study, tmp_path / "study")  # the stage not named: the cell alone
    assert unstaged["sac+os+r"] == (pytest.approx(5.0), "measured: 1 finished cell")


def test_the_verdict_plan_credits_seeds_kept_in_the_stage(tmp_path):
    from study_budget import verdict_plan
    from roser_lib.provenance import REPO_ROOT
    from roser_lib.study import load_study
    study = load_study(REPO_ROOT / "studies" / "cpu-dmc.toml")
    finish_seeds(study, tmp_path / "staged" / study.name, "sac+r", "dmc:cheetah-run", study.seeds[:2])
    per_cell = {p: 1.0 for p in study.presets}
    plain = verdict_plan(per_cell, study, tmp_path / "none")
    staged = verdict_plan(per_cell, study, tmp_path / "none", tmp_path / "staged")
    assert plain[0]["finding"] == staged[0]["finding"] == 2
    assert staged[0]["cpu_hours_next"] == pytest.approx(plain[0]["cpu_hours_next"] - 2 / 5)
    assert "sac+r/dmc:cheetah-run (2/5 seeds staged)" in staged[0]["new_cells"]
    assert staged[-1]["cpu_hours_cumulative"] == pytest.approx(plain[-1]["cpu_hours_cumulative"] - 2 / 5)
