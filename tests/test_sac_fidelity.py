"""The SAC fidelity rule (roser_lib.fidelity, applied by bench/sac_fidelity.py and chapter 1)."""
import pytest

from roser_lib.fidelity import compare, study_sac_check, verdicts
from roser_lib.reference import published_range

LOCO = ["dmc:walker-walk", "dmc:cheetah-run"]


def row(cand, env, seeds, mean, lo=100.0, hi=900.0):
    where = "below" if mean < lo else "above" if mean > hi else "inside"
    return dict(candidate=cand, env=env, seeds=seeds, mean=mean, published_min=lo, published_max=hi,
                inside=where == "inside", where=where)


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


@pytest.mark.parametrize("offset, where", [(-1.0, "below"), (None, "inside"), (+1.0, "above")])
def test_compare_places_the_seed_mean_against_the_published_range(offset, where):
    ref = published_range("walker-walk", 100_000)
    mean = ref["mean"] if offset is None else ref["min"] + offset if offset < 0 else ref["max"] + offset
    got = compare("dmc:walker-walk", [mean - 50, mean + 50], 100_000)
    assert got["where"] == where and got["inside"] == (where == "inside")
    assert got["seeds"] == 2 and got["mean"] == pytest.approx(mean)
    assert (got["published_min"], got["published_max"]) == (ref["min"], ref["max"])


def test_compare_without_runs_says_so():
    assert compare("dmc:walker-walk", [])["where"] == "no runs"
    with pytest.raises(ValueError, match="no published SAC curve"):
        compare("dmc:no-such-task", [1.0])


def test_study_check_shows_finished_sac_cells_only(tmp_path):
    from test_study_evidence import NAME, make_study
    from test_findings import SEEDS, synthetic

    assert study_sac_check(NAME, make_study(tmp_path / "empty"), reps=50).figures == {}
    res = synthetic()  # every run ramps to about 300: below walker-walk's published range
    res = res[~((res.exp_name == "sac") & (res.env_name == "dmc:reacher-hard") & (res.seed == 1))]
    shown = study_sac_check(NAME, make_study(tmp_path / "partial", res), reps=50)
    fig = shown.figures["sac_vs_published"]
    assert [ax.get_title() for ax in fig.axes if ax.get_title()] == ["walker-walk"]
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert any(lab.startswith("our SAC") for lab in labels)
    assert {"simba", "tdmpc2", "pytorch_sac"} <= {lab.split(": ")[1].split(" ")[0] for lab in labels
                                                  if lab.startswith("published: ")}
    assert shown.values["walker_walk_where"] == "below" and shown.values["verdict"] == "fails"
    assert shown.awaiting == ["sac on reacher-hard"] and "awaiting sac on reacher-hard" in shown.text
    good = study_sac_check(NAME, make_study(tmp_path / "good", synthetic({"sac": 400})), reps=50)
    assert good.values["walker_walk_where"] == "inside" and good.values["verdict"] == "passes"
    assert f"our {len(SEEDS)}-seed mean" in good.text and good.awaiting == []
