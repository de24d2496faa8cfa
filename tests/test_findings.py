"""Study findings (roser_lib.findings): verdict rule, partial studies, paper numbers, report;
and report.u2p_reversal_table. Synthetic results.csv with known effects, 200 resamples."""
import numpy as np
import pandas as pd
import pytest

from roser_lib import findings, paper, report, stats

REPS = 200
# a small grid keeps the tests fast: one task per category, 4 seeds (the study: 4 tasks, 5 seeds)
ENVS = ["dmc:walker-walk", "dmc:reacher-hard"]
SEEDS = [0, 1, 2, 3]
PRESETS = ["sac", "sac+os", "sac+r", "sac+er", "sac+os+r", "sac+os+rstar", "naive-stack",
           "roser(p)", "roser"]
STEPS = np.arange(5_000, 50_001, 5_000)  # agent steps; env steps = 2x (action repeat 2)


def design():
    return dict(name="synthetic", presets=PRESETS, envs=ENVS, seeds=SEEDS, file="(test)",
                categories={e: ("manipulation" if ("finger" in e or "reacher" in e)
                                else "locomotion") for e in ENVS})


def synthetic(effects=None, collapse=(), drop=(), noise=20.0, seed=0):
    """Long-format results: every run ramps up to ``300 + effect`` (raw return); runs of a
    preset in ``collapse`` peak at mid-training and end 250 lower; ``drop``: (preset, env, seed)
    runs left out. Effects are per preset, or per (preset, category) when given as a dict."""
    effects = effects or {}
    rng = np.random.default_rng(seed)
    rows = []
    for p in PRESETS:
        for e in ENVS:
            cat = design()["categories"][e]
            eff = effects.get(p, 0.0)
            eff = eff.get(cat, 0.0) if isinstance(eff, dict) else eff
            for s in SEEDS:
                level = 300 + eff + rng.normal(0, noise)
                if (p, e, s) in drop:
                    continue
                curve = level * np.minimum(1, STEPS / STEPS[-1] * 1.25)
                if p in collapse:
                    curve = np.where(STEPS > STEPS[len(STEPS) // 2], level - 250, curve)
                for t, v in zip(STEPS, curve):
                    rows.append((p, e, s, "eval_return", 2 * t, t, v))
    return pd.DataFrame(rows, columns=list(stats.LONG_COLUMNS))


def _row(table, finding, scope="all"):
    return table[(table.finding == finding) & (table.scope == scope)].iloc[0]


@pytest.fixture(scope="module")
def known():
    """sac+os +300 (reproduced); sac+r -200 only in locomotion; sac+os+rstar = sac+os+r (no
    effect); roser(p) clearly above sac+os+rstar (refutes 'ER(P) hurts')."""
    fx = {"sac+os": 300, "sac+r": {"locomotion": -200}, "sac+os+r": 350, "sac+os+rstar": 350,
          "roser(p)": 550, "roser": 560, "naive-stack": 300}
    return findings.compute_findings(synthetic(fx), design(), reps=REPS)


def test_verdicts_follow_the_rule(known):
    assert list(known.columns[:7]) == ["finding", "scope", "estimate", "ci_low", "ci_high",
                                       "paper", "verdict"]
    assert len(known) == 7 * 3
    f1 = _row(known, 1)
    assert f1.verdict == "reproduced" and f1.ci_low > 0
    assert f1.estimate == pytest.approx(0.3, abs=0.03)  # normalised by 1000
    assert _row(known, 2, "locomotion").verdict == "reproduced"  # the claim's sign is negative
    assert _row(known, 2, "manipulation").verdict == "inconclusive"
    assert _row(known, 4).verdict == "inconclusive"  # no effect
    assert _row(known, 5).verdict == "refuted"  # opposite of the claimed harm
    assert set(known.verdict) <= set(findings.VERDICTS)
    assert (known.n_runs == known.n_tasks * len(SEEDS)).all()
    primary = known[known.primary]
    assert list(primary.finding) == list(range(1, 8))  # one primary row per finding
    assert _row(known, 2, "locomotion").primary and not _row(known, 2).primary


def test_interaction_is_the_corner_contrast(known):
    f3 = _row(known, 3)
    # S(os+r) - S(os) - S(r) + S(sac): levels 650, 600, 300; sac+r is 100 on half the runs
    # (locomotion) and 300 on the other half, so its IQM over the pooled runs is ~200
    assert f3.estimate == pytest.approx(0.65 - 0.6 - 0.2 + 0.3, abs=0.03)
    assert f3.contrast == "+1·S(sac+os+r) -1·S(sac+os) -1·S(sac+r) +1·S(sac)"
    assert np.isnan(f3.relative)


def test_identical_scores_are_inconclusive_and_reversed_is_refuted():
    base = synthetic()
    same = base[base.exp_name == "sac"].assign(exp_name="sac+os")
    res = pd.concat([base[base.exp_name != "sac+os"], same])
    t = findings.compute_findings(res, design(), reps=REPS)
    f1 = _row(t, 1)
    assert f1.estimate == 0 and f1.ci_low < 0 < f1.ci_high and f1.verdict == "inconclusive"
    t = findings.compute_findings(synthetic({"sac+os": -300}), design(), reps=REPS)
    assert _row(t, 1).verdict == "refuted" and _row(t, 1).ci_high < 0


def test_final_score_is_a_sensitivity_column():
    t = findings.compute_findings(synthetic({"sac+os": 200}, collapse={"sac+os"}), design(),
                                  reps=REPS)
    f1 = _row(t, 1)
    assert f1.verdict == "reproduced"  # max during training: +0.2
    assert f1.final_estimate == pytest.approx(-0.05, abs=0.03) and f1.final_verdict != "reproduced"


def test_missing_cells_make_rows_inconclusive_and_name_them():
    res = synthetic({"sac+os": 300}, drop={("sac+os", "dmc:reacher-hard", 3)})
    t = findings.compute_findings(res, design(), reps=REPS)
    for scope in ("all", "manipulation"):
        r = _row(t, 1, scope)
        assert np.isnan(r.estimate)
        assert r.verdict == "inconclusive (cells missing: sac+os/dmc:reacher-hard seeds [3])"
    assert _row(t, 1, "locomotion").verdict == "reproduced"  # its cells are complete
    assert _row(t, 7).verdict == "inconclusive"  # findings not needing sac+os are computed
    per_task = findings.per_task_contrasts(res, design(), reps=REPS)
    f1_tasks = set(per_task.loc[per_task.finding == 1, "task"])
    assert f1_tasks == set(design()["envs"]) - {"dmc:reacher-hard"}  # only the task lacking a seed
    assert set(per_task.loc[per_task.finding == 7, "task"]) == set(design()["envs"])
    # each task is bootstrapped on its own: a task's row does not move when another task lands
    full = findings.per_task_contrasts(synthetic({"sac+os": 300}), design(), reps=REPS)
    key = ["finding", "task", "estimate", "ci_low", "ci_high"]
    both = per_task[key].merge(full[key], on=["finding", "task"], suffixes=("", "_full"))
    assert len(both) == len(per_task)
    for c in ("estimate", "ci_low", "ci_high"):
        assert np.allclose(both[c], both[c + "_full"])


def test_verdict_function():
    assert findings.verdict(0.1, 0.2, +1) == "reproduced"
    assert findings.verdict(0.1, 0.2, -1) == "refuted"
    assert findings.verdict(-0.2, -0.1, -1) == "reproduced"
    assert findings.verdict(-0.1, 0.1, +1) == "inconclusive"
    assert findings.verdict(np.nan, np.nan, +1) == "inconclusive"
    with pytest.raises(ValueError, match="direction"):
        findings.verdict(0.1, 0.2, 0)


def test_paper_numbers_come_from_the_tables():
    p = findings.paper_numbers().set_index(["finding", "scope"])
    s, _ = paper.paper_scores(True)
    iqm = stats.aggregate_func("IQM")
    assert p.loc[(1, "all"), "paper"] == pytest.approx(iqm(s["SAC+OS"]) - iqm(s["SAC"]))
    loco, _ = paper.paper_scores(True, "locomotion")
    assert p.loc[(2, "locomotion"), "paper"] == pytest.approx(iqm(loco["SAC+R"]) - iqm(loco["SAC"]))
    assert p.loc[(4, "locomotion"), "paper_relative"] == pytest.approx(
        paper.claim("rstar_gain_loco_vs_os_r") / 100)
    assert p.loc[(6, "all"), "paper"] == pytest.approx(paper.claim("u2p_delta_roser"))
    assert p.loc[(7, "all"), "paper_relative"] == pytest.approx(
        paper.claim("abstract_gain_over_naive") / 100)
    assert np.isnan(p.loc[(3, "all"), "paper"]) and "exp_os_effect" in p.loc[(3, "all"), "paper_source"]


def test_study_file_is_the_design(tmp_path):
    d = findings.study_design(paper.repo_root() / "studies" / "cpu-dmc.toml")
    assert d["envs"] == ["dmc:walker-walk", "dmc:cheetah-run", "dmc:finger-turn_hard",
                         "dmc:reacher-hard"]
    assert d["seeds"] == [0, 1, 2, 3, 4] and sorted(d["presets"]) == sorted(PRESETS)
    assert sorted(d["categories"].values()) == ["locomotion"] * 2 + ["manipulation"] * 2
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\npresets = ["sac"]\nenvs = ["dmc:walker-walk"]\nseeds = [0]\n')
    with pytest.raises(ValueError, match="need presets"):
        findings.study_design(bad)


def test_report_cpu_dmc_writes_findings_and_figures(tmp_path, capsys):
    results = tmp_path / "results.csv"
    synthetic({"sac+os": 300, "sac+os+r": 400}).to_csv(results, index=False)
    study = tmp_path / "study.toml"
    study.write_text(f'name = "synthetic"\npresets = {PRESETS}\nenvs = {ENVS}\nseeds = {SEEDS}\n'
                     .replace("'", '"'))
    out = tmp_path / "out"
    assert report.main(["cpu-dmc", "--study-file", str(study), "--results", str(results),
                        "--out", str(out), "--reps", str(REPS)]) == 0
    t = pd.read_csv(out / "findings.csv")
    assert len(t) == 21 and _row(t, 1).verdict == "reproduced"
    names = {p.name for p in (out / "figures").glob("*.png")}
    assert {"curves.png", "scores.png", "scores_final.png", "task_dots.png", "profiles.png", "os_r_corners.png",
            "findings_matrix.png", "sign_map.png", "curves_finding1.png",
            "sac_vs_published.png"} <= names
    assert "reproduced" in capsys.readouterr().out


def test_u2p_reversal_table_reads_both_roser_values():
    u = report.u2p_reversal_table()
    t = paper.synergy_analysis().set_index(["framework", "variant"])["iqm"]
    assert list(u.roser_full) == [t[("ROSER", "R★")], t[("ROSER", "ER(U2P)")]]
    assert (u.roser_er_p == t[("ROSER", "ER(P)")]).all()
    assert np.allclose(u.delta_in_sac, t[("Vanilla SAC", "ER(U2P)")] - t[("Vanilla SAC", "ER(P)")])
    assert np.allclose(u.interaction, u.delta_in_roser - u.delta_in_sac)
    assert list(u.u2p_helps_in_roser) == [False, True]  # 0.657 < 0.671 < 0.713
    assert u.delta_in_roser.iloc[1] == pytest.approx(paper.claim("u2p_delta_roser"))
    assert "does not help" in u.in_words.iloc[0] and "still helps" in u.in_words.iloc[1]
