"""Run folders: refuse / skip / force, the appended log, failed.json, checkpoint format, file modes.

No training here: every case builds the folder's files by hand, so each rule is checked alone.
"""
import json
import os
import stat

import pandas as pd
import pytest
import torch

from roser_lib import provenance, rundir
from roser_lib.config import preset, with_overrides
from roser_lib.rundir import (LOG_COLUMNS, LogFile, RunFolderError, check_finished, folder_state, load_checkpoint,
                              prepare_run_folder, read_json, read_log, save_checkpoint, write_failed)
from roser_lib.safety import DivergedError


@pytest.fixture
def cfg():
    return preset("sac", "smoke", env="gym:Pendulum-v1", seed=1)


def _finished(folder, cfg, steps=None):
    """A folder as a finished run leaves it: config, a log reaching the last step, a manifest."""
    steps = cfg.run.total_agent_steps if steps is None else steps
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.json").write_text(cfg.to_json())
    LogFile(folder / "log.csv", [("sac", cfg.run.env, cfg.run.seed, "eval_return", 2 * t, t, -100.0)
                                 for t in (150, steps)])
    (folder / "manifest.json").write_text(json.dumps({"agent_steps": cfg.run.total_agent_steps,
                                                      "config_hash": cfg.hash()}))
    return folder


def test_an_empty_or_foreign_free_folder_starts_a_new_run(tmp_path, cfg):
    assert prepare_run_folder(tmp_path / "new", cfg) == "new"
    (tmp_path / "notes.txt").write_text("mine")  # a user's own file is no run
    assert prepare_run_folder(tmp_path, cfg) == "new"


def test_a_finished_run_of_another_config_is_refused_naming_the_fields(tmp_path, cfg):
    _finished(tmp_path, cfg)
    other = with_overrides(cfg, {"agent.tau": 0.01, "agent.batch_size": 8})
    with pytest.raises(RunFolderError, match=r"finished run of another config \(agent.tau: 0.005 there, 0.01 now; "
                                             r"agent.batch_size: 16 there, 8 now\).*--force"):
        prepare_run_folder(tmp_path, other)
    assert (tmp_path / "config.json").read_text() == cfg.to_json()  # nothing was touched


def test_the_same_config_finished_is_skipped_and_operational_fields_do_not_count(tmp_path, cfg):
    _finished(tmp_path, cfg)
    assert prepare_run_folder(tmp_path, cfg) == "finished"
    assert prepare_run_folder(tmp_path, with_overrides(cfg, {"run.checkpoint_minutes": 5})) == "finished"


def test_force_deletes_the_runs_files_and_nothing_else(tmp_path, cfg):
    _finished(tmp_path, cfg)
    (tmp_path / "tensorboard").mkdir()
    (tmp_path / "notes.txt").write_text("mine")
    assert prepare_run_folder(tmp_path, with_overrides(cfg, {"agent.tau": 0.01}), force=True) == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_partial_runs_resume_and_failed_runs_are_refused(tmp_path, cfg):
    tmp_path.joinpath("config.json").write_text(cfg.to_json())
    assert folder_state(tmp_path, cfg) == "partial"
    assert prepare_run_folder(tmp_path, cfg) == "new"  # started, but no checkpoint yet
    save_checkpoint(tmp_path / "checkpoint.pt", {"t": 100})
    assert prepare_run_folder(tmp_path, cfg) == "resume"
    with pytest.raises(RunFolderError, match=r"another config \(run.seed: 1 there, 2 now\)"):
        prepare_run_folder(tmp_path, with_overrides(cfg, {"run.seed": 2}))
    write_failed(tmp_path, cfg, DivergedError(120, "critic_loss", float("nan")))
    with pytest.raises(RunFolderError, match="failed .*diverged at agent step 120: critic_loss=nan.*--force"):
        prepare_run_folder(tmp_path, cfg)
    assert prepare_run_folder(tmp_path, cfg, force=True) == "new"


