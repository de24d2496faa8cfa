"""Divergence checks, stop signals and the checkpoint clock (no training: each rule alone)."""
import os
import signal

import numpy as np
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


def test_a_second_sigint_stops_at_once():
    with StopSignals() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.signum == signal.SIGINT
        with pytest.raises(KeyboardInterrupt):  # Python runs the handler right after the kill call
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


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
