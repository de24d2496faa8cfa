"""roser_lib.stats / roser_lib.synergy / roser_lib.report: rliable-backed evidence statistics."""
import warnings

import numpy as np
import pandas as pd
import pytest
from rliable import library as rly
from rliable import metrics as rlm

from roser_lib import paper, report, stats, synergy

REPS = 100


@pytest.fixture
def runs():
    rng = np.random.default_rng(0)
    return {"A": rng.uniform(size=(5, 6)), "B": rng.uniform(size=(4, 6)) + 0.2}


def _long(values: dict, envs=("e1", "e2"), seeds=(0, 1, 2), steps=(100, 200, 300)):
    rows = []
    for exp, base in values.items():
        for env in envs:
            for seed in seeds:
                for k, step in enumerate(steps):
                    rows.append(dict(exp_name=exp, env_name=env, seed=seed, metric="eval_return",
                                     env_step=step, agent_step=step // 2,
                                     value=base + 10 * seed + k))
    return pd.DataFrame(rows)


NORMS = stats.normaliser_table({"e1": 10.0, "e2": ("eval_return", 100.0)})


def test_default_reps_follow_run_mode(monkeypatch):
    monkeypatch.setenv("ROSER_MODE", "smoke")
    assert stats.default_reps() == 200
    monkeypatch.setenv("ROSER_MODE", "book")
    assert stats.default_reps() == 2000
    assert stats.default_reps(37) == 37
    with pytest.raises(ValueError):
        stats.default_reps(0)


def test_seeded_is_reproducible_and_restores_global_state(runs):
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = stats.aggregate_estimates(runs, reps=REPS, seed=1)
    assert np.array_equal(np.random.get_state()[1], before)  # caller's RNG untouched
    b = stats.aggregate_estimates(runs, reps=REPS, seed=1)
    c = stats.aggregate_estimates(runs, reps=REPS, seed=2)
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(a["ci_low"], c["ci_low"])


def test_runs_mode_is_rliables_get_interval_estimates(runs):
    df = stats.aggregate_estimates(runs, aggregates=("IQM", "Mean"), reps=REPS, seed=3)
    assert set(df["bootstrap"]) == {"runs"} and (df["reps"] == REPS).all()
    np.random.seed(3)
    point, ci = rly.get_interval_estimates(
        runs, lambda x: np.array([rlm.aggregate_iqm(x), rlm.aggregate_mean(x)]), reps=REPS)
    got = df.set_index(["method", "aggregate"])
    for m in runs:
        assert got.loc[(m, "IQM"), "estimate"] == pytest.approx(point[m][0])
        assert got.loc[(m, "Mean"), "ci_low"] == pytest.approx(ci[m][0, 1])
        assert got.loc[(m, "IQM"), "ci_high"] == pytest.approx(ci[m][1, 0])


def test_vectorised_aggregates_equal_rliable():
    rng = np.random.default_rng(1)
    for shape in [(1, 18), (3, 7), (8, 5)]:
        x = np.round(rng.uniform(size=(*shape, 3)), 1)  # rounding makes ties
        for name, f in stats.AGGREGATES.items():
            want = [f(x[..., k]) for k in range(3)]
            assert np.allclose(stats.VECTORISED[name](x), want), name
        y = x[..., 1]
        assert stats._poi_counts(x[..., 0], y) == pytest.approx(
            rlm.probability_of_improvement(x[..., 0], y))


def test_one_run_uses_a_paired_task_bootstrap():
    x = np.random.default_rng(2).uniform(size=(1, 10))
    scores = {"base": x, "plus": x + 0.25}
    df = stats.aggregate_estimates(scores, reps=REPS)
    assert set(df["bootstrap"]) == {"tasks"} and "tasks only" in df["note"].iloc[0]
    # paired: every resample shifts by exactly 0.25, so the CI of the difference is degenerate
    out = synergy.contrast(scores, {"plus": 1, "base": -1}, aggregate="Mean", reps=REPS)
    assert out["ci_low"] == pytest.approx(0.25) and out["ci_high"] == pytest.approx(0.25)


