"""Environment facts and cost per step: what the environment appendix of the book reads.

For each env of ``--envs``: suite, observation and action dims, action repeat, episode length
(env steps and agent steps), the discount the trainer derives (``roser_lib.envs.discount_heuristic``)
and the cost of stepping the simulator alone: uniform random actions in [-1, 1] for
``--seconds`` seconds of wall time (resets included, as in training), timed in wall and process
CPU seconds per agent step. No network is involved: this is the floor under every training step
(the agent's update cost is in ``bench/components.py``).

    MUJOCO_GL=disable python bench/envs.py                       # writes bench/results/envs.{json,md}
    MUJOCO_GL=disable python bench/envs.py --envs gym:Pendulum-v1 --seconds 1
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import md_table  # noqa: E402

DEFAULT_ENVS = ("dmc:cartpole-swingup", "dmc:cheetah-run", "dmc:walker-walk", "dmc:humanoid-run",
                "dmc:dog-run", "gym:Pendulum-v1", "gym:Hopper-v5", "gym:HalfCheetah-v5")
RESULTS = Path(__file__).resolve().parent / "results" / "envs.json"


def measure(name: str, seconds: float, seed: int = 0) -> dict:
    """Facts and stepping cost of one env (random actions for ``seconds`` of wall time)."""
    from roser_lib.envs import discount_heuristic, episode_agent_steps, make_env

    env = make_env(name, seed)
    repeat = env.get_wrapper_attr("action_repeat")
    length = episode_agent_steps(env)
    rng = np.random.default_rng(seed)
    act_dim = env.action_space.shape[0]
    env.reset(seed=seed)
    steps = frames = episodes = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - wall0 < seconds:
        _, _, terminated, truncated, info = env.step(rng.uniform(-1.0, 1.0, act_dim).astype(np.float32))
        steps += 1
        frames += int(info["env_steps"])
        if terminated or truncated:
            episodes += 1
            env.reset()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    env.close()
    return {"env": name, "suite": name.split(":", 1)[0], "obs_dim": int(env.observation_space.shape[0]),
            "act_dim": int(act_dim), "action_repeat": int(repeat),
            "episode_env_steps": int(env.get_wrapper_attr("max_episode_frames") or length * repeat),
            "episode_agent_steps": int(length), "discount": discount_heuristic(length),
            "timed_agent_steps": steps, "timed_env_steps": frames, "episodes_finished": episodes,
            "wall_ms_per_agent_step": 1000 * wall / steps, "cpu_ms_per_agent_step": 1000 * cpu / steps,
            "wall_ms_per_env_step": 1000 * wall / frames}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--envs", nargs="+", default=list(DEFAULT_ENVS), help="roser_lib env names")
    p.add_argument("--seconds", type=float, default=3.0, help="wall seconds of random stepping per env")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=RESULTS, help="output (a .md table is written beside it)")
    args = p.parse_args(argv)
    if args.seconds <= 0:
        p.error(f"--seconds must be positive, got {args.seconds}")
    command = shlex.join(["python", "bench/envs.py", *(argv if argv is not None else sys.argv[1:])])

    from roser_lib.provenance import atomic_write_text, manifest, write_json

    load_start = os.getloadavg()
    rows = []
    for name in args.envs:
        rows.append(measure(name, args.seconds, args.seed))
        print(f"{name}: {rows[-1]['wall_ms_per_agent_step']:.3f} ms/agent step (wall), "
              f"{rows[-1]['cpu_ms_per_agent_step']:.3f} ms (CPU)", flush=True)
    result = manifest(command=command, settings={"seconds_per_env": args.seconds, "seed": args.seed,
                                                 "actions": "uniform random in [-1, 1]"},
                      envs=rows, loadavg_start=load_start, loadavg_end=os.getloadavg())
    write_json(args.json, result)
    columns = ["env", "obs_dim", "act_dim", "action_repeat", "episode_agent_steps", "discount",
               "wall_ms_per_agent_step", "cpu_ms_per_agent_step"]
    md = (f"# Environments: dims, episode length, discount, cost per step\n\n`{command}`\n\n"
          f"commit `{result['git_commit']}`, {result['hardware']['processor']}, {args.seconds:g} s of random "
          f"actions per env, created {result['created']}; load average at start/end "
          f"{load_start[0]:.1f}/{result['loadavg_end'][0]:.1f} ({os.cpu_count()} cores)\n\n"
          f"{md_table(rows, columns)}\n")
    atomic_write_text(args.json.with_suffix(".md"), md)
    print(f"wrote {args.json} and {args.json.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
