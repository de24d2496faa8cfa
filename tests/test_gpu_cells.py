"""``bench/gpu_cells.sh``, the one-call GPU route for study cells, checked on a CPU: cells run side
by side, one stopped at the time limit; what comes back is a tarball without checkpoints whose
finished cells ``scripts/publish_cells.py`` publishes and whose unfinished cell keeps its log."""
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from roser_lib.provenance import REPO_ROOT
from roser_lib.study import cell_finished, load_study

pytestmark = pytest.mark.skipif(shutil.which("bash") is None or shutil.which("timeout") is None,
                                reason="needs bash and coreutils' timeout")


def _gpu_cells(tmp_path, study_text: str, *args: str) -> tuple[Path, Path, subprocess.CompletedProcess]:
    """Run the script on a CPU with a study of its own; returns (study file, $OUT, the process)."""
    study_file, out = tmp_path / "study.toml", tmp_path / "out"
    study_file.write_text(study_text)
    env = {**os.environ, "GPU_CELLS_DEVICE": "cpu", "OUT": str(out), "STUDY": str(study_file),
           "PYTHON": sys.executable}
    done = subprocess.run(["bash", "bench/gpu_cells.sh", *args], cwd=REPO_ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    return study_file, out, done


def test_cells_run_side_by_side_and_come_back_publishable(tmp_path):
    study_file, out, done = _gpu_cells(
        tmp_path, 'name = "tiny"\nscale = "smoke"\npresets = ["sac", "sac+er"]\nenvs = ["gym:Pendulum-v1"]\n'
        'seeds = [0, 1]\nsteps = 300\n', "300", "sac@gym:Pendulum-v1", "sac+er@gym:Pendulum-v1")
    assert "packed" in done.stdout
    with tarfile.open(out / "gpu_cells.tar.gz") as tar:
        names = tar.getnames()
        assert not [n for n in names if n.endswith(".pt")]  # checkpoints stay there
        tar.extractall(tmp_path / "back")
    roots = sorted((tmp_path / "back").iterdir())
    assert [r.name for r in roots] == ["sac_er_gym_Pendulum-v1", "sac_gym_Pendulum-v1"]
    dest = tmp_path / "data"
    published = subprocess.run([sys.executable, "scripts/publish_cells.py", str(study_file), "--work", *map(str, roots),
                                "--dest", str(dest)], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert published.returncode == 0, published.stderr
    assert all(cell_finished(cell, dest / "tiny") for cell in load_study(study_file).cells())


def test_a_cell_past_the_limit_is_stopped_and_keeps_its_log(tmp_path):
    _, out, done = _gpu_cells(
        tmp_path, 'name = "slow"\nscale = "smoke"\npresets = ["sac"]\nenvs = ["gym:Pendulum-v1"]\nseeds = [0]\n'
        'steps = 1000000\n[overrides]\n"run.log_every" = 100\n', "25", "sac@gym:Pendulum-v1")
    assert "== sac@gym:Pendulum-v1 (sweep exit code 143)" in done.stdout  # SIGTERM at the limit: unfinished, resumable
    with tarfile.open(out / "gpu_cells.tar.gz") as tar:
        names = tar.getnames()
    assert any(n.endswith("seed0/log.csv") for n in names) and not any(n.endswith(".pt") for n in names)
    assert not any(n.endswith("error.txt") for n in names)  # stopped, not failed


def test_a_bad_cell_name_is_refused(tmp_path):
    env = {**os.environ, "GPU_CELLS_DEVICE": "cpu", "OUT": str(tmp_path), "PYTHON": sys.executable}
    done = subprocess.run(["bash", "bench/gpu_cells.sh", "10", "sac"], cwd=REPO_ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "bad cell 'sac': write PRESET@ENV" in done.stderr
    assert not (tmp_path / "logs").exists()  # refused before anything started
