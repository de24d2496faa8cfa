"""Seed vectorisation: agent steps/s of K seeds in one process against K sequential single runs.

Protocol (issue 8): demo scale on one core (``torch.set_num_threads(1)``, ``run.cpu_threads=1``),
presets ``sac``, ``sac+os`` and ``roser`` on ``--env`` (default ``dmc:cheetah-run``), K = 1, 2, 5
and 10. Each measurement is one real training run (env steps, acting, RSNorm, replay writes,
encoder bursts, updates; no evaluation inside the timed interval): ``--warmup`` random steps,
then ``--steps`` learning steps, and the timed interval is the learning phase, read from the
run's own log (``cpu_seconds`` and ``steps_per_second`` rows at the end of the warm-up and at the
end). The defaults are shorter than a study run (a 500-step warm-up instead of demo's 2000, 1500
learning steps), so the bench fits in about 15 CPU-minutes; the learning phase of a 50k run has
the same per-step cost.

"K sequential single runs" take K times as long as one single run, so their throughput is the
single run's: the ratio for K is ``K * sps(K seeds, per seed) / sps(single run)``, from CPU time
(the steadier figure on a shared machine; wall time is recorded too). Measured side by side: per
repeat, preset and K, a single run and the K-seed run are measured back to back (which one first
alternates with the repeat, and the order of the K values is
reversed on odd repeats), and the table reports the median over repeats of each pair's ratio. Goal: at least 3x at K = 5.

    MUJOCO_GL=disable TQDM_DISABLE=1 .venv/bin/python bench/seeds.py
    ... bench/seeds.py --quick      # seconds; numbers meaningless; bench/results/quick/seeds.json
"""
from __future__ import annotations

import argparse
import math
import os
import shlex
import statistics
import sys
import time
from pathlib import Path

from bench_common import md_table

HERE = Path(__file__).resolve().parent
PRESETS = ("sac", "sac+os", "roser")
KS = (1, 2, 5, 10)


def bench_config(name: str, env: str, warmup: int, steps: int):
    from roser_lib.config import preset
    total = warmup + steps
    return preset(name, "demo", env=env, seed=0, **{
        "agent.warmup_steps": warmup, "run.total_agent_steps": total, "run.log_every": math.gcd(warmup, total),
        "run.eval_every": 10**9, "run.eval_episodes": 1, "run.checkpoint_every": 10**9,
        "run.device": "cpu", "run.cpu_threads": 1})


def measure(name: str, env: str, k: int | None, warmup: int, steps: int) -> dict:
    """One run: ``k=None`` a plain single run, else ``train(..., seeds=range(k))``; learning-phase
    wall and CPU seconds from the run's log."""
    from roser_lib.trainer import train
    cfg = bench_config(name, env, warmup, steps)
    run = train(cfg, progress=False) if k is None else train(cfg, progress=False, seeds=list(range(k)))[0]
    total = warmup + steps
    sps = run.metric("steps_per_second").set_index("agent_step").value
    cpu = run.metric("cpu_seconds").set_index("agent_step").value
    wall_s = total / sps[total] - warmup / sps[warmup]
    cpu_s = float(cpu[total] - cpu[warmup])
    return {"preset": name, "k": 1 if k is None else k, "vectorised": k is not None, "learning_wall_s": wall_s,
            "learning_cpu_s": cpu_s, "per_seed_cpu_sps": steps / cpu_s, "per_seed_wall_sps": steps / wall_s}


