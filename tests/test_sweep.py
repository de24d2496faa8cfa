"""The study runner: study files, cell layout, finished-cell checks, failures, backends, provenance."""
import json
import shutil

import pandas as pd
import pytest

from roser_lib import config as config_module
from roser_lib.backends import CellJob, StudyProgress, _last_logged_step, run_cell, submitit_parameters
from roser_lib.locks import RunLock
from roser_lib.study import Study, load_study
from roser_lib.sweep import main as sweep_main
from roser_lib.trainer import LOG_COLUMNS

ENV = "gym:Pendulum-v1"


def study_file(folder, name, presets=("sac",), seeds=(0, 1), steps=120, extra=""):
    path = folder / f"{name}.toml"
    path.write_text(f'name = "{name}"\nscale = "smoke"\npresets = {list(presets)!r}\nenvs = ["{ENV}"]\n'
                    f'seeds = {list(seeds)!r}\nsteps = {steps}\n{extra}\n'
                    '[overrides]\n"agent.warmup_steps" = 100\n'.replace("'", '"'))
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One small study, trained once in this process: 1 cell x 2 seeds."""
    folder = tmp_path_factory.mktemp("study")
    path = study_file(folder, "tiny")
    assert sweep_main([str(path), "--root", str(folder / "root")]) == 0
    return path, folder / "root" / "tiny"


def test_the_cell_layout_is_the_committed_one(finished):
    _, study_dir = finished
    cell = study_dir / "cells" / "sac" / "gym_Pendulum-v1"
    assert sorted(p.name for p in cell.iterdir() if p.is_dir()) == ["seed0", "seed1"]
    for seed in (0, 1):  # each seed folder is a single run's folder: what data/runs/pendulum_components holds
        run = cell / f"seed{seed}"
        assert {"config.json", "log.csv", "manifest.json"} <= {p.name for p in run.iterdir()}
        assert not (run / ".lock").exists() and not (cell / ".lock").exists()
        assert json.loads((run / "config.json").read_text())["run"]["seed"] == seed
        log = pd.read_csv(run / "log.csv")
        assert set(log.seed) == {seed} and log.agent_step.max() == 120
    results = pd.read_csv(study_dir / "results.csv")
    logs = [pd.read_csv(cell / f"seed{s}" / "log.csv") for s in (0, 1)]
    pd.testing.assert_frame_equal(results, pd.concat(logs, ignore_index=True)[LOG_COLUMNS])


def test_the_manifest_records_grid_cells_and_a_runnable_command(finished):
    path, study_dir = finished
    man = json.loads((study_dir / "manifest.json").read_text())
    assert man["command"] == f"python -m roser_lib sweep {path}"
    assert man["grid"]["presets"] == ["sac"] and man["grid"]["seeds"] == [0, 1] and man["grid"]["steps"] == 120
    assert man["overrides"] == {"agent.warmup_steps": 100, "run.total_agent_steps": 120}
    (cell,) = man["cells"]
    assert cell["status"] == "done" and cell["seeds"] == [0, 1] and cell["dir"] == "cells/sac/gym_Pendulum-v1"
    seed_man = json.loads((study_dir / "cells/sac/gym_Pendulum-v1/seed0/manifest.json").read_text())
    assert cell["git_commit"] == seed_man["git_commit"] and cell["versions"] == seed_man["versions"]
    assert cell["hardware"] == seed_man["hardware"] and cell["wall_time_s"] > 0
    assert [r["seed"] for r in man["runs"]] == [0, 1]
    # collected after the cell finished (results.csv stays current), then once more at the end
    assert [c["cells_added"] for c in man["collections"]] == [["sac|gym:Pendulum-v1"], []]


def test_collecting_again_keeps_provenance_and_appends_a_collection(finished):
    path, study_dir = finished
    before = json.loads((study_dir / "manifest.json").read_text())
    results = (study_dir / "results.csv").read_text()
    seed_manifest = study_dir / "cells/sac/gym_Pendulum-v1/seed0/manifest.json"
    stamp = seed_manifest.stat().st_mtime_ns
    # a plain rerun trains nothing (the cell is finished) and only collects
    assert sweep_main([str(path), "--root", str(study_dir.parent)]) == 0
    assert sweep_main([str(path), "--root", str(study_dir.parent), "--collect-only"]) == 0
    after = json.loads((study_dir / "manifest.json").read_text())
    assert seed_manifest.stat().st_mtime_ns == stamp and (study_dir / "results.csv").read_text() == results
    assert after["cells"] == before["cells"] and after["created"] == before["created"]
    assert after["git_commit"] == before["git_commit"]
    assert after["collections"][:2] == before["collections"] and len(after["collections"]) == 4
    assert after["collections"][-1]["cells_added"] == [] and "--collect-only" in after["collections"][-1]["command"]


def test_damaged_or_stale_runs_stop_the_sweep_naming_the_file(finished, tmp_path, capsys):
    path, study_dir = finished
    copy = tmp_path / "tiny"
    shutil.copytree(study_dir, copy)
    root = ["--root", str(tmp_path)]
    # another config (a changed override) must not mix with the finished cell
    assert sweep_main([str(path), *root, "--set", "agent.batch_size=8", "--collect-only"]) == 2
    log = copy / "cells/sac/gym_Pendulum-v1/seed1/log.csv"
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[: len(lines) // 2]) + "\n")  # truncated, as by a crash mid-copy
    assert sweep_main([str(path), *root, "--collect-only"]) == 2
    err = capsys.readouterr().err
    assert str(log) in err and "truncated" in err
    shutil.copy(study_dir / "cells/sac/gym_Pendulum-v1/seed1/log.csv", log)
    manifest = copy / "cells/sac/gym_Pendulum-v1/seed0/manifest.json"
    manifest.write_text(manifest.read_text()[:40])
    assert sweep_main([str(path), *root]) == 2
    err = capsys.readouterr().err
    assert str(manifest) in err and "not valid JSON" in err and "nothing was started" in err


def test_a_failing_cell_is_recorded_the_others_go_on_and_a_rerun_resubmits_it(tmp_path, capsys):
    """Through submitit's local executor: the submission path the Slurm backend uses."""
    pytest.importorskip("submitit")
    path = study_file(tmp_path, "fail", presets=("sac", "sac+os"), seeds=(0,))
    # a damaged cell: its training raises on resume (the single-seed trainer resumes from the seed
    # folder, the seed-vectorised one from the cell folder: damage both)
    cell = tmp_path / "root/fail/cells/sac+os/gym_Pendulum-v1"
    bad = [cell / "checkpoint.pt", cell / "seed0" / "checkpoint.pt"]
    bad[1].parent.mkdir(parents=True)
    for file in bad:
        file.write_bytes(b"not a checkpoint")
    assert sweep_main([str(path), "--root", str(tmp_path / "root"), "--backend", "submitit-local", "-j", "2"]) == 1
    assert "FAILED sac+os on gym:Pendulum-v1" in capsys.readouterr().err
    error = (tmp_path / "root/fail/cells/sac+os/gym_Pendulum-v1/error.txt").read_text()
    assert error.startswith("cell sac+os on gym:Pendulum-v1") and "Traceback" in error and "checkpoint.pt" in error
    man = json.loads((tmp_path / "root/fail/manifest.json").read_text())
    assert [(c["exp_name"], c["status"]) for c in man["cells"]] == [("sac", "done"), ("sac+os", "failed")]
    assert set(pd.read_csv(tmp_path / "root/fail/results.csv").exp_name) == {"sac"}  # finished cells only
    assert list((tmp_path / "root/fail/.submitit").iterdir())  # the jobs went through submitit
    sac_manifest = tmp_path / "root/fail/cells/sac/gym_Pendulum-v1/seed0/manifest.json"
    stamp = sac_manifest.stat().st_mtime_ns
    for file in bad:
        file.unlink()
    assert sweep_main([str(path), "--root", str(tmp_path / "root"), "--backend", "submitit-local"]) == 0
    assert "1 to run" in capsys.readouterr().err and sac_manifest.stat().st_mtime_ns == stamp  # only the unfinished cell
    assert not (tmp_path / "root/fail/cells/sac+os/gym_Pendulum-v1/error.txt").exists()
    man = json.loads((tmp_path / "root/fail/manifest.json").read_text())
    assert [c["cells_added"] for c in man["collections"]] == [["sac|gym:Pendulum-v1"], [], ["sac+os|gym:Pendulum-v1"], []]


