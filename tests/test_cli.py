"""The command line, run as a user runs it (a subprocess), including its error messages."""
import json
import subprocess
import sys

import pandas as pd
import pytest

from roser_lib.trainer import LOG_COLUMNS


def cli(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "roser_lib", *args], capture_output=True, text=True, timeout=300)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
    return proc


def test_train_writes_log_config_and_manifest(tmp_path):
    out = tmp_path / "run"
    proc = cli("train", "--preset", "roser", "--env", "gym:Pendulum-v1", "--seed", "2", "--steps", "250",
               "--scale", "smoke", "--out", str(out), "--set", "rep.update_every=50", "--set", "eval_every=125")
    assert "replay.alpha_schedule" in proc.stdout  # the config is printed with every run
    log = pd.read_csv(out / "log.csv")
    assert list(log.columns) == LOG_COLUMNS and set(log.seed) == {2}
    assert log[log.metric == "eval_return"].agent_step.tolist() == [125, 250]
    config = json.loads((out / "config.json").read_text())
    assert config["rep"]["update_every"] == 50 and config["run"]["total_agent_steps"] == 250
    manifest = json.loads((out / "manifest.json").read_text())
    assert {"command", "git_commit", "versions", "hardware", "config_hash", "wall_time_s"} <= set(manifest)


@pytest.mark.parametrize("args, message", [
    (["train", "--preset", "rosr"], "invalid choice"),
    (["train", "--scale", "smoke", "--env", "dmc:cartpol-swingup", "--steps", "10"], "cartpole-swingup"),
    (["train", "--scale", "smoke", "--set", "batch_sise=3"], "unknown config field 'batch_sise'"),
    (["train", "--scale", "smoke", "--set", "replay.alpha_schedule=u2p"], "stores no priorities"),
    (["train", "--scale", "smoke", "--set", "novalue"], "key=value"),
])
def test_bad_input_gets_a_clear_error(args, message):
    proc = cli(*args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr


def test_presets_lists_every_variant_as_a_diff():
    out = cli("presets").stdout
    assert "sac  " in out and "(the baseline)" in out
    roser = next(line for line in out.splitlines() if line.startswith("roser "))
    assert "rep.bypass=True" in roser and "replay.alpha_schedule='u2p'" in roser
    assert "agent.batch_size" in cli("presets", "--fields").stdout


def test_envs_and_params_commands():
    envs = cli("envs").stdout
    assert "dmc:dog-run" in envs and "gym:HalfCheetah-v5" in envs
    params = cli("params", "--presets", "sac", "roser", "--env", "gym:Pendulum-v1").stdout
    assert "encoder" in params and "False" not in params.split("match", 1)[1]


def test_sweep_collects_a_long_format_study(tmp_path):
    cli("sweep", "--study", "tiny", "--presets", "sac", "sac+os", "--envs", "gym:Pendulum-v1", "--seeds", "0", "1",
        "--scale", "smoke", "--steps", "150", "--set", "warmup_steps=100", "--root", str(tmp_path))
    results = pd.read_csv(tmp_path / "tiny" / "results.csv")
    assert set(results.exp_name) == {"sac", "sac+os"} and set(results.seed) == {0, 1}
    manifest = json.loads((tmp_path / "tiny" / "manifest.json").read_text())
    assert len(manifest["runs"]) == 4 and len(manifest["cells"]) == 2 and "sweep" in manifest["command"]
    assert manifest["overrides"] == {"warmup_steps": "100", "run.total_agent_steps": 150}
    # the same study with a changed config must not silently keep the old cells
    proc = cli("sweep", "--study", "tiny", "--presets", "sac", "--envs", "gym:Pendulum-v1", "--seeds", "0",
               "--scale", "smoke", "--steps", "150", "--set", "agent.batch_size=8", "--root", str(tmp_path), check=False)
    assert proc.returncode != 0 and "another config" in proc.stderr and "seed0" in proc.stderr
