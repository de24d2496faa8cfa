"""SAC fidelity: does our SAC at a candidate scale score what published SACs score on DMC?

The cpu-dmc study's scale is chosen by this check (issue 9), not by whether components help: for
each candidate scale, the mean over seeds of our SAC's evaluation return at 100k env steps is
compared with the range (min..max over seeds and sources) that published SACs reach at the same
step (``roser_lib.reference.published_range``; sources in ``data/reference/README.md``). A
candidate passes a task when its mean lies inside that range, and passes when it does so on every
locomotion task of the study.

The runs themselves are ordinary run folders (``<root>/<suite>_<task>/seed<k>/`` with ``log.csv``,
``config.json``, ``manifest.json``), made by ``bench/sac_learning.py`` with ``--set`` overrides,
e.g. the width-256 candidate::

    bench/sac_learning.py --envs dmc:walker-walk dmc:cheetah-run --seeds 0 1 2 3 4 --steps 50000 \\
        --set net.critic_hidden=256 --set net.actor_hidden=256 --set agent.batch_size=256 \\
        --set run.eval_every=5000 --set run.eval_episodes=10 --out bench/results/pilot_w256

This script only reads finished runs (a folder without ``manifest.json`` is listed as unfinished,
never counted), applies the decision rule per candidate (``roser_lib.fidelity.verdicts``, the rule chapter 1
shows on the study's own cells) and writes
``bench/results/sac_fidelity.json`` and ``.md``::

    python bench/sac_fidelity.py --candidate w256=bench/results/pilot_w256
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bench_common import md_table
from roser_lib import fidelity
from roser_lib.provenance import atomic_write_text, manifest, write_json
from roser_lib.reference import TASK_CATEGORY, task_name
from roser_lib.trainer import load_run

HERE = Path(__file__).resolve().parent


def score_at(log, env_step: int) -> float | None:
    """The evaluation return logged at ``env_step`` (None when the run did not reach it)."""
    ev = log[(log.metric == "eval_return") & (log.env_step == env_step)]
    return float(ev.value.iloc[-1]) if len(ev) else None


def candidate_rows(name: str, root: Path, env_step: int) -> tuple[list[dict], list[str]]:
    rows, unfinished = [], []
    for run_dir in sorted(root.glob("*/seed*")):
        if not (run_dir / "manifest.json").exists():
            unfinished.append(str(run_dir))
            continue
        cfg, log = load_run(run_dir)
        man = json.loads((run_dir / "manifest.json").read_text())
        rows.append({"candidate": name, "env": cfg.run.env, "seed": cfg.run.seed,
                     "score": score_at(log, env_step), "critic_hidden": cfg.net.critic_hidden,
                     "actor_hidden": cfg.net.actor_hidden, "batch_size": cfg.agent.batch_size,
                     "cpu_time_s": man.get("cpu_time_s"), "agent_steps": man.get("agent_steps"),
                     "git_commit": man.get("git_commit"), "config_hash": man.get("config_hash")})
    return rows, unfinished


def summarise(rows: list[dict], env_step: int) -> list[dict]:
    """Per candidate and task: the seed mean against the published range (``fidelity.compare``)."""
    out = []
    for (cand, env) in sorted({(r["candidate"], r["env"]) for r in rows}):
        scores = [r["score"] for r in rows if r["candidate"] == cand and r["env"] == env
                  and r["score"] is not None]
        c = fidelity.compare(env, scores, env_step)
        out.append({"candidate": cand, **c})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--candidate", action="append", required=True, metavar="NAME=DIR",
                   help="a candidate scale and the folder of its SAC runs (repeatable)")
    p.add_argument("--env-step", type=int, default=fidelity.ENV_STEP, help="the step compared (env steps)")
    p.add_argument("--json", type=Path, default=HERE / "results" / "sac_fidelity.json")
    p.add_argument("--study", type=Path, default=HERE.parent / "studies" / "cpu-dmc.toml",
                   help="its locomotion tasks and seed count are the rule's")
    args = p.parse_args(argv)
    from roser_lib.sweep import load_study
    study = load_study(args.study)
    locomotion = [e for e in study.envs if TASK_CATEGORY.get(task_name(e)) == "locomotion"]
    rows, unfinished = [], []
    for spec in args.candidate:
        if "=" not in spec:
            raise SystemExit(f"--candidate expects NAME=DIR, got {spec!r}")
        name, folder = spec.split("=", 1)
        r, u = candidate_rows(name, Path(folder), args.env_step)
        rows += r
        unfinished += u
    summary = summarise(rows, args.env_step)
    decided = fidelity.verdicts(summary, locomotion, len(study.seeds))
    command = "python bench/sac_fidelity.py " + " ".join(sys.argv[1:] if argv is None else argv)
    result = manifest(command=command, env_step=args.env_step, runs=rows, summary=summary,
                      verdicts=decided, study=str(args.study), unfinished=unfinished,
                      rule="candidate passes a task when its seed mean at env_step lies inside the "
                           "published [min, max] (roser_lib.reference.published_range)")
    write_json(args.json, result)
    md = (f"# SAC fidelity at {args.env_step} env steps\n\n`{command}`\n\ncommit `{result['git_commit']}`, "
          f"created {result['created']}\n\n"
          f"Decision rule: a candidate passes when its mean over {len(study.seeds)} seeds lies inside the "
          f"published range on every locomotion task of `{args.study.name}`; fewer seeds are shown but "
          f"never decide.\n\n" + md_table(decided, ["candidate", *locomotion, "verdict"])
          + "\n\nPer task:\n\n" + md_table(summary, list(summary[0]) if summary else ["candidate"])
          + "\n\nPer run:\n\n" + md_table(rows, list(rows[0]) if rows else ["candidate"])
          + (f"\n\nUnfinished (not counted): {', '.join(unfinished)}\n" if unfinished else "\n"))
    atomic_write_text(args.json.with_suffix(".md"), md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
