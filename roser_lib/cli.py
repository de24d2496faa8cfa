"""Command line: ``python -m roser_lib {train,eval,sweep,envs,presets,params,report} ...``.

``train`` builds its config in this order, each step overriding the one before:
the scale's sizes < the preset (or ``--config FILE``) < ``--set KEY=VALUE`` (a later ``--set`` of a
field wins) < the flags ``--env``, ``--seed``, ``--steps``, ``--device``, ``--tensorboard``. A flag
that overrides a ``--set`` of the same field says so. Exit codes: 0 done (or skipped: the same
config already finished in ``--out``), 2 bad input or a folder that cannot be used, 3 diverged
(``failed.json``), 130/143 stopped by SIGINT/SIGTERM after a checkpoint (the resume command is
printed).
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from .config import coerce, diff, field_help, resolve_key, with_overrides
from .presets import PRESET_ALIASES, PRESETS, SCALES, canonical_preset, preset

PRESET_CHOICES = list(PRESETS) + list(PRESET_ALIASES)


def parse_sets(pairs: list[str]) -> dict[str, str]:
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise ValueError(f"--set expects key=value, got {pair!r} (e.g. --set replay.rule=per)")
        key, value = pair.split("=", 1)
        out[key.strip()] = value.strip()
    return out


# flag -> the field it sets; flags win over --set (see the module docstring)
FLAG_FIELDS = {"env": "run.env", "seed": "run.seed", "steps": "run.total_agent_steps", "device": "run.device",
               "tensorboard": "run.tensorboard"}


def overrides_from_args(args) -> dict[str, object]:
    """``--set`` pairs and the flags as one ``{section.field: value}`` dict, flags winning."""
    out: dict[str, object] = {}
    for key, value in parse_sets(args.set or []).items():
        out[resolve_key(key)] = value  # a later --set of the same field wins
    for flag, key in FLAG_FIELDS.items():
        value = getattr(args, flag, None)
        if value is None or value is False:
            continue
        if key in out and coerce(key, out[key]) != coerce(key, value):
            print(f"note: --{flag} {value} overrides --set {key}={out[key]} (flags win over --set)", file=sys.stderr)
        out[key] = value
    return out


def config_from_args(args):
    """``(config, reference, what the reference is, scale)``: the reference is the preset or the
    config file before any override, for the banner's diff (scale None for a config file)."""
    overrides = overrides_from_args(args)
    if args.config:
        if args.preset is not None or args.scale is not None:
            raise ValueError("--config FILE already fixes the preset and scale: drop --preset/--scale "
                             "(change single fields with --set)")
        from .rundir import read_config

        path = Path(args.config)
        reference = read_config(path / "config.json" if path.is_dir() else path)
        return with_overrides(reference, overrides), reference, str(path), None
    name, scale = args.preset or "sac", args.scale or "demo"
    if name in PRESET_ALIASES:
        print(f"note: preset {name} is {canonical_preset(name)} (the same config)", file=sys.stderr)
    reference = preset(name, scale)
    return preset(name, scale, **overrides), reference, f"preset {reference.run.exp_name} at scale {scale}", scale


