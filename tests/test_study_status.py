"""``sweep --status``: each cell's state, steps and CPU time, read from the files alone."""
import math

import pytest

from roser_lib.backends import CellJob, run_cell
from roser_lib.locks import RunLock
from roser_lib.study import Study
from roser_lib.study_status import format_status, study_status
from roser_lib.sweep import main as sweep_main
from roser_lib.trainer import train

ENV = "gym:Pendulum-v1"


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    """A 4-cell study: one finished, one partial (a crash at step 300 of 400), one failed, one untouched."""
    root = tmp_path_factory.mktemp("status") / "st"  # what `sweep --root R` reads: R/<study name>
    study = Study("st", "smoke", ("sac", "sac+os", "ddpg", "sac+er"), (ENV,), (0, 1), 400,
                  {"agent.warmup_steps": 100, "run.log_every": 50, "run.checkpoint_every": 100})
    done, partial, failed, _ = study.cells()
    assert run_cell(CellJob(done, str(root), "local"))["status"] == "done"
    train(partial.configs[0], out_dir=partial.dir(root), seeds=list(partial.seeds), progress=False, _interrupt_at=300)
    failed.dir(root).mkdir(parents=True)
    (failed.dir(root) / "error.txt").write_text("cell ddpg\nRuntimeError: boom\n")
    return study, root


def test_each_cell_gets_its_state_steps_and_cpu_time(grid):
    study, root = grid
    frame = study_status(study, root)
    assert frame.state.tolist() == ["done", "partial", "failed", "absent"]
    assert frame.steps.tolist() == [400, 300, 0, 0] and set(frame.total) == {400}
    done, partial = frame.iloc[0], frame.iloc[1]
    assert done.cpu_h > 0 and done.cpu_h_left == 0
    assert partial.cpu_h > 0 and 0 < partial.cpu_h_left < 10 * partial.cpu_h  # 100 of 400 steps left
    assert math.isnan(frame.cpu_h_left.iloc[2]) and math.isnan(frame.cpu_h_left.iloc[3])
    # wall time left at the segment's own logged speed: 100 steps at steps_per_second
    from roser_lib.study_status import _metric_rows, _read_log
    sps = _metric_rows(_read_log(partial_dir(study, root) / "log.csv"), "steps_per_second").value.iloc[-1]
    assert done.wall_h_left == 0 and partial.wall_h_left == pytest.approx(100 / sps / 3600)
    assert math.isnan(frame.wall_h_left.iloc[2]) and math.isnan(frame.wall_h_left.iloc[3])


def partial_dir(study, root):
    cell = study.cells()[1]
    return cell.seed_dir(root, cell.seeds[0])


def test_a_locked_cell_is_running_and_the_cli_prints_the_table(grid, capsys, tmp_path):
    study, root = grid
    partial = study.cells()[1]
    with RunLock(partial.dir(root)):  # this live process holds the cell, as a sweep worker would
        assert study_status(study, root).state.iloc[1] == "running"
    text = format_status(study, study_status(study, root))
    assert "300/400" in text and text.splitlines()[-1].startswith(
        "study st: 1 of 4 cells done, 0 running, 1 partial, 1 failed, 1 not started")
    path = tmp_path / "st.toml"
    path.write_text('name = "st"\nscale = "smoke"\npresets = ["sac", "sac+os", "ddpg", "sac+er"]\n'
                    f'envs = ["{ENV}"]\nseeds = [0, 1]\nsteps = 400\n[overrides]\n"agent.warmup_steps" = 100\n'
                    '"run.log_every" = 50\n"run.checkpoint_every" = 100\n')
    assert sweep_main([str(path), "--root", str(root.parent), "--status"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[-1].startswith("study st: 1 of 4 cells done") and "300/400" in out
    assert not (study.cells()[3].dir(root)).exists()  # --status trained nothing


def test_a_seed_group_root_reports_its_own_seeds(grid, tmp_path):
    study, _ = grid
    partial = study.cells()[1]
    root = tmp_path / "st"  # `sweep --seeds 0 --root R`: only seed 0 of the cell was started here
    train(partial.configs[0], out_dir=partial.dir(root), seeds=[0], progress=False, _interrupt_at=300)
    whole, group = study_status(study, root).iloc[1], study_status(study, root, seeds=[0]).iloc[1]
    assert whole.state == "partial" and whole.steps == 0  # its slowest seed, 1, has not started
    assert group.state == "partial" and group.steps == 300 and group.wall_h_left > 0


def test_a_cell_still_in_warm_up_has_no_rate_yet(tmp_path):
    """Warm-up steps (no updates) run far faster than learning steps: a rate taken from them would
    promise a cell done in minutes that needs hours."""
    study = Study("st", "smoke", ("sac",), (ENV,), (0,), 400,
                  {"agent.warmup_steps": 200, "run.log_every": 50, "run.checkpoint_every": 100})
    (cell,) = study.cells()
    train(cell.configs[0], out_dir=cell.dir(tmp_path), seeds=[0], progress=False, _interrupt_at=150)
    row = study_status(study, tmp_path).iloc[0]
    assert row.state == "partial" and 0 < row.steps <= 200
    assert math.isnan(row.cpu_h_left) and math.isnan(row.wall_h_left)
    assert "1 of them still in warm-up, with no rate yet" in format_status(study, study_status(study, tmp_path))
