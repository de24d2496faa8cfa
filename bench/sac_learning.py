"""Does our SAC learn? SAC at ``demo`` scale on Pendulum and DMC cartpole-swingup, several seeds.

Protocol (the issue's): ``preset("sac", "demo", env=ENV, seed=s, total_agent_steps=N)`` for

* ``gym:Pendulum-v1``: 5 seeds x 10k agent steps. A correct SAC reaches about -200 (random: about
  -1200 to -1500).
* ``dmc:cartpole-swingup``: 5 seeds x 50k agent steps = 100k env steps at action repeat 2.
  Published SACs reach 800-850 there (at full scale, usually 500k env steps and wider networks).

Per seed: the final evaluation return, the mean of the last 3 evaluations, the wall time of the
run and ms per agent step (wall time / agent steps, evaluations and env included). Over seeds: the
IQM with a 95% stratified-bootstrap CI from ``roser_lib.stats.aggregate_estimates`` (rliable
underneath, numpy's global RNG seeded there).

Every run trains with ``train(cfg, out_dir=<out>/<env>/seed<k>/)``: the long-format log, the config
and the manifest land there, and a folder that already has ``manifest.json`` is reused instead of
rerun (a checkpoint left by a crash is resumed by ``train`` itself). So a crash loses no finished
run, and ``--max-minutes`` can stop the sweep early without losing what was done: runs it did not
start are listed under ``not_run`` in the JSON, never filled in.

    MUJOCO_GL=disable TQDM_DISABLE=1 .venv/bin/python bench/sac_learning.py
    ... bench/sac_learning.py --envs gym:Pendulum-v1 --seeds 0 1 2
    ... bench/sac_learning.py --quick          # seconds; numbers meaningless
    ... bench/sac_learning.py --envs dmc:cartpole-swingup --seeds 4 --set net.critic_hidden=256 \
        --set net.actor_hidden=256 --out bench/results/sac_wide --json bench/results/sac_wide.json
    ... bench/sac_learning.py --envs dmc:cartpole-swingup --seeds 4 --pole-stats ...   # what the policy does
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

import numpy as np
from tqdm.auto import tqdm

from bench_common import md_table
from roser_lib.cli import parse_sets
from roser_lib.config import preset
from roser_lib.provenance import atomic_write_text, manifest, write_json
from roser_lib.stats import aggregate_estimates
from roser_lib.trainer import finished_run, load_run, train

HERE = Path(__file__).resolve().parent
DEFAULT_STEPS = {"gym:Pendulum-v1": 10_000, "dmc:cartpole-swingup": 50_000}
REFERENCE = {"gym:Pendulum-v1": "a correct SAC reaches about -200",
             "dmc:cartpole-swingup": "published SACs reach 800-850 (full scale)"}
QUICK = {"agent.warmup_steps": 100, "run.eval_every": 150, "run.eval_episodes": 1, "run.log_every": 50}


def env_dirname(env: str) -> str:
    return env.replace(":", "_").replace("/", "_")


def pole_stats(agent, env_name: str, seed: int) -> dict:
    """What the trained policy does with the pole: one deterministic episode of a DMC cartpole task.

    The observation is ``[x, cos θ, sin θ, ẋ, θ̇]`` (θ = 0 upright). A policy that swings up and
    balances spends most of the episode upright with little angular speed; one that spins the
    pole round and round collects about half the upright reward at high |θ̇| and many rotations.
    """
    from roser_lib.envs import make_env
    env = make_env(env_name, seed)
    obs, _ = env.reset(seed=seed)
    observations, total, done = [obs], 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(agent.act(obs, deterministic=True))
        observations.append(obs)
        total += float(reward)
        done = terminated or truncated
    o = np.asarray(observations, dtype=float)
    angle = np.unwrap(np.arctan2(o[:, 2], o[:, 1]))
    return {"episode_return": total, "upright_fraction": float((o[:, 1] > 0.95).mean()),
            "mean_abs_angular_velocity": float(np.abs(o[:, 4]).mean()),
            "rotations": float(abs(angle[-1] - angle[0]) / (2 * np.pi)),
            "final_upright_fraction_last_half": float((o[len(o) // 2:, 1] > 0.95).mean()),
            "eval_seed": seed}


def one_run(env: str, seed: int, steps: int, root: Path, quick: bool, progress: bool,
            overrides: dict | None = None, with_pole_stats: bool = False) -> dict:
    cfg = preset("sac", "demo", env=env, seed=seed, total_agent_steps=steps,
                 **{**(QUICK if quick else {}), **(overrides or {})})
    out = root / env_dirname(env) / f"seed{seed}"
    reused = finished_run(out, cfg)
    if reused:
        _, log = load_run(out)
    else:
        run = train(cfg, out_dir=out, progress=progress)
        if with_pole_stats:
            write_json(out / "pole_stats.json", pole_stats(run.agent, env, seed + 20_000))
        log = run.log
    man = json.loads((out / "manifest.json").read_text())  # wall and CPU time over all segments
    evals = log[log.metric == "eval_return"].sort_values("agent_step")
    values = evals.value.to_numpy(dtype=float)
    wall = float(man["wall_time_s"])
    agent_steps = int(man["agent_steps"])
    return {"env": env, "seed": seed, "agent_steps": agent_steps, "env_steps": int(man["env_steps"]),
            "final_eval_return": float(values[-1]), "last3_eval_mean": float(values[-3:].mean()),
            "n_evals": int(len(values)), "eval_steps": evals.agent_step.astype(int).tolist(),
            "eval_returns": values.tolist(), "wall_time_s": wall, "ms_per_agent_step": 1000.0 * wall / agent_steps,
            "cpu_time_s": man["cpu_time_s"], "segments": man["segments"],
            "cpu_ms_per_agent_step": 1000.0 * man["cpu_time_s"] / agent_steps,
            "config_hash": cfg.hash(), "run_dir": str(out.relative_to(HERE.parent) if out.is_relative_to(HERE.parent)
                                                      else out),
            "reused": reused, "run_created": man.get("created"), "run_commit": man.get("git_commit"),
            "pole_stats": (json.loads((out / "pole_stats.json").read_text())
                           if (out / "pole_stats.json").exists() else None)}


def summarise(runs: list[dict], reps: int) -> dict:
    out = {"n_seeds": len(runs)}
    for key in ("final_eval_return", "last3_eval_mean"):
        scores = np.array([r[key] for r in runs], dtype=float)
        entry = {"mean": float(scores.mean()), "min": float(scores.min()), "max": float(scores.max())}
        if len(scores) >= 2:
            est = aggregate_estimates({"sac": scores[:, None]}, aggregates=("IQM",), reps=reps, seed=0,
                                      bootstrap="runs").iloc[0]
            entry.update(iqm=float(est.estimate), ci_low=float(est.ci_low), ci_high=float(est.ci_high))
        else:  # one run: no interval (rliable would give a zero-width one)
            entry.update(iqm=float(scores[0]), ci_low=float("nan"), ci_high=float("nan"))
        out[key] = entry
    out["wall_time_s_mean"] = float(np.mean([r["wall_time_s"] for r in runs]))
    out["ms_per_agent_step_mean"] = float(np.mean([r["ms_per_agent_step"] for r in runs]))
    cpu = [r["cpu_ms_per_agent_step"] for r in runs if r["cpu_ms_per_agent_step"] is not None]
    out["cpu_ms_per_agent_step_mean"] = float(np.mean(cpu)) if cpu else None
    return out


def markdown(result: dict) -> str:
    parts = [f"# SAC learning check (demo scale)\n\n`{result['command']}`\n\n"
             f"commit `{result['git_commit']}`, {result['hardware']['processor']}, "
             f"torch threads {result['torch_threads']}, created {result['created']}\n"]
    if result["protocol"].get("overrides"):
        parts.append("\nOverrides of the demo preset: " + ", ".join(
            f"`{k}={v}`" for k, v in result["protocol"]["overrides"].items()) + "\n")
    for env, block in result["envs"].items():
        parts.append(f"\n## {env} ({block['agent_steps']} agent steps, {REFERENCE.get(env, '')})\n")
        rows = [{**{k: r[k] for k in ("seed", "env_steps", "final_eval_return", "last3_eval_mean", "wall_time_s",
                                      "ms_per_agent_step", "cpu_ms_per_agent_step")},
                 **{f"pole: {k}": v for k, v in (r.get("pole_stats") or {}).items()
                    if k in ("upright_fraction", "mean_abs_angular_velocity", "rotations")}}
                for r in block["runs"]]
        parts.append(md_table(rows, list(dict.fromkeys(k for r in rows for k in r)) if rows else ["seed"]))
        s = block.get("summary")
        if s:
            parts.append("\n\n" + md_table(
                [{"statistic": k, "IQM": s[k]["iqm"], "CI low": s[k]["ci_low"], "CI high": s[k]["ci_high"],
                  "mean": s[k]["mean"], "min": s[k]["min"], "max": s[k]["max"], "seeds": s["n_seeds"]}
                 for k in ("final_eval_return", "last3_eval_mean")],
                ["statistic", "IQM", "CI low", "CI high", "mean", "min", "max", "seeds"]))
        if block["not_run"]:
            parts.append(f"\n\nNot run (time budget): seeds {block['not_run']}")
        parts.append("\n")
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--envs", nargs="+", default=list(DEFAULT_STEPS))
    p.add_argument("--seeds", nargs="+", type=int, default=None, help="default 0 1 2 3 4 (--quick: 0)")
    p.add_argument("--steps", type=int, default=None,
                   help="agent steps for every env (default: Pendulum 10000, cartpole 50000, others 50000)")
    p.add_argument("--out", type=Path, default=None, help="run folders (default bench/results/sac_learning)")
    p.add_argument("--json", type=Path, default=None, help="default bench/results/sac_learning.json")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap resamples for the IQM CI")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="start no new run after this much wall time (finished runs are kept)")
    p.add_argument("--quick", action="store_true", help="seconds-long sanity run (seed 0, 300 steps)")
    p.add_argument("--progress", action="store_true", help="per-run progress bars")
    p.add_argument("--pole-stats", action="store_true",
                   help="DMC cartpole: after each new run, record what the final policy does with the pole")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field of every run (repeatable); use with --out and --json")
    args = p.parse_args(argv)
    if args.quick:
        args.seeds, args.steps = args.seeds or [0], args.steps or 300
        args.reps = min(args.reps, 200)
    args.seeds = args.seeds or [0, 1, 2, 3, 4]
    results = HERE / "results" / ("quick" if args.quick else "")
    root = args.out or results / "sac_learning"
    json_path = args.json or results / "sac_learning.json"
    command = " ".join(["bench/sac_learning.py", *map(shlex.quote, sys.argv[1:] if argv is None else argv)])

    import torch
    torch.set_num_threads(1)
    start = time.perf_counter()
    load_start = os.getloadavg()
    blocks: dict = {}
    jobs = [(env, s) for env in args.envs for s in args.seeds]
    overrides = parse_sets(args.set)
    for env in args.envs:
        steps = args.steps or DEFAULT_STEPS.get(env, 50_000)
        blocks[env] = {"agent_steps": steps, "seeds_requested": args.seeds, "runs": [], "not_run": []}
    stopped = False
    for env, seed in tqdm(jobs, desc="sac_learning runs", unit="run"):
        block = blocks[env]
        if args.max_minutes is not None and (time.perf_counter() - start) / 60 > args.max_minutes:
            stopped = True
            block["not_run"].append(seed)
            continue
        r = one_run(env, seed, block["agent_steps"], root, args.quick, args.progress, overrides,
                    with_pole_stats=args.pole_stats and env.startswith("dmc:cartpole"))
        block["runs"].append(r)
        tqdm.write(f"{env} seed {seed}: final {r['final_eval_return']:.1f}, last-3 {r['last3_eval_mean']:.1f}, "
                   f"{r['wall_time_s']:.0f} s, {r['ms_per_agent_step']:.2f} ms/step"
                   + (" (reused)" if r["reused"] else ""))
    for block in blocks.values():
        block["summary"] = summarise(block["runs"], args.reps) if block["runs"] else None
        block["complete"] = not block["not_run"]

    result = manifest(command=command, protocol={"preset": "sac", "scale": "demo", "quick": args.quick,
                                                 "overrides": overrides,
                                                 "ci": "95% percentile bootstrap over seeds (rliable "
                                                       "StratifiedIndependentBootstrap via roser_lib.stats)",
                                                 "reps": args.reps},
                      torch_threads=torch.get_num_threads(), envs=blocks, stopped_by_time_budget=stopped,
                      total_wall_time_s=time.perf_counter() - start,
                      loadavg_start=load_start, loadavg_end=os.getloadavg())
    write_json(json_path, result)
    atomic_write_text(json_path.with_suffix(".md"), markdown(result))
    print(markdown(result))
    print(f"wrote {json_path} and {json_path.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