def test_bad_scores_give_clear_errors(runs):
    with pytest.raises(ValueError, match="one run"):
        stats.aggregate_estimates({"A": runs["A"], "solo": runs["B"][:1]}, reps=REPS)
    with pytest.raises(ValueError, match="non-finite"):
        stats.aggregate_estimates({"A": np.array([[1.0, np.nan]])}, reps=REPS)
    with pytest.raises(ValueError, match="2-D"):
        stats.aggregate_estimates({"A": np.ones(4)}, reps=REPS)
    with pytest.raises(ValueError, match="task counts"):
        stats.aggregate_estimates({"A": np.ones((2, 3)), "B": np.ones((2, 4))}, reps=REPS)
    with pytest.raises(ValueError, match="did you mean"):
        stats.aggregate_estimates(runs, aggregates=("IQMs",), reps=REPS)
    with pytest.raises(ValueError, match="runs"):
        stats.aggregate_estimates({"A": runs["A"][:1]}, reps=REPS, bootstrap="runs")


def test_score_matrix_from_long_table():
    df = _long({"sac": 0.0, "roser": 5.0})
    scores, envs = stats.score_matrix(df, NORMS)
    assert envs == ["e1", "e2"] and scores["sac"].shape == (3, 2)
    assert scores["roser"][1, 0] == pytest.approx((5 + 10 + 2) / 10)   # last point / normaliser
    assert scores["roser"][2, 1] == pytest.approx((5 + 20 + 2) / 100)
    last2, _ = stats.score_matrix(df, NORMS, last_k=2)
    assert last2["sac"][0, 0] == pytest.approx(1.5 / 10)


def test_score_matrix_bad_input():
    df = _long({"sac": 0.0})
    with pytest.raises(ValueError, match="agent_step"):
        stats.score_matrix(df.drop(columns="agent_step"), NORMS)
    with pytest.raises(ValueError, match="no normaliser"):
        stats.score_matrix(df.assign(env_name=df["env_name"].replace("e2", "e3")), NORMS)
    short = df[~((df["seed"] == 0) & (df["env_step"] == 300))]
    with pytest.raises(ValueError, match="different env_steps"):
        stats.score_matrix(short, NORMS)
    mixed = df.copy()
    mixed.loc[mixed["seed"] == 1, "agent_step"] = mixed["env_step"]
    with pytest.raises(ValueError, match="mixed step units"):
        stats.score_matrix(mixed, NORMS, step="agent_step")
    with pytest.warns(UserWarning, match="one run"):
        stats.score_matrix(df[df["seed"] == 0], NORMS)


def test_profile_and_probability_of_improvement(runs):
    taus = np.linspace(0, 1.2, 7)
    prof = stats.performance_profile(runs, taus=taus, reps=REPS)
    for m, x in runs.items():
        assert np.allclose(prof["profiles"][m], [(x > t).mean() for t in taus])
        assert (prof["lower"][m] <= prof["profiles"][m] + 1e-12).all()
    poi = stats.probability_of_improvement(runs, [("B", "A")], reps=REPS).iloc[0]
    assert poi["estimate"] == pytest.approx(rlm.probability_of_improvement(runs["B"], runs["A"]))
    assert poi["ci_low"] <= poi["estimate"] <= poi["ci_high"]


def test_curve_intervals():
    df = _long({"sac": 0.0}, envs=("e1",))
    ci = stats.curve_intervals(df, "eval_return", reps=REPS)
    assert list(ci["mean"]) == pytest.approx([10.0, 11.0, 12.0]) and (ci["n_seeds"] == 3).all()
    assert (ci["ci_low"] <= ci["mean"]).all() and (ci["mean"] <= ci["ci_high"]).all()
    with pytest.warns(UserWarning, match="one seed"):
        stats.curve_intervals(df[df["seed"] == 0], "eval_return", reps=REPS)


def _lattice_scores(inter=0.3, runs=1):
    rng = np.random.default_rng(4)
    x = rng.uniform(size=(runs, 8))
    return {"SAC": x, "SAC+OS": x + 0.1, "SAC+R": x - 0.05, "SAC+OS+R": x + 0.05 + inter}


def test_components_of_names():
    assert synergy.components_of("SAC") == frozenset()
    assert synergy.components_of("SAC+OS+R★+ER(P)") == {"OS", "R★", "ER"}
    assert synergy.components_of("Naive Stack") == {"OS", "R", "ER"}
    assert synergy.components_of("DDPG+ROSER") == {"OS", "R★", "ER(U2P)"}