def test_a_local_process_pool_trains_cells_in_parallel(tmp_path):
    path = study_file(tmp_path, "pool", presets=("sac", "sac+os"), seeds=(0,))
    assert sweep_main([str(path), "--root", str(tmp_path / "root"), "-j", "2"]) == 0
    hosts = [json.loads((tmp_path / f"root/pool/cells/{p}/gym_Pendulum-v1/cell.json").read_text())["backend"]
             for p in ("sac", "sac+os")]
    assert hosts == ["local", "local"]
    assert set(pd.read_csv(tmp_path / "root/pool/results.csv").exp_name) == {"sac", "sac+os"}


def test_bad_study_files_and_names_fail_before_any_cell_starts(tmp_path, capsys):
    (tmp_path / "bad.toml").write_text('name = "x"\nscale = "smoke"\npresets = ["sac"]\nenvs = ["gym:Pendulum-v1"]\n'
                                       'seeds = [0]\nsteeps = 3\n')
    with pytest.raises(ValueError, match=r"bad.toml: unknown keys \['steeps'\].*optional: steps"):
        load_study(tmp_path / "bad.toml")
    with pytest.raises(ValueError, match="missing keys"):
        (tmp_path / "m.toml").write_text('name = "x"\n')
        load_study(tmp_path / "m.toml")
    with pytest.raises(ValueError, match="lists a value twice"):
        Study("x", "smoke", ("sac",), (ENV,), (0, 0))
    root = ["--root", str(tmp_path / "root")]
    typo = study_file(tmp_path, "typo", presets=("sac", "sac+oss"))
    assert sweep_main([str(typo), *root]) == 2  # unknown preset, named with its close match
    env = tmp_path / "env.toml"
    env.write_text(typo.read_text().replace("sac+oss", "sac+os").replace(ENV, "gym:Pendulumm-v1"))
    assert sweep_main([str(env), *root]) == 2 and "Pendulumm" in capsys.readouterr().err
    assert not (tmp_path / "root").exists()  # nothing was started


