"""Published SAC reference curves: the table's shape, provenance and ``published_range``."""
import json

import numpy as np
import pandas as pd
import pytest

from roser_lib import reference
from roser_lib.paper import data_dir

STUDY_TASKS = ("walker-walk", "cheetah-run", "finger-turn_hard", "reacher-hard")


def test_table_is_tidy_with_env_steps_and_three_sources():
    df = reference.load_curves()
    assert list(df.columns) == list(reference.COLUMNS)
    assert set(df["source"]) == {"tdmpc2", "simba", "pytorch_sac"}
    assert not df.duplicated(["source", "task", "env_step", "seed"]).any()
    assert df["return"].between(0, reference.CEILING).all()
    assert df["env_step"].max() <= 1_000_000
    for task in STUDY_TASKS:  # every study task has >= 2 independent sources at 100k env steps
        at = df[(df.task == task) & (df.env_step == 100_000)]
        assert at["source"].nunique() >= 2, task


def test_manifest_names_every_source_with_commit_and_licence():
    m = json.loads((data_dir("reference") / "manifest.json").read_text())
    for name, src in m["sources"].items():
        assert len(src["commit"]) == 40 and src["licence"] and src["blobs"], name
    rows = reference.load_curves().groupby("source").size().to_dict()
    assert {k: v["rows"] for k, v in m["sources"].items()} == rows


def _toy():
    return pd.DataFrame(dict(
        source=["a"] * 4 + ["b"] * 4, task="walker-walk",
        env_step=[40_000, 40_000, 60_000, 60_000, 100_000, 100_000, 50_000, 50_000],
        seed=[0, 1, 0, 1, 0, 1, 0, 1], **{"return": [10.0, 30.0, 50.0, 70.0, 900, 800, 300, 500]}))


def test_published_range_nearest_step_tie_and_tolerance():
    r = reference.published_range("dmc:walker-walk", 50_000, curves=_toy())
    # source a: 40k and 60k tie -> the earlier (40k); source b: exactly 50k
    assert r["per_source"]["a"]["env_step"] == 40_000
    assert r["per_source"]["b"]["env_step"] == 50_000
    assert (r["min"], r["max"]) == (10.0, 500.0)
    assert r["mean"] == pytest.approx(np.mean([10, 30, 300, 500]))
    r = reference.published_range("walker-walk", 100_000, curves=_toy())
    assert r["excluded"] == {"a": 60_000} and r["n_values"] == 2  # 40k away > 20% of 100k
    with pytest.raises(ValueError, match="within 1%"):
        reference.published_range("walker-walk", 75_000, tolerance=0.01, curves=_toy())


def test_unknown_task_is_a_clear_error():
    with pytest.raises(ValueError, match="did you mean.*walker-walk"):
        reference.published_range("walker-wlak", 100_000)
    with pytest.raises(ValueError, match="positive"):
        reference.published_range("walker-walk", 0)


def test_reference_numbers_at_100k():
    """The real table at 100k env steps (what the study README quotes)."""
    t = reference.reference_table(STUDY_TASKS, env_steps=(100_000,)).set_index("task")
    assert (t["n_values"] == 16).all()  # 3 + 10 + 3 seeds
    assert t.loc["walker-walk", "min"] < t.loc["walker-walk", "mean"] < t.loc["walker-walk", "max"]
    assert (t["headroom"] > 0.2).all()
    assert set(t["category"]) == {"locomotion", "manipulation"}