def test_interaction_and_stack_excess():
    s = _lattice_scores(0.3)
    out = synergy.interaction(s, "OS", "R", aggregate="Mean", reps=REPS)
    assert out["estimate"] == pytest.approx(0.3) and out["ci_low"] == pytest.approx(0.3)
    ex = synergy.stack_excess(s, {"OS", "R"}, aggregate="Mean", reps=REPS).set_index("quantity")
    assert ex.loc["excess", "estimate"] == pytest.approx(0.3)
    assert ex.loc["joint gain", "estimate"] == pytest.approx(0.35)
    with pytest.raises(ValueError, match=r"S\(ER\+OS\)"):
        synergy.interaction(s, "OS", "ER", reps=REPS)


def test_shapley_values_and_missing_corners():
    s = _lattice_scores(0.3, runs=3)
    sh = synergy.shapley_values(s, aggregate="Mean", reps=REPS).set_index("component")
    assert sh.loc["OS", "estimate"] == pytest.approx(0.1 + 0.15)
    assert sh.loc["R", "estimate"] == pytest.approx(-0.05 + 0.15)
    total = rlm.aggregate_mean(s["SAC+OS+R"]) - rlm.aggregate_mean(s["SAC"])
    assert sh["estimate"].sum() == pytest.approx(total)  # efficiency
    p, _ = paper.paper_scores()
    with pytest.raises(ValueError, match="missing"):
        synergy.shapley_values(p, reps=REPS)
    assert synergy.complete_sublattices(p) == [{"ER"}, {"OS"}, {"R"}]


def test_deltas_and_sign_map():
    s = _lattice_scores(0.3, runs=3)
    add = synergy.add_one_deltas(s, aggregate="Mean", reps=REPS).set_index("component")
    assert add.loc["OS", "estimate"] == pytest.approx(0.1)
    loo = synergy.leave_one_out_deltas(s, aggregate="Mean", reps=REPS).set_index("component")
    assert loo.loc["R", "estimate"] == pytest.approx(0.05 + 0.3 - 0.1)
    p, tasks = paper.paper_scores()
    loo_p = synergy.leave_one_out_deltas(p, reps=REPS)
    assert loo_p["status"].str.startswith("not computable").all()
    with pytest.raises(ValueError, match="needs"):
        synergy.leave_one_out_deltas(p, reps=REPS, strict=True)
    rng = np.random.default_rng(5)
    ref = 0.5 + 0.01 * rng.standard_normal((4, 3))
    meth = ref[::-1] + np.array([1.0, -1.0, 0.0])  # helps, hurts, no effect (within noise)
    sm = synergy.sign_map({"SAC": ref, "SAC+OS": meth}, "SAC", tasks=["a", "b", "c"], reps=REPS)
    assert list(sm["sign"][:2]) == [1, -1]
    assert list(sm["evidence"]) == ["CI excludes 0", "CI excludes 0", "CI includes 0"]
    one = synergy.sign_map(p, "SAC", ["SAC+R"], tasks=tasks)
    assert set(one["evidence"]) == {"single run: sign only"}


def _paper_csv(name):
    """A data/paper table read with the csv module, independently of roser_lib.paper."""
    import csv

    from roser_lib.provenance import REPO_ROOT
    with open(REPO_ROOT / "data" / "paper" / name, newline="") as f:
        return list(csv.DictReader(f))


