"""Build ``data/reference/sac_curves.csv``: published SAC learning curves on DMC, three sources.

Usage (each argument is a git directory of the source repository, a clone or a bare mirror):

    git clone https://github.com/nicklashansen/tdmpc2      /tmp/tdmpc2
    git clone https://github.com/SonyResearch/simba        /tmp/simba
    git clone https://github.com/denisyarats/pytorch_sac   /tmp/pytorch_sac
    python data/reference/fetch_reference.py --tdmpc2 /tmp/tdmpc2 --simba /tmp/simba \
        --pytorch-sac /tmp/pytorch_sac

Only the sources' *data files* are read (``git show <commit>:<path>``, at the pinned commit below,
and checked against the pinned blob id, so a different checkout cannot change the numbers); no
code of theirs is used. The script writes ``sac_curves.csv`` (tidy: source, task, env_step,
seed, return) and ``manifest.json`` (sources, commits, blob ids, licences, protocols, row counts)
next to itself. What each source's numbers are is in ``README.md`` and in ``SOURCES`` here.

Why three sources: the issue asks for at least two independent published SAC curves; the three
differ in implementation (TD-MPC2's baseline, SimBa's JAX SAC, Yarats & Kostrikov's PyTorch SAC),
network size, update ratio and action repeat, which is the spread a "published range" should span.
"""
from __future__ import annotations

import argparse
import hashlib
import io
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd

HERE = Path(__file__).resolve().parent
MAX_ENV_STEP = 1_000_000  # curves are cut here: the study runs 100k env steps; 1M keeps context

# Our task name (roser_lib's dmc:<domain>-<task>, without the prefix) -> each source's name.
# None: the source has no SAC curve for that task.
TASKS = {
    "walker-walk": ("walker-walk", "walker_walk", "walker_walk"),
    "walker-run": ("walker-run", "walker_run", "walker_run"),
    "walker-stand": ("walker-stand", "walker_stand", "walker_stand"),
    "cheetah-run": ("cheetah-run", "cheetah_run", "cheetah_run"),
    "hopper-hop": ("hopper-hop", "hopper_hop", "hopper_hop"),
    "hopper-stand": ("hopper-stand", "hopper_stand", "hopper_stand"),
    "quadruped-walk": ("quadruped-walk", "quadruped_walk", "quadruped_walk"),
    "quadruped-run": ("quadruped-run", "quadruped_run", "quadruped_run"),
    "finger-turn_hard": ("finger-turn-hard", "finger_turn_hard", "finger_turn_hard"),
    "finger-turn_easy": ("finger-turn-easy", "finger_turn_easy", "finger_turn_easy"),
    "finger-spin": ("finger-spin", "finger_spin", "finger_spin"),
    "reacher-hard": ("reacher-hard", "reacher_hard", "reacher_hard"),
    "reacher-easy": ("reacher-easy", "reacher_easy", "reacher_easy"),
    "ball_in_cup-catch": ("cup-catch", None, "ball_in_cup_catch"),
    "acrobot-swingup": ("acrobot-swingup", "acrobot_swingup", "acrobot_swingup"),
    "cartpole-swingup": ("cartpole-swingup", "cartpole_swingup", "cartpole_swingup"),
}

SOURCES = {
    "tdmpc2": dict(
        repository="nicklashansen/tdmpc2", commit="e9f59321933cbc8e11a002b842adc7d4ffae8ff1",
        path="results/sac/<task>.csv", licence="MIT (LICENSE, Copyright (c) Nicklas Hansen 2023)",
        columns="step,reward,seed", seeds="3 (1, 2, 3)", eval_every_env_steps=100_000,
        env_step_unit=("env steps (simulator frames): the files already multiply the trainer's "
                       "step by the action repeat 2 (maintainer, nicklashansen/tdmpc2 issue #45)"),
        evaluation="mean evaluation return as logged by the TD-MPC2 authors' SAC baseline "
                   "(episode count per evaluation not stated in the data files)",
        algorithm="SAC baseline of the TD-MPC2 paper (Hansen et al., ICLR 2024); action repeat 2; "
                  "its hyperparameters are in that paper, not in these files"),
    "simba": dict(
        repository="SonyResearch/simba", commit="7d0358b1f1fa3404fc5ea0ffedf9dc1424b49a45",
        path="results/sac.csv", blob="cc43ec91389335ddc40aec130f75dffeddb83662",
        licence="Apache-2.0 (LICENSE)",
        columns=",exp_name,env_name,seed,metric,env_step,value (metric avg_return kept)",
        seeds="10 (0, 1000, ..., 9000)", eval_every_env_steps=50_000,
        env_step_unit=("env steps: configs/env/dmc_em.yaml, num_env_steps 500000 with "
                       "action_repeat 2; evaluation every 25000 interaction steps = 50000 env steps"),
        evaluation="avg_return: mean over num_eval_episodes = 10 (configs/base.yaml)",
        algorithm="SimBa paper's plain-MLP SAC baseline (configs/agent/sac.yaml: 1 block, hidden "
                  "256, lr 3e-4, no weight decay, no observation normalisation); 2 updates per "
                  "interaction step (configs/base.yaml)"),
    "pytorch_sac": dict(
        repository="denisyarats/pytorch_sac", commit="81c5b536d3a1c5616b2531e446450df412a064fb",
        path="data/sac.csv", blob="ec512ecdf8fb9e16371f96b72bfd508582fa62b9",
        licence="MIT (LICENSE, Copyright (c) 2019 Denis Yarats)",
        columns=",episode,episode_reward,step,run_id,agent,env,seed,experiment,...",
        seeds="1-3 per task (see n_seeds in manifest.json)", eval_every_env_steps=20_000,
        env_step_unit="env steps = agent steps (dmc2gym, action repeat 1)",
        evaluation="episode_reward of the evaluation log (eval_frequency 20000; "
                   "num_eval_episodes 10 in config/train.yaml at this commit)",
        algorithm="Yarats & Kostrikov PyTorch SAC (config/agent/sac.yaml at this commit: hidden "
                  "1024 x 2 layers, batch 1024, lr 1e-4, init temperature 0.1, 1 update per step)"),
}


