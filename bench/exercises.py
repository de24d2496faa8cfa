"""What every ablation assignment costs: CPU minutes of ``Assignment.run(mode, out_dir)`` per run mode.

Every ``ASSIGNMENTS`` entry of ``roser_lib.exercises.chNN`` (one module per chapter) is run once per
requested mode in this process (one torch thread, as the runs use), into a fresh scratch folder
under ``runs/bench_exercises/`` (git-ignored), and its result is passed to its own check. Reported:
CPU minutes (``time.process_time``, the steadier figure on a shared machine), wall minutes, the
1-minute load average, and whether the check passed. The ``full`` mode is never run here: where an
assignment's ``run`` states its work per mode (``run.work(mode)``, in ``run.work_unit``), the
``full`` cost is the measured ``book`` cost per unit of work times the ``full`` work, marked
``"extrapolated": true``. Modes that were not run keep their previous entry (with its commit).

    nice -n 10 python bench/exercises.py                    # smoke and book
    nice -n 10 python bench/exercises.py --modes smoke
    nice -n 10 python bench/exercises.py --labels ex-roser-ablation --modes book
"""
from __future__ import annotations

import argparse
import os
import shlex
import shutil
import sys
import time
from pathlib import Path

from bench_common import md_table
from roser_lib.provenance import REPO_ROOT, atomic_write_text, loaded_commit, manifest, write_json

HERE = Path(__file__).resolve().parent
JSON_PATH = HERE / "results" / "exercises.json"
SCRATCH = REPO_ROOT / "runs" / "bench_exercises"
MEASURED_MODES = ("smoke", "book")


def all_assignments() -> dict:
    """Every chapter's ASSIGNMENTS, in chapter order, keyed by exercise label."""
    from roser_lib.exercises import assignments_by_chapter
    out = {}
    for registry in assignments_by_chapter(REPO_ROOT / "notebooks").values():
        out.update(registry)
    return out


def measure(assignment, mode: str) -> dict:
    out_dir = SCRATCH / assignment.label / mode
    shutil.rmtree(out_dir, ignore_errors=True)
    load0 = os.getloadavg()[0]
    cpu0, wall0 = time.process_time(), time.perf_counter()
    produced = assignment.run(mode, out_dir)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    check = assignment.check(**produced)
    row = {"cpu_minutes": cpu / 60, "wall_minutes": wall / 60, "load_start": load0, "load_end": os.getloadavg()[0],
           "check_passed": check.passed, "check_message": check.message, "extrapolated": False,
           "git_commit": loaded_commit(), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    if hasattr(assignment.run, "work"):
        row.update(work=assignment.run.work(mode), work_unit=assignment.run.work_unit)
    return row


def extrapolate_full(assignment, book: dict | None) -> dict | None:
    """``full`` from the ``book`` cost per unit of work, or None without a book entry or a work budget."""
    if not book or not hasattr(assignment.run, "work") or not book.get("work"):
        return None
    work = assignment.run.work("full")
    return {"cpu_minutes": book["cpu_minutes"] / book["work"] * work, "work": work,
            "work_unit": assignment.run.work_unit, "extrapolated": True,
            "from": f"book: {book['cpu_minutes']:.3g} CPU min for {book['work']} {assignment.run.work_unit}",
            "git_commit": book.get("git_commit"), "created": book.get("created")}


def markdown(result: dict) -> str:
    rows = []
    for label, e in result["assignments"].items():
        row = {"assignment": label, "chapter": e["chapter"]}
        for mode in ("smoke", "book", "full"):
            m = e.get(mode)
            row[f"{mode} CPU min"] = ("not measured yet" if not m else
                                      f"{m['cpu_minutes']:.3g}" + (" (extrapolated)" if m.get("extrapolated") else ""))
        row["check (book, else smoke)"] = next((("pass" if e[m]["check_passed"] else "FAIL")
                                                for m in ("book", "smoke") if e.get(m) and "check_passed" in e[m]), "-")
        rows.append(row)
    cols = ["assignment", "chapter", "smoke CPU min", "book CPU min", "full CPU min", "check (book, else smoke)"]
    return (f"# Assignment costs\n\n`{result['command']}`\n\ncommit `{result['git_commit']}`, "
            f"{result['hardware'].get('cpu_count')} CPUs, created {result['created']}\n\n" + md_table(rows, cols)
            + "\n\nCPU minutes of `Assignment.run(mode, out_dir)` (`time.process_time`, one torch thread), one run "
              "each; `full` is never run here: it is the book cost per unit of work (agent steps or bootstrap "
              "resamples) times the full mode's work.\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--modes", nargs="+", default=list(MEASURED_MODES), choices=MEASURED_MODES)
    p.add_argument("--labels", nargs="+", default=None, help="assignment labels (default: all)")
    a = p.parse_args(argv)
    import torch

    import roser_lib.trainer  # noqa: F401  (import torch and the simulators before timing)

    torch.set_num_threads(1)
    assignments = all_assignments()
    if a.labels:
        bad = [x for x in a.labels if x not in assignments]
        if bad:
            raise SystemExit(f"unknown assignment(s) {bad}; valid: {', '.join(assignments)}")
        assignments = {x: assignments[x] for x in a.labels}
    command = " ".join(["bench/exercises.py", *map(shlex.quote, sys.argv[1:] if argv is None else argv)])
    previous = __import__("json").loads(JSON_PATH.read_text()).get("assignments", {}) if JSON_PATH.exists() else {}
    entries = {label: dict(previous[label]) for label in previous}
    ok = True
    for label, assignment in assignments.items():
        entry = entries.setdefault(label, {})
        entry["chapter"] = assignment.chapter
        for mode in a.modes:
            print(f"{label:28s} {mode:5s} ...", flush=True)
            entry[mode] = measure(assignment, mode)
            ok &= entry[mode]["check_passed"]
            print(f"{label:28s} {mode:5s} {entry[mode]['cpu_minutes']:.3g} CPU min, check "
                  f"{'pass' if entry[mode]['check_passed'] else 'FAIL: ' + entry[mode]['check_message']}", flush=True)
        full = extrapolate_full(assignment, entry.get("book"))
        if full:
            entry["full"] = full
        else:
            entry.pop("full", None)
    entries = dict(sorted(entries.items(), key=lambda kv: (kv[1]["chapter"], kv[0])))   # chapter order
    result = manifest(command=command, assignments=entries)
    write_json(JSON_PATH, result)
    atomic_write_text(JSON_PATH.with_suffix(".md"), markdown(result))
    print(markdown(result))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