def print_banner(cfg, reference, what: str, scale: str | None) -> None:
    """The resolved config, what its preset changes relative to sac (``scale``: the preset's scale;
    None for a config file), and every field the overrides changed."""
    print(cfg)
    if scale is not None:
        comp = {k: v[1] for k, v in diff(preset("sac", scale), reference).items() if k != "run.exp_name"}
        print(f"\n{cfg.run.exp_name} differs from sac in: "
              + (", ".join(f"{k}={v!r}" for k, v in comp.items()) or "nothing (it is the baseline)"))
    changed = diff(reference, cfg)
    print(f"overrides of {what}: " + (", ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in changed.items()) or "none")
          + "\n")


def resume_command(argv: list[str]) -> str:
    """The command that resumes an interrupted ``train`` (the same one, minus --force/--no-resume)."""
    keep = [a for a in argv if a not in ("--force", "--no-resume")]
    return shlex.join(["python", "-m", "roser_lib", *keep])


def _cmd_train(args) -> int:
    from .safety import DivergedError, Interrupted
    from .trainer import train

    cfg, reference, what, scale = config_from_args(args)
    print_banner(cfg, reference, what, scale)
    if args.dry_run:
        return 0
    try:
        run = train(cfg, out_dir=args.out, resume=not args.no_resume, force=args.force)
    except Interrupted as err:
        print(f"{err}\nresume with: {resume_command(args.argv)}", file=sys.stderr)
        return err.exit_code
    except DivergedError as err:
        where = f"; {Path(args.out) / 'failed.json'} records it" if args.out else ""
        print(f"error: {err}{where}", file=sys.stderr)
        return err.exit_code
    if run.extra.get("skipped"):  # train() said so
        return 0
    evals = run.metric("eval_return")
    final = evals.value.iloc[-1] if len(evals) else float("nan")
    print(f"done: {len(run.log)} log rows, final eval_return {final:.2f}, wall {run.wall_time_s:.1f}s"
          + (f", results in {run.out_dir}" if run.out_dir else ""))
    return 0


def _cmd_eval(args) -> int:
    if args.video and not os.environ.get("MUJOCO_GL"):
        os.environ["MUJOCO_GL"] = "egl"  # headless rendering; must be set before mujoco is imported
    from .policy import evaluate_policy, load_agent

    policy = load_agent(args.run_dir, device=args.device)
    returns = evaluate_policy(policy, args.episodes, seed=args.seed, video=args.video, fps=args.fps,
                              max_steps=args.max_steps)
    for k, r in enumerate(returns):
        print(f"episode {k}: return {r:.2f}")
    print(f"{policy.config.run.exp_name} {policy.config.run.env} seed {policy.seed}: mean return "
          f"{sum(returns) / len(returns):.2f} over {len(returns)} episode(s)" + (f", video {args.video}" if args.video else ""))
    return 0


def _cmd_envs(args) -> int:
    from .envs import list_envs

    for entry in list_envs():
        print(entry if isinstance(entry, str) else "  ".join(str(v) for v in (entry.values() if isinstance(entry, dict) else entry)))
    return 0


def _cmd_presets(args) -> int:
    if args.fields:
        print("config fields: name, type, default (the paper's value), meaning (valid values)")
        print(field_help())
        scaled = {k: v[1] for k, v in diff(preset("sac", "paper"), preset("sac", args.scale)).items()}
        if scaled:
            print(f"\nscale {args.scale} changes: " + ", ".join(f"{k}={v!r}" for k, v in scaled.items()))
        return 0
    base = preset("sac", args.scale)
    width = max(map(len, PRESET_CHOICES))
    for name in PRESETS:
        changes = {k: v[1] for k, v in diff(base, preset(name, args.scale)).items() if k != "run.exp_name"}
        print(f"{name:<{width}}  " + (", ".join(f"{k}={v!r}" for k, v in changes.items()) or "(the baseline)"))
    for alias, name in PRESET_ALIASES.items():
        print(f"{alias:<{width}}  = {name} (another name for the same config)")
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

    t = sub.add_parser("train", help="train one agent", formatter_class=argparse.RawDescriptionHelpFormatter,
                       description=__doc__.split("\n\n", 1)[1],
                       epilog="config fields for --set KEY=VALUE (KEY: section.field, or the field alone when "
                              "unique):\n" + field_help())
    t.add_argument("--preset", default=None, choices=PRESET_CHOICES, metavar="PRESET",
                   help=f"default sac; one of: {', '.join(PRESET_CHOICES)}")
    t.add_argument("--scale", default=None, choices=SCALES, help="default demo")
    t.add_argument("--config", default=None, metavar="FILE",
                   help="rerun a saved config (RUN_DIR/config.json, or RUN_DIR) instead of --preset/--scale")
    t.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field, repeatable")
    t.add_argument("--env", default=None, help="environment (run.env; default dmc:cartpole-swingup)")
    t.add_argument("--seed", type=int, default=None, help="run.seed (default 0)")
    t.add_argument("--steps", type=int, default=None, help="run.total_agent_steps (policy decisions)")
    t.add_argument("--device", default=None, choices=["auto", "cpu", "cuda"], help="run.device")
    t.add_argument("--tensorboard", action="store_true", help="run.tensorboard: also log to OUT/tensorboard")
    t.add_argument("--out", default=None, help="folder for log.csv, config.json, manifest.json, checkpoints")
    t.add_argument("--no-resume", action="store_true", help="restart an unfinished run in --out from scratch")
    t.add_argument("--force", action="store_true",
                   help="overwrite a run of another config (or a failed run) in --out")
    t.add_argument("--dry-run", action="store_true", help="print the resolved config and its overrides, do not train")
    t.set_defaults(func=_cmd_train)

    ev = sub.add_parser("eval", help="run the trained policy of a finished run (RUN_DIR/agent.pt)")
    ev.add_argument("run_dir", metavar="RUN_DIR")
    ev.add_argument("--episodes", type=int, default=1)
    ev.add_argument("--seed", type=int, default=None, help="reset seed of episode 0 (default run.seed + 10000)")
    ev.add_argument("--video", default=None, metavar="FILE.mp4",
                    help="record the episodes (headless MuJoCo: MUJOCO_GL=egl unless set; pip install imageio-ffmpeg)")
    ev.add_argument("--fps", type=int, default=30)
    ev.add_argument("--max-steps", type=int, default=None, help="cut each episode after this many agent steps")
    ev.add_argument("--device", default="cpu")
    ev.set_defaults(func=_cmd_eval)

    sub.add_parser("sweep", help="run a study file (studies/NAME.toml) into data/runs/NAME/ (resumable)",
                   add_help=False)

    e = sub.add_parser("envs", help="list environment names")
    e.set_defaults(func=_cmd_envs)

    pr = sub.add_parser("presets", help="list presets and the fields each changes relative to sac")
    pr.add_argument("--scale", default="demo", choices=SCALES)
    pr.add_argument("--fields", action="store_true", help="print every config field and its default")
    pr.set_defaults(func=_cmd_presets)

    pa = sub.add_parser("params", help="parameter counts of actor, critic and encoder")
    pa.add_argument("--presets", nargs="+", default=["sac", "sac+os", "sac+r", "roser"], choices=PRESET_CHOICES,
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
    if argv and argv[0] == "sweep":
        from .sweep import main as sweep_main

        return sweep_main(argv[1:])
    args = build_parser().parse_args(argv)
    args.argv = argv
    from .locks import LockedError

    try:
        return args.func(args)
    except (ValueError, ImportError, FileNotFoundError, LockedError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
