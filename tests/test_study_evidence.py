"""What a chapter shows of a study (roser_lib.study_evidence): a synthetic study folder in
tmp_path, empty, partial and complete, with the known effects of tests/test_findings.py."""
import json

import numpy as np
import pandas as pd
import pytest

from roser_lib import findings
from roser_lib import study_evidence as se
from roser_lib import study_overview as so
from test_findings import ENVS, PRESETS, SEEDS, synthetic

REPS = 200
NAME = "synthetic"


def make_study(root, results=None, manifest=None):
    """``root/studies/NAME.toml`` and, when given, ``root/data/runs/NAME/results.csv`` and
    ``manifest.json``: the layout of a project checkout."""
    (root / "studies").mkdir(parents=True, exist_ok=True)
    (root / "studies" / f"{NAME}.toml").write_text(
        f'name = "{NAME}"\npresets = {PRESETS}\nenvs = {ENVS}\nseeds = {SEEDS}\n'.replace("'", '"'))
    study_dir = root / "data" / "runs" / NAME
    study_dir.mkdir(parents=True, exist_ok=True)
    if results is not None:
        results.to_csv(study_dir / "results.csv", index=False)
    if manifest is not None:
        (study_dir / "manifest.json").write_text(json.dumps(manifest))
    return root


def panel_titles(fig):
    return [ax.get_title() for ax in fig.axes if ax.get_title()]


def test_empty_study_awaits_every_cell(tmp_path):
    root = make_study(tmp_path)
    status = se.study_status(NAME, root)
    assert status.shape == (len(PRESETS), len(ENVS))
    assert (status == f"0/{len(SEEDS)}").all().all()
    v = se.status_values(NAME, root)
    assert v["cells_done"] == 0 and v["cells_total"] == len(PRESETS) * len(ENVS)
    assert se.status_sentence(NAME, root).startswith(f"0 of {len(PRESETS) * len(ENVS)} cells finished")
    ev = se.finding_evidence(1, NAME, root, reps=REPS)
    assert list(ev.figures) == ["awaits"]
    assert "awaits 4 of its 4 cells" in ev.text and ev.values["verdict"] == "awaiting cells"
    assert ev.values["secondary"] == "" and "Secondary" not in ev.text
    assert ev.table.empty and "Task by task" not in ev.text
    assert ev.values["reading"] == "cannot say yet (cells missing)"
    for p in ("sac", "sac+os"):
        assert f"{p} on walker-walk, reacher-hard (0/{len(SEEDS)} seeds)" in ev.text
    assert "sac+r on" not in ev.text  # only the finding's own cells
    assert "The paper's number for the same contrast: +" in ev.text  # OS helps in the paper
    f2 = se.finding_evidence(2, NAME, root, reps=REPS)  # primary scope locomotion: 2 cells
    assert "awaits 2 of its 2 cells" in f2.text and "reacher-hard" not in f2.text
    for shown, key in ((so.performance_profiles(NAME, root, REPS), "awaits"),
                       (so.sign_map(NAME, root, REPS), "awaits"),
                       (so.interaction_matrix(NAME, root, REPS), "os_r_awaits")):
        assert list(shown.figures) == [key] and "await" in shown.text
    assert set(so.agreement_table(NAME, root, REPS)["our runs"]) == {"awaits cells"}


