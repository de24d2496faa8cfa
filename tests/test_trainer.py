"""Training: every preset runs on DMC and Gym; seeded runs repeat; a resumed run equals an uninterrupted one."""
import json
import math
import time

import pandas as pd
import pytest
import torch

from roser_lib.config import PRESETS, preset
from roser_lib.trainer import LOG_COLUMNS, finished_run, load_run, train

TIMING = {"steps_per_second", "cpu_seconds"}


def _deterministic(log: pd.DataFrame) -> pd.DataFrame:
    return log[~log.metric.isin(TIMING)].reset_index(drop=True)


@pytest.mark.parametrize("env", ["gym:Pendulum-v1", "dmc:cartpole-balance"])
@pytest.mark.parametrize("name", list(PRESETS))
def test_every_preset_trains_at_smoke_scale_without_nans(name, env):
    cfg = preset(name, "smoke", env=env, total_agent_steps=200, warmup_steps=100, eval_every=1000,
                 **{"rep.update_every": 50})
    run = train(cfg, progress=False)
    log = run.log
    assert list(log.columns) == LOG_COLUMNS
    assert log.value.map(math.isfinite).all(), log[~log.value.map(math.isfinite)]
    assert {"eval_return", "critic_loss", "actor_loss"} <= set(log.metric)
    if cfg.rep.kind == "mrq":
        assert "encoder_loss" in set(log.metric)
    final = log[log.metric == "eval_return"].iloc[-1]
    assert final.agent_step == 200
    assert final.env_step == 200 * (2 if env.startswith("dmc") else 1)  # both step units logged


def test_seeded_cpu_run_is_deterministic_and_seeds_matter():
    cfg = preset("roser", "smoke", env="gym:Pendulum-v1", seed=3)
    a, b = train(cfg, progress=False).log, train(cfg, progress=False).log
    pd.testing.assert_frame_equal(_deterministic(a), _deterministic(b))
    other = train(preset("roser", "smoke", env="gym:Pendulum-v1", seed=4), progress=False).log
    assert not _deterministic(other).value.equals(_deterministic(a).value)


@pytest.mark.parametrize("name", ["sac+os", "roser"])
def test_killed_and_resumed_run_gives_the_uninterrupted_log(tmp_path, name):
    cfg = preset(name, "smoke", env="gym:Pendulum-v1", seed=1, total_agent_steps=500, checkpoint_every=100)
    full = train(cfg, out_dir=tmp_path / "full", progress=False).log
    crashed = train(cfg, out_dir=tmp_path / "resumed", progress=False, _interrupt_at=330)
    assert crashed.extra.get("interrupted") and (tmp_path / "resumed" / "checkpoint.pt").exists()
    ckpt = torch.load(tmp_path / "resumed" / "checkpoint.pt", map_location="cpu", weights_only=True)  # plain data
    start = time.perf_counter()
    resumed = train(cfg, out_dir=tmp_path / "resumed", progress=False).log
    second_segment = time.perf_counter() - start
    pd.testing.assert_frame_equal(_deterministic(full), _deterministic(resumed))
    cfg_back, log_back = load_run(tmp_path / "resumed")
    assert cfg_back == cfg and len(log_back) == len(resumed)
    man = json.loads((tmp_path / "resumed" / "manifest.json").read_text())
    assert man["segments"] == 2  # time of the first segment is carried over, not lost
    assert 0 < man["wall_time_s"] - ckpt["elapsed_wall_s"] <= second_segment
    assert man["cpu_time_s"] > ckpt["elapsed_cpu_s"] > 0


def test_resume_refuses_a_checkpoint_from_another_config(tmp_path):
    cfg = preset("sac", "smoke", env="gym:Pendulum-v1", total_agent_steps=400, checkpoint_every=100)
    train(cfg, out_dir=tmp_path, progress=False, _interrupt_at=300)
    with pytest.raises(ValueError, match=r"another config \(run.seed: 0 there, 9 now\)"):
        train(preset("sac", "smoke", env="gym:Pendulum-v1", seed=9, total_agent_steps=400, checkpoint_every=100),
              out_dir=tmp_path, progress=False)


def test_load_run_rejects_a_foreign_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a roser_lib run folder"):
        load_run(tmp_path)
    (tmp_path / "config.json").write_text("{}")
    (tmp_path / "log.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="missing columns"):
        load_run(tmp_path)


def test_corrupt_checkpoint_gets_a_clear_error(tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable roser_lib checkpoint"):
        train(preset("sac", "smoke", env="gym:Pendulum-v1"), out_dir=tmp_path, progress=False)


def test_finished_run_reuses_only_the_same_config(tmp_path):
    cfg = preset("sac", "smoke", env="gym:Pendulum-v1", total_agent_steps=150)
    assert not finished_run(tmp_path / "run", cfg)  # nothing there yet
    train(cfg, out_dir=tmp_path / "run", progress=False)
    assert finished_run(tmp_path / "run", cfg)
    with pytest.raises(ValueError, match="finished run of another config"):
        finished_run(tmp_path / "run", preset("sac", "smoke", env="gym:Pendulum-v1", total_agent_steps=160))
