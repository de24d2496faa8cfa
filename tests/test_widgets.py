"""The explorers of roser_lib.widgets: their numbers are the library's, their figures and widgets build.

Why: the explorers page shows these figures as facts about the components; a figure function that
drifted from the code it claims to show would teach something false. Each data function is
checked against an independent statement of the behaviour (the spec's U2P example, the sampling
formula, the two-hot decoding identity, a running mean computed with numpy, the paper's table),
and each figure and widget must build.
"""
from __future__ import annotations

import math

import matplotlib
import numpy as np
import pandas as pd
import pytest

from roser_lib import paper, widgets


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt
    plt.close("all")


# ----------------------------------------------------------------------------------- U2P
def test_u2p_curve_counts_the_learning_phase():
    # spec §7's example is a function of learning-phase steps, T = 100_000: shift it by the warm-up
    warm = 5_000
    curve = widgets.u2p_curve(total=100_000 + warm, warmup=warm, points=211).set_index("agent_step")["alpha"]
    for t_learn, expected in ((20_000, 0.0), (35_000, 0.175), (50_000, 0.3), (80_000, 0.4)):
        assert curve[t_learn + warm] == pytest.approx(expected, abs=1e-12)
    assert curve.loc[:warm].isna().all() and not curve.loc[warm + 1:].isna().any()
    assert curve.iloc[-1] == pytest.approx(0.4)


def test_u2p_curve_rejects_a_warmup_longer_than_the_run():
    with pytest.raises(ValueError, match="warmup"):
        widgets.u2p_curve(total=1_000, warmup=1_000)


# ------------------------------------------------------------------------ prioritised sampling
def test_sampling_distribution_follows_the_priority_formula():
    p = np.array([4.0, 2.0, 1.0, 0.5, 0.25])
    for alpha in (0.0, 0.4, 1.0):
        df = widgets.sampling_distribution(p, alpha, beta=0.5, draws=40_000)
        expected = p ** alpha / (p ** alpha).sum()
        np.testing.assert_allclose(df["prob"], expected, rtol=1e-9)
        assert df["prob"].sum() == pytest.approx(1.0)
        # the buffer's draws follow P(i) (5 sigma of a binomial share)
        sigma = np.sqrt(expected * (1 - expected) / 40_000)
        assert (np.abs(df["drawn_share"] - expected) < 5 * sigma + 1e-12).all()
    w = widgets.sampling_distribution(p, 1.0, beta=0.5)["is_weight"].to_numpy()
    np.testing.assert_allclose(w, (len(p) * expected) ** -0.5 / ((len(p) * expected) ** -0.5).max(), rtol=1e-6)
    assert np.all(np.diff(w) > 0), "lower priority, higher weight"


def test_sampling_is_uniform_with_unit_weights_at_alpha_zero_and_beta_zero():
    df = widgets.sampling_distribution([5.0, 1.0, 0.1], alpha=0.0, beta=0.0)
    np.testing.assert_allclose(df["prob"], 1 / 3)
    np.testing.assert_allclose(df["is_weight"], 1.0)


@pytest.mark.parametrize("bad", [[1.0], [1.0, 0.0], [[1.0, 2.0]]])
def test_sampling_distribution_rejects_bad_priorities(bad):
    with pytest.raises(ValueError, match="priorities"):
        widgets.sampling_distribution(bad, 0.5, 0.5)


# ------------------------------------------------------------------------------------ two-hot
@pytest.mark.parametrize("reward", [0.0, 0.37, -2.5, 1.7, 300.0])
def test_two_hot_code_decodes_to_the_reward_with_two_neighbours(reward):
    code = widgets.two_hot_code(reward)
    assert len(code) == 65 and code["mass"].sum() == pytest.approx(1.0)
    hot = code.index[code["mass"] > 0]
    assert len(hot) <= 2 and (len(hot) < 2 or hot[1] - hot[0] == 1)
    assert (code["bin"] * code["mass"]).sum() == pytest.approx(reward, rel=1e-9, abs=1e-12)
    # bins at symexp(linspace(-10, 10, 65)), written out independently
    x = np.linspace(-10, 10, 65)
    np.testing.assert_allclose(code["bin"], np.sign(x) * np.expm1(np.abs(x)), rtol=1e-6)


def test_two_hot_code_clamps_outside_the_range():
    code = widgets.two_hot_code(1e9, n_bins=9, reward_range=3.0)
    assert code["mass"].iloc[-1] == pytest.approx(1.0)


# ------------------------------------------------------------------------------------ RSNorm
def test_rsnorm_trace_matches_running_moments():
    df = widgets.rsnorm_trace(steps=300, scale=3.0, drift=2.0, noise=0.5)
    raw = df["raw"].to_numpy()
    n = np.arange(1, len(raw) + 1)
    # RSNorm starts from mean 0, var 1 with count 1e-4: the prior's weight is negligible after one sample
    mean = np.cumsum(raw) / n
    var = np.array([raw[:k].var() for k in n])
    np.testing.assert_allclose(df["running_mean"][5:], mean[5:], rtol=1e-4)
    np.testing.assert_allclose(df["running_std"][5:], np.sqrt(var[5:]), rtol=1e-3)
    # the network sees x normalised with the statistics *before* the update
    k = 100
    assert df["normalised"][k] == pytest.approx((raw[k] - mean[k - 1]) / math.sqrt(var[k - 1]), rel=1e-3)


