"""What a study costs before it runs: per variant, the CPU time of one cell (all its seeds in one
process) at the study's scale, measured on a short piece of the real run, and the whole grid's.

Protocol (issue 9, "measure one cell of each variant first"): for each preset of the study file,
one vectorised run of the study's seeds at the study's scale and overrides on ``--env`` (default
the study's first env), ``--warmup`` random steps then ``--steps`` learning steps, one thread, no
evaluation; the learning phase's CPU seconds per agent step come from the run's own log
(``cpu_seconds`` rows), as in ``bench/seeds.py``. A cell's estimate is that rate times the study's
learning steps (``steps`` minus the preset's ``agent.warmup_steps``); warm-up and evaluation are
left out. ``--calibrate`` (below) shows a finished cell's true cost over the estimate and splits
it, from the cell's own ``cpu_seconds`` log, into evaluation (``eval_share``: the excess of the log
windows holding an evaluation over the median learning window, plus the final evaluation after the
last log row) and learning (``learning_over_estimate``: the cell's mean learning window against
the short measurement's rate, which shows how much slower the learning steps ran in the long run,
e.g. beside other jobs on a shared machine). ``--measure-seeds N`` measures N seeds and
scales by seeds/N, giving no credit for vectorisation (an upper bound: at this width the update is
compute-bound, so the credit is small; ``bench/seeds.py`` measures it at demo width). ``--calibrate DIR`` divides a finished cell's
recorded ``cpu_time_s`` (its seeds' manifests) by its estimate, so the table can say how far the
short measurement is from a whole cell; ``--calibrate-only`` does that for the rows already in
the JSON, measuring nothing (so a loaded machine does not replace an idle-machine measurement).
With ``--calibrate`` the report also plans "the cheapest route to verdicts", pricing each
variant's missing cells at what its finished seeds really cost (:func:`route_prices`); ``--staged
studies/staged`` credits the seeds finished there (``scripts/publish_cells.py --stage``) and counts
their cost in that price.

    MUJOCO_GL=disable TQDM_DISABLE=1 .venv/bin/python bench/study_budget.py studies/cpu-dmc.toml
    ... --presets sac roser --steps 300      # a part; the JSON keeps the other rows
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path

from bench_common import md_table, merge_rows

HERE = Path(__file__).resolve().parent


def measure(study, name: str, env: str, warmup: int, steps: int, seeds: list[int]) -> dict:
    from roser_lib.config import with_overrides
    from roser_lib.trainer import train
    total = warmup + steps
    cfg = with_overrides(study.config(name, env, study.seeds[0]), {
        "agent.warmup_steps": warmup, "run.total_agent_steps": total, "run.log_every": math.gcd(warmup, total),
        "run.eval_every": 10**9, "run.eval_episodes": 1, "run.checkpoint_every": 10**9, "run.cpu_threads": 1})
    run = train(cfg, progress=False, seeds=seeds)[0]
    cpu = run.metric("cpu_seconds").set_index("agent_step").value
    per_step = float(cpu[total] - cpu[warmup]) / steps
    # measured with fewer seeds than the study's: scaled linearly (no credit for vectorisation)
    return {"preset": name, "env": env, "measured_seeds": len(seeds), "study_seeds": len(study.seeds),
            "cpu_s_per_agent_step": per_step * len(study.seeds) / len(seeds)}


def cell_cpu_time(study_dir: Path, exp_name: str, env: str) -> float | None:
    """A finished cell's recorded CPU seconds (its processes' sum: vectorised seeds share one), or None."""
    from roser_lib.study import process_total, safe_name
    cell = study_dir / "cells" / safe_name(exp_name) / safe_name(env)
    mans = sorted(cell.glob("seed*/manifest.json"))
    return process_total([json.loads(m.read_text()) for m in mans], "cpu_time_s") if mans else None


def _process_split(seed_dir: Path, warmup: int) -> tuple[float, float, float]:
    """One training process's (total CPU s, evaluation CPU s, learning CPU s per agent step), from
    one of its seeds' log (every seed of a vectorised process logs that process's ``cpu_seconds``)."""
    import pandas as pd
    log = pd.read_csv(seed_dir / "log.csv")
    total = json.loads((seed_dir / "manifest.json").read_text())["cpu_time_s"]
    cpu = log[log.metric == "cpu_seconds"].set_index("agent_step")["value"].sort_index()
    ends = list(cpu.index[1:])
    delta = cpu.diff().dropna()  # CPU seconds of each log window, indexed by the window's end
    holding = set()  # an evaluation at step s runs in the window ending at s or the next: the larger
    for s in sorted(log.loc[log.metric == "eval_return", "agent_step"].unique()):
        near = [w for w in ends if w >= s][:2]
        if near and s < cpu.index[-1]:
            holding.add(max(near, key=lambda w: delta[w]))
    learning = delta[[w for w, start in zip(ends, cpu.index[:-1]) if start >= warmup and w not in holding]]
    base = float(learning.median())
    eval_cpu = sum(float(delta[w]) - base for w in holding) + (total - float(cpu.iloc[-1]))
    return total, eval_cpu, float(learning.mean()) / float(ends[1] - ends[0])


def cell_split(study_dir: Path, exp_name: str, env: str, warmup: int) -> dict:
    """A finished cell's CPU time split into evaluation and learning, summed over the processes
    that trained it: one for a vectorised cell, one per seed group for a cell run as groups (a
    group's rate covers its own seeds only, so the cell's learning rate is the groups' sum)."""
    from roser_lib.study import safe_name
    groups: dict = {}
    for seed_dir in sorted((study_dir / "cells" / safe_name(exp_name) / safe_name(env)).glob("seed*")):
        group = json.loads((seed_dir / "manifest.json").read_text()).get("vectorised_seeds")
        groups.setdefault(tuple(group) if group else seed_dir.name, seed_dir)
    parts = [_process_split(d, warmup) for d in groups.values()]
    return {"eval_share": sum(p[1] for p in parts) / sum(p[0] for p in parts),
            "learning_cpu_s_per_agent_step": sum(p[2] for p in parts)}


def calibrate(r: dict, study, study_dir: Path) -> None:
    """Add a finished cell's true cost to its row ``r`` (nothing when the cell is not in)."""
    cfg = study.config(r["preset"], r["env"], study.seeds[0])
    actual = cell_cpu_time(study_dir, cfg.run.exp_name, r["env"])
    if actual:
        split = cell_split(study_dir, cfg.run.exp_name, r["env"], cfg.agent.warmup_steps)
        r.update(measured_cell_cpu_hours=actual / 3600,
                 measured_over_estimate=actual / 3600 / r["cell_cpu_hours"],
                 eval_share=split["eval_share"],
                 learning_over_estimate=split["learning_cpu_s_per_agent_step"] / r["cpu_s_per_agent_step"])


def staged_seeds(study, staged_root: Path | None) -> set:
    """``{(preset, env, seed)}`` finished in the stage (``scripts/publish_cells.py --stage``)."""
    from roser_lib.study import finished_seeds
    if staged_root is None or not (Path(staged_root) / study.name).is_dir():
        return set()
    staged = Path(staged_root) / study.name
    return {(c.preset, c.env, s) for c in study.cells() for s in finished_seeds(c, staged)}


def route_prices(estimate: dict, study, study_dir: Path, staged_root: Path | None = None) -> dict:
    """What the route charges for one whole cell of each preset: ``{preset: (CPU-hours, basis)}``.

    A preset with finished seeds (its complete cells in ``study_dir``, its seeds kept in the stage)
    is charged what those seeds really cost on this machine: their processes' recorded CPU time
    (:func:`cell_cpu_time`, so a vectorised group counts once) over the number of
    seeds, times the study's seeds. That figure includes evaluation, warm-up and whatever shared
    the cores, which the short measurement leaves out, and it does not inherit a short measurement's
    error (``sac+os+r``'s one-seed estimate came out well above its first finished cell). A preset
    with no finished seed is charged the table's ``estimate`` (``cell_cpu_hours``), said so in
    ``basis``; one never measured costs infinity."""
    from roser_lib.study import cell_finished
    staged = staged_seeds(study, staged_root)
    seen: dict = {}  # preset -> {"cpu_s", "seeds", "cells" (complete), "staged" (seeds)}
    for cell in study.cells():
        complete = cell_finished(cell, study_dir)
        kept = 0 if complete else sum((cell.preset, cell.env, s) in staged for s in cell.seeds)
        if not (complete or kept):
            continue
        where = study_dir if complete else Path(staged_root) / study.name  # a stage keeps finished seeds only
        tally = seen.setdefault(cell.preset, dict(cpu_s=0.0, seeds=0, cells=0, staged=0))
        tally["cpu_s"] += cell_cpu_time(where, cell.exp_name, cell.env)
        tally["seeds"] += len(cell.seeds) if complete else kept
        tally["cells"] += complete
        tally["staged"] += kept
    prices = {p: (h, "estimate (no finished seed)") for p, h in estimate.items()}
    for p, t in seen.items():
        parts = ([f"{t['cells']} finished cell" + "s" * (t["cells"] != 1)] if t["cells"] else []) + \
                ([f"{t['staged']} staged seed" + "s" * (t["staged"] != 1)] if t["staged"] else [])
        prices[p] = (t["cpu_s"] / 3600 / t["seeds"] * len(study.seeds), "measured: " + " + ".join(parts))
    return prices


def verdict_plan(per_cell: dict, study, study_dir: Path, staged_root: Path | None = None) -> list[dict]:
    """The order in which the findings' primary verdicts become computable at least cost: greedily,
    the finding whose still-missing cells (every task of its primary scope, all seeds) cost the
    fewest CPU-hours next, counting a cell two findings share once. ``per_cell``: the price of one
    cell per preset (:func:`route_prices`; a preset never measured costs infinity, so its findings
    come last). A cell with seeds finished in the
    stage (``staged_root``) costs only its missing seeds' share (seeds vectorise with little
    credit at this width)."""
    import pandas as pd
    from roser_lib import findings
    design = findings.study_design(study.source)
    results = study_dir / "results.csv"
    runs = findings.run_scores(pd.read_csv(results)) if results.exists() else pd.DataFrame(
        columns=["exp_name", "env_name", "seed"])
    have = set(zip(runs["exp_name"], runs["env_name"], runs["seed"]))
    staged = staged_seeds(study, staged_root)
    seeds = design["seeds"]

    def missing(f) -> set:
        return {(p, e) for p in f.weights for e in findings.scope_envs(design, f.primary_scope)
                if any((p, e, s) not in have for s in seeds)}

    def cost(cells) -> float:
        return sum(per_cell.get(p, math.inf) * sum((p, e, s) not in staged for s in seeds) / len(seeds)
                   for p, e in cells)

    def label(p, e) -> str:
        n = sum((p, e, s) in staged for s in seeds)
        return f"{p}/{e}" + (f" ({n}/{len(seeds)} seeds staged)" if n else "")

    planned, plan, todo = set(), [], list(findings.FINDINGS)
    while todo:
        next_cost = {f.id: cost(missing(f) - planned) for f in todo}
        f = min(todo, key=lambda f: (next_cost[f.id], f.id))
        new = sorted(missing(f) - planned)
        planned |= set(new)
        plan.append({"finding": f.id, "claim": f.claim, "scope": f.primary_scope,
                     "cells_missing": len(missing(f)), "new_cells": "; ".join(label(p, e) for p, e in new) or "none",
                     "cpu_hours_next": next_cost[f.id], "cpu_hours_cumulative": cost(planned)})
        todo.remove(f)
    return plan


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("study_file")
    p.add_argument("--env", default=None, help="default: the study's first env")
    p.add_argument("--presets", nargs="+", default=None, help="default: the study's presets")
    p.add_argument("--warmup", type=int, default=500)
    p.add_argument("--steps", type=int, default=1000, help="timed learning steps")
    p.add_argument("--measure-seeds", type=int, default=None,
                   help="measure with the study's first N seeds and scale by seeds/N (no vectorisation credit: "
                        "an upper bound); default all the study's seeds")
    p.add_argument("--calibrate", type=Path, default=None, help="a study folder holding finished cells")
    p.add_argument("--staged", type=Path, default=None,
                   help="with --calibrate: a stage root (studies/staged) whose finished seeds the route credits")
    p.add_argument("--calibrate-only", action="store_true",
                   help="measure nothing: recalibrate the JSON's rows against --calibrate's finished cells")
    p.add_argument("--budget-cpu-hours", type=float, default=30.0)
    p.add_argument("--json", type=Path, default=None, help="default bench/results/study_budget_<study>.json")
    args = p.parse_args()

    import torch
    from roser_lib.provenance import atomic_write_text, manifest, write_json
    from roser_lib.study import load_study
    torch.set_num_threads(1)
    study = load_study(args.study_file)
    env = args.env or study.envs[0]
    json_path = args.json or HERE / "results" / f"study_budget_{study.name}.json"
    previous = json.loads(json_path.read_text()) if json_path.exists() else {}
    command = shlex.join(["python", "bench/study_budget.py", *sys.argv[1:]])
    listed = [n for n in study.presets if n not in study.aliases()]  # an alias trains no cell of its own
    presets = [n for n in (args.presets or study.presets) if n not in study.aliases()]
    load_start, started = os.getloadavg(), time.perf_counter()
    rows = []
    if args.calibrate_only:  # the rows as measured, with their own commits and dates
        if not args.calibrate:
            p.error("--calibrate-only needs --calibrate DIR")
        rows = [dict(r) for r in previous.get("rows", []) if r["preset"] in presets]
        for r in rows:
            calibrate(r, study, args.calibrate)
    for name in [] if args.calibrate_only else presets:
        r = measure(study, name, env, args.warmup, args.steps, list(study.seeds[:args.measure_seeds]))
        cfg = study.config(name, env, study.seeds[0])
        learning = cfg.run.total_agent_steps - cfg.agent.warmup_steps
        r["cell_cpu_hours"] = r["cpu_s_per_agent_step"] * learning / 3600
        if args.calibrate:
            calibrate(r, study, args.calibrate)
        rows.append(r)
        print(f"{name:14s} {r['cpu_s_per_agent_step'] * 1000:7.1f} CPU ms per agent step (all {len(study.seeds)} seeds), "
              f"cell {r['cell_cpu_hours']:.2f} CPU-h", flush=True)
    if args.calibrate_only:
        done = {r["preset"] for r in rows}
        rows += [r for r in previous.get("rows", []) if r["preset"] not in done]
    else:
        rows = merge_rows(rows, previous, "rows", key=lambda r: r["preset"])
    # rows are keyed by the study's own preset names (never an alias: those are skipped above)
    per_cell = {r["preset"]: r["cell_cpu_hours"] for r in rows}
    measured = [n for n in listed if n in per_cell]
    missing = [n for n in listed if n not in per_cell]
    grid = sum(per_cell[n] for n in measured) * len(study.envs)
    settings = {"study": study.name, "scale": study.scale, "env": env, "warmup": args.warmup, "steps": args.steps,
                "threads": 1, "budget_cpu_hours": args.budget_cpu_hours, "measure_seeds": args.measure_seeds}
    load_end, measured_by = os.getloadavg(), command
    if args.calibrate_only:  # nothing measured now: the measurement's own settings and load stand
        settings, measured_by = previous["settings"], previous.get("measured_by", previous["command"])
        load_start, load_end = previous["load_average_start"], previous["load_average_end"]
    result = manifest(command=command, measured_by=measured_by, settings=settings,
        load_average_start=load_start, load_average_end=load_end,
        bench_wall_s=time.perf_counter() - started, rows=rows, grid_cpu_hours=grid,
        grid_cells=len(study.envs) * len(measured), presets_not_measured=missing,
        fits_budget=grid <= args.budget_cpu_hours and not missing)
    write_json(json_path, result)
    table = md_table(rows, ["preset", "env", "measured_seeds", "study_seeds", "cpu_s_per_agent_step", "cell_cpu_hours",
                            "measured_cell_cpu_hours", "measured_over_estimate", "eval_share",
                            "learning_over_estimate", "git_commit"])
    recal = f"; calibrated against finished cells by `{command}`" if args.calibrate_only else ""
    md = (f"# Study budget: {study.name} (bench/study_budget.py)\n\n`{measured_by}`, scale {study.scale}, "
          f"{settings['warmup']} warm-up + {settings['steps']} timed learning steps per variant on {settings['env']}, "
          f"one thread, load average {load_start[0]:.1f} at the start{recal}.\n\n{table}\n\nGrid estimate: **{grid:.1f} CPU-hours** for "
          f"{len(study.envs)} envs x {len(measured)} variants (evaluation and warm-up left out)"
          + (f"; not measured: {', '.join(missing)}" if missing else "")
          + f". Budget: {args.budget_cpu_hours:g} CPU-hours.\n")
    if args.calibrate:
        prices = route_prices(per_cell, study, args.calibrate, args.staged)
        plan = verdict_plan({p: h for p, (h, _) in prices.items()}, study, args.calibrate, args.staged)
        price_rows = [{"preset": n, "cell_cpu_hours": prices[n][0], "basis": prices[n][1]}
                      for n in listed if n in prices]
        result.update(route_prices=price_rows, verdict_plan=plan)
        write_json(json_path, result)
        md += ("\n## The cheapest route to verdicts\n\nFrom the finished cells in "
               f"`{args.calibrate}`: each finding's primary verdict, in the order that makes it computable at "
               "the least cost, a cell two findings share counted once"
               + (f", a cell with seeds finished in `{args.staged}` costing only its missing seeds' share"
                  if args.staged else "")
               + ". A whole cell is priced at what the preset's finished seeds really cost here (their recorded "
               "CPU time per seed, times the study's seeds: evaluation and shared cores included) where it has "
               "any, else at the table's idle-machine estimate:\n\n"
               + md_table(price_rows, ["preset", "cell_cpu_hours", "basis"]) + "\n\n"
               + md_table(plan, list(plan[0])) + "\n")
    atomic_write_text(json_path.with_suffix(".md"), md)
    print(table)
    print(f"grid estimate {grid:.1f} CPU-hours; wrote {json_path} and {json_path.with_suffix('.md')}")


if __name__ == "__main__":
    main()
