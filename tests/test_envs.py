"""Behaviour of roser_lib.envs (spec §1): the contract every agent relies on."""
import os

os.environ.setdefault("MUJOCO_GL", "disable")

import sys  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium import spaces  # noqa: E402

from roser_lib import envs  # noqa: E402
from roser_lib.envs import (RoserEnv, discount_heuristic, episode_agent_steps,  # noqa: E402
                            list_envs, make_env)


def _raw_dmc(domain, task, seed):
    from dm_control import suite
    return suite.load(domain, task, task_kwargs={"random": seed})


def _flat(obs_dict):
    return np.concatenate([np.ravel(v) for v in obs_dict.values()]).astype(np.float32)


class _Recorder(gym.Env):
    """Tiny env with asymmetric action bounds that records the actions it receives."""

    def __init__(self):
        self.action_space = spaces.Box(np.array([0.0, -3.0]), np.array([1.0, 5.0]), dtype=float)
        self.observation_space = spaces.Box(-1, 1, (2, 2), np.float64)
        self.received = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros((2, 2)), {}

    def step(self, action):
        self.received.append(np.array(action))
        return np.ones((2, 2)), 1.0, False, False, {"solved": True}


# --------------------------------------------------------------------------- spaces and obs
@pytest.mark.parametrize("name", ["dmc:walker-walk", "dmc:ball_in_cup-catch", "gym:Hopper-v5"])
def test_flat_float32_obs_and_unit_action_box(name):
    env = make_env(name, 0)
    obs, info = env.reset()
    assert env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert env.observation_space.shape == obs.shape and obs.ndim == 1 and obs.dtype == np.float32
    obs, *_ = env.step(env.action_space.sample())
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape


def test_dmc_flatten_matches_spec_order_with_scalars():
    env, raw = make_env("dmc:walker-walk", 3), _raw_dmc("walker", "walk", 3)
    assert env.observation_space.shape == (24,)  # orientations 14 + height (scalar) 1 + velocity 9
    np.testing.assert_array_equal(env.reset()[0], _flat(raw.reset().observation))


def test_rescaling_maps_unit_box_onto_native_bounds():
    rec = _Recorder()
    env = RoserEnv(rec, "test:recorder", action_repeat=1)
    env.reset()
    for a, want in [([-1, -1], [0, -3]), ([1, 1], [1, 5]), ([0, 0], [0.5, 1]), ([2, -7], [1, -3])]:
        env.step(np.array(a, dtype=np.float32))
        np.testing.assert_allclose(rec.received[-1], want)
    obs, _, _, _, info = env.step(env.action_space.sample())
    assert obs.shape == (4,) and obs.dtype == np.float32 and info["success"] == 1.0
    pend = make_env("gym:Pendulum-v1", 0)  # native bounds ±2
    np.testing.assert_allclose(pend.native_action([-1.0]), [-2.0])
    np.testing.assert_allclose(pend.native_action([1.0]), [2.0])


# --------------------------------------------------------------------------- action repeat
def test_gym_action_repeat_sums_rewards_like_raw_env():
    env, raw = make_env("gym:HalfCheetah-v5", 5, action_repeat=3), gym.make("HalfCheetah-v5")
    env.reset(seed=5)
    raw.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-1, 1, 6).astype(np.float32)
        obs, r, _, _, info = env.step(a)
        raw_r = sum(raw.step(a)[1] for _ in range(3))
        assert info["env_steps"] == 3
        assert r == pytest.approx(raw_r, rel=1e-6, abs=1e-9)
    np.testing.assert_allclose(obs, raw.unwrapped._get_obs(), rtol=1e-6)


def test_dmc_repeat_two_matches_raw_dm_control():
    env, raw = make_env("dmc:cartpole-swingup", 7), _raw_dmc("cartpole", "swingup", 7)
    env.reset()
    raw.reset()
    for a in np.linspace(-1, 1, 5):  # exactly representable in float32
        obs, r, _, _, info = env.step(np.array([a], dtype=np.float32))
        steps = [raw.step([a]) for _ in range(2)]
        assert r == pytest.approx(sum(ts.reward for ts in steps)) and info["env_steps"] == 2
        np.testing.assert_array_equal(obs, _flat(steps[-1].observation))
    assert info["episode_env_steps"] == 10