def test_partial_study_plots_only_finished_cells(tmp_path):
    res = synthetic({"sac+os": 300})
    # sac+os on reacher-hard not started; sac on reacher-hard lacks a seed (never collected so
    # by the sweep, but a hand-made results.csv might: it must not count as finished)
    res = res[~((res.exp_name == "sac+os") & (res.env_name == "dmc:reacher-hard"))]
    res = res[~((res.exp_name == "sac") & (res.env_name == "dmc:reacher-hard") & (res.seed == 3))]
    # and sac+os+r on reacher-hard lacks a seed beside a finished sac+os+rstar (finding 4)
    res = res[~((res.exp_name == "sac+os+r") & (res.env_name == "dmc:reacher-hard") & (res.seed == 0))]
    cells = [dict(preset=p, env=e, status="done") for p in PRESETS for e in ENVS]
    cells[-1]["status"] = "failed"
    root = make_study(tmp_path, res, dict(cells=cells))
    status = se.study_status(NAME, root)
    assert status.loc["sac+os", "reacher-hard"] == f"0/{len(SEEDS)}"
    assert status.loc["sac", "reacher-hard"] == f"{len(SEEDS) - 1}/{len(SEEDS)}"
    assert status.loc["sac", "walker-walk"] == f"{len(SEEDS)}/{len(SEEDS)}"
    assert "1 failed" in se.status_sentence(NAME, root)
    ev = se.finding_evidence(1, NAME, root, reps=REPS)
    assert set(ev.figures) == {"curves", "scores", "awaits"}
    assert panel_titles(ev.figures["curves"]) == ["dmc:walker-walk"]
    assert panel_titles(ev.figures["scores"]) == ["walker-walk"]  # no all-tasks panel yet
    primary_text = ev.text.split("Secondary")[0]
    assert "awaits 2 of its 4 cells" in primary_text and "reproduced" not in primary_text
    assert f"sac on reacher-hard ({len(SEEDS) - 1}/{len(SEEDS)} seeds)" in ev.text
    assert f"sac+os on reacher-hard (0/{len(SEEDS)} seeds)" in ev.text and "walker-walk (" not in ev.text
    assert ev.values["cells_in"] == 2 and np.isnan(ev.values["estimate"])
    # its locomotion row (walker-walk alone here) is complete: named as secondary, with its verdict
    assert ev.values["secondary"].startswith("Secondary row of finding 1 with every cell in")
    assert "locomotion tasks +0.2" in ev.values["secondary"] and "reproduced" in ev.values["secondary"]
    loco = se.finding_tables(se.load(NAME, root, REPS))[0].query("finding == 1 and scope == 'locomotion'")
    assert f"against the paper's {float(loco['paper'].iloc[0]):+.3f}, reproduced" in ev.values["secondary"]
    assert ev.values["secondary"] in ev.text and "manipulation tasks" not in ev.text
    # task by task: walker-walk only (reacher-hard's sac lacks a seed), described, not judged
    assert list(ev.table["task"]) == ["walker-walk"] and ev.table["ci_low"].iloc[0] > 0
    assert f"walker-walk {ev.table['estimate'].iloc[0]:+.3f} [" in ev.text.split("Task by task")[1]
    assert (ev.values["tasks_above"], ev.values["tasks_below"], ev.values["tasks_unclear"],
            ev.values["n_tasks_in"]) == ("walker-walk", "none", "none", 1)
    f4 = se.finding_evidence(4, NAME, root, reps=REPS)  # a half-collected cell is not plotted
    assert panel_titles(f4.figures["curves"]) == ["dmc:walker-walk", "dmc:reacher-hard"]
    reacher = [c for c in f4.figures["curves"].axes[1].get_lines()]
    assert [line.get_label() for line in reacher] == ["SAC+OS+R★ (95% bootstrap CI over 4 seeds)"]
    scores = f4.figures["scores"].axes[1]
    assert [c.get_gid() for c in scores.collections if c.get_gid()] == ["dots:reacher-hard:sac+os+rstar"]
    # the sign map describes every task whose cells are in, the others stay blank
    signs = so.sign_map(NAME, root, REPS)
    texts = {t.get_gid(): t.get_text() for t in signs.figures["sign_map"].axes[0].texts}
    f1_label = next(f.label for f in findings.FINDINGS if f.id == 1)
    assert texts[f"sign:dmc:walker-walk:{f1_label}"].startswith("+")
    assert texts[f"awaits:dmc:reacher-hard:{f1_label}"] == "awaits"
    assert "a blank square awaits" in signs.text and signs.values["n_pairs"] < len(findings.FINDINGS) * len(ENVS)
    # finding 2 (locomotion) has all its cells: its verdict is computed on the partial study
    f2 = se.finding_evidence(2, NAME, root, reps=REPS)
    assert "awaits" not in f2.text and f2.values["verdict"] in ("inconclusive", "reproduced", "refuted")


