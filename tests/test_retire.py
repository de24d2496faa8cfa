"""A diverged seed of a K-seed run is retired; the other seeds train on exactly as if it had not
diverged (members share no state), finish with manifests, and the run says which seed failed."""
import json
import math

import numpy as np
import pandas as pd
import pytest
import torch

from roser_lib.agent import Agent
from roser_lib.backends import CellJob, run_cell
from roser_lib.config import preset
from roser_lib.evaluation import evaluate_members
from roser_lib.envs import make_env
from roser_lib.rundir import read_log
from roser_lib.safety import SeedsDiverged, nonfinite_members, nonfinite_rows
from roser_lib.study import Study, seed_state
from roser_lib.trainer import CHECKPOINT, train

SEEDS = [0, 1, 2]
TIMING = {"steps_per_second", "cpu_seconds"}


def _cfg(name="sac", **kw):
    base = dict(env="gym:Pendulum-v1", total_agent_steps=400, warmup_steps=100, log_every=50, eval_every=200,
                eval_episodes=1, checkpoint_every=100)
    return preset(name, "smoke", **{**base, **kw, "rep.update_every": 25, "rep.replay_ratio": 0.2})


def _poison(monkeypatch, at: int, member: int = 1):
    """After the update of agent step ``at``, every network, normaliser and target of ``member``
    becomes NaN: its next action is NaN, and so is everything it computes afterwards."""
    update = Agent.update

    def poisoned(self, buffer, t, total):
        metrics = update(self, buffer, t, total)
        if t == at:
            for module in self._modules().values():
                for v in module.state_dict().values():
                    rows = v.shape[0] // self.n_members
                    v[member * rows:(member + 1) * rows] = float("nan")
        return metrics

    monkeypatch.setattr(Agent, "update", poisoned)


def _deterministic(log: pd.DataFrame) -> pd.DataFrame:
    return log[~log.metric.isin(TIMING)].reset_index(drop=True)


@pytest.mark.parametrize("name", ["sac", "sac+er", "sac+r", "roser", "sac+os+rstar+laber", "ddpg+roser"])
def test_the_other_seeds_train_on_exactly_as_without_the_diverged_one(name, tmp_path, monkeypatch):
    cfg = _cfg(name)
    clean = train(cfg, out_dir=tmp_path / "clean", progress=False, seeds=SEEDS)
    _poison(monkeypatch, at=150)
    expected = r"seed 1: diverged at agent step 150: action=nan .*seeds \[0, 2\] finished"
    with pytest.raises(SeedsDiverged, match=expected) as err:
        train(cfg, out_dir=tmp_path / "poisoned", progress=False, seeds=SEEDS)
    assert err.value.finished == [0, 2] and [r.config.run.seed for r in err.value.runs] == [0, 2]
    assert err.value.exit_code == 3
    for run, seed in zip(err.value.runs, [0, 2]):  # bit-identical: no member reads another's state
        pd.testing.assert_frame_equal(_deterministic(run.log), _deterministic(clean[seed].log))
        folder = tmp_path / "poisoned" / f"seed{seed}"
        assert (folder / "manifest.json").exists() and (folder / "agent.pt").exists()
        assert json.loads((folder / "manifest.json").read_text())["vectorised_seeds"] == SEEDS
    failed_dir = tmp_path / "poisoned" / "seed1"
    failed = json.loads((failed_dir / "failed.json").read_text())
    assert (failed["seed"], failed["agent_step"], failed["metric"]) == (1, 150, "action")
    assert not (failed_dir / "manifest.json").exists() and not (failed_dir / "agent.pt").exists()
    log = read_log(failed_dir / "log.csv")  # its rows up to the divergence, nothing after
    assert log.agent_step.max() <= 150 and log.value.map(math.isfinite).all()
    assert not (tmp_path / "poisoned" / CHECKPOINT).exists()


