"""Agent steps per second: our SAC against stable-baselines3's SAC at the same settings, same run.

Settings shared by both (issue 8's protocol): each env of ``--envs`` (default
``gym:HalfCheetah-v5`` and ``dmc:cheetah-run``); MLP 256x2 for actor and critic (twin critics);
batch 256; one gradient update per agent step; ``--warmup`` uniform-random steps before learning,
then ``--steps`` learning steps; CPU; ``torch.set_num_threads(1)``; AdamW with weight decay 0.01,
learning rate 1e-4, initial temperature 0.01, target entropy -|A|/2, our discount (TD-MPC2
heuristic from the episode length: 0.995 for HalfCheetah's 1000 steps, 0.99 for DMC's 500 agent
steps). The timed figure is the learning phase only (warm-up excluded): steps W+1 .. W+N, each
one env step, one action and one update.

Both step the same env object: stable-baselines3 is handed ``roser_lib.envs.make_env(env, seed)``
(actions rescaled to [-1, 1], DMC's action repeat 2, flat float32 observations), not a
``gym.make`` of the bare id, which does not exist for DMC tasks.

Ours is ``train(preset("sac", "paper", env=..., net.critic_hidden=256, net.actor_hidden=256,
agent.replay_ratio=1, agent.batch_size=256, agent.warmup_steps=W, ...))`` and its learning-phase
time comes from the ``steps_per_second`` rows of its own log (logged at t = W and t = W + N, so
the final evaluation is outside the interval). stable-baselines3's is ``SAC("MlpPolicy", ...)
.learn(W + N)`` with a callback that stamps the time after env step W (sb3 trains only once
``num_timesteps > learning_starts``).

Remaining differences (not settings but implementations): our twin critic is one batched
ensemble module (one ``baddbmm`` per layer for both critics) and our optimisers use the fused
AdamW kernel; sb3 runs two ``nn.Sequential`` critics and torch's default optimiser loop; our
log-std is tanh-squashed, sb3's clipped. Per repeat and env, ours and sb3 run back to back, ours
first on even repeats and sb3 first on odd ones; the table reports the median over repeats and
the ratio ours / sb3 per env.

stable-baselines3 is an optional dependency (extra ``bench``): ``pip install -e .[bench]``.

    MUJOCO_GL=disable TQDM_DISABLE=1 python bench/throughput.py
    ... bench/throughput.py --quick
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

from tqdm.auto import tqdm

from bench_common import md_table, train_phases

HERE = Path(__file__).resolve().parent
DEFAULT_ENVS = ("gym:HalfCheetah-v5", "dmc:cheetah-run")
HINT = ("stable-baselines3 is not importable in this Python ({err}). It is the optional `bench` extra: "
        "pip install -e .[bench]   (see bench/README.md to install it beside .venv instead of into it)")


def our_config(env: str, warmup: int, steps: int, seed: int):
    from roser_lib.config import preset
    total = warmup + steps
    return preset("sac", "paper", env=env, seed=seed, **{
        "net.critic_hidden": 256, "net.actor_hidden": 256, "agent.replay_ratio": 1, "agent.batch_size": 256,
        "agent.warmup_steps": warmup, "agent.buffer_size": total, "run.total_agent_steps": total,
        "run.eval_every": 10**9, "run.eval_episodes": 1, "run.log_every": math.gcd(warmup, total),
        "run.checkpoint_every": 10**9, "run.device": "cpu", "run.cpu_threads": 1})


def run_ours(env: str, warmup: int, steps: int, seed: int) -> dict:
    cfg = our_config(env, warmup, steps, seed)
    total = warmup + steps
    run, wall, cpu = train_phases(cfg, warmup, total)
    sps = run.metric("steps_per_second").set_index("agent_step").value
    return {"impl": "roser_lib", "learning_sps": steps / wall, "learning_cpu_sps": steps / cpu if cpu else None,
            "overall_sps": float(sps[total]), "learning_s": wall, "learning_cpu_s": cpu,
            "warmup_s": warmup / sps[warmup], "run_wall_s_incl_final_eval": run.wall_time_s,
            "discount": run.extra["discount"], "parameter_counts": run.agent.parameter_counts(),
            "config_hash": cfg.hash()}


def run_sb3(env: str, warmup: int, steps: int, seed: int, discount: float, act_dim: int) -> dict:
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    class Stamp(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == warmup:
                self.t_warm, self.cpu_warm = time.perf_counter(), time.process_time()
            return True

    torch.set_num_threads(1)
    total = warmup + steps
    from roser_lib.envs import make_env
    # our env object (action rescaling to [-1, 1], action repeat, float32 flat observations), so
    # both implementations step the same MDP and DMC tasks work too
    model = SAC("MlpPolicy", make_env(env, seed), learning_rate=1e-4, buffer_size=total,
                learning_starts=warmup, batch_size=256, tau=5e-3, gamma=discount, train_freq=1, gradient_steps=1,
                ent_coef="auto_0.01", target_entropy=-0.5 * act_dim, device="cpu", seed=seed, verbose=0,
                policy_kwargs=dict(net_arch=[256, 256], optimizer_class=torch.optim.AdamW,
                                   optimizer_kwargs=dict(weight_decay=1e-2)))
    cb = Stamp()
    start = time.perf_counter()
    model.learn(total_timesteps=total, callback=cb, progress_bar=False)
    end, cpu_end = time.perf_counter(), time.process_time()
    counts = {"actor": sum(p.numel() for p in model.actor.parameters()),
              "critic": sum(p.numel() for p in model.critic.parameters())}
    return {"impl": "stable-baselines3", "learning_sps": steps / (end - cb.t_warm),
            "learning_cpu_sps": steps / (cpu_end - cb.cpu_warm), "overall_sps": total / (end - start),
            "learning_s": end - cb.t_warm, "learning_cpu_s": cpu_end - cb.cpu_warm, "warmup_s": cb.t_warm - start, "parameter_counts": counts,
            "gradient_steps": int(model._n_updates)}


def summarise(runs: list[dict], env: str) -> tuple[list[dict], float, float]:
    """Per implementation: medians over repeats; then ours/sb3 ratios (wall and CPU time)."""
    summary = []
    for impl in ("roser_lib", "stable-baselines3"):
        mine = [r for r in runs if r["env"] == env and r["impl"] == impl]
        vals = [r["learning_sps"] for r in mine]
        cvals = [r["learning_cpu_sps"] for r in mine if r["learning_cpu_sps"]]
        med = statistics.median(vals)
        cmed = statistics.median(cvals) if cvals else float("nan")
        summary.append({"env": env, "impl": impl, "learning_sps_median": med, "ms_per_agent_step": 1000 / med,
                        "learning_sps_all": vals, "learning_cpu_sps_median": cmed, "cpu_ms_per_agent_step": 1000 / cmed,
                        "learning_cpu_sps_all": cvals,
                        "overall_sps_median": statistics.median(r["overall_sps"] for r in mine),
                        "parameter_counts": mine[0]["parameter_counts"]})
    ratio = summary[0]["learning_sps_median"] / summary[1]["learning_sps_median"]
    cpu_ratio = summary[0]["learning_cpu_sps_median"] / summary[1]["learning_cpu_sps_median"]
    return summary, ratio, cpu_ratio


def write_results(json_path: Path, args, command: str, runs: list[dict], repeats_done: int,
                  discounts: dict, act_dims: dict, load_start) -> str:
    """JSON + Markdown from the runs of the ``repeats_done`` repeats finished so far (written after
    every repeat, atomically, so a killed measurement keeps what it measured); returns the Markdown."""
    import stable_baselines3

    from roser_lib.provenance import atomic_write_text, manifest, write_json
    per_env, summary = {}, []
    for env in args.envs:
        rows, ratio, cpu_ratio = summarise(runs, env)
        summary += rows
        per_env[env] = {"ratio_ours_over_sb3": ratio, "cpu_ratio_ours_over_sb3": cpu_ratio,
                        "target_entropy": -0.5 * act_dims[env], "discount": discounts[env]}
    result = manifest(command=command, settings={
        "envs": args.envs, "warmup_steps": args.warmup, "timed_learning_steps": args.steps, "repeats": args.repeats,
        "hidden": [256, 256], "batch_size": 256, "updates_per_agent_step": 1, "device": "cpu", "torch_threads": 1,
        "optimizer": "AdamW(lr=1e-4, weight_decay=1e-2)", "initial_temperature": 0.01,
        "target_entropy": "-|A|/2", "sb3_env": "roser_lib.envs.make_env(env, seed)", "quick": args.quick},
        repeats_done=repeats_done, complete=repeats_done == args.repeats,
        stable_baselines3_version=stable_baselines3.__version__, runs=runs, summary=summary, per_env=per_env,
        loadavg_start=load_start, loadavg_end=os.getloadavg())
    write_json(json_path, result)
    columns = ["env", "implementation", "agent steps/s (learning)", "ms/agent step", "CPU ms/agent step",
               "steps/s incl. warm-up", "actor params", "critic params"]
    table = md_table([{"env": s["env"], "implementation": s["impl"], "agent steps/s (learning)": s["learning_sps_median"],
                       "ms/agent step": s["ms_per_agent_step"], "CPU ms/agent step": s["cpu_ms_per_agent_step"],
                       "steps/s incl. warm-up": s["overall_sps_median"],
                       "actor params": s["parameter_counts"]["actor"], "critic params": s["parameter_counts"]["critic"]}
                      for s in summary], columns)
    ratios = md_table([{"env": env, "ratio (wall)": d["ratio_ours_over_sb3"], "ratio (process CPU)": d["cpu_ratio_ours_over_sb3"],
                        "discount": d["discount"]} for env, d in per_env.items()],
                      ["env", "ratio (wall)", "ratio (process CPU)", "discount"])
    partial = "" if result["complete"] else f" (**incomplete: {repeats_done} of {args.repeats} repeats done**)"
    md = (f"# SAC throughput: roser_lib vs stable-baselines3 {stable_baselines3.__version__}\n\n`{command}`\n\n"
          f"commit `{result['git_commit']}`, {result['hardware']['processor']}, torch threads 1, "
          f"{args.warmup} warm-up + {args.steps} timed learning steps, median of {repeats_done} repeat(s) per env"
          f"{partial} (ours/sb3 order alternating), both on the env object of `roser_lib.envs.make_env`, "
          f"created {result['created']}\n\n{table}\n\nRatio ours / sb3 in agent steps per second (learning phase):\n\n"
          f"{ratios}\n\nload average at start/end {load_start[0]:.1f}/{result['loadavg_end'][0]:.1f} "
          f"({os.cpu_count()} cores)\n")
    atomic_write_text(json_path.with_suffix(".md"), md)
    return md


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--envs", nargs="+", default=list(DEFAULT_ENVS), help="roser_lib env names, measured in turn")
    p.add_argument("--warmup", type=int, default=1000, help="random-action agent steps before learning")
    p.add_argument("--steps", type=int, default=3000, help="timed learning steps (one update each)")
    p.add_argument("--repeats", type=int, default=3,
                   help="ours/sb3 pairs per env, the order alternating between repeats; the median is reported")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="default bench/results/throughput.json")
    p.add_argument("--quick", action="store_true", help="sanity run (100 + 300 steps, 1 repeat per env)")
    args = p.parse_args(argv)
    if args.quick:
        args.warmup, args.steps, args.repeats = 100, 300, 1
    json_path = args.json or HERE / "results" / ("quick" if args.quick else "") / "throughput.json"
    command = " ".join(["bench/throughput.py", *map(shlex.quote, sys.argv[1:] if argv is None else argv)])
    try:
        import stable_baselines3
    except ImportError as err:
        print(HINT.format(err=err), file=sys.stderr)
        return 2
    import torch

    from roser_lib.envs import discount_heuristic, episode_agent_steps, make_env

    torch.set_num_threads(1)
    act_dims, discounts = {}, {}
    for env in args.envs:                      # bad names fail here, before any timing
        probe = make_env(env, 0)
        act_dims[env] = probe.action_space.shape[0]
        # the discount our trainer derives (preset leaves agent.discount None); sb3 gets the same
        fixed = our_config(env, args.warmup, args.steps, args.seed).agent.discount
        discounts[env] = fixed if fixed is not None else discount_heuristic(episode_agent_steps(probe))
        probe.close()
    load_start = os.getloadavg()
    runs = []
    with tqdm(total=2 * args.repeats * len(args.envs), desc="throughput runs") as bar:
        for rep in range(args.repeats):
            for env in args.envs:
                seed = args.seed + rep
                # ours first on even repeats, sb3 first on odd ones: neither always runs on a
                # machine warmed (or loaded) by the other
                order = ("ours", "sb3") if rep % 2 == 0 else ("sb3", "ours")
                for which in order:
                    r = (run_ours(env, args.warmup, args.steps, seed) if which == "ours"
                         else run_sb3(env, args.warmup, args.steps, seed, discounts[env], act_dims[env]))
                    if which == "ours" and r["discount"] != discounts[env]:
                        raise RuntimeError(f"{env}: our run used discount {r['discount']}, sb3 got {discounts[env]}")
                    r.update(env=env, repeat=rep, order=order.index(which))
                    runs.append(r)
                    bar.update()
                    tqdm.write(f"repeat {rep} {env} {r['impl']}: {r['learning_sps']:.1f} agent steps/s "
                               f"(learning phase), {1000 / r['learning_sps']:.2f} ms/step")
            md = write_results(json_path, args, command, runs, rep + 1, discounts, act_dims, load_start)
    print(md)
    print(f"wrote {json_path} and {json_path.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