def test_complete_study_states_the_verdict_with_the_estimate(tmp_path):
    root = make_study(tmp_path, synthetic({"sac+os": 300, "sac+os+r": 600}))
    ev = se.finding_evidence(1, NAME, root, reps=REPS)
    assert set(ev.figures) == {"curves", "scores"}
    assert panel_titles(ev.figures["scores"])[-1].startswith("all tasks")
    assert ev.values["verdict"] == "reproduced" and ev.values["reading"] == "agree with the paper's sign"
    assert ev.values["estimate"] == pytest.approx(0.3, abs=0.03)
    assert f"= {ev.values['estimate']:+.3f}, 95% CI [" in ev.text and "**reproduced**" in ev.text
    assert "The paper's number for the same contrast" in ev.text and "awaits" not in ev.text
    table = se.findings_table(NAME, root, REPS)
    final = table[(table.finding == 1) & (table.scope == "all")].iloc[0]
    assert final.final_estimate == pytest.approx(0.3, abs=0.03)  # no collapse: last = best
    assert f"instead of the best: {final.final_estimate:+.3f}" in ev.text
    f4 = se.finding_evidence(4, NAME, root, reps=REPS)  # sac+os+rstar (0) far below sac+os+r
    assert f4.values["verdict"] == "refuted" and "**refuted**" in f4.text
    assert f4.values["reading"].startswith("disagree with the paper")
    f6 = se.finding_evidence(6, NAME, root, reps=REPS)  # no effect
    assert f6.values["verdict"] == "inconclusive" and "includes 0" in f6.text
    assert f6.values["reading"].startswith("cannot tell the sign")
    assert list(so.performance_profiles(NAME, root, REPS).figures) == ["profiles"]
    assert list(so.sign_map(NAME, root, REPS).figures) == ["sign_map"]
    assert set(so.interaction_matrix(NAME, root, REPS).figures) == {"os_r_corners", "findings_matrix"}
    agree = so.agreement_table(NAME, root, REPS).set_index("finding")["our runs"]
    assert agree[1] == "agrees" and agree[4] == "disagrees" and agree[6] == "cannot tell"


def test_unknown_finding_is_named():
    with pytest.raises(ValueError, match=r"finding 9 unknown; valid: \[1, 2, 3, 4, 5, 6, 7\]"):
        se.finding_evidence(9)


def test_horizon_note_reads_both_lengths(tmp_path):
    """The paper's column comes from its own tasks at its own length: the note says both lengths,
    from the paper's environment table and the study file, and follows a change of either."""
    from roser_lib import findings, paper
    root = make_study(tmp_path)
    h = findings.paper_horizon()
    assert h["env_steps"] == int(paper.environments()["total_env_steps"].max())
    assert h["n_tasks"] == paper.main_results()["task"].nunique()
    note = se.horizon_note(NAME, root)
    assert "this study runs its scale's default length:" in note and f"{h['env_steps']:,} env steps" in note
    assert "shares none" in note  # the synthetic study runs DMC tasks the paper does not
    toml = root / "studies" / f"{NAME}.toml"
    toml.write_text(toml.read_text() + 'steps = 25000\n[overrides]\n"run.action_repeat" = 4\n')
    assert findings.study_design(toml)["env_steps"] == {e: 100_000 for e in ENVS}
    note = se.horizon_note(NAME, root)
    assert f"{h['env_steps'] / 100_000:.3g} times longer than this study's 100,000:" in note
    toml.write_text(toml.read_text().replace("steps = 25000", "steps = 2500000"))
    assert f"{10_000_000 / h['env_steps']:.3g} times shorter" in se.horizon_note(NAME, root)
    toml.write_text(toml.read_text().replace("steps = 2500000", "steps = 25000"))
    assert note in se.status_note(NAME, root)
    v = se.horizon_values(NAME, root)
    assert v["ratio"] == h["env_steps"] / 100_000 and v["shared_tasks"] == 0