def test_repeat_stops_early_on_termination():
    push = np.array([0.4], dtype=np.float32)
    native = make_env("gym:InvertedPendulum-v5", 1).native_action(push)  # native bounds ±3
    raw = gym.make("InvertedPendulum-v5")
    raw.reset(seed=1)
    frames = 0
    while True:  # a constant push topples the pole after a few frames
        frames += 1
        _, _, terminated, truncated, _ = raw.step(native)
        if terminated or truncated:
            break
    assert terminated and frames >= 3
    k = frames - 1  # so the termination falls inside the second repeat
    env = make_env("gym:InvertedPendulum-v5", 1, action_repeat=k)
    env.reset()
    calls, terminated = [], False
    while not terminated:
        _, _, terminated, truncated, info = env.step(push)
        calls.append(info["env_steps"])
        assert not truncated
    assert calls == [k, 1] and info["episode_env_steps"] == frames


# --------------------------------------------------------------------------- episodes
def test_dmc_500_agent_steps_then_truncated_with_real_final_obs():
    env, raw = make_env("dmc:cartpole-swingup", 2), _raw_dmc("cartpole", "swingup", 2)
    reset_obs, info = env.reset()
    raw.reset()
    assert info["env_steps"] == 0 and info["episode_env_steps"] == 0
    a = np.array([0.5], dtype=np.float32)
    for t in range(1, 501):
        obs, _, terminated, truncated, info = env.step(a)
        assert not terminated and truncated == (t == 500)
    for _ in range(1000):
        ts = raw.step([0.5])
    assert ts.last()
    assert info["episode_env_steps"] == 1000 and info["env_steps"] == 2
    np.testing.assert_array_equal(obs, _flat(ts.observation))  # the real final observation
    assert not np.allclose(obs, reset_obs)
    with pytest.raises(RuntimeError):
        env.step(a)
    assert not np.allclose(env.reset()[0], obs)
    assert episode_agent_steps(env) == 500


def test_every_dm_control_task_is_reachable():
    from dm_control import suite
    names = [r["name"] for r in list_envs("dmc")]
    assert names == [f"dmc:{d}-{t}" for d, t in suite.ALL_TASKS]  # e.g. ball_in_cup-catch
    first_of_domain = {n.partition("-")[0]: n for n in reversed(names)}.values()
    # one task per domain (loading all 51 takes ~10 s), plus quadruped-escape, which needs the
    # headless GL fix; lqr (±1e10 bounds, infinite dm_control time limit) is among the domains.
    for name in sorted(first_of_domain) + ["dmc:quadruped-escape"]:
        env = make_env(name, 0)
        obs, _ = env.reset()
        obs2, *_ = env.step(env.action_space.sample())
        assert obs.shape == obs2.shape == env.observation_space.shape, name
        assert np.all(np.isfinite(obs2)), name


# --------------------------------------------------------------------------- seeding
@pytest.mark.parametrize("name", ["dmc:cartpole-swingup", "gym:Hopper-v5"])
def test_seeding_determinism(name):
    def rollout(seed, reset_seed=None):
        env = make_env(name, seed)
        out = [env.reset(seed=reset_seed)[0]]
        for _ in range(10):
            out.append(env.step(np.full(env.action_space.shape, 0.3, np.float32))[0])
        return np.stack(out), env.action_space.sample()

    (a, act_a), (b, act_b), (c, _) = rollout(11), rollout(11), rollout(12)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(act_a, act_b)
    assert not np.allclose(a[0], c[0])
    np.testing.assert_array_equal(rollout(12, reset_seed=11)[0], a)  # reset(seed=) reseeds
    env = make_env(name, 0)
    first = env.reset(seed=4)[0]
    env.step(env.action_space.sample())
    np.testing.assert_array_equal(env.reset(seed=4)[0], first)
    assert not np.allclose(env.reset()[0], first)  # no seed: the RNG moves on


# --------------------------------------------------------------------------- names and errors
def test_unknown_names_raise_with_suggestions():
    with pytest.raises(ValueError, match="dmc:cartpole-swingupp") as err:
        make_env("dmc:cartpole-swingupp", 0)
    assert "dmc:cartpole-swingup" in str(err.value).split("did you mean")[1]
    with pytest.raises(ValueError, match="gym:HalfCheetah-v5"):
        make_env("gym:HalfCheeta-v5", 0)
    with pytest.raises(ValueError, match="ball_in_cup-catch"):
        make_env("dmc:ball-in-cup-catch", 0)
    with pytest.raises(ValueError) as err:
        make_env("mujoco:Hopper-v5", 0)
    assert "mujoco:Hopper-v5" in str(err.value) and all(f"{p}:" in str(err.value)
                                                         for p in envs.PREFIXES)
    with pytest.raises(ValueError, match="Box"):
        make_env("gym:CartPole-v1", 0)


