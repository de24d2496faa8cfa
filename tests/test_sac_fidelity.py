"""The pilot's decision rule (bench/sac_fidelity.py): which candidate scale is faithful."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from sac_fidelity import verdicts  # noqa: E402

LOCO = ["dmc:walker-walk", "dmc:cheetah-run"]


def row(cand, env, seeds, mean, lo=100.0, hi=900.0):
    return dict(candidate=cand, env=env, seeds=seeds, mean=mean, published_min=lo, published_max=hi,
                inside=lo <= mean <= hi)


@pytest.mark.parametrize("rows, expected", [
    ([row("a", LOCO[0], 5, 500), row("a", LOCO[1], 5, 300)], {LOCO[0]: "inside", LOCO[1]: "inside", "verdict": "passes"}),
    ([row("a", LOCO[0], 5, 50), row("a", LOCO[1], 1, 300)], {LOCO[0]: "below", LOCO[1]: "1 of 5 seeds", "verdict": "fails"}),
    ([row("a", LOCO[0], 5, 950)], {LOCO[0]: "above", LOCO[1]: "0 of 5 seeds", "verdict": "fails"}),
    ([row("a", LOCO[0], 5, 500), row("a", LOCO[1], 2, 300)], {LOCO[1]: "2 of 5 seeds", "verdict": "undecided"}),
    ([row("a", LOCO[0], 2, 5), row("a", LOCO[1], 2, 5)], {LOCO[0]: "2 of 5 seeds", "verdict": "undecided"}),
])
def test_a_candidate_passes_only_on_every_locomotion_task_with_all_its_seeds(rows, expected):
    (got,) = verdicts(rows, LOCO, seeds=5)
    assert {k: got[k] for k in expected} == expected


def test_each_candidate_is_judged_on_its_own_runs():
    rows = [row("w128", LOCO[0], 5, 50), row("w256", LOCO[0], 5, 500), row("w256", LOCO[1], 5, 500)]
    assert {r["candidate"]: r["verdict"] for r in verdicts(rows, LOCO, seeds=5)} == {"w128": "fails", "w256": "passes"}