def test_nested_override_tables_and_aliases(tmp_path):
    path = study_file(tmp_path, "nested", presets=("sac+os+rstar", "sac+os+rstar+uniform"))
    path.write_text(path.read_text().replace('[overrides]\n"agent.warmup_steps" = 100', "[overrides.agent]\nwarmup_steps = 100"))
    study = load_study(path)
    assert study.overrides == {"agent.warmup_steps": 100}
    assert [c.preset for c in study.cells()] == ["sac+os+rstar"]  # an alias of a listed preset: trained once
    assert study.grid()["aliases"] == {"sac+os+rstar+uniform": "sac+os+rstar"}
    alone = Study("alone", "smoke", ("sac+os+rstar+relo",), (ENV,), (0,))  # an alias alone is trained
    assert [c.preset for c in alone.cells()] == ["sac+os+rstar+relo"]
    assert alone.cells()[0].configs[0] == config_module.preset("roser(p)", "smoke", env=ENV, seed=0)


def test_slurm_parameters_and_a_locked_cell(tmp_path):
    assert submitit_parameters({"partition": "gpu", "slurm_qos": "high", "mem_gb": 8}) == {
        "timeout_min": 1440, "slurm_partition": "gpu", "slurm_qos": "high", "mem_gb": 8}
    study = Study("locked", "smoke", ("sac",), (ENV,), (0,), 120)
    (cell,) = study.cells()
    with RunLock(cell.dir(tmp_path)):  # another worker (here: this process) holds the cell
        result = run_cell(CellJob(cell, str(tmp_path), "local"))
    assert result["status"] == "locked" and "locked by process" in result["message"]
    assert not (cell.dir(tmp_path) / "error.txt").exists()