# ----------------------------------------------------------------------------- interactions
def test_interaction_table_matches_the_paper_table():
    table = widgets.interaction_table("paper").set_index("task")
    main = paper.main_results().merge(paper.environments()[["task_id", "normaliser"]], on="task_id")
    score = main.assign(v=main.score / main.normaliser).pivot(index="task_id", columns="method", values="v")
    np.testing.assert_allclose(table["gain OS"], (score["SAC+OS"] - score["SAC"]).loc[table.index], atol=1e-12)
    np.testing.assert_allclose(table["joint gain ROSER"], (score["ROSER"] - score["SAC"]).loc[table.index], atol=1e-12)
    singles = sum(score[m] - score["SAC"] for m in ("SAC+OS", "SAC+R", "SAC+ER")).loc[table.index]
    np.testing.assert_allclose(table["excess Naive Stack"],
                               (score["Naive Stack"] - score["SAC"]).loc[table.index] - singles, atol=1e-12)


def test_interaction_sources_include_the_paper_and_reject_unknown_studies():
    assert widgets.interaction_sources()[0] == "paper"
    with pytest.raises(ValueError, match="unknown source"):
        widgets.interaction_table("no-such-study")


def test_a_study_without_two_single_components_is_not_a_source_and_says_why(tmp_path, monkeypatch):
    def study(name, presets):
        rows = [dict(exp_name=m, env_name=e, seed=s, metric="eval_return", env_step=1000, agent_step=500,
                     value=float(i + s)) for i, m in enumerate(presets) for e in ("dmc:a", "dmc:b") for s in (0, 1)]
        (tmp_path / "data" / "runs" / name).mkdir(parents=True)
        pd.DataFrame(rows).to_csv(tmp_path / "data" / "runs" / name / "results.csv", index=False)
    study("only-sac", ["sac"])
    study("no-baseline", ["sac+os", "sac+r"])
    study("two-singles", ["sac", "sac+os", "sac+r"])
    monkeypatch.setattr(widgets.paper, "repo_root", lambda: tmp_path)
    assert widgets.interaction_sources() == ["paper", "two-singles"]
    with pytest.raises(ValueError, match=r"study 'only-sac' has methods \['sac'\].*SAC\+OS"):
        widgets.interaction_table("only-sac")
    table = widgets.interaction_table("two-singles")
    assert list(table.columns) == ["task", "gain OS", "gain R"]
    np.testing.assert_allclose(table["gain R"], [2.0, 2.0])


def test_a_running_grid_gives_the_interaction_table_only_the_tasks_all_its_methods_have(tmp_path):
    rows = [("sac", e) for e in ("walker", "cheetah", "finger")] + [("sac+r", "walker"), ("sac+er", "walker"),
                                                                     ("sac+er", "cheetah")]
    path = tmp_path / "results.csv"
    pd.DataFrame(rows, columns=["exp_name", "env_name"]).to_csv(path, index=False)
    assert widgets._study_coverage(path) == (["sac", "sac+er", "sac+r"], ["walker"])


def test_interaction_table_of_each_study_builds():
    sources = widgets.interaction_sources()[1:]
    assert "pendulum_components" in sources
    for source in sources:
        table = widgets.interaction_table(source)
        gains = {c for c in table.columns if c.startswith("gain ")}
        # a study still running its grid has the single components whose cells are in (at least two)
        assert len(gains) >= 2 and gains <= {"gain OS", "gain R", "gain ER"}
        if source == "pendulum_components":  # the complete lattice
            assert gains == {"gain OS", "gain R", "gain ER"}
        assert len(table) and np.isfinite(table.drop(columns="task").to_numpy(float)).all()


# ---------------------------------------------------------------------- figures and widgets
FIGURES = [(widgets.u2p_figure, {"total": 20_000, "warmup": 1_000}), (widgets.sampling_figure, {"alpha": 0.3}),
           (widgets.two_hot_figure, {"reward": -4.0}), (widgets.rsnorm_figure, {"steps": 200}),
           (widgets.interaction_figure, {"source": "paper", "sort_by": "excess Naive Stack"})]


@pytest.mark.parametrize("func,kwargs", FIGURES, ids=lambda x: getattr(x, "__name__", ""))
def test_figure_builds_and_says_what_it_shows(func, kwargs):
    fig = func(**kwargs)
    assert isinstance(fig, matplotlib.figure.Figure)
    titles = [ax.get_title() for ax in fig.axes] + [fig._suptitle.get_text() if fig._suptitle else ""]
    assert any(t.strip() for t in titles), f"{func.__name__}: the figure says nothing about what it shows"
    assert all(ax.get_xlabel() for ax in fig.axes), f"{func.__name__}: an axis without a label"


EXPLORERS = [widgets.u2p_explorer, widgets.sampling_explorer, widgets.two_hot_explorer,
             widgets.rsnorm_explorer, widgets.interaction_explorer]


@pytest.mark.parametrize("make", EXPLORERS, ids=lambda f: f.__name__)
def test_explorer_builds_and_redraws(make, monkeypatch):
    ipywidgets = pytest.importorskip("ipywidgets")
    shown = []
    monkeypatch.setattr(widgets, "_show", lambda fig: shown.append(fig))
    w = make()
    assert isinstance(w, ipywidgets.interactive)
    controls = [c for c in w.children if isinstance(c, ipywidgets.ValueWidget)]
    assert controls, "no controls"
    assert len(shown) == 1  # drawn once when built
    first = controls[0]
    options = getattr(first, "options", None)
    if options:
        first.value = options[-1]
    elif isinstance(first.value, tuple):
        first.value = (first.min, first.max)
    else:
        first.value = first.max
    assert len(shown) == 2, "moving a control did not redraw the figure"
    assert isinstance(shown[-1], matplotlib.figure.Figure)