def test_run_files_without_a_config_are_never_overwritten(tmp_path, cfg):
    tmp_path.joinpath("log.csv").write_text("x\n")
    with pytest.raises(RunFolderError, match="no config.json"):
        prepare_run_folder(tmp_path, cfg)


def test_failed_json_replaces_the_manifest_and_records_the_divergence(tmp_path, cfg):
    _finished(tmp_path, cfg)
    path = write_failed(tmp_path, cfg, DivergedError(250, "q_mean", float("inf"), member=0, seed=1))
    data = json.loads(path.read_text())  # strict JSON: the non-finite value is stored as text
    assert not (tmp_path / "manifest.json").exists()
    assert data["agent_step"] == 250 and data["metric"] == "q_mean" and data["value"] == "inf"
    assert data["config_hash"] == cfg.hash() and data["seed"] == 1 and "git_commit" in data
    assert data["error"] == "diverged at agent step 250: q_mean=inf (seed 1) (try a lower agent.critic_lr)"


def test_log_file_appends_complete_rows_and_restarts_from_the_checkpoints_rows(tmp_path):
    path = tmp_path / "log.csv"
    rows = [("sac", "gym:Pendulum-v1", 0, "critic_loss", 2 * t, t, 0.5 * t) for t in range(1, 7)]
    seen = []
    log = LogFile(path, on_append=seen.extend)
    assert read_log(path).empty and list(read_log(path).columns) == LOG_COLUMNS
    log.append(rows[:2])
    log.append(rows[2:5])
    back = read_log(path)
    assert back.agent_step.tolist() == [1, 2, 3, 4, 5] and back.value.tolist() == [0.5, 1.0, 1.5, 2.0, 2.5]
    assert seen == rows[:5]
    pd.testing.assert_frame_equal(back, pd.DataFrame(rows[:5], columns=LOG_COLUMNS))
    LogFile(path, rows[:2]).append(rows[5:])  # resume from a checkpoint that had 2 rows
    assert read_log(path).agent_step.tolist() == [1, 2, 6]
    assert not [p for p in tmp_path.iterdir() if p.name != "log.csv"]  # no temporary file left behind


def test_readers_name_the_file_they_fail_on(tmp_path, cfg):
    (tmp_path / "manifest.json").write_text('{"agent_steps": 3')
    with pytest.raises(ValueError, match=f"{tmp_path / 'manifest.json'} is not readable JSON"):
        read_json(tmp_path / "manifest.json")
    (tmp_path / "log.csv").write_text(",".join(LOG_COLUMNS) + "\nsac,e,0,eval_return,2,1,3.5\nsac,e,0,eval")
    with pytest.raises(ValueError, match="log.csv ends in a partial row"):
        read_log(tmp_path / "log.csv")
    (tmp_path / "config.json").write_text('{"agent": {"tau": 7}}')
    with pytest.raises(ValueError, match=r"config.json: agent.tau=7.0 is out of range"):
        rundir.read_config(tmp_path / "config.json")


def test_a_finished_log_must_reach_the_manifests_step_count(tmp_path, cfg):
    _finished(tmp_path, cfg)
    assert check_finished(tmp_path).agent_step.max() == cfg.run.total_agent_steps
    _finished(tmp_path, cfg, steps=200)  # a log cut short of the 300 steps its manifest claims
    with pytest.raises(ValueError, match="ends at agent step 200, but .*manifest.json records a finished run of 300"):
        check_finished(tmp_path)