def test_progress_counts_agent_steps_of_all_cells(finished, tmp_path):
    _, study_dir = finished
    assert _last_logged_step(study_dir / "cells/sac/gym_Pendulum-v1/seed0/log.csv") == 120
    assert _last_logged_step(tmp_path / "missing.csv") == 0
    study = Study("tiny", "smoke", ("sac", "sac+os"), (ENV,), (0, 1), 120, {"agent.warmup_steps": 100})
    cells = study.cells()
    with StudyProgress(cells, study_dir, done=set(), interval_s=60) as progress:
        assert progress.total == 2 * 2 * 120
        assert progress.n == 2 * 120  # the finished sac cell's seeds, read from their files
        assert progress.start_n == 2 * 120  # the bar starts there: its rate counts only new steps
        progress.cell_result(cells[1], {"status": "failed"})
        assert progress.n == progress.total and progress.failed == {cells[1].label}


def test_the_seed_vectorised_cell_writes_the_same_folders_as_single_runs(finished, tmp_path):
    from roser_lib.trainer import train

    path, study_dir = finished  # the cell trained by one call: train(cfg, out_dir=cell, seeds=[0, 1])
    cell = study_dir / "cells/sac/gym_Pendulum-v1"
    for cfg in load_study(path).cells()[0].configs:  # what the sweep ran before: one run per seed
        train(cfg, out_dir=tmp_path / f"seed{cfg.run.seed}", progress=False)
    for seed in (0, 1):
        single, vec = tmp_path / f"seed{seed}", cell / f"seed{seed}"
        assert sorted(p.name for p in single.iterdir()) == sorted(p.name for p in vec.iterdir())
        assert (single / "config.json").read_text() == (vec / "config.json").read_text()
        keys = ["exp_name", "env_name", "seed", "metric", "agent_step"]
        pd.testing.assert_frame_equal(pd.read_csv(single / "log.csv")[keys], pd.read_csv(vec / "log.csv")[keys])


def test_the_slurm_backend_off_a_cluster_says_so_before_any_cell_starts(tmp_path, capsys):
    pytest.importorskip("submitit")
    if shutil.which("srun"):
        pytest.skip("this machine is a Slurm node")
    path = study_file(tmp_path, "slurm", seeds=(0,))
    assert sweep_main([str(path), "--root", str(tmp_path / "root"), "--backend", "slurm", "--slurm", "partition=x"]) == 2
    assert "Slurm login node" in capsys.readouterr().err
    from roser_lib.sweep import _toml_value
    assert [_toml_value(v) for v in ("600", "true", "gpu", "[1, 2]")] == [600, True, "gpu", [1, 2]]
    assert not (tmp_path / "root" / "slurm" / "cells").exists()


def test_started_or_failed_runs_of_another_config_stop_the_sweep(finished, tmp_path):
    from roser_lib.study import StaleRunError, seed_state

    path, study_dir = finished
    cfg = load_study(path).cells()[0].configs[0]
    run = tmp_path / "seed0"
    run.mkdir()
    shutil.copy(study_dir / "cells/sac/gym_Pendulum-v1/seed0/config.json", run / "config.json")
    assert seed_state(run, cfg) == "started"
    other = config_module.with_overrides(cfg, {"agent.batch_size": 8})
    with pytest.raises(StaleRunError, match="started run of another config"):
        seed_state(run, other)
    (run / "failed.json").write_text(json.dumps({"config_hash": cfg.hash(), "error": "diverged at agent step 7"}))
    assert seed_state(run, cfg) == "diverged"
    with pytest.raises(StaleRunError, match="failed run of another config"):
        seed_state(run, other)


def test_a_cell_with_a_diverged_seed_fails_without_retraining_it(tmp_path):
    study = Study("div", "smoke", ("sac",), (ENV,), (0,), 120)
    (cell,) = study.cells()
    run = cell.seed_dir(tmp_path, 0)
    run.mkdir(parents=True)
    (run / "config.json").write_text(cell.configs[0].to_json())
    (run / "failed.json").write_text(json.dumps({"config_hash": cell.configs[0].hash(),
                                                 "error": "diverged at agent step 7: critic_loss=nan"}))
    result = run_cell(CellJob(cell, str(tmp_path), "local"))
    assert result["status"] == "failed" and "critic_loss=nan" in result["message"]
    error = (cell.dir(tmp_path) / "error.txt").read_text()
    assert error.startswith("cell sac on gym:Pendulum-v1") and "failed.json" in error
    assert not (run / "log.csv").exists()  # nothing was retrained


