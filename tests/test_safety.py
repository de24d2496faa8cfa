"""Divergence checks, stop signals and the checkpoint clock (no training: each rule alone)."""
import os
import signal

import numpy as np
import pandas as pd
import pytest
import torch

from roser_lib.safety import (CheckpointClock, DivergedError, Interrupted, StopSignals, check_finite,
                              check_finite_array, hint)


def test_finite_metrics_pass_and_the_first_non_finite_one_is_named_with_its_seed():
    k3 = {"critic_loss": torch.tensor([0.5, 0.4, 0.3]), "q_mean": torch.tensor([1.0, 2.0, 3.0]),
          "alpha": torch.tensor(0.01), "steps_per_second": 123.0}
    check_finite(k3, step=100, seeds=[0, 1, 2])
    k3["critic_loss"] = torch.tensor([0.5, float("nan"), 0.3])
    with pytest.raises(DivergedError) as err:
        check_finite(k3, step=200, seeds=[4, 5, 6])
    assert str(err.value) == "diverged at agent step 200: critic_loss=nan (seed 5) (try a lower agent.critic_lr)"
    assert err.value.details == {"agent_step": 200, "metric": "critic_loss", "value": err.value.details["value"],
                                 "member": 1, "seed": 5}
    assert np.isnan(err.value.details["value"]) and err.value.exit_code == 3


def test_single_runs_numpy_values_and_infinities():
    with pytest.raises(DivergedError, match=r"^diverged at agent step 7: actor_loss=-inf \(try a lower agent.actor_lr\)$"):
        check_finite({"actor_loss": np.float32(-np.inf)}, step=7)
    with pytest.raises(DivergedError, match="eval_return=nan"):
        check_finite({"train_return": 3.0, "eval_return": float("nan")}, step=9)
    check_finite({}, step=1)


@pytest.mark.parametrize("metric, field", [
    ("critic_loss", "agent.critic_lr"), ("q_mean", "agent.critic_lr"), ("actor_loss", "agent.actor_lr"),
    ("alpha", "agent.temperature_lr"), ("encoder_loss", "rep.lr"), ("dynamics_loss", "rep.lr"),
    ("eval_return", "agent.critic_lr"), ("action", "agent.actor_lr"),
])
def test_the_hint_names_the_learning_rate_of_the_part_that_diverged(metric, field):
    assert hint(metric) == field


def test_actions_are_checked_before_they_reach_the_simulator():
    check_finite_array("action", np.zeros((3, 2)), step=5)
    actions = np.zeros((3, 2))
    actions[2, 1] = np.nan
    with pytest.raises(DivergedError, match=r"diverged at agent step 5: action=nan \(seed 12\)"):
        check_finite_array("action", actions, step=5, seeds=[10, 11, 12])


def test_a_signal_sets_the_flag_and_the_handlers_come_back(capsys):
    before = signal.getsignal(signal.SIGTERM)
    with StopSignals() as stop:
        assert not stop.requested
        os.kill(os.getpid(), signal.SIGTERM)  # what Slurm sends before preemption
        assert stop.signum == signal.SIGTERM  # the process is still alive: the trainer decides when to stop
    assert signal.getsignal(signal.SIGTERM) is before
    assert "SIGTERM received: writing a checkpoint" in capsys.readouterr().out