def test_pair_contrast_describes_each_finished_task_without_a_verdict(tmp_path):
    """sac+er 100 below sac and collapsing after mid-training (its peak is 75% of its level, 200,
    and it ends 250 below its level): both scores' differences are right task by task; a task
    with a missing seed is left out and named."""
    res = synthetic({"sac+er": -100}, collapse=("sac+er",), noise=5.0)
    res = res[~((res.exp_name == "sac+er") & (res.env_name == "dmc:reacher-hard") & (res.seed == 2))]
    root = make_study(tmp_path, res)
    shown = so.pair_contrast("sac+er", "sac", NAME, root, REPS)
    assert list(shown.table["task"]) == ["walker-walk"]  # reacher-hard lacks a seed
    row = shown.table.iloc[0]
    assert row.best == pytest.approx((0.75 * 200 - 300) / 1000, abs=0.01) and row.best_ci_high < 0
    assert row.final == pytest.approx((200 - 250 - 300) / 1000, abs=0.01) and row.final_ci_high < 0
    assert shown.values == dict(n_tasks=1, n_best_below=1, n_best_above=0, n_final_below=1, n_final_above=0)
    assert set(shown.figures) == {"curves", "scores", "difference", "awaits"}
    diff = {c.lines[0].get_gid(): c.lines[0] for c in shown.figures["difference"].axes[0].containers}
    assert diff["diff:best"].get_xdata()[0] == pytest.approx(row.best)
    assert diff["diff:final"].get_xdata()[0] == pytest.approx(row.final)
    assert panel_titles(shown.figures["scores"]) == ["walker-walk"]
    assert "no verdict" in shown.text and "reproduced" not in shown.text
    assert f"sac+er on reacher-hard ({len(SEEDS) - 1}/{len(SEEDS)} seeds)" in shown.text
    assert f"walker-walk: {row.best:+.3f} [" in shown.text and "(CI below 0)" in shown.text
    whole = so.pair_contrast("sac+er", "sac", NAME, make_study(tmp_path / "b", synthetic()), REPS)
    assert "awaits" not in whole.figures and len(whole.table) == len(ENVS)
    assert whole.values["n_best_below"] == whole.values["n_best_above"] == 0  # no effect: CIs cover 0
    with pytest.raises(ValueError, match=r"preset 'sac\+x' is not in study 'synthetic'; valid: \['sac'"):
        so.pair_contrast("sac+x", "sac", NAME, root, REPS)


def test_task_split_sorts_tasks_by_where_their_interval_lies():
    tasks = pd.DataFrame(dict(task=["a", "b", "c", "d"], ci_low=[0.1, -0.3, -0.1, 0.0],
                              ci_high=[0.4, -0.05, 0.2, 0.3]))
    split = se.task_split(tasks)
    assert split == dict(tasks_above="a", tasks_below="b", tasks_unclear="c, d", n_tasks_in=4)
    assert se.task_split(tasks.iloc[:0]) == dict(tasks_above="none", tasks_below="none",
                                                  tasks_unclear="none", n_tasks_in=0)


def test_interaction_ceiling_bounds_i_os_r_by_the_corners_and_says_where_it_forces_the_sign(tmp_path):
    # walker-walk: OS alone 0.9, R alone 0.8, so the pair can add at most 1 - 0.9 - 0.8 + 0.3 =
    # -0.4; reacher-hard: 0.6 and 0.6 leave room up to +0.1, yet the pair reaches only 0.65
    effects = {"sac+os": {"locomotion": 600, "manipulation": 300},
               "sac+r": {"locomotion": 500, "manipulation": 300},
               "sac+os+r": {"locomotion": 650, "manipulation": 350}}
    root = make_study(tmp_path, synthetic(effects, noise=1.0))
    table = so.interaction_ceiling(NAME, root, REPS).set_index("task")
    assert list(table.index) == ["walker-walk", "reacher-hard"]
    assert table["bound"].to_dict() == pytest.approx({"walker-walk": -0.4, "reacher-hard": 0.1}, abs=0.005)
    assert table["interaction"].to_dict() == pytest.approx(
        {"walker-walk": -0.45, "reacher-hard": -0.25}, abs=0.005)
    assert table["forced"].to_dict() == {"walker-walk": True, "reacher-hard": False}
    assert table["below"].all()
    partial = synthetic(effects, noise=1.0, drop=[("sac+os+r", "dmc:reacher-hard", 0)])
    root = make_study(tmp_path / "partial", partial)
    assert list(so.interaction_ceiling(NAME, root, REPS)["task"]) == ["walker-walk"]
    assert so.interaction_ceiling(NAME, make_study(tmp_path / "empty"), REPS).empty
