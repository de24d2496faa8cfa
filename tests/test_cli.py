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
    assert (out / "agent.pt").exists() and not (out / "checkpoint.pt").exists()
    # the same command again: skipped (exit 0, said so); another config into the same folder: refused
    same = ["train", "--preset", "roser", "--env", "gym:Pendulum-v1", "--seed", "2", "--steps", "250", "--scale",
            "smoke", "--out", str(out), "--set", "rep.update_every=50", "--set", "eval_every=125"]
    before = (out / "log.csv").read_bytes()
    assert "already there; skipped" in cli(*same).stdout
    assert (out / "log.csv").read_bytes() == before  # untouched
    proc = cli(*same, "--set", "agent.tau=0.01", check=False)
    assert proc.returncode == 2 and "another config (agent.tau: 0.005 there, 0.01 now)" in proc.stderr
    assert "--force" in proc.stderr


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
    assert "sac+os+rstar+uniform" in out and "= sac+os+rstar (another name for the same config)" in out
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


# ------------------------------------------------------------------ config from the command line
def _dry(*args):
    return cli("train", "--scale", "smoke", *args, "--dry-run")


def _field(stdout, key):
    return next(line.split(None, 1)[1] for line in stdout.splitlines() if line.split()[:1] == [key])


def test_set_seed_and_env_work_and_flags_win_over_set_in_any_order():
    out = _dry("--set", "seed=7", "--set", "env=gym:Pendulum-v1").stdout
    assert _field(out, "run.seed") == "7" and _field(out, "run.env") == "'gym:Pendulum-v1'"
    for args in (["--steps", "100", "--set", "total_agent_steps=200"], ["--set", "total_agent_steps=200", "--steps", "100"]):
        proc = _dry(*args)
        assert _field(proc.stdout, "run.total_agent_steps") == "100"
        assert "--steps 100 overrides --set run.total_agent_steps=200" in proc.stderr
    proc = _dry("--seed", "3", "--set", "run.seed=7")
    assert _field(proc.stdout, "run.seed") == "3" and "flags win over --set" in proc.stderr


def test_the_banner_shows_the_preset_diff_and_every_override():
    out = _dry("--preset", "roser", "--set", "agent.tau=0.01", "--steps", "120").stdout
    assert "roser differs from sac in: net.backbone='simba'" in out
    assert "overrides of preset roser at scale smoke: run.total_agent_steps: 300 -> 120, agent.tau: 0.005 -> 0.01" in out
    assert "overrides of preset sac at scale smoke: none" in _dry().stdout


@pytest.mark.parametrize("args, message", [
    (["--set", "agent.batch_size=abc"], "agent.batch_size='abc': expected int"),
    (["--set", "agent.critic_lr=abc"], "agent.critic_lr='abc': expected float"),
    (["--set", "agent.tau=2"], "agent.tau=2.0 is out of range: valid (0, 1]"),
    (["--set", "agent.replay_ratio=0.5"], "agent.replay_ratio='0.5': expected int"),
    (["--set", "buffer_size=4"], "agent.buffer_size=4 is smaller than agent.batch_size=16"),
])
def test_bad_values_end_in_a_message_not_a_traceback(args, message):
    proc = cli("train", "--scale", "smoke", *args, "--dry-run", check=False)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_train_config_reruns_a_saved_config(tmp_path):
    saved = tmp_path / "config.json"
    from roser_lib.config import preset
    saved.write_text(preset("sac+os", "smoke", env="gym:Pendulum-v1", seed=4).to_json())
    out = cli("train", "--config", str(saved), "--set", "agent.tau=0.01", "--dry-run").stdout
    assert _field(out, "run.exp_name") == "'sac+os'" and _field(out, "run.seed") == "4"
    assert f"overrides of {saved}: agent.tau: 0.005 -> 0.01" in out
    assert _field(cli("train", "--config", str(tmp_path), "--dry-run").stdout, "net.backbone") == "'simba'"
    proc = cli("train", "--config", str(saved), "--preset", "roser", "--dry-run", check=False)
    assert proc.returncode == 2 and "--config FILE already fixes the preset" in proc.stderr


def test_an_alias_preset_is_its_canonical_preset():
    proc = _dry("--preset", "sac+os+rstar+relo")
    assert "preset sac+os+rstar+relo is roser(p)" in proc.stderr and _field(proc.stdout, "run.exp_name") == "'roser(p)'"


def test_train_help_lists_every_config_field_with_type_default_and_meaning():
    from roser_lib.config import FIELDS

    text = cli("train", "--help").stdout
    for key in FIELDS:
        assert key in text, key
    line = next(ln for ln in text.splitlines() if ln.split()[:1] == ["agent.discount"])
    assert "float | None" in line and "None" in line and "TD-MPC2" in line and "(0, 1) or None" in line
    assert "flags" in text and "--set" in text  # the precedence is documented where it applies


def test_a_diverged_run_exits_3_with_the_message(monkeypatch, capsys, tmp_path):
    from roser_lib import cli as cli_module
    from roser_lib import trainer
    from roser_lib.safety import DivergedError

    def diverging(cfg, **kwargs):
        raise DivergedError(1200, "critic_loss", float("nan"), member=0, seed=cfg.run.seed)

    monkeypatch.setattr(trainer, "train", diverging)
    code = cli_module.main(["train", "--scale", "smoke", "--seed", "4", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 3
    assert "error: diverged at agent step 1200: critic_loss=nan (seed 4) (try a lower agent.critic_lr)" in err
    assert "failed.json records it" in err
