"""Transcription checks for data/paper/ (the paper's tables, copied from roser-paper.tex).

Regenerate nothing: the CSVs are hand transcriptions. This file is the check that
data/paper/README.md names: counts, completeness, CI brackets, dims vs the env tables, and
spot values read off the LaTeX source.
"""
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from roser_lib import paper

DATA = Path(paper.__file__).resolve().parent.parent / "data" / "paper"
TEX = Path("/work/shared/paper/roser-paper.tex")

SHAPES = {  # table -> (rows, columns)
    "main_results": (108, 9), "main_results_aggregates": (18, 6), "synergy_analysis": (8, 7),
    "ddpg_comparison": (18, 7), "environments": (18, 14), "environment_suites": (4, 10),
    "hparams_backbone": (19, 4), "hparams_r": (19, 3), "hparams_os": (12, 4),
    "hparams_er": (7, 4), "text_claims": (7, 5),
}


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_table_shapes(name):
    assert paper.load_table(name).shape == SHAPES[name]


def test_validate_finds_no_problem():
    assert paper.validate() == []


def test_every_method_for_every_task():
    main = paper.main_results()
    assert main["task_id"].nunique() == 18
    counts = main.groupby("task_id")["method"].apply(lambda m: sorted(m))
    assert all(c == sorted(paper.PAPER_METHODS) for c in counts)
    agg = paper.main_aggregates()
    assert sorted(agg["aggregate"].unique()) == ["IQM", "Mean", "Median"]
    assert (agg.groupby("aggregate")["method"].nunique() == 6).all()


@pytest.mark.parametrize("name,col", [("main_results", "score"),
                                      ("main_results_aggregates", "score"),
                                      ("synergy_analysis", "iqm"), ("ddpg_comparison", "value")])
def test_ci_brackets_point(name, col):
    df = paper.load_table(name)
    assert (df["ci_low"] <= df[col]).all() and (df[col] <= df["ci_high"]).all()


def test_environment_tables_agree():
    env, suites, main = paper.environments(), paper.environment_suites(), paper.main_results()
    assert env.groupby("suite").size().to_dict() == {"DMC": 2, "HumanoidBench": 11,
                                                     "MyoSuite": 2, "ManiSkill": 3}
    assert env.groupby("category").size().to_dict() == {"locomotion": 9, "manipulation": 9}
    hb = env[env["suite"] == "HumanoidBench"]
    assert list(hb["category"]) == ["locomotion"] * 7 + ["manipulation"] * 4  # caption
    assert set(main["task_id"]) == set(env["task_id"])
    merged = main.drop_duplicates("task_id").merge(env, on="task_id", suffixes=("", "_env"))
    assert (merged["suite"] == merged["suite_env"]).all()
    assert (merged["category"] == merged["category_env"]).all()
    assert (env["category_printed"].map({"loco": "locomotion", "mani": "manipulation"})
            == env["category"]).all()
    assert suites.set_index("suite")["action_repeat"].eq(2).all()
    assert (suites["effective_length_max"] * suites["action_repeat"]
            == suites["episode_length_max"]).all()
    assert set(env.loc[env["metric"] == "success_rate", "suite"]) == {"MyoSuite", "ManiSkill"}


def test_dims_spot_values():
    env = paper.environments().set_index("task_id")
    expected = {"dog-run": (223, 38), "humanoid-run": (67, 24), "h1-balance-hard": (77, 19),
                "h1-bookshelf-simple": (308, 61), "h1-spoon": (167, 61),
                "key-turn-hard": (93, 39), "pen-twirl-hard": (83, 39), "liftcube": (42, 4),
                "turnfaucet": (40, 7)}
    for task, dims in expected.items():
        assert tuple(env.loc[task, ["obs_dim", "act_dim"]]) == dims
    assert env.loc["h1-reach", "normaliser"] == 10000
    assert env.loc["h1-run", "normaliser"] == 1000 and env.loc["pickcube", "normaliser"] == 1


