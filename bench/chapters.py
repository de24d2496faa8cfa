"""How long each chapter takes to execute in ``book`` mode: wall and CPU time against the budget.

The issue's budget: a chapter in ``book`` mode executes within 3 minutes on 2 cores. Each chapter
(``notebooks/NN_*.md``) is read with jupytext and executed by nbclient in a fresh subprocess with
``ROSER_MODE=book``, ``MUJOCO_GL=disable`` and ``TQDM_DISABLE=1`` (exactly what ``make book`` sets),
kernel working directory ``notebooks/``, so the timing includes kernel start and imports. Reported:
wall seconds; CPU seconds of the subprocess and its kernel (``RUSAGE_CHILDREN``, the steadier
figure on a shared machine); the slowest cell; and the load average before and after, because
a loaded 2-core machine stretches wall time. Chapters run one after the other, never side by side.

    MUJOCO_GL=disable python bench/chapters.py
    ... bench/chapters.py --chapters 03_representation 05_roser
    ... bench/chapters.py --mode smoke        # the CI mode, for comparison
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
from datetime import datetime
from pathlib import Path

from tqdm.auto import tqdm

from bench_common import md_table, merge_rows
from roser_lib.provenance import REPO_ROOT, atomic_write_text, manifest, write_json

HERE = Path(__file__).resolve().parent
BUDGET_S = 180.0


def _cell_seconds(cell: dict) -> float | None:
    t = cell.get("metadata", {}).get("execution", {})
    start, end = t.get("iopub.execute_input"), t.get("shell.execute_reply")
    if not start or not end:
        return None
    parse = lambda s: datetime.fromisoformat(s.replace("Z", "+00:00"))  # noqa: E731
    return (parse(end) - parse(start)).total_seconds()


def _worker(path: str, timeout: int) -> int:
    """Execute one chapter; print a JSON line with its slowest cell."""
    import jupytext
    from nbclient import NotebookClient

    nb = jupytext.read(path)
    NotebookClient(nb, timeout=timeout, kernel_name="python3",
                   resources={"metadata": {"path": str(Path(path).parent)}}).execute()
    cells = [(i, _cell_seconds(c)) for i, c in enumerate(nb.cells) if c.cell_type == "code"]
    cells = [(i, s) for i, s in cells if s is not None]
    i, s = max(cells, key=lambda x: x[1]) if cells else (None, None)
    src = nb.cells[i].source.strip().splitlines()[0][:60] if i is not None else ""
    print(json.dumps({"code_cells": len(cells), "slowest_cell_s": s, "slowest_cell_index": i,
                      "slowest_cell_first_line": src}))
    return 0


def time_chapter(path: Path, mode: str, timeout: int) -> dict:
    env = {**os.environ, "ROSER_MODE": mode, "MUJOCO_GL": "disable", "TQDM_DISABLE": "1"}
    load0 = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--_worker", str(path), "--timeout", str(timeout)],
                          env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    row = {"chapter": path.stem, "mode": mode, "wall_s": wall, "cpu_s": cpu, "ok": proc.returncode == 0,
           "load_start": load0, "load_end": os.getloadavg()[0]}
    if proc.returncode == 0:
        row.update(json.loads(proc.stdout.strip().splitlines()[-1]))
    else:
        row["error"] = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["(no output)"]
    row["within_budget"] = row["ok"] and wall <= BUDGET_S
    return row


def markdown(result: dict) -> str:
    rows = [{**r, "within 3 min": "PASS" if r["within_budget"] else "FAIL"} for r in result["chapters"]]
    rows = [{**r, "commit": str(r.get("git_commit") or result["git_commit"])[:12]} for r in rows]
    cols = ["chapter", "mode", "wall_s", "cpu_s", "within 3 min", "slowest_cell_s", "slowest_cell_first_line",
            "load_start", "load_end", "commit"]
    return (f"# Chapter execution times\n\n`{result['command']}`\n\ncommit `{result['git_commit']}`, "
            f"{result['hardware'].get('cpu_count')} CPUs, created {result['created']}\n\n"
            + md_table(rows, cols)
            + "\n\n*wall_s*: whole chapter, kernel start and imports included; *cpu_s*: CPU time of the "
              "executing process and its kernel; budget 180 s wall in `book` mode on 2 cores; "
              "*load_start/load_end*: 1-minute load average (2 = both cores busy).\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--chapters", nargs="+", default=None, help="stems of notebooks/*.md (default: all)")
    p.add_argument("--mode", default="book", choices=["smoke", "book", "full"])
    p.add_argument("--timeout", type=int, default=1800, help="seconds per cell, as in _config.yml")
    p.add_argument("--json", type=Path, default=None, help="default bench/results/chapters[_<mode>].json")
    p.add_argument("--_worker", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a._worker:
        return _worker(a._worker, a.timeout)
    paths = sorted((REPO_ROOT / "notebooks").glob("[0-9][0-9]_*.md"))
    if a.chapters:
        known = {q.stem: q for q in paths}
        bad = [c for c in a.chapters if c not in known]
        if bad:
            raise SystemExit(f"unknown chapter(s) {bad}; valid: {', '.join(known)}")
        paths = [known[c] for c in a.chapters]
    command = " ".join(["bench/chapters.py", *map(shlex.quote, sys.argv[1:] if argv is None else argv)])
    rows = []
    for path in tqdm(paths, desc="chapters", unit="chapter"):
        rows.append(time_chapter(path, a.mode, a.timeout))
        r = rows[-1]
        tqdm.write(f"{r['chapter']:22s} wall {r['wall_s']:7.1f} s  cpu {r['cpu_s']:7.1f} s  "
                   + ("ok" if r["ok"] else f"FAILED {r['error']}"))
    json_path = a.json or HERE / "results" / ("chapters.json" if a.mode == "book" else f"chapters_{a.mode}.json")
    previous = json.loads(json_path.read_text()) if json_path.exists() else {}
    rows = sorted(merge_rows(rows, previous, "chapters", key=lambda r: r["chapter"]), key=lambda r: r["chapter"])
    result = manifest(command=command, budget_s=BUDGET_S, chapters=rows)
    write_json(json_path, result)
    atomic_write_text(json_path.with_suffix(".md"), markdown(result))
    print(markdown(result))
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