def test_list_envs_contents():
    rows = list_envs()
    names = {r["name"] for r in rows}
    assert {"dmc:dog-run", "gym:HalfCheetah-v5", "gym:Pendulum-v1", "myo:key-turn-hard",
            "hb:h1-run-v0", "ms:PickCube-v1"} <= names
    assert all(r["available"] for r in rows if r["suite"] in ("dmc", "gym"))
    assert {r["suite"] for r in rows} == set(envs.PREFIXES)


@pytest.mark.parametrize("prefix, name, module, expect", [
    ("myo", "myo:key-turn-hard", "myosuite", "pip install myosuite==3.0.0"),
    ("ms", "ms:PickCube-v1", "mani_skill", "pip install mani-skill"),
    ("hb", "hb:h1-run-v0", "humanoid_bench", "source repository"),
])
def test_missing_optional_suite_says_how_to_install(monkeypatch, prefix, name, module, expect):
    monkeypatch.setitem(sys.modules, module, None)  # make the import fail even if installed
    with pytest.raises(ImportError, match=expect):
        make_env(name, 0)
    assert not any(r["available"] for r in list_envs(prefix))


# --------------------------------------------------------------------------- horizons
def test_discount_heuristic_and_episode_length():
    assert discount_heuristic(500) == pytest.approx(0.99)
    assert discount_heuristic(1000) == pytest.approx(0.995)
    assert discount_heuristic(50) == pytest.approx(0.95)
    assert discount_heuristic(100_000) == pytest.approx(0.995)
    assert episode_agent_steps(make_env("gym:Hopper-v5", 0)) == 1000
    assert episode_agent_steps(gym.make("Hopper-v5")) == 1000  # a plain Gymnasium env too
    assert episode_agent_steps(make_env("gym:Hopper-v5", 0, action_repeat=3)) == 334
    assert episode_agent_steps(make_env("dmc:cartpole-swingup", 0, action_repeat=3)) == 334
    with pytest.raises(ValueError):
        discount_heuristic(0)


# --------------------------------------------------------------------------- MyoSuite (optional)
@pytest.mark.parametrize("name, dims", [("myo:key-turn-hard", (93, 39)),
                                        ("myo:myoHandPenTwirlRandom-v0", (83, 39))])
def test_myosuite_paper_tasks(name, dims):
    pytest.importorskip("myosuite")
    env = make_env(name, 0)
    obs, _ = env.reset()
    assert (obs.shape[0], env.action_space.shape[0]) == dims and obs.dtype == np.float32
    assert episode_agent_steps(env) == 50
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["env_steps"] == 2 and info["success"] in (0.0, 1.0)


# ------------------------------------------------------------------ the ecosystem's own checkers
SUITE_ENVS = ["dmc:cartpole-swingup", "gym:Pendulum-v1", "gym:HalfCheetah-v5"]


@pytest.mark.parametrize("name", SUITE_ENVS)
def test_gymnasium_check_env_passes_and_the_spec_rebuilds_the_env(name):
    from gymnasium.utils.env_checker import check_env

    env = make_env(name, seed=0)
    check_env(env, skip_render_check=True)  # raises on any violation of the Env API
    if name.startswith("gym:"):  # the spec records RoserEnv's arguments, so gymnasium can rebuild it
        rebuilt = gym.make(env.spec)
        assert type(rebuilt) is type(env) and rebuilt.get_wrapper_attr("action_repeat") == env.action_repeat
        assert rebuilt.observation_space == env.observation_space


@pytest.mark.parametrize("name", SUITE_ENVS)
def test_stable_baselines3_check_env_passes(name):
    sb3_env_checker = pytest.importorskip(
        "stable_baselines3.common.env_checker",
        reason="stable-baselines3 is not installed (extra 'bench'; the lead pins stable-baselines3==2.9.2)")
    sb3_env_checker.check_env(make_env(name, seed=0), warn=True, skip_render_check=True)


def test_wrapped_observation_bounds_keep_the_inner_envs_bounds():
    env = make_env("gym:Pendulum-v1", seed=0)
    inner = gym.make("Pendulum-v1").observation_space  # [cos, sin, angular velocity]
    np.testing.assert_array_equal(env.observation_space.low, np.array([-1.0, -1.0, -8.0], np.float32))
    np.testing.assert_array_equal(env.observation_space.high, inner.high.astype(np.float32))
    dmc = make_env("dmc:cartpole-swingup", seed=0).observation_space  # DMC specs carry no bounds
    assert not dmc.is_bounded("below") and not dmc.is_bounded("above")