def test_main_table_spot_values():
    m = paper.main_results().set_index(["task_id", "method"])
    assert tuple(m.loc[("dog-run", "ROSER"), ["score", "ci_low", "ci_high"]]) == (632, 525, 723)
    assert m.loc[("dog-run", "ROSER"), "bold"]
    assert tuple(m.loc[("h1-reach", "SAC"), ["score", "ci_low", "ci_high"]]) == (3510, 3226, 3810)
    assert m.loc[("h1-reach", "ROSER"), "score"] == 7141
    assert tuple(m.loc[("key-turn-hard", "SAC"), ["score", "ci_low", "ci_high"]]) == (0.25, 0.08, 0.5)
    assert m.loc[("h1-spoon", "SAC+OS"), "score"] == 380 and m.loc[("h1-spoon", "SAC+OS"), "bold"]
    assert m.loc[("liftcube", "SAC+R"), "score"] == 0.65
    assert m.loc[("humanoid-run", "Naive Stack"), "bold"]
    assert m["bold"].sum() == 22  # bold task cells (ties included), counted in the LaTeX
    agg = paper.main_aggregates().set_index(["aggregate", "method"])
    assert tuple(agg.loc[("IQM", "ROSER"), ["score", "ci_low", "ci_high"]]) == (374, 357, 390)
    assert agg.loc[("Mean", "SAC"), "score"] == 289


def test_other_tables_spot_values():
    t = paper.synergy_analysis().set_index(["framework", "variant"])
    assert tuple(t.loc[("ROSER", "R★"), ["iqm", "ci_low", "ci_high"]]) == (0.657, 0.524, 0.754)
    assert t.loc[("Vanilla SAC", "ER(P)"), "iqm"] == 0.25
    d = paper.ddpg_comparison().set_index(["method", "category", "aggregate"])
    assert d.loc[("DDPG+ROSER", "manipulation", "IQM"), "value"] == 0.7577
    assert d.loc[("DDPG", "locomotion", "Mean"), "ci_high"] == 0.0906
    r = paper.hyperparameters("r").set_index("hyperparameter")["value"]
    assert r["z_sa dim"] == "256" and r["Encoder update frequency"] == "250"
    er = paper.hyperparameters("er").set_index("hyperparameter")["value"]
    assert er["alpha_F"] == "0.4" and er["t_start"] == "0.2 * Total env. steps"
    assert paper.hyperparameters("os").set_index("hyperparameter").loc[
        "Critic num blocks", "value"] == "2"
    assert paper.claim("abstract_gain_over_naive") == pytest.approx(17.60)


def test_paper_scores_matrix():
    s, tasks = paper.paper_scores()
    assert len(tasks) == 18 and all(v.shape == (1, 18) for v in s.values())
    assert s["ROSER"][0, tasks.index("h1-reach")] == pytest.approx(0.7141)
    raw, _ = paper.paper_scores(normalised=False)
    assert raw["SAC"][0].mean() == pytest.approx(288.8917, abs=1e-4)
    loco, lt = paper.paper_scores(category="locomotion")
    assert len(lt) == 9 and loco["SAC"].shape == (1, 9)
    with pytest.raises(ValueError, match="valid"):
        paper.paper_scores(category="loco")


def test_manifest_hashes_match_files():
    m = json.loads((DATA / "manifest.json").read_text())
    for name, info in m["files"].items():
        assert hashlib.sha256((DATA / name).read_bytes()).hexdigest() == info["sha256"], name
        assert paper.load_table(Path(name).stem).shape[0] == info["rows"]
    assert set(m["files"]) == {p.name for p in DATA.glob("*.csv")}
    if TEX.is_file():
        assert hashlib.sha256(TEX.read_bytes()).hexdigest() == m["source_sha256"]


def test_loader_errors(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="main_results"):
        paper.load_table("main_result")
    monkeypatch.setattr(paper, "repo_root", lambda: tmp_path)
    with pytest.raises(FileNotFoundError, match="roser_lib/../data"):
        paper.main_results()


def test_normaliser_table_for_long_format():
    n = paper.paper_normalisers()
    assert set(n["metric"]) == {"eval_return", "eval_success"}
    assert np.isclose(n.set_index("env_name").loc["h1-reach", "normaliser"], 10000)
