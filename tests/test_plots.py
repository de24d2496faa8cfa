"""roser_lib.plots: each figure renders to PNG and is drawn from the numbers it was given."""
from pathlib import Path

import matplotlib

matplotlib.rcParams["backend"] = "agg"  # tests only; the library never picks a backend

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from roser_lib import plots, report, stats  # noqa: E402

REPS = 50


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _png(fig, tmp_path, name):
    path = tmp_path / f"{name}.png"
    fig.savefig(path)
    assert path.stat().st_size > 1000
    return path


def _footer(fig):
    return " ".join(t.get_text() for t in fig.texts if t.get_gid() == "footer")


def _curves():
    rows = []
    for exp, base in {"SAC": 0.0, "ROSER": 100.0}.items():
        for seed in range(3):
            for k, step in enumerate((1000, 2000, 3000, 4000)):
                rows.append(dict(exp_name=exp, env_name="walker-walk", seed=seed,
                                 metric="eval_return", env_step=step, agent_step=step // 2,
                                 value=base + 10 * k + seed))
    return pd.DataFrame(rows)


def _agg_df():
    return pd.DataFrame(dict(method=["SAC", "ROSER", "SAC", "ROSER"],
                             aggregate=["IQM", "IQM", "Mean", "Mean"],
                             estimate=[0.2, 0.6, 0.25, 0.55], ci_low=[0.1, 0.5, 0.2, 0.4],
                             ci_high=[0.3, 0.7, 0.3, 0.7], reps=REPS, bootstrap="tasks", note=""))


def test_no_backend_is_chosen_in_the_library():
    src = Path(plots.__file__).read_text() + Path(report.__file__).read_text()
    assert "matplotlib.use(" not in src


def test_fixed_palette():
    assert plots.method_color("ROSER") == plots.METHOD_COLORS["ROSER"]
    assert plots.method_color("DDPG+ROSER") == plots.method_color("ROSER")
    assert plots.method_color("my-variant") == plots.method_color("my-variant")


@pytest.mark.parametrize("step,label", [("env_step", "environment steps"),
                                        ("agent_step", "agent steps")])
def test_learning_curves(tmp_path, step, label):
    df = _curves()
    fig = plots.learning_curves(df, step=step, reps=REPS)
    _png(fig, tmp_path, f"curves_{step}")
    ax = fig.axes[0]
    assert label in ax.get_xlabel() and ax.get_ylabel() == "evaluation return"
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    roser = lines["ROSER (95% bootstrap CI over 3 seeds)"]
    want = df[df.exp_name == "ROSER"].groupby(step)["value"].mean()
    assert np.allclose(roser.get_xdata(), want.index) and np.allclose(roser.get_ydata(), want)
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 2
    ys = np.concatenate([b.get_paths()[0].vertices[:, 1] for b in bands])
    assert ys.min() >= df["value"].min() - 1e-9 and ys.max() <= df["value"].max() + 1e-9
    assert f"{REPS} resamples" in _footer(fig)


def test_interval_plot(tmp_path):
    df = _agg_df()
    fig = plots.interval_plot(df)
    _png(fig, tmp_path, "intervals")
    ax = fig.axes[0]
    assert ax.get_title() == "IQM" and ax.get_xlabel() == "normalised score"
    bars = [p for p in ax.patches]
    assert [b.get_x() for b in bars] == pytest.approx([0.1, 0.5])
    assert [b.get_width() for b in bars] == pytest.approx([0.2, 0.2])
    ticks = [ln.get_xdata()[0] for ln in ax.get_lines()]
    assert ticks == pytest.approx([0.2, 0.6])
    assert f"{REPS} resamples" in _footer(fig)


def test_seed_scores_plot(tmp_path):
    panels = {"gym:Pendulum-v1": {"seeds": [0, 1, 2], "scores": [-150.0, -170.0, -900.0], "iqm": -170.0,
                                  "ci_low": -500.0, "ci_high": -150.0, "reps": REPS}}
    fig = plots.seed_scores_plot(panels, ylabel="final evaluation return")
    _png(fig, tmp_path, "seeds")
    ax = fig.axes[0]
    dots = ax.collections[0].get_offsets()
    assert dots[:, 0].tolist() == [0, 1, 2] and dots[:, 1].tolist() == [-150.0, -170.0, -900.0]
    band = next(a for a in ax.patches if a.get_gid() == "ci")
    ys = band.get_path().transformed(band.get_patch_transform()).vertices[:, 1]
    assert (ys.min(), ys.max()) == pytest.approx((-500.0, -150.0))
    assert ax.get_xlabel() == "seed" and f"{REPS} resamples" in _footer(fig)
    with pytest.raises(ValueError, match="3 seeds but 2 scores"):
        plots.seed_scores_plot({"x": {**panels["gym:Pendulum-v1"], "scores": [1.0, 2.0]}}, ylabel="y")