def test_checkpoints_load_with_weights_only_and_foreign_files_are_refused(tmp_path):
    good = tmp_path / "checkpoint.pt"
    save_checkpoint(good, {"t": 7, "state": {"w": torch.ones(2)}, "rng": torch.get_rng_state(),
                           "numpy": {"state": {"key": [1, 2], "pos": 3}}})
    back = load_checkpoint(good)
    assert back["t"] == 7 and torch.equal(back["state"]["w"], torch.ones(2)) and back["rng"].dtype == torch.uint8
    old = tmp_path / "old.pt"  # the pickled format of before: arbitrary objects
    torch.save({"config": {"a": 1}, "obj": _Pickled()}, old)
    with pytest.raises(ValueError, match=f"{old} is not a readable roser_lib file .*UnpicklingError"):
        load_checkpoint(old)
    untagged = tmp_path / "untagged.pt"
    torch.save({"t": 1}, untagged)
    with pytest.raises(ValueError, match="is not a roser_lib.checkpoint/2 file \\(format None\\)"):
        load_checkpoint(untagged)
    (tmp_path / "cut.pt").write_bytes(good.read_bytes()[:50])
    with pytest.raises(ValueError, match="cut.pt is not a readable roser_lib file"):
        load_checkpoint(tmp_path / "cut.pt")


class _Pickled:
    """Stands for any object a pickle can carry (a weights_only load must refuse it)."""


# ------------------------------------------------------------------ provenance: modes, default root
@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_writes_respect_the_umask_like_a_plain_write(tmp_path, umask):
    old = os.umask(umask)
    try:
        provenance.atomic_write_text(tmp_path / "atomic.txt", "x")
        (tmp_path / "plain.txt").write_text("x")
    finally:
        os.umask(old)
    mode = stat.S_IMODE(os.stat(tmp_path / "atomic.txt").st_mode)
    assert mode == stat.S_IMODE(os.stat(tmp_path / "plain.txt").st_mode) == 0o666 & ~umask


def test_atomic_rewrite_keeps_an_existing_files_mode(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("a")
    os.chmod(path, 0o640)
    provenance.write_json(path, {"a": 1})
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o640 and json.loads(path.read_text()) == {"a": 1}


def test_default_runs_root_is_the_projects_data_runs_or_runs_of_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(provenance.REPO_ROOT / "notebooks")  # anywhere inside this project's checkout
    assert provenance.default_runs_root() == provenance.REPO_ROOT / "data" / "runs"
    monkeypatch.chdir(tmp_path)  # anywhere else (e.g. a user's folder with an installed copy)
    assert provenance.default_runs_root() == tmp_path / "runs"


def test_an_installed_copy_is_not_taken_for_the_project(tmp_path, monkeypatch):
    site = tmp_path / "site-packages"  # what `pip install .` leaves: the package, no pyproject.toml
    (site / "roser_lib").mkdir(parents=True)
    (site / "roser_lib" / "__init__.py").write_text("")
    assert not provenance.is_project_root(site) and provenance.is_project_root(provenance.REPO_ROOT)
    monkeypatch.setattr(provenance, "REPO_ROOT", site)
    assert provenance.git_commit().startswith(("installed-", "unknown"))
    monkeypatch.chdir(site / "roser_lib")
    assert provenance.default_runs_root() == site / "roser_lib" / "runs"


def test_results_name_the_commit_of_the_imported_code_not_of_head_at_write_time(monkeypatch):
    """A run that trains while someone commits must keep the commit it started from."""
    loaded = provenance.loaded_commit()
    assert loaded == provenance.LOADED_COMMIT and loaded  # taken once, when roser_lib was imported
    monkeypatch.setattr(provenance, "git_commit", lambda: "f" * 40 + "-dirty")  # HEAD moved meanwhile
    assert provenance.manifest(command="x")["git_commit"] == loaded


def test_hardware_names_the_cpu_and_the_instruction_set_torchs_kernels_use(tmp_path, monkeypatch):
    """Float rounding differs between CPU kernels (AVX2, AVX512), so the same seed trains a different
    trajectory on another machine kind; a manifest must say which kind computed it."""
    import torch

    hw = provenance.manifest(command="x")["hardware"]
    assert hw["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert isinstance(hw["cpu_model"], str) and hw["cpu_model"]
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) Gold 6338\n")
    assert provenance.cpu_model(cpuinfo) == "Intel(R) Xeon(R) Gold 6338"
    monkeypatch.setattr(provenance.platform, "processor", lambda: "")
    assert provenance.cpu_model(tmp_path / "absent") == "unknown"  # not Linux: no /proc/cpuinfo