@pytest.mark.parametrize("at", [150, 250])  # before the checkpoint of step 200 (it holds the NaNs), after it
def test_a_run_interrupted_after_a_retirement_resumes_with_the_seed_still_retired(at, tmp_path, monkeypatch):
    cfg = _cfg("sac+er")
    clean = train(cfg, out_dir=tmp_path / "clean", progress=False, seeds=SEEDS)
    _poison(monkeypatch, at=at)
    train(cfg, out_dir=tmp_path / "run", progress=False, seeds=SEEDS, _interrupt_at=300)  # a crash at 300
    seed1 = tmp_path / "run" / "seed1"
    assert (seed1 / "failed.json").exists() and (tmp_path / "run" / CHECKPOINT).exists()
    log_at_failure = (seed1 / "log.csv").read_text()
    monkeypatch.undo()  # the resumed segment restarts at step 200 without the poison: seed 1 stays retired
    with pytest.raises(SeedsDiverged, match=rf"seed 1: diverged at agent step {at}: action=nan") as err:
        train(cfg, out_dir=tmp_path / "run", progress=False, seeds=SEEDS)
    for run, seed in zip(err.value.runs, [0, 2]):
        pd.testing.assert_frame_equal(_deterministic(run.log), _deterministic(clean[seed].log))
        assert json.loads((tmp_path / "run" / f"seed{seed}" / "manifest.json").read_text())["segments"] == 2
    assert (seed1 / "log.csv").read_text() == log_at_failure and not (seed1 / "manifest.json").exists()


def test_a_single_seed_run_still_stops_at_its_divergence(tmp_path, monkeypatch):
    _poison(monkeypatch, at=150, member=0)
    with pytest.raises(Exception, match=r"^diverged at agent step 150: action=nan \(seed 0\)") as err:
        train(_cfg(), out_dir=tmp_path, progress=False)
    assert not isinstance(err.value, SeedsDiverged) and (tmp_path / "failed.json").exists()
    with pytest.raises(Exception, match=r"diverged at agent step 150: action=nan \(seed 4\)"):
        train(_cfg(seed=4), out_dir=tmp_path / "one", progress=False, seeds=[4])  # K = 1: nothing to go on with


def test_a_study_cell_keeps_its_finished_seeds_and_names_the_diverged_one(tmp_path, monkeypatch):
    study = Study("retire", "smoke", ("sac",), ("gym:Pendulum-v1",), (0, 1, 2), 300)
    (cell,) = study.cells()
    _poison(monkeypatch, at=cell.configs[0].agent.warmup_steps + 20)
    result = run_cell(CellJob(cell, str(tmp_path), "local"))
    assert result["status"] == "failed" and "seed 1: diverged" in result["message"]
    assert "seeds [0, 2] finished" in result["message"]
    states = {s: seed_state(cell.seed_dir(tmp_path, s), c) for s, c in zip(cell.seeds, cell.configs)}
    assert states == {0: "done", 1: "diverged", 2: "done"}
    logs = {s: (cell.seed_dir(tmp_path, s) / "log.csv").read_text() for s in cell.seeds}
    again = run_cell(CellJob(cell, str(tmp_path), "local"))  # nothing is retrained, the verdict stands
    assert again["status"] == "failed" and "seed 1 failed" in again["message"]
    assert logs == {s: (cell.seed_dir(tmp_path, s) / "log.csv").read_text() for s in cell.seeds}


def test_nonfinite_members_names_every_member_once_and_skips_the_retired():
    metrics = {"critic_loss": torch.tensor([0.1, float("nan"), 0.3]), "q_mean": np.array([np.inf, np.nan, 1.0])}
    errors = nonfinite_members(metrics, step=9, seeds=[5, 6, 7])
    assert [(e.details["member"], e.details["seed"]) for e in errors] == [(0, 5), (1, 6)]  # once each
    assert errors[0].details["metric"] == "q_mean" and errors[1].details["metric"] in metrics
    assert {e.details["member"] for e in errors} == {0, 1}
    assert [e.details["member"] for e in nonfinite_members(metrics, 9, [5, 6, 7], skip=[1])] == [0]
    assert nonfinite_members({"x": torch.ones(3)}, 9, [5, 6, 7]) == []
    actions = np.array([[0.0, 1.0], [np.nan, 0.0], [0.0, -np.inf]])
    assert [e.details["seed"] for e in nonfinite_rows("action", actions, 3, [5, 6, 7])] == [6, 7]
    assert [e.details["seed"] for e in nonfinite_rows("action", actions, 3, [5, 6, 7], skip=[2])] == [6]


