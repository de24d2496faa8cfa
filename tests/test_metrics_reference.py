"""The logged-metrics page (book/metrics.md) lists every metric a run can write, and nothing else.

Why: CleanRL-style docs explain every logged value; a metric added to the agent or trainer without
a line on the page would leave readers guessing. Every preset trains for a few steps at smoke
scale (one Pendulum episode, learning for its last steps, encoder bursts every few steps) and the
union of the metric names in their logs is compared with the names in the page's tables.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "book" / "metrics.md"

# Metrics the page documents that no smoke run on Pendulum can write, with the reason.
CONDITIONAL = {"eval_success": "only tasks that report success (MyoSuite, ManiSkill) log it"}

# One Pendulum episode (200 agent steps) so that train_return is written; learning starts at 190,
# an encoder burst runs every 5 steps, metrics are logged at 200 and the evaluation runs at 201.
TINY = {"run.total_agent_steps": 201, "agent.warmup_steps": 190, "rep.update_every": 5,
        "run.log_every": 100, "run.eval_every": 201, "run.eval_episodes": 1}


def documented_metrics(text: str) -> set[str]:
    """Names in the first column of the page's tables: rows that start with | `name` |."""
    return set(re.findall(r"^\|\s*`([a-z_]+)`\s*\|", text, flags=re.M))


def test_documented_metrics_parser_finds_rows():
    rows = documented_metrics("| metric | what |\n|---|---|\n| `critic_loss` | x |\n| not `a` | y |\n")
    assert rows == {"critic_loss"}


@pytest.fixture(scope="module")
def logged_metrics() -> dict[str, set[str]]:
    from roser_lib.config import PRESETS, preset
    from roser_lib.trainer import train

    found = {}
    for name in PRESETS:
        run = train(preset(name, "smoke", env="gym:Pendulum-v1", seed=0, **TINY), progress=False)
        runs = run if isinstance(run, list) else [run]
        found[name] = set().union(*(set(r.log["metric"]) for r in runs))
    return found


def test_every_logged_metric_is_documented(logged_metrics):
    documented = documented_metrics(PAGE.read_text(encoding="utf-8"))
    missing = {p: sorted(m - documented) for p, m in logged_metrics.items() if m - documented}
    assert not missing, f"metrics logged but not explained in book/metrics.md: {missing}"


def test_every_documented_metric_can_be_logged(logged_metrics):
    documented = documented_metrics(PAGE.read_text(encoding="utf-8"))
    logged = set().union(*logged_metrics.values())
    stale = sorted(documented - logged - set(CONDITIONAL))
    assert not stale, f"book/metrics.md documents metrics that no preset logs (remove or explain): {stale}"


def test_component_metrics_appear_where_the_component_is_on(logged_metrics):
    # The page's sections promise these: SAC-only temperature, R-only encoder losses, replay alpha.
    assert "temperature" in logged_metrics["sac"] and "temperature" not in logged_metrics["ddpg"]
    assert "encoder_loss" in logged_metrics["sac+r"] and "encoder_loss" not in logged_metrics["sac"]
    assert "priority_alpha" in logged_metrics["sac+er"] and "priority_alpha" not in logged_metrics["sac"]