def test_profile_plot(tmp_path):
    scores = {"SAC": np.array([[0.1, 0.4, 0.9]]), "ROSER": np.array([[0.5, 0.8, 1.0]])}
    prof = stats.performance_profile(scores, taus=np.linspace(0, 1, 11), reps=REPS)
    fig = plots.profile_plot(prof)
    _png(fig, tmp_path, "profile")
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert np.allclose(lines["ROSER"].get_ydata(), prof["profiles"]["ROSER"])
    assert "tasks" in ax.get_ylabel() and "τ" in ax.get_xlabel()
    assert len([c for c in ax.collections if isinstance(c, PolyCollection)]) == 2


def test_interaction_heatmap_marks_non_significant(tmp_path):
    df = pd.DataFrame(dict(a=["OS", "OS", "R", "R"], b=["R", "ER", "R", "ER"],
                           estimate=[0.3, 0.05, -0.2, 0.0], ci_low=[0.1, -0.05, -0.3, -0.1],
                           ci_high=[0.5, 0.1, -0.1, 0.1], reps=REPS, bootstrap="runs", note=""))
    fig = plots.interaction_heatmap(df, "a", "b")
    _png(fig, tmp_path, "heatmap")
    ax = fig.axes[0]
    cells = {t.get_gid(): t.get_text() for t in ax.texts}
    assert cells["cell:0,0"].startswith("0.300") and "n.s." not in cells["cell:0,0"]
    assert "n.s." in cells["cell:0,1"] and "n.s." in cells["cell:1,1"]
    assert "n.s." not in cells["cell:1,0"] and "-0.200" in cells["cell:1,0"]
    hatched = sorted(p.get_gid() for p in ax.patches if str(p.get_gid()).startswith("ns:"))
    assert hatched == ["ns:0,1", "ns:1,1"]
    assert np.allclose(ax.images[0].get_array(), [[0.3, 0.05], [-0.2, 0.0]])


def test_delta_bars(tmp_path):
    df = pd.DataFrame(dict(component=["OS", "R", "OS", "R"],
                           kind=["add-one", "add-one", "leave-one-out", "leave-one-out"],
                           estimate=[0.17, -0.04, np.nan, 0.1], ci_low=[0.1, -0.1, np.nan, 0.0],
                           ci_high=[0.3, 0.1, np.nan, 0.2],
                           status=["ok", "ok", "not computable: needs S(R)", "ok"],
                           reps=REPS, bootstrap="tasks", note=""))
    fig = plots.delta_bars(df)
    _png(fig, tmp_path, "deltas")
    ax = fig.axes[0]
    heights = {k: [p.get_height() for p in ax.patches if p.get_gid() == k]
               for k in ("add-one", "leave-one-out")}
    assert heights["add-one"] == pytest.approx([0.17, -0.04])
    assert heights["leave-one-out"] == pytest.approx([0.0, 0.1])
    assert [t.get_text() for t in ax.texts if t.get_gid() == "n/a"] == ["n/a"]
    assert "n/a" in _footer(fig)


def test_sign_map_plot(tmp_path):
    df = pd.DataFrame(dict(task=["t1", "t2", "t1", "t2"], method=["SAC+R"] * 2 + ["SAC+OS"] * 2,
                           reference="SAC", delta=[-0.2, 0.1, 0.0, 0.5], sign=[-1, 1, 0, 1],
                           evidence="single run: sign only"))
    fig = plots.sign_map_plot(df)
    _png(fig, tmp_path, "signs")
    texts = {t.get_gid(): t.get_text() for t in fig.axes[0].texts}
    assert texts["sign:t1:SAC+R"] == "− 0.20" and texts["sign:t2:SAC+OS"] == "+ 0.50"
    assert texts["sign:t1:SAC+OS"] == "0 0.00"
    assert "single run" in _footer(fig)


def test_before_after_plot(tmp_path):
    printed = pd.DataFrame(dict(method=["SAC", "ROSER"] * 2, aggregate=["Mean"] * 2 + ["IQM"] * 2,
                                score=[289, 746, 60, 374]))
    fig = plots.before_after_plot(printed, _agg_df())
    _png(fig, tmp_path, "before_after")
    left, right = fig.axes
    h = {p.get_gid(): [] for p in left.patches}
    for p in left.patches:
        h[p.get_gid()].append(p.get_height())
    assert h["score:ROSER"] == pytest.approx([746, 374])
    right_h = [p.get_height() for p in right.patches if p.get_gid() == "estimate:SAC"]
    assert right_h == pytest.approx([0.25, 0.2])   # Mean, IQM order of the printed table
    assert "raw score" in left.get_ylabel() and "normalised" in right.get_ylabel()


def test_report_command_writes_figures(tmp_path, capsys):
    out = tmp_path / "figs"
    assert report.main(["paper", "--out", str(out), "--reps", "30"]) == 0
    text = capsys.readouterr().out
    assert "bootstrap reps=30" in text and "17.60" in text
    names = {p.name for p in out.glob("*.png")}
    assert {"before_after.png", "aggregates.png", "profiles.png", "sign_map.png", "deltas.png",
            "superadditivity.png", "gains.png"} <= names
    assert (out / "manifest.json").is_file() and (out / "gains.csv").is_file()


