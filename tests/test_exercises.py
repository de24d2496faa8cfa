"""Every exercise's solution runs on its own in smoke mode and passes its own check; every chapter has
enough exercises, at least one of them an assignment of ``roser_lib.exercises.chNN``.

A solution is the ```python block inside a ```{solution} fence of notebooks/*.md. Each is executed
alone in a fresh interpreter (nothing from the chapter's namespace), with ``ROSER_MODE=smoke`` and
a temporary working directory, so the ``runs/`` folder it writes lands there and never in the repo.
A solution ends with its check's ``.require()``, so a failing check fails the test.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CHAPTERS = sorted((REPO / "notebooks").glob("[0-9][0-9]_*.md"))
MIN_EXERCISES = 3
SOLUTION_TIMEOUT_S = 1800   # wall seconds: generous, the shared machine may be loaded (the CPU budget is what counts)

_FENCE = re.compile(r"^(?P<ticks>`{3,}|:{3,})\{(?P<kind>exercise|solution)\}\s*(?P<arg>.*)$")
_LABEL = re.compile(r"^:label:\s*(\S+)\s*$")


def _directives(path: Path) -> list[dict]:
    """The {exercise} and {solution} directives of a chapter: kind, label, body lines."""
    lines, out, i = path.read_text().splitlines(), [], 0
    while i < len(lines):
        m = _FENCE.match(lines[i].strip())
        if not m:
            i += 1
            continue
        ticks, body, j = m["ticks"], [], i + 1
        while j < len(lines) and lines[j].strip() != ticks:
            body.append(lines[j])
            j += 1
        if j == len(lines):
            raise ValueError(f"{path.name}:{i + 1}: {m['kind']} fence {ticks} is never closed")
        label = m["arg"].strip() if m["kind"] == "solution" else next(
            (lm[1] for lm in map(_LABEL.match, body) if lm), None)
        out.append({"kind": m["kind"], "label": label, "body": body, "line": i + 1})
        i = j + 1
    return out


def _python_block(body: list[str]) -> str | None:
    """The one ```python block of a solution body (None if it has none)."""
    text = "\n".join(body)
    blocks = re.findall(r"^```python\s*\n(.*?)^```\s*$", text, flags=re.S | re.M)
    if len(blocks) > 1:
        raise ValueError(f"a solution has {len(blocks)} python blocks; keep one self-contained block")
    return blocks[0] if blocks else None


_WRITES = re.compile(r"\.to_csv\(|write_text\(|write_bytes\(|write_json\(|\bsweep\b|open\([^)]*['\"][wa]")


def _writes_into_data(code: str) -> list[str]:
    """Lines that write and name the committed data/ folder (a solution may read data/, never write it;
    other helpers may rewrite data/ while the tests run, so this is checked in the code, not on disk)."""
    return [ln.strip() for ln in code.splitlines() if "data" in ln and _WRITES.search(ln)]


def _solutions() -> list:
    params = []
    for path in CHAPTERS:
        for d in _directives(path):
            if d["kind"] == "solution":
                params.append(pytest.param(path, d, id=f"{path.stem}:{d['label']}"))
    return params


def _assignments() -> dict[str, dict]:
    """{chapter stem: ASSIGNMENTS} of every roser_lib.exercises.chNN module."""
    from roser_lib.exercises import assignments_by_chapter
    return assignments_by_chapter(REPO / "notebooks")


@pytest.mark.parametrize("path,solution", _solutions())
def test_solution_runs_and_passes_its_check(path, solution, tmp_path):
    code = _python_block(solution["body"])
    assert code is not None, (f"{path.name}:{solution['line']}: solution {solution['label']} has no ```python "
                              "block (CI runs every solution)")
    assert ".require()" in code, f"solution {solution['label']} must end with its check's .require()"
    assert not _writes_into_data(code), f"solution {solution['label']} writes into data/: {_writes_into_data(code)}"
    env = {**os.environ, "ROSER_MODE": "smoke", "MUJOCO_GL": "disable", "TQDM_DISABLE": "1",
           "MPLBACKEND": "Agg", "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=SOLUTION_TIMEOUT_S)
    assert proc.returncode == 0, (f"solution {solution['label']} ({path.name}:{solution['line']}) failed:\n"
                                  f"{proc.stderr[-4000:]}")
    written = [p for p in tmp_path.rglob("*") if p.is_file()]
    outside = [str(p.relative_to(tmp_path)) for p in written if tmp_path / "runs" not in p.parents]
    assert not outside, f"solution {solution['label']} wrote outside the scratch folder runs/: {outside[:5]}"


@pytest.mark.parametrize("path", CHAPTERS, ids=lambda p: p.stem)
def test_chapter_has_exercises_and_an_assignment(path):
    exercises = [d for d in _directives(path) if d["kind"] == "exercise"]
    labels = [d["label"] for d in exercises]
    assert len(exercises) >= MIN_EXERCISES, f"{path.stem} has {len(exercises)} exercises {labels}; want >= {MIN_EXERCISES}"
    assert all(labels), f"{path.stem}: every exercise needs a :label:"
    solved = {d["label"] for d in _directives(path) if d["kind"] == "solution"}
    assert set(labels) <= solved, f"{path.stem}: exercises without a solution: {sorted(set(labels) - solved)}"
    registry = _assignments().get(path.stem)
    assert registry, f"roser_lib.exercises.ch{path.stem[:2]} is missing or has no ASSIGNMENTS"
    assert set(registry) & set(labels), f"{path.stem}: no exercise is an assignment (registry {sorted(registry)})"


def test_every_assignment_is_an_exercise_of_its_chapter():
    stems = {p.stem: p for p in CHAPTERS}
    for stem, registry in _assignments().items():
        for label, a in registry.items():
            assert a.label == label, f"ASSIGNMENTS[{label!r}].label is {a.label!r}"
            assert a.chapter in stems, f"{label}: chapter {a.chapter!r} is not one of {sorted(stems)}"
            labels = {d["label"] for d in _directives(stems[a.chapter]) if d["kind"] == "exercise"}
            assert label in labels, f"{label} is not an exercise of {a.chapter} (its exercises: {sorted(labels)})"
            assert a.rubric and a.wrong_answers, f"{label}: the instructor guide needs a rubric and wrong answers"


def test_parser_finds_nested_blocks(tmp_path):
    """The parser handles the chapters' nesting: a 4-backtick solution holding a 3-backtick block."""
    md = tmp_path / "99_x.md"
    md.write_text("````{exercise} T\n:label: ex-a\ntext\n````\n\n````{solution} ex-a\n:class: dropdown\n\n"
                  "```python\nx = 1\n```\n````\n")
    ds = _directives(md)
    assert [(d["kind"], d["label"]) for d in ds] == [("exercise", "ex-a"), ("solution", "ex-a")]
    assert _python_block(ds[1]["body"]).strip() == "x = 1"
    assert _writes_into_data('df.to_csv("data/runs/x/results.csv")')
    assert not _writes_into_data('df = pd.read_csv(REPO_ROOT / "data" / "runs" / "x.csv")')