@pytest.fixture
def python_sigint():
    """SIGINT as an interactive Python has it, whatever the test process inherited (a background
    ``nohup`` job starts with SIGINT ignored); restored afterwards."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_a_second_sigint_stops_at_once(python_sigint):
    with StopSignals() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.signum == signal.SIGINT
        with pytest.raises(KeyboardInterrupt):  # Python runs the handler right after the kill call
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_signal_ignored_on_entry_stays_ignored():
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with StopSignals() as stop:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            assert not stop.requested
            assert signal.getsignal(signal.SIGTERM) == stop._handle  # the other one is still caught
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


def test_interrupted_exit_codes_follow_the_shell_convention(tmp_path):
    assert Interrupted(signal.SIGINT, 10).exit_code == 130
    err = Interrupted(signal.SIGTERM, 500, tmp_path)
    assert err.exit_code == 143 and str(err) == f"stopped by SIGTERM at agent step 500; the checkpoint in {tmp_path} resumes it"


def test_the_checkpoint_clock_is_due_by_steps_or_by_wall_time():
    now = [0.0]
    clock = CheckpointClock(every_steps=1000, minutes=2, clock=lambda: now[0])
    assert not clock.due(999) and clock.due(1000)
    now[0] = 119.0
    assert not clock.due(10)
    now[0] = 120.0
    assert clock.due(10)  # two minutes passed: a checkpoint at the next episode end
    clock.mark(10)
    assert not clock.due(500) and clock.due(1010)
    off = CheckpointClock(every_steps=1000, minutes=0, clock=lambda: now[0])
    now[0] = 1e9
    assert not off.due(999)


def test_an_uncaught_interruption_exits_with_the_signal_code():
    with pytest.raises(SystemExit) as err:
        raise Interrupted(signal.SIGTERM, 3)
    assert err.value.code == 143


def test_a_simulator_failure_is_reported_as_divergence():
    err = DivergedError(40, "physics", float("nan"), member=0, seed=2, reason="the simulator failed (PhysicsError)")
    assert str(err) == "diverged at agent step 40: the simulator failed (PhysicsError) (seed 2) (try a lower agent.critic_lr)"


# ------------------------------------------------------------------ wired into train() (tiny runs)
import json  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from roser_lib.config import preset, with_overrides  # noqa: E402
from roser_lib.locks import LockedError  # noqa: E402
from roser_lib.rundir import RunFolderError, read_log  # noqa: E402
from roser_lib.trainer import train  # noqa: E402

TINY = dict(total_agent_steps=60, warmup_steps=20, log_every=10, eval_every=60, eval_episodes=1)


def _tiny(**kw):
    return preset("sac", "smoke", env="gym:Pendulum-v1", seed=1, **{**TINY, **kw})


def test_train_skips_the_same_config_refuses_another_and_force_overwrites(tmp_path, capsys):
    cfg = _tiny(tensorboard=True)
    run = train(cfg, out_dir=tmp_path, progress=False)
    assert {p.name for p in tmp_path.iterdir()} >= {"config.json", "log.csv", "manifest.json", "agent.pt", "tensorboard"}
    again = train(_tiny(), out_dir=tmp_path, progress=False)  # tensorboard is not part of the run's identity
    assert again.extra["skipped"] and "already there; skipped" in capsys.readouterr().out
    pd.testing.assert_frame_equal(again.log, run.log, rtol=1e-12)  # read back from log.csv
    assert again.agent is not None
    other = with_overrides(_tiny(), {"agent.tau": 0.01})
    with pytest.raises(RunFolderError, match=r"finished run of another config \(agent.tau: 0.005 there, 0.01 now\)"):
        train(other, out_dir=tmp_path, progress=False)
    train(other, out_dir=tmp_path, progress=False, force=True)
    assert json.loads((tmp_path / "config.json").read_text())["agent"]["tau"] == 0.01
    assert json.loads((tmp_path / "manifest.json").read_text())["config_hash"] == other.hash()
    assert not (tmp_path / "tensorboard").exists()  # force removed the old run's files, this run logs none


def test_tensorboard_gets_the_same_metrics_as_log_csv(tmp_path):
    pytest.importorskip("tensorboard", reason="tensorboard is not installed (extra 'tensorboard')")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = train(_tiny(tensorboard=True), out_dir=tmp_path, progress=False)
    events = EventAccumulator(str(tmp_path / "tensorboard"))
    events.Reload()
    log = read_log(tmp_path / "log.csv")
    assert set(events.Tags()["scalars"]) == set(log.metric)
    critic = log[log.metric == "critic_loss"]
    got = events.Scalars("critic_loss")
    assert [e.step for e in got] == critic.env_step.tolist()
    assert [e.value for e in got] == pytest.approx(critic.value.tolist(), rel=1e-6)
    assert len(run.log) == len(log)


def test_a_diverged_run_writes_failed_json_and_no_manifest(tmp_path, monkeypatch):
    from roser_lib.agent import Agent

    update = Agent.update

    def poisoned(self, buffer, t, total):  # a critic that blows up at agent step 30
        metrics = update(self, buffer, t, total)
        if t >= 30:
            metrics["critic_loss"] = metrics["critic_loss"] * float("nan")
        return metrics

    monkeypatch.setattr(Agent, "update", poisoned)
    with pytest.raises(DivergedError, match=r"^diverged at agent step 30: critic_loss=nan \(seed 1\) "
                                            r"\(try a lower agent.critic_lr\)$"):
        train(_tiny(), out_dir=tmp_path, progress=False)
    failed = json.loads((tmp_path / "failed.json").read_text())
    assert failed["agent_step"] == 30 and failed["metric"] == "critic_loss" and failed["seed"] == 1
    assert not (tmp_path / "manifest.json").exists() and not (tmp_path / "agent.pt").exists()
    log = read_log(tmp_path / "log.csv")  # the rows up to the divergence, the NaN included, were appended
    assert log.agent_step.max() == 30 and np.isnan(log[log.metric == "critic_loss"].value.iloc[-1])
    with pytest.raises(RunFolderError, match="failed .*diverged at agent step 30"):
        train(_tiny(), out_dir=tmp_path, progress=False)  # the same config would fail the same way


def test_log_csv_grows_every_log_every_and_time_checkpoints_are_written(tmp_path):
    cfg = preset("sac", "smoke", env="gym:InvertedPendulum-v5", seed=0, **{**TINY, "total_agent_steps": 400},
                 checkpoint_every=10_000, checkpoint_minutes=1e-9)  # episodes end often: many safe points
    train(cfg, out_dir=tmp_path, progress=False, _interrupt_at=40)  # a crash at step 40: no final writes
    log = read_log(tmp_path / "log.csv")
    assert sorted(set(log[log.metric == "critic_loss"].agent_step)) == [20, 30, 40]
    assert (tmp_path / "checkpoint.pt").exists()  # by the clock: checkpoint_every is far away
    assert not (tmp_path / "manifest.json").exists()


def test_a_locked_run_folder_stops_a_second_writer(tmp_path):
    holder = {"pid": 1, "host": socket.gethostname(), "started": "2026-01-01T00:00:00"}  # pid 1 is alive
    (tmp_path / ".lock").write_text(json.dumps(holder))
    with pytest.raises(LockedError, match="locked by process 1"):
        train(_tiny(), out_dir=tmp_path, progress=False)
    assert not (tmp_path / "config.json").exists()


@pytest.mark.slow
def test_sigterm_checkpoints_at_the_next_safe_point_and_exits_143(tmp_path):
    out = tmp_path / "run"
    args = ["train", "--scale", "smoke", "--env", "gym:InvertedPendulum-v5", "--steps", "20000", "--out", str(out),
            "--set", "log_every=10", "--set", "warmup_steps=20", "--set", "checkpoint_every=100000"]
    proc = subprocess.Popen([sys.executable, "-m", "roser_lib", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 240
        while not (out / "log.csv").exists() or len(read_log(out / "log.csv")) < 3:  # the log grows while it runs
            assert proc.poll() is None and time.time() < deadline, proc.communicate()
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        proc.kill()
    assert proc.returncode == 143, stderr
    assert "stopped by SIGTERM at agent step" in stderr
    assert f"resume with: python -m roser_lib {' '.join(args)}" in stderr
    assert (out / "checkpoint.pt").exists() and not (out / "manifest.json").exists()