def test_evaluation_leaves_out_a_retired_seed():
    cfg = _cfg()
    agent = Agent(cfg, 3, 1, 0.99, torch.device("cpu"), seeds=SEEDS)
    envs = [make_env("gym:Pendulum-v1", s) for s in SEEDS]
    full = evaluate_members(agent, envs, 1, [10, 11, 12])
    part = evaluate_members(agent, [envs[0], None, envs[2]], 1, [10, 11, 12])
    assert part[1] is None and part[0] == full[0] and part[2] == full[2]


def test_a_simulator_failure_retires_its_seed_and_a_retired_env_is_never_stepped():
    from roser_lib.run_seeds import SeedState, step_envs

    class PhysicsError(Exception):  # dm_control's, by name
        pass

    class Env:
        def __init__(self, fail=False):
            self.fail, self.calls = fail, 0

        def step(self, a):
            self.calls += 1
            if self.fail:
                raise PhysicsError("mjWARN_BADQACC")
            return np.ones(3), 1.0, False, False, {"env_steps": 2}

    members = [SeedState(_cfg(seed=s), None, Env(fail=(s == 1)), None, np.random.default_rng(s), None,
                         obs=np.full(3, float(s))) for s in SEEDS]
    steps, errors = step_envs(members, np.zeros((3, 1)), 7, SEEDS)
    assert [(e.details["member"], e.details["seed"], e.details["agent_step"]) for e in errors] == [(1, 1, 7)]
    assert "the simulator failed (PhysicsError: mjWARN_BADQACC)" in str(errors[0])
    assert steps[0][1] == steps[2][1] == 1.0
    idle_obs, reward, terminated, truncated, info = steps[1]  # same observation, nothing earned, ended
    assert np.array_equal(idle_obs, members[1].obs)
    assert (reward, terminated, truncated, info["env_steps"]) == (0.0, False, True, 0)
    members[1].retired = True
    step_envs(members, np.zeros((3, 1)), 8, SEEDS)
    assert [m.env.calls for m in members] == [2, 1, 2]  # the retired env was stepped once, when it failed


def test_an_exercise_keeps_the_seeds_that_finished_and_records_the_divergence(tmp_path, monkeypatch):
    from roser_lib.exercises._ablation import ArmsRun, Budget

    budget = Budget("smoke", 300, (0, 1, 2), 150)
    arms = ArmsRun({"a": "sac", "b": "sac+er"}, {"smoke": budget, "book": budget, "full": budget})
    _poison(monkeypatch, at=150)  # seed 1 of both arms
    out = arms("smoke", tmp_path)
    assert sorted(set(out["results"].seed)) == [0, 2]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["diverged"]) == {"a", "b"} and "(seed 1)" in summary["diverged"]["a"]["1"]


def test_a_policy_gone_nan_is_not_evaluated_in_the_simulator():
    agent = Agent(_cfg(), 3, 1, 0.99, torch.device("cpu"), seeds=SEEDS)
    envs = [make_env("gym:Pendulum-v1", s) for s in SEEDS]
    full = evaluate_members(agent, envs, 1, [10, 11, 12])
    for v in agent.actor.state_dict().values():
        v[1:2] = float("nan")
    stepped = []
    step = envs[1].step
    envs[1].step = lambda a: stepped.append(a) or step(a)
    out = evaluate_members(agent, envs, 1, [10, 11, 12])
    assert math.isnan(out[1]["eval_return"]) and not stepped
    assert out[0] == full[0] and out[2] == full[2]