def test_learning_curves_from_precomputed_intervals_and_a_method_subset(tmp_path):
    df = _curves()
    ci = stats.curve_intervals(df, "eval_return", reps=REPS)
    fig = plots.learning_curves(None, ci=ci, methods=["ROSER"])
    _png(fig, tmp_path, "curves_subset")
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert labels == ["ROSER (95% bootstrap CI over 3 seeds)"]
    assert f"{REPS} resamples" in _footer(fig)


def test_task_dots_plot(tmp_path):
    scores = {"SAC": np.array([[0.1, 0.5], [0.3, 0.7]]), "ROSER": np.array([[0.6, 0.9], [0.8, 1.0]])}
    fig = plots.task_dots_plot(scores, ["t1", "t2"], ylabel="max return / 1000")
    _png(fig, tmp_path, "dots")
    ax = fig.axes[1]
    assert ax.get_title() == "t2"
    dots = next(c for c in ax.collections if c.get_gid() == "dots:t2:ROSER")
    assert dots.get_offsets()[:, 1].tolist() == [0.9, 1.0]
    mean = next(ln for ln in ax.get_lines() if ln.get_gid() == "mean:t2:SAC")
    assert mean.get_ydata().tolist() == pytest.approx([0.6, 0.6])
    assert "2 per method" in _footer(fig)


def test_corner_matrix_plot(tmp_path):
    cells = pd.DataFrame(dict(OS=["without OS", "with OS", "without OS", "with OS"],
                              R=["without R", "without R", "with R", "with R"],
                              label=["SAC", "SAC+OS", "SAC+R", "SAC+OS+R"],
                              estimate=[0.2, 0.5, 0.1, 0.7], ci_low=[0.1, 0.4, 0.0, 0.6],
                              ci_high=[0.3, 0.6, 0.2, 0.8], reps=REPS, bootstrap="runs", note=""))
    fig = plots.corner_matrix_plot(cells, row="R", col="OS",
                                   interaction=dict(estimate=0.3, ci_low=0.1, ci_high=0.5))
    _png(fig, tmp_path, "corners")
    ax = fig.axes[0]
    # rows: "without R" on top, then "with R"; columns: "without OS", then "with OS"
    assert np.allclose(ax.images[0].get_array(), [[0.2, 0.5], [0.1, 0.7]])
    texts = {t.get_gid(): t.get_text() for t in ax.texts}
    assert texts["corner:1,1"].startswith("SAC+OS+R\n0.700")
    assert "+0.300 [+0.100, +0.500] (CI excludes 0)" in ax.get_title()


def test_sign_map_plot_marks_unresolved_signs(tmp_path):
    df = pd.DataFrame(dict(task=["t1", "t2"], method="1. OS improves SAC", reference="SAC",
                           delta=[0.3, 0.05], sign=[1, 1],
                           evidence=["CI excludes 0", "CI includes 0"]))
    fig = plots.sign_map_plot(df)
    _png(fig, tmp_path, "signs_ns")
    texts = {t.get_gid(): t.get_text() for t in fig.axes[0].texts}
    assert texts["sign:t1:1. OS improves SAC"] == "+ 0.30"
    assert texts["sign:t2:1. OS improves SAC"] == "+ 0.05\nn.s."


def test_sign_map_plot_leaves_missing_pairs_blank(tmp_path):
    df = pd.DataFrame(dict(task=["t1", "t1", "t2"], method=["a", "b", "a"], reference="SAC",
                           delta=[0.3, -0.2, 0.1], sign=[1, -1, 1], evidence="CI excludes 0"))
    fig = plots.sign_map_plot(df, tasks=["t1", "t2", "t3"], methods=["a", "b", "c"])
    _png(fig, tmp_path, "signs_missing")
    texts = {t.get_gid(): t.get_text() for t in fig.axes[0].texts}
    assert texts["sign:t1:b"] == "− 0.20"
    assert texts["awaits:t2:b"] == "awaits" and texts["awaits:t3:a"] == "awaits"
    assert texts["awaits:t1:c"] == "awaits"  # a column with no row at all is still drawn
    assert np.isnan(np.ma.getdata(fig.axes[0].images[0].get_array())[2, 0])


def test_add_reference_ranges(tmp_path):
    fig = plots.learning_curves(_curves(), reps=REPS)
    env = fig.axes[0].get_title()
    plots.add_reference_ranges(fig, {env: [dict(env_step=2000, min=10.0, mean=50.0, max=90.0)]})
    _png(fig, tmp_path, "curves_reference")
    bars = [c for c in fig.axes[0].containers if c.lines[0].get_gid() == "reference:2000"]
    assert len(bars) == 1
    assert bars[0].lines[0].get_ydata().tolist() == [50.0]
    seg = bars[0].lines[2][0].get_segments()[0]
    assert seg[:, 1].tolist() == [10.0, 90.0]