def test_reanalysis_of_the_paper():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no silent numerical warnings in the report
        res = report.reanalyse_paper(reps=50)
    # Every expected value below is recomputed here from the paper's CSV tables with numpy/scipy,
    # not copied from the report's output.
    from scipy.stats import trim_mean

    tasks = _paper_csv("main_results.csv")
    raw: dict = {}
    for row in tasks:
        raw.setdefault(row["method"], []).append(float(row["score"]))
    printed = {(r["aggregate"], r["method"]): float(r["score"]) for r in _paper_csv("main_results_aggregates.csv")}
    recompute = {"Mean": np.mean, "Median": np.median, "IQM": lambda x: trim_mean(x, 0.25)}
    want = {agg: sum(abs(f(np.array(raw[m])) - printed[(agg, m)]) <= 0.5 for (a, m) in printed if a == agg)
            for agg, f in recompute.items()}
    pv = res["printed_vs_recomputed"].groupby("aggregate")["reproduced"].sum()
    assert {agg: int(pv[agg]) for agg in recompute} == want

    syn = {(r["framework"], r["variant"]): float(r["iqm"]) for r in _paper_csv("synergy_analysis.csv")}

    def interaction(new, old):  # (effect of the refinement inside ROSER) - (its effect in vanilla SAC)
        return (syn[("ROSER", new)] - syn[("ROSER", old)]) - (syn[("Vanilla SAC", new)] - syn[("Vanilla SAC", old)])

    a = res["analysis"].set_index("refinement")
    assert a.loc["R★ vs R", "interaction"] == pytest.approx(interaction("R★", "R"))
    assert a.loc["ER(U2P) vs ER(P)", "interaction"] == pytest.approx(interaction("ER(U2P)", "ER(P)"))
    claims = {r["claim"]: float(r["value"]) for r in _paper_csv("text_claims.csv")}
    stated = (claims["rstar_delta_vanilla"], claims["rstar_delta_roser"])
    assert a.loc["R★ vs R", "text_matches_table"] == bool(np.allclose(
        stated, (syn[("Vanilla SAC", "R★")] - syn[("Vanilla SAC", "R")], syn[("ROSER", "R★")] - syn[("ROSER", "R")])))
    assert a["text_matches_table"].all()

    g = res["gains"].set_index(["source", "aggregate", "scope"])
    assert g.loc[("printed (raw)", "IQM", "all"), "gain_pct"] == pytest.approx(
        100 * (printed[("IQM", "ROSER")] / printed[("IQM", "Naive Stack")] - 1))
    assert "minus_abstract_pp" in g and not res["os_r"]["computable"]
    by_task = {}
    for row in tasks:
        by_task.setdefault(row["task_id"], {})[row["method"]] = float(row["score"])
    wins = sum(t["ROSER"] > t["Naive Stack"] for t in by_task.values())
    assert res["meta"]["reps"] == 50 and res["roser_vs_naive_tasks"]["wins"] == wins
    assert any(f"{claims['abstract_gain_over_naive']:.2f}" in t for t in res["statements"])


def test_curve_intervals_name_a_diverged_run_instead_of_dropping_it():
    df = _long({"sac": 0.0}, envs=("e1",))
    df.loc[(df["seed"] == 1) & (df["env_step"] == 200), "value"] = np.nan  # seed 1 diverged at 200
    with pytest.raises(ValueError, match=r"sac/e1 seed 1 \(from env_step 200\)"):
        stats.curve_intervals(df, "eval_return", reps=REPS)
    with pytest.warns(UserWarning, match=r"dropped 1 run.*sac/e1 seed 1"):
        ci = stats.curve_intervals(df, "eval_return", reps=REPS, nonfinite="drop")
    # the whole run is left out, not just its bad point: means of seeds 0 and 2 at every step
    assert list(ci["mean"]) == pytest.approx([np.mean([0 + k, 20 + k]) for k in range(3)])
    assert (ci["n_seeds"] == 2).all()
    full = _long({"sac": 0.0}, envs=("e1",))
    with pytest.warns(UserWarning, match=r"1 env_steps lack seed\(s\) \[2\]"):
        stats.curve_intervals(full[~((full["seed"] == 2) & (full["env_step"] == 300))], "eval_return", reps=REPS)


def test_score_matrix_names_runs_with_non_finite_scores():
    df = _long({"sac": 0.0, "roser": 5.0})
    df.loc[(df["exp_name"] == "roser") & (df["seed"] == 2) & (df["env_name"] == "e2"), "value"] = np.inf
    with pytest.raises(ValueError, match="roser/e2 seed 2"):
        stats.score_matrix(df, NORMS)
    with pytest.warns(UserWarning, match="roser/e2 seed 2"), pytest.raises(ValueError, match="runs per env"):
        stats.score_matrix(df, NORMS, nonfinite="drop")  # then roser lacks a run on e2: rliable refuses