def git_show(repo: Path, commit: str, path: str) -> tuple[bytes, str]:
    """Bytes of ``path`` at ``commit`` and its blob id (errors name the repo and the path)."""
    def run(*args):
        res = subprocess.run(["git", f"--git-dir={_git_dir(repo)}", *args], capture_output=True)
        if res.returncode:
            raise SystemExit(f"git {' '.join(args)} failed in {repo}: {res.stderr.decode().strip()}")
        return res.stdout
    blob = run("rev-parse", f"{commit}:{path}").decode().strip()
    return run("cat-file", "blob", blob), blob


def _git_dir(repo: Path) -> Path:
    return repo / ".git" if (repo / ".git").exists() else repo


def load_tdmpc2(repo: Path) -> tuple[pd.DataFrame, dict]:
    src, frames, blobs = SOURCES["tdmpc2"], [], {}
    for task, (name, _, _) in TASKS.items():
        if name is None:
            continue
        path = f"results/sac/{name}.csv"
        data, blobs[path] = git_show(repo, src["commit"], path)
        df = pd.read_csv(io.BytesIO(data))
        frames.append(pd.DataFrame(dict(source="tdmpc2", task=task, env_step=df["step"],
                                        seed=df["seed"], value=df["reward"])))
    return pd.concat(frames), blobs


def load_simba(repo: Path) -> tuple[pd.DataFrame, dict]:
    src = SOURCES["simba"]
    data, blob = git_show(repo, src["commit"], src["path"])
    _check_blob(blob, src)
    df = pd.read_csv(io.BytesIO(data), index_col=0)
    df = df[(df["exp_name"] == "sac") & (df["metric"] == "avg_return")]
    names = {v[1]: k for k, v in TASKS.items() if v[1] is not None}
    df = df[df["env_name"].isin(names)]
    return pd.DataFrame(dict(source="simba", task=df["env_name"].map(names),
                             env_step=df["env_step"], seed=df["seed"], value=df["value"])), \
        {src["path"]: blob}


def load_pytorch_sac(repo: Path) -> tuple[pd.DataFrame, dict]:
    src = SOURCES["pytorch_sac"]
    data, blob = git_show(repo, src["commit"], src["path"])
    _check_blob(blob, src)
    df = pd.read_csv(io.BytesIO(data), index_col=0)
    names = {v[2]: k for k, v in TASKS.items() if v[2] is not None}
    df = df[df["env"].isin(names) & (df["agent"] == "sac")]
    return pd.DataFrame(dict(source="pytorch_sac", task=df["env"].map(names),
                             env_step=df["step"], seed=df["seed"],
                             value=df["episode_reward"])), {src["path"]: blob}


def _check_blob(blob: str, src: dict) -> None:
    if blob != src["blob"]:
        raise SystemExit(f"{src['repository']}:{src['path']} at {src['commit']} has blob {blob}, "
                         f"expected {src['blob']}: not the file this reference was built from")


def build(repos: dict[str, Path]) -> tuple[pd.DataFrame, dict]:
    loaders = {"tdmpc2": load_tdmpc2, "simba": load_simba, "pytorch_sac": load_pytorch_sac}
    frames, manifest = [], {"command": "python data/reference/fetch_reference.py "
                                       + " ".join(sys.argv[1:]),
                            "max_env_step": MAX_ENV_STEP, "sources": {}}
    for name, load in loaders.items():
        df, blobs = load(repos[name])
        df = df[df["env_step"] <= MAX_ENV_STEP]
        frames.append(df)
        manifest["sources"][name] = {**SOURCES[name], "blobs": blobs, "rows": len(df),
                                     "n_seeds": df.groupby("task")["seed"].nunique().to_dict()}
    out = pd.concat(frames, ignore_index=True)
    out = out.rename(columns={"value": "return"})
    out["env_step"] = out["env_step"].astype(int)
    out["seed"] = out["seed"].astype(int)
    out = out.sort_values(["source", "task", "seed", "env_step"]).reset_index(drop=True)
    return out, manifest


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tdmpc2", type=Path, required=True)
    ap.add_argument("--simba", type=Path, required=True)
    ap.add_argument("--pytorch-sac", type=Path, required=True, dest="pytorch_sac")
    ap.add_argument("--out", type=Path, default=HERE)
    args = ap.parse_args(argv)
    df, manifest = build({"tdmpc2": args.tdmpc2, "simba": args.simba,
                          "pytorch_sac": args.pytorch_sac})
    csv = df.to_csv(index=False, float_format="%.4f")
    (args.out / "sac_curves.csv").write_text(csv)
    manifest["sac_curves_sha256"] = hashlib.sha256(csv.encode()).hexdigest()
    (args.out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    print(f"wrote {len(df)} rows ({df['source'].nunique()} sources, {df['task'].nunique()} tasks) "
          f"to {args.out / 'sac_curves.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
