"""Command line: ``python -m roser_lib {train,sweep,envs,presets,params,report} ...``."""
from __future__ import annotations

import argparse
import sys

from .config import PRESETS, SCALES, diff, flatten, preset


def parse_sets(pairs: list[str]) -> dict[str, str]:
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise ValueError(f"--set expects key=value, got {pair!r} (e.g. --set replay.rule=per)")
        key, value = pair.split("=", 1)
        out[key.strip()] = value.strip()
    return out


def _config_from_args(args) -> "object":
    overrides = parse_sets(args.set or [])
    if args.steps is not None:
        overrides["run.total_agent_steps"] = args.steps
    if getattr(args, "device", None):
        overrides["run.device"] = args.device
    return preset(args.preset, args.scale, env=args.env, seed=args.seed, **overrides)


def _cmd_train(args) -> int:
    from .trainer import train

    cfg = _config_from_args(args)
    print(cfg)
    print(f"\n{args.preset} differs from sac in: {diff(preset('sac', args.scale), preset(args.preset, args.scale)) or 'nothing'}\n")
    run = train(cfg, out_dir=args.out, resume=not args.no_resume)
    evals = run.metric("eval_return")
    final = evals.value.iloc[-1] if len(evals) else float("nan")
    print(f"done: {len(run.log)} log rows, final eval_return {final:.2f}, wall {run.wall_time_s:.1f}s"
          + (f", results in {run.out_dir}" if run.out_dir else ""))
    return 0


def _cmd_sweep(args) -> int:
    from .sweep import run_sweep

    try:
        shard = tuple(int(v) for v in args.shard.split("/"))
        assert len(shard) == 2 and 0 <= shard[0] < shard[1]
    except (ValueError, AssertionError):
        raise ValueError(f"--shard expects K/N with 0 <= K < N (e.g. 0/4), got {args.shard!r}") from None
    run_sweep(args.study, presets=args.presets, envs=args.envs, seeds=args.seeds, scale=args.scale, steps=args.steps,
              overrides=parse_sets(args.set or []), root=args.root, shard=shard,
              command="python -m roser_lib " + " ".join(sys.argv[1:]))
    return 0


def _cmd_envs(args) -> int:
    from .envs import list_envs

    for entry in list_envs():
        print(entry if isinstance(entry, str) else "  ".join(str(v) for v in (entry.values() if isinstance(entry, dict) else entry)))
    return 0


def _cmd_presets(args) -> int:
    if args.fields:
        for key, value in flatten(preset("sac", args.scale)).items():
            print(f"{key} = {value!r}")
        return 0
    base = preset("sac", args.scale)
    width = max(map(len, PRESETS))
    for name in PRESETS:
        changes = {k: v[1] for k, v in diff(base, preset(name, args.scale)).items() if k != "run.exp_name"}
        print(f"{name:<{width}}  " + (", ".join(f"{k}={v!r}" for k, v in changes.items()) or "(the baseline)"))
    return 0


def _cmd_params(args) -> int:
    from .params import parameter_table

    print(parameter_table(args.presets, args.env, args.scale).to_string(index=False))
    return 0


def _cmd_report(argv: list[str]) -> int:
    from .report import main as report_main

    return report_main(argv)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m roser_lib", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    def add_run_args(sp, single: bool):
        sp.add_argument("--scale", default="demo", choices=SCALES)
        sp.add_argument("--steps", type=int, default=None, help="total agent steps (policy decisions)")
        sp.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field, repeatable")
        if single:
            sp.add_argument("--preset", default="sac", choices=list(PRESETS), metavar="PRESET",
                            help=f"one of: {', '.join(PRESETS)}")
            sp.add_argument("--env", default="dmc:cartpole-swingup")
            sp.add_argument("--seed", type=int, default=0)
            sp.add_argument("--device", default=None, choices=["auto", "cpu", "cuda"])

    t = sub.add_parser("train", help="train one agent")
    add_run_args(t, single=True)
    t.add_argument("--out", default=None, help="folder for log.csv, config.json, manifest.json, checkpoints")
    t.add_argument("--no-resume", action="store_true", help="ignore an existing checkpoint in --out")
    t.set_defaults(func=_cmd_train)

    s = sub.add_parser("sweep", help="presets x envs x seeds into data/runs/<study>/ (resumable)")
    add_run_args(s, single=False)
    s.add_argument("--study", required=True)
    s.add_argument("--presets", nargs="+", required=True, choices=list(PRESETS), metavar="PRESET")
    s.add_argument("--envs", nargs="+", required=True)
    s.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    s.add_argument("--root", default=None, help="results root (default: the repo's data/runs)")
    s.add_argument("--shard", default="0/1", help="K/N: run every N-th cell from K (cluster array jobs)")
    s.set_defaults(func=_cmd_sweep)

    e = sub.add_parser("envs", help="list environment names")
    e.set_defaults(func=_cmd_envs)

    pr = sub.add_parser("presets", help="list presets and the fields each changes relative to sac")
    pr.add_argument("--scale", default="demo", choices=SCALES)
    pr.add_argument("--fields", action="store_true", help="print every config field and its default")
    pr.set_defaults(func=_cmd_presets)

    pa = sub.add_parser("params", help="parameter counts of actor, critic and encoder")
    pa.add_argument("--presets", nargs="+", default=["sac", "sac+os", "sac+r", "roser"], choices=list(PRESETS),
                    metavar="PRESET")
    pa.add_argument("--env", default="dmc:dog-run")
    pa.add_argument("--scale", default="paper", choices=SCALES)
    pa.set_defaults(func=_cmd_params)

    sub.add_parser("report", help="re-analysis reports (e.g. `report paper`)", add_help=False)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "report":
        return _cmd_report(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, ImportError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
