"""``python -m roser_lib sweep``: run a study file's cells on a backend, then collect them.

    python -m roser_lib sweep studies/NAME.toml [--backend local|slurm|submitit-local] [-j N]
                              [--collect-only | --status] [--root DIR] [--steps N]
                              [--set KEY=VALUE ...] [--slurm KEY=VALUE ...] [--no-wait]
                              [--presets P ...] [--envs E ...] [--seeds S ...]

The study file format is in :mod:`roser_lib.study` and ``data/runs/README.md``. Without a file,
the flag form ``--study NAME --presets ... --envs ... --seeds ... [--scale S]`` describes the same
study on the command line. Before the first cell starts, every cell's config is built and every
environment is made once, and finished cells of another config stop the sweep (it would mix old
and new runs); then the unfinished cells run (finished ones are skipped, started ones resume from
their checkpoints), failing cells are recorded in their ``error.txt`` while the others go on, and
:func:`roser_lib.study.collect` writes ``results.csv`` and ``manifest.json``. Exit status: 0 when
every cell is finished, 1 when some failed or are unfinished, 2 for bad input, 130/143 when a
signal stopped it (after the running cell's checkpoint; the same command resumes). ``--status``
trains nothing and prints where each cell stands (:mod:`roser_lib.study_status`).

With a study file, ``--presets``/``--envs`` pick the cells that run now and ``--seeds`` the seeds
of each: a cell too long for one sitting can run as seed groups, side by side (each process under
its own ``--root``, since a cell's checkpoint and lock are its folder's) or one after another,
and ``scripts/publish_cells.py --work ROOT ...`` assembles the cell from the finished seeds of
every root. A K-seed group equals those seeds trained in any other grouping, to float rounding
(``tests/test_vectorised.py``); each seed's manifest records the group it trained in.
"""
from __future__ import annotations

import argparse
import shlex
import sys
import tomllib
from pathlib import Path

from .backends import BACKENDS, CellJob, StudyProgress, execute
from .envs import make_env
from .safety import Interrupted
from .study import StaleRunError, Study, collect, default_root, load_study, _display_path, cell_finished

PREFIX = "python -m roser_lib sweep"


def validate_envs(study: Study, cells) -> None:
    """Make every env once (with the action repeat its cells use) so a bad name fails up front."""
    for env in dict.fromkeys(c.env for c in cells):
        cfg = next(c.configs[0] for c in cells if c.env == env)
        make_env(env, seed=0, action_repeat=cfg.run.action_repeat).close()


def select(study: Study, presets: list[str] | None, envs: list[str] | None) -> set[tuple[str, str]] | None:
    """The (preset, env) pairs a study file's ``--presets``/``--envs`` pick (None: every cell).

    Selection only chooses what runs now (the pilot's SAC cells first, say); collection still
    covers the whole grid, so the manifest says which cells are done."""
    if not presets and not envs:
        return None
    for given, valid, what in ((presets, study.presets, "presets"), (envs, study.envs, "envs")):
        bad = [v for v in given or [] if v not in valid]
        if bad:
            raise ValueError(f"--{what} {bad} not in study {study.name!r}; valid choices: {', '.join(valid)}")
    return {(p, e) for p in (presets or study.presets) for e in (envs or study.envs)}


def select_seeds(study: Study, seeds: list[int] | None) -> list[int] | None:
    """The seeds a study file's ``--seeds`` picks (None: all), checked against the file's."""
    if not seeds:
        return None
    bad = [s for s in seeds if s not in study.seeds]
    if bad:
        raise ValueError(f"--seeds {bad} not in study {study.name!r}; valid choices: "
                         f"{', '.join(map(str, study.seeds))}")
    return list(dict.fromkeys(seeds))


