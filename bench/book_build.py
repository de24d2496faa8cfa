"""How long ``make book`` takes, end to end, on this machine: the 15-minute budget of issue 10.

Runs the real target (``make book``: clean build, every chapter executed in ``book`` mode, one
process per core, then the HTML) as a subprocess from the repository root and records its wall
and CPU seconds (``RUSAGE_CHILDREN``: make and everything it started), the share of the machine it
used, the 1-minute load average before and after (a second job on a 2-core machine stretches the
wall time; a fair timing starts at a load near 0), and how long the parallel execution phase took,
read from the log's own timestamps. The venv must exist already (``make venv``): its creation is
set-up, not the build, and is not timed here.

    python bench/book_build.py                 # writes bench/results/book_build.json and .md
    python bench/book_build.py --target student

Each run appends a row; the table keeps the earlier rows with their own commit and date.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import subprocess
import sys
import time
from pathlib import Path

from bench_common import md_table
from roser_lib.provenance import REPO_ROOT, atomic_write_text, loaded_commit, manifest, write_json

HERE = Path(__file__).resolve().parent
BUDGET_S = 15 * 60.0
EXECUTED = "executing every chapter"  # the Makefile's banner before the parallel execution phase
BUILDING = "building the HTML"        # ... and before the HTML build


def time_target(target: str) -> dict:
    load0 = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    marks: dict[str, float] = {}
    tail: list[str] = []
    with subprocess.Popen(["make", target], cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, env={**os.environ, "TQDM_DISABLE": "1"}) as proc:
        for line in proc.stdout:
            for name, banner in (("execute", EXECUTED), ("html", BUILDING)):
                if banner in line and name not in marks:
                    marks[name] = time.perf_counter() - t0
            tail = (tail + [line.rstrip()])[-20:]
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    row = {"target": target, "ok": proc.returncode == 0, "wall_s": wall, "cpu_s": cpu,
           "cpu_share": cpu / wall, "cpu_count": os.cpu_count(),
           "execute_phase_s": marks["html"] - marks["execute"] if {"execute", "html"} <= set(marks) else None,
           "html_phase_s": wall - marks["html"] if "html" in marks else None,
           "load_start": load0, "load_end": os.getloadavg()[0],
           "within_budget": proc.returncode == 0 and wall <= BUDGET_S,
           "git_commit": loaded_commit(), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    if not row["ok"]:
        row["error_tail"] = tail
    return row


def markdown(result: dict) -> str:
    rows = [{**r, "within 15 min": "PASS" if r["within_budget"] else "FAIL", "commit": str(r["git_commit"])[:12]}
            for r in result["runs"]]
    cols = ["target", "wall_s", "within 15 min", "execute_phase_s", "html_phase_s", "cpu_s", "cpu_share",
            "cpu_count", "load_start", "load_end", "created", "commit"]
    return (f"# `make book`: end-to-end time\n\n`{result['command']}`\n\n"
            + md_table(rows, cols)
            + "\n\n*wall_s*: the whole target (clean build: cache cleared, every chapter executed in `book` "
              "mode, HTML built), venv already made; *execute_phase_s*: the parallel execution of the "
              "chapters (a process per core); *html_phase_s*: the build from the cache; *cpu_s*: CPU seconds "
              "of make and all it started; *cpu_share*: cpu_s / wall_s (2.0 = both cores busy throughout); "
              "*load_start/load_end*: 1-minute load average (a second job on the machine stretches the wall "
              "time). Budget: 15 min on 2 cores (issue 10).\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--target", default="book", choices=["book", "student"])
    p.add_argument("--json", type=Path, default=HERE / "results" / "book_build.json")
    a = p.parse_args(argv)
    command = " ".join(["bench/book_build.py", *map(shlex.quote, sys.argv[1:] if argv is None else argv)])
    row = time_target(a.target)
    print(json.dumps(row, indent=1))
    previous = json.loads(a.json.read_text()).get("runs", []) if a.json.exists() else []
    result = manifest(command=command, budget_s=BUDGET_S, runs=[*previous, row])
    write_json(a.json, result)
    atomic_write_text(a.json.with_suffix(".md"), markdown(result))
    print(markdown(result))
    return 0 if row["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