def summarise(runs: list[dict], presets, ks) -> list[dict]:
    """Per preset and K: the median over repeats of each pair's ratio K * sps(K seeds) / sps(single)."""
    rows = []
    for name in presets:
        for k in ks:
            pairs = {}
            for r in runs:
                if r["preset"] == name and r["pair_k"] == k:
                    pairs.setdefault(r["repeat"], {})["vec" if r["vectorised"] else "single"] = r
            pairs = [p for p in pairs.values() if len(p) == 2]
            if not pairs:
                continue
            med = lambda f: statistics.median(f(p) for p in pairs)  # noqa: E731
            rows.append({"preset": name, "K": k,
                         "single_run_cpu_sps": med(lambda p: p["single"]["per_seed_cpu_sps"]),
                         "per_seed_cpu_sps": med(lambda p: p["vec"]["per_seed_cpu_sps"]),
                         "total_cpu_sps": med(lambda p: k * p["vec"]["per_seed_cpu_sps"]),
                         "ratio_vs_sequential_cpu": med(lambda p: k * p["vec"]["per_seed_cpu_sps"]
                                                        / p["single"]["per_seed_cpu_sps"]),
                         "ratio_vs_sequential_wall": med(lambda p: k * p["vec"]["per_seed_wall_sps"]
                                                         / p["single"]["per_seed_wall_sps"]),
                         "repeats": len(pairs)})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--env", default="dmc:cheetah-run")
    p.add_argument("--presets", nargs="+", default=list(PRESETS))
    p.add_argument("--ks", nargs="+", type=int, default=list(KS), help="numbers of seeds per process")
    p.add_argument("--warmup", type=int, default=500, help="random-action agent steps before learning")
    p.add_argument("--steps", type=int, default=1500, help="timed learning steps")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--json", type=Path, default=None, help="default bench/results/seeds.json")
    p.add_argument("--quick", action="store_true", help="sanity run (100 + 200 steps, K = 1, 2, sac only)")
    args = p.parse_args()
    if args.quick:
        args.warmup, args.steps, args.ks, args.presets, args.repeats = 100, 200, [1, 2], ["sac"], 1
    json_path = args.json or HERE / "results" / ("quick" if args.quick else "") / "seeds.json"
    command = shlex.join(["python", "bench/seeds.py", *sys.argv[1:]])

    import torch
    from roser_lib.provenance import atomic_write_text, manifest, write_json
    torch.set_num_threads(1)
    load_start = os.getloadavg()
    runs: list[dict] = []
    started = time.perf_counter()
    for rep in range(args.repeats):
        for name in args.presets:
            for k in (args.ks if rep % 2 == 0 else list(reversed(args.ks))):
                # a pair measured back to back: a single run and the K-seed run, order alternating
                for which in ((None, k) if rep % 2 == 0 else (k, None)):
                    r = measure(name, args.env, which, args.warmup, args.steps)
                    r.update(repeat=rep, pair_k=k)
                    runs.append(r)
                    print(f"{name:8s} K={k:2d} {'vectorised' if r['vectorised'] else 'single    '} "
                          f"{r['per_seed_cpu_sps']:7.1f} CPU steps/s per seed", flush=True)
    rows = summarise(runs, args.presets, args.ks)
    k5 = {r["preset"]: r["ratio_vs_sequential_cpu"] for r in rows if r["K"] == 5}
    result = manifest(command=command, settings={
        "env": args.env, "scale": "demo", "warmup": args.warmup, "steps": args.steps, "repeats": args.repeats,
        "presets": args.presets, "ks": args.ks, "threads": 1, "quick": args.quick},
        load_average_start=load_start, load_average_end=os.getloadavg(),
        bench_wall_s=time.perf_counter() - started, rows=rows, runs=runs,
        ratio_k5_cpu=k5, goal="ratio_vs_sequential >= 3 at K = 5 for every preset",
        goal_met={name: v >= 3 for name, v in k5.items()})
    write_json(json_path, result)
    table = md_table(rows, ["preset", "K", "single_run_cpu_sps", "per_seed_cpu_sps", "total_cpu_sps",
                            "ratio_vs_sequential_cpu", "ratio_vs_sequential_wall", "repeats"])
    md = (f"# Seed vectorisation (bench/seeds.py)\n\n`{command}` at {result['git_commit']}, env {args.env}, demo "
          f"scale, {args.warmup} warm-up + {args.steps} timed learning steps, one thread, load average "
          f"{load_start[0]:.1f} at the start.\n\n{table}\n\n*ratio* = K x per-seed steps/s of the K-seed run / "
          f"steps/s of one single run (K sequential runs), from process CPU time (and wall time). "
          f"Goal: >= 3 at K = 5.\n")
    atomic_write_text(json_path.with_suffix(".md"), md)
    print(table)
    print(f"wrote {json_path} and {json_path.with_suffix('.md')}")


if __name__ == "__main__":
    main()