def plan(study: Study, study_dir: Path, only: set[tuple[str, str]] | None = None,
         seeds: list[int] | None = None) -> tuple[list, list]:
    """Split the cells into (finished, to run); a stale or damaged run anywhere stops the sweep here.
    With ``only``, cells outside it are left out of the to-run list (finished ones still count).
    With ``seeds``, a to-run cell is restricted to them (:meth:`Cell.with_seeds`), and one whose
    chosen seeds are all finished is not run again."""
    cells = study.cells()
    done, todo, problems = [], [], []
    for cell in cells:
        try:
            if cell_finished(cell, study_dir):
                done.append(cell)
            elif seeds is None:
                todo.append(cell)
            elif not cell_finished(part := cell.with_seeds(seeds), study_dir):
                todo.append(part)
        except StaleRunError as err:
            problems.append(f"{err} (the study's config changed)")
        except ValueError as err:  # a corrupt manifest or truncated log: a person must look at it
            problems.append(str(err))
    if problems:
        raise ValueError("the study folder holds runs that cannot be reused; nothing was started:\n  "
                         + "\n  ".join(problems))
    if only is not None:
        todo = [c for c in todo if (c.preset, c.env) in only]
    return done, todo


def run_study(study: Study, root: str | Path | None = None, backend: str = "local", workers: int = 1,
              collect_only: bool = False, slurm: dict | None = None, wait_for_jobs: bool = True,
              command: str | None = None, collection_command: str | None = None,
              only: set[tuple[str, str]] | None = None, seeds: list[int] | None = None) -> int:
    """Run and collect a study; return the exit status (0 all finished, 1 otherwise). ``only``
    (from :func:`select`) restricts which unfinished cells run, ``seeds`` (from
    :func:`select_seeds`) which of their seeds; the exit status still counts whole cells."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid choices: {', '.join(BACKENDS)}")
    study_dir = Path(root or default_root()) / study.name
    command = command or regenerate_command(study)
    done, todo = plan(study, study_dir, only, seeds)
    if not collect_only:
        validate_envs(study, todo)
    failures, elsewhere = [], []
    if not collect_only and todo:
        jobs = [CellJob(cell, str(study_dir), backend) for cell in todo]
        print(f"study {study.name}: {len(done)} of {len(study.cells())} cells finished, "
              f"{len(jobs)} to run on {backend}" + (f" (-j {workers})" if backend != "slurm" else "")
              + (" (the cells selected)" if only is not None else "")
              + (f" (seeds {', '.join(map(str, seeds))} of each)" if seeds else ""), file=sys.stderr)
        # the bar covers the selection: finished cells outside it would start it part-full
        shown = done if only is None else [c for c in done if (c.preset, c.env) in only]
        with StudyProgress(shown + todo, study_dir, {c.label for c in shown}, desc=f"study {study.name}") as progress:
            def on_result(cell, result):
                progress.cell_result(cell, result)
                if result["status"] == "done":  # keep results.csv current: a killed sweep loses no finished cell
                    try:
                        collect(study, study_dir, command=command, collection_command=collection_command or command)
                    except ValueError as err:  # the final collection below raises it with the file named
                        print(f"warning: collection after {cell.label} failed: {err}", file=sys.stderr)

            results = execute(jobs, backend, workers, {**study.slurm, **(slurm or {})}, study_dir / ".submitit",
                              on_result=on_result, wait_for_jobs=wait_for_jobs)
        if not wait_for_jobs:
            for r in results:
                print(f"submitted {r['cell']}: job {r['job_id']}", file=sys.stderr)
            print(f"rerun `{command}` once the jobs ended to collect (and resubmit unfinished cells)", file=sys.stderr)
            return 0
        failures += [(r["cell"], r["message"], r.get("error_file", "")) for r in results if r["status"] == "failed"]
        elsewhere = [(r["cell"], r["message"]) for r in results if r["status"] == "locked"]
    out = collect(study, study_dir, command=command, collection_command=collection_command or command)
    print(f"study {study.name}: {out['cells_done']} of {out['cells_total']} cells finished; "
          f"results in {study_dir / 'results.csv'}", file=sys.stderr)
    for label, message in elsewhere:
        print(f"  running elsewhere: {label}: {message}", file=sys.stderr)
    for label, message, path in failures:
        print(f"  FAILED {label}: {message.strip().splitlines()[-1] if message.strip() else ''}"
              + (f" (see {path})" if path else ""), file=sys.stderr)
    return 0 if out["cells_done"] == out["cells_total"] else 1


def regenerate_command(study: Study, file_extras: list[str] | None = None) -> str:
    """A runnable line that rebuilds the study: its file (plus the command-line additions that
    changed its configs), or the flag form for a study without a file."""
    if study.source is not None:
        parts = [_display_path(study.source), *(file_extras or [])]
    else:
        parts = ["--study", study.name, "--presets", *study.presets, "--envs", *study.envs,
                 "--seeds", *map(str, study.seeds), "--scale", study.scale]
        parts += ["--steps", str(study.steps)] if study.steps is not None else []
        for key, value in study.overrides.items():
            parts += ["--set", f"{key}={value}"]
    return f"{PREFIX} {shlex.join(parts)}"


def _pairs(values: list[str] | None, flag: str) -> dict[str, str]:
    out = {}
    for pair in values or []:
        if "=" not in pair:
            raise ValueError(f"{flag} expects KEY=VALUE, got {pair!r} (e.g. {flag} "
                             + ("agent.batch_size=128)" if flag == "--set" else "partition=gpu)"))
        key, value = pair.split("=", 1)
        out[key.strip()] = value.strip()
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PREFIX, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study_file", nargs="?", help="studies/NAME.toml (or use the flag form below)")
    p.add_argument("--backend", default="local", choices=BACKENDS)
    p.add_argument("-j", "--jobs", type=int, default=1, help="cells at once (local pool, submitit-local chunk)")
    p.add_argument("--collect-only", action="store_true", help="train nothing: rewrite results.csv and manifest.json")
    p.add_argument("--status", action="store_true",
                   help="train nothing: print each cell's state, steps and CPU time (spent, and left at its own rate)")
    p.add_argument("--root", default=None, help="results root (default: the project's data/runs)")
    p.add_argument("--steps", type=int, default=None, help="total agent steps, replaces the file's `steps`")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="config override for every cell, repeatable")
    p.add_argument("--slurm", action="append", metavar="KEY=VALUE",
                   help="submitit/Slurm parameter (timeout_min=600, partition=gpu, ...), repeatable")
    p.add_argument("--no-wait", action="store_true", help="slurm: submit and exit; rerun the command to collect")
    flags = p.add_argument_group("flag form (instead of a study file); with a file, --presets, --envs and "
                                 "--seeds pick which of its cells and seeds run now")
    flags.add_argument("--study", help="study name")
    flags.add_argument("--presets", nargs="+", help="with a study file: run only these of its presets")
    flags.add_argument("--envs", nargs="+", help="with a study file: run only these of its envs")
    flags.add_argument("--seeds", nargs="+", type=int, default=None,
                       help="flag form: the study's seeds (default 0 1 2); with a file: train only these "
                            "of each cell now (a second process on the same cell needs its own --root)")
    flags.add_argument("--scale", default="demo")
    return p


def _toml_value(text: str):
    """``600`` -> 600, ``true`` -> True, ``gpu`` -> "gpu": a --slurm value as the [slurm] table would hold it."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def study_from_args(args) -> Study:
    overrides = _pairs(args.set, "--set")
    slurm = {k: _toml_value(v) for k, v in _pairs(args.slurm, "--slurm").items()}
    if args.study_file:
        if args.study:
            raise ValueError("give a study file or --study (the flag form), not both")
        return load_study(args.study_file).with_changes(steps=args.steps, overrides=overrides, slurm=slurm)
    if not (args.study and args.presets and args.envs):
        raise ValueError("give a study file (studies/NAME.toml) or all of --study, --presets and --envs")
    return Study(args.study, args.scale, tuple(args.presets), tuple(args.envs), tuple(args.seeds or (0, 1, 2)), args.steps,
                 overrides, slurm)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        study = study_from_args(args)
        extras = ([f"--steps={args.steps}"] if args.steps is not None else []) + [f"--set={p}" for p in args.set or []]
        command = regenerate_command(study, extras)
        only = select(study, args.presets, args.envs) if args.study_file else None
        seeds = select_seeds(study, args.seeds) if args.study_file else None
        if args.status:
            from .study_status import format_status, study_status

            print(format_status(study, study_status(study, Path(args.root or default_root()) / study.name, seeds)))
            return 0
        return run_study(study, root=args.root, backend=args.backend, workers=args.jobs,
                         collect_only=args.collect_only, only=only, seeds=seeds,
                         wait_for_jobs=not args.no_wait, command=command,
                         collection_command=f"{PREFIX} {shlex.join(argv)}")
    except Interrupted as stop:  # the cell wrote its checkpoint: the same command resumes it
        print(f"{stop}; rerun `{PREFIX} {shlex.join(argv)}` to resume", file=sys.stderr)
        return stop.exit_code
    except (ValueError, ImportError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
