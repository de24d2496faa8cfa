"""agent.pt and load_agent: a finished run's policy acts as the trained member did; eval CLI + video."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from roser_lib.agent import Agent
from roser_lib.config import preset
from roser_lib.policy import evaluate_policy, load_agent, save_agent
from roser_lib.rundir import AGENT_FORMAT, load_checkpoint

ENV, OBS, ACT = "dmc:cartpole-swingup", 5, 1


def _trained_like_agent(name="sac+os+rstar", seeds=(2, 3)):
    """A 2-seed agent whose RSNorm statistics and weights are not at their initial values."""
    cfg = preset(name, "smoke", env=ENV, seed=seeds[0])
    agent = Agent(cfg, OBS, ACT, 0.99, torch.device("cpu"), seeds=list(seeds))
    rng = np.random.default_rng(0)
    for _ in range(3):
        agent.observe(rng.normal(2.0, 3.0, size=(len(seeds), OBS)).astype(np.float32))
    with torch.no_grad():
        for p in agent.actor.parameters():
            p.add_(0.1 * torch.randn_like(p))
    return agent


def test_agent_pt_holds_one_members_acting_networks_and_loads_with_weights_only(tmp_path):
    agent = _trained_like_agent()
    save_agent(tmp_path / "agent.pt", agent, member=1)
    data = load_checkpoint(tmp_path / "agent.pt", fmt=AGENT_FORMAT)  # weights_only=True inside
    assert set(data["modules"]) == {"norm", "actor", "encoder"}  # no critic, no optimiser, no buffer
    assert data["seed"] == 3 and data["config"]["run"]["seed"] == 3
    assert torch.equal(data["modules"]["norm"]["mean"][0], agent.norm.mean[1])


@pytest.mark.parametrize("name", ["sac", "sac+os+rstar", "ddpg+roser"])
def test_load_agent_acts_exactly_as_the_trained_member(tmp_path, name):
    agent = _trained_like_agent(name)
    save_agent(tmp_path / "agent.pt", agent, member=1)
    (tmp_path / "config.json").write_text(agent.cfg.to_json())
    policy = load_agent(tmp_path)
    assert policy.seed == 3 and policy.config.run.exp_name == name
    obs = np.random.default_rng(1).normal(size=(4, OBS)).astype(np.float32)
    for o in obs:
        both = agent.act(np.stack([o, o]), deterministic=True)
        # equal to float rounding (a 2-member batched matmul rounds differently from a 1-member one)
        np.testing.assert_allclose(policy.act(o), both[1], rtol=1e-5, atol=1e-6)
        assert np.abs(both[0] - both[1]).max() > 1e-3  # the other member acts differently: a mix-up would show


def test_load_agent_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="agent.pt does not exist; only finished runs keep one"):
        load_agent(tmp_path)
    torch.save({"actor": torch.ones(1)}, tmp_path / "agent.pt")
    with pytest.raises(ValueError, match="is not a roser_lib.agent/1 file"):
        load_agent(tmp_path)


def test_evaluate_policy_is_deterministic_and_checks_its_arguments(tmp_path):
    save_agent(tmp_path / "agent.pt", _trained_like_agent("sac"), member=0)
    policy = load_agent(tmp_path)
    a = evaluate_policy(policy, episodes=2, max_steps=20)
    assert len(a) == 2 and a == evaluate_policy(policy, episodes=2, max_steps=20)
    assert a != evaluate_policy(policy, episodes=2, max_steps=20, seed=123)
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        evaluate_policy(policy, episodes=0)


def _headless_gl() -> str | None:
    """A MuJoCo GL backend that can render here (EGL, then OSMesa), probed in a subprocess because
    MuJoCo reads MUJOCO_GL once per process (the tests run with MUJOCO_GL=disable)."""
    probe = "import mujoco; c = mujoco.GLContext(32, 32); c.make_current(); c.free()"
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        if subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, timeout=120).returncode == 0:
            return backend
    return None


@pytest.mark.slow
def test_eval_cli_writes_a_video_of_the_episode(tmp_path):
    pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg is not installed (extra 'video')")
    backend = _headless_gl()
    if backend is None:
        pytest.skip("no headless OpenGL for MuJoCo here: install libegl1 (MUJOCO_GL=egl) or libosmesa6 (osmesa)")
    run = tmp_path / "run"
    run.mkdir()
    agent = _trained_like_agent("sac")
    save_agent(run / "agent.pt", agent, member=0)
    (run / "config.json").write_text(agent.cfg.to_json())
    video = tmp_path / "clip.mp4"
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    proc = subprocess.run([sys.executable, "-m", "roser_lib", "eval", str(run), "--episodes", "1", "--max-steps", "4",
                           "--video", str(video)], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "mean return" in proc.stdout and "seed 2" in proc.stdout
    import imageio.v2 as imageio

    frames = [frame for frame in imageio.get_reader(str(video))]  # list() would ask len(): inf for ffmpeg
    assert len(frames) == 5  # the reset frame and one per agent step
    assert frames[0].shape == (240, 320, 3) and frames[0].std() > 0  # a rendered scene, not a blank image
    assert json.loads((run / "config.json").read_text())["run"]["seed"] == 2