def test_a_study_file_runs_only_the_selected_cells_and_collects_the_whole_grid(tmp_path, capsys):
    path = study_file(tmp_path, "pick", presets=("sac", "ddpg"), seeds=(0,), steps=110)
    root = tmp_path / "root"
    assert sweep_main([str(path), "--root", str(root), "--presets", "nope"]) == 2
    assert "--presets ['nope'] not in study 'pick'; valid choices: sac, ddpg" in capsys.readouterr().err
    assert sweep_main([str(path), "--root", str(root), "--presets", "ddpg"]) == 1  # sac still to run
    assert "0 of 2 cells finished, 1 to run on local (-j 1) (the cells selected)" in capsys.readouterr().err
    man = json.loads((root / "pick" / "manifest.json").read_text())
    assert {c["preset"]: c["status"] == "done" for c in man["cells"]} == {"sac": False, "ddpg": True}
    assert not (root / "pick" / "cells" / "sac").exists()


def _publish_cells():
    import importlib.util
    from roser_lib.provenance import REPO_ROOT
    spec = importlib.util.spec_from_file_location("publish_cells", REPO_ROOT / "scripts" / "publish_cells.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_publishing_copies_finished_cells_only_and_collects_them(finished, tmp_path):
    from roser_lib.study import cell_finished
    publish_cells = _publish_cells()
    path, study_dir = finished
    work = tmp_path / "work"
    shutil.copytree(study_dir, work / "tiny")
    (work / "tiny" / "cells" / "sac" / "gym_Pendulum-v1" / "seed0" / "agent.pt").write_bytes(b"x")
    copied, waiting = publish_cells.publish(str(path), work, tmp_path / "data")
    assert copied == ["sac on gym:Pendulum-v1"] and waiting == []
    dest = tmp_path / "data" / "tiny"
    (cell,) = load_study(path).cells()
    assert cell_finished(cell, dest)
    assert sorted(p.name for p in (dest / "cells/sac/gym_Pendulum-v1/seed0").iterdir()) == \
        ["config.json", "log.csv", "manifest.json"]  # no checkpoint, no agent.pt
    pd.testing.assert_frame_equal(pd.read_csv(dest / "results.csv"), pd.read_csv(study_dir / "results.csv"))
    collections = json.loads((dest / "manifest.json").read_text())["collections"]
    assert publish_cells.publish(str(path), work, tmp_path / "data")[0] == []  # already there: nothing copied
    assert json.loads((dest / "manifest.json").read_text())["collections"] == collections  # and no empty entry
    publish_cells.publish(str(path), work, tmp_path / "data", recollect=True)
    again = json.loads((dest / "manifest.json").read_text())["collections"]
    assert len(again) == len(collections) + 1 and again[-1]["cells_added"] == []
    # a cell that is not finished in the work root is left out
    (work / "tiny" / "cells/sac/gym_Pendulum-v1/seed1/manifest.json").unlink()
    shutil.rmtree(dest)
    copied, waiting = publish_cells.publish(str(path), work, tmp_path / "data")
    assert copied == [] and waiting == ["sac on gym:Pendulum-v1"] and not dest.exists()


def test_seed_groups_in_two_roots_make_one_cell_and_the_stage_keeps_finished_seeds(finished, tmp_path, capsys):
    from roser_lib.study import cell_finished, seed_state
    from test_vectorised import RUN_RTOL, _deterministic
    publish_cells = _publish_cells()
    path, whole = finished  # the same study trained as one 2-seed group
    (cell,) = load_study(path).cells()
    a, b, stage, data = (tmp_path / n for n in ("a", "b", "staged", "data"))
    assert sweep_main([str(path), "--root", str(a), "--seeds", "7"]) == 2
    assert "--seeds [7] not in study 'tiny'; valid choices: 0, 1" in capsys.readouterr().err
    assert sweep_main([str(path), "--root", str(a), "--seeds", "0"]) == 1  # the cell still lacks seed 1
    assert "(seeds 0 of each)" in capsys.readouterr().err
    assert seed_state(cell.seed_dir(a / "tiny", 0), cell.configs[0]) == "done"
    assert not cell.seed_dir(a / "tiny", 1).exists()
    assert json.loads((cell.dir(a / "tiny") / "cell.json").read_text())["trained_seeds"] == [0]
    assert sweep_main([str(path), "--root", str(a), "--seeds", "0"]) == 1  # its seeds are done: nothing runs
    assert "to run" not in capsys.readouterr().err
    # one root has only seed 0: nothing is published, and the stage keeps the finished seed
    assert publish_cells.publish(str(path), [a], data, stage) == ([], [cell.label])
    assert not (data / "tiny" / "cells").exists()
    assert seed_state(cell.seed_dir(stage / "tiny", 0), cell.configs[0]) == "done"
    assert sorted(q.name for q in cell.seed_dir(stage / "tiny", 0).iterdir()) == sorted(publish_cells.SEED_FILES)
    # a later sitting trains seed 1 elsewhere; the stage and that root make the cell
    assert sweep_main([str(path), "--root", str(b), "--seeds", "1"]) == 1
    assert publish_cells.publish(str(path), [b, stage], data, stage) == ([cell.label], [])
    assert cell_finished(cell, data / "tiny")
    assert stage.is_dir() and not (stage / "tiny").exists()  # its staged seeds gone, and no empty study folder
    assert not (cell.dir(data / "tiny") / "cell.json").exists()  # no single call trained both seeds
    entry = json.loads((data / "tiny" / "manifest.json").read_text())["cells"][0]
    assert entry["status"] == "done" and entry["config_hashes"] == {"0": cell.configs[0].hash(),
                                                                     "1": cell.configs[1].hash()}
    for seed in (0, 1):  # seed groups train what the 2-seed group trained, to float rounding
        mine = _deterministic(pd.read_csv(cell.seed_dir(data / "tiny", seed) / "log.csv"))
        ref = _deterministic(pd.read_csv(cell.seed_dir(whole, seed) / "log.csv"))
        pd.testing.assert_frame_equal(mine, ref, rtol=RUN_RTOL, atol=1e-5)
        man = json.loads((cell.seed_dir(data / "tiny", seed) / "manifest.json").read_text())
        assert man["vectorised_seeds"] == [seed]


def test_publishing_recomputes_committed_findings_in_the_destination_only(tmp_path):
    from roser_lib.provenance import REPO_ROOT
    publish_cells = _publish_cells()
    source = REPO_ROOT / "data" / "runs" / "cpu-dmc"
    if not (source / "findings_manifest.json").exists():
        pytest.skip("no committed findings for cpu-dmc")
    dest = tmp_path / "cpu-dmc"
    dest.mkdir()
    for name in ("results.csv", "findings.csv", "findings_manifest.json"):
        shutil.copy(source / name, dest / name)
    before = (source / "findings.csv").read_bytes()
    (dest / "findings.csv").write_text("stale\n")
    publish_cells.refresh_findings(str(REPO_ROOT / "studies" / "cpu-dmc.toml"), dest)
    fresh = pd.read_csv(dest / "findings.csv")
    assert list(fresh["verdict"]) == list(pd.read_csv(source / "findings.csv")["verdict"])
    assert (source / "findings.csv").read_bytes() == before  # the committed study is not touched
    assert json.loads((dest / "findings_manifest.json").read_text())["reps"] == \
        json.loads((source / "findings_manifest.json").read_text())["reps"]


def test_a_cell_stopped_by_a_signal_is_unfinished_not_failed(tmp_path, monkeypatch, capsys):
    import signal

    from roser_lib import backends
    from roser_lib.safety import Interrupted

    def stopped(*args, **kwargs):  # what train() raises after SIGTERM's checkpoint
        raise Interrupted(signal.SIGTERM, 2600, tmp_path)

    monkeypatch.setattr(backends, "train", stopped)
    study = Study("stop", "smoke", ("sac",), (ENV,), (0,), 120)
    (cell,) = study.cells()
    with pytest.raises(SystemExit) as err:
        run_cell(CellJob(cell, str(tmp_path), "local"))
    assert err.value.code == 143 and not (cell.dir(tmp_path) / "error.txt").exists()
    path = study_file(tmp_path, "stop")
    assert sweep_main([str(path), "--root", str(tmp_path / "root")]) == 143
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("stopped by SIGTERM at agent step 2600") and last.endswith(
        f"rerun `python -m roser_lib sweep {path} --root {tmp_path / 'root'}` to resume")
