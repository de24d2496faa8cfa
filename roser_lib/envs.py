"""Environments behind one name: ``make_env("dmc:dog-run", seed)`` (spec §1).

Why this module exists: every algorithm in the book sees the same contract, whatever the suite:
a ``gymnasium.Env`` with a flat float32 ``Box`` observation, a ``Box(-1, 1)`` action space, action
repeat done here (rewards summed, early stop on termination), and two step units in ``info``
(``env_steps`` = simulator frames in this call, ``episode_env_steps`` = frames since reset), plus
``info["success"]`` where the task defines one.  Agent code then never branches on the suite.

Names are ``<prefix>:<id>``:

* ``dmc:<domain>-<task>``: every ``dm_control.suite.ALL_TASKS`` entry, split on the FIRST ``-``
  (domains and tasks may contain ``_``: ``dmc:ball_in_cup-catch``, ``dmc:acrobot-swingup_sparse``).
  A small hand-written adapter (no shimmy): the observation dict is flattened in the task's
  observation-spec key order (scalars become length 1) with precomputed slices.  1000 frames per
  episode (500 agent steps at the default repeat 2); episodes end by truncation only, never
  termination (spec §1).  Deviations, stated here: ``lqr`` tasks have an infinite dm_control time
  limit and a goal-reached termination; both are mapped to the same 1000-frame truncation rule, and
  their ±1e10 action bounds are not rescaled (a dimension whose bound is non-finite or larger than
  1e6 passes the [-1, 1] action through unchanged).  ``quadruped-escape`` asks for a GL context in
  ``initialize_episode``; when no context can be made (``MUJOCO_GL=disable``) the adapter makes that
  physics report none, which is what dm_control sees when it never rendered.
* ``gym:<id>``: any Gymnasium id with a Box action space (MuJoCo ``-v5``, ``Pendulum-v1``, ...);
  the env's own TimeLimit, terminations pass through; repeat 1 by default.
* Optional suites (ImportError with the install command when missing):

  - ``myo:<id>`` MyoSuite (``pip install myosuite==3.0.0``; aliases ``myo:key-turn-hard`` =
    ``myoHandKeyTurnRandom-v0``, ``myo:pen-twirl-hard`` = ``myoHandPenTwirlRandom-v0``).
    Checked in a throwaway venv: myosuite 3.0.0 installs beside gymnasium 1.2.3 / mujoco 4.0.1,
    ships its models (package ``myo-sim``) and runs with no network (checked under
    ``unshare -n``).  Dims match the paper: key turn 93/39, pen twirl 83/39.  Success key is
    ``solved`` (mapped to ``info["success"]``); pen twirl terminates when the pen drops (passed
    through).  Registered time limits are 200 (key turn) and 50 (pen twirl) frames; the paper uses
    100 frames for MyoSuite, so ``myo:`` defaults to ``max_episode_steps=100`` (50 agent steps at
    repeat 2); pass ``max_episode_steps=`` to override.
  - ``hb:<id>`` HumanoidBench (e.g. ``hb:h1-run-v0``): not on PyPI; install from its source
    repository.  Repeat 2, its own time limit.  Untested here (package not installable offline).
  - ``ms:<id>`` ManiSkill (``pip install mani-skill``).  Found from the 3.0.1 wheel's metadata (not
    installed): it needs ``sapien>=3`` (a 50 MB binary wheel), ``torch`` via
    ``pytorch_kinematics==0.7.6``, ``mplib``, ``huggingface_hub`` and more.  The Panda robot assets
    ship in the wheel, so ``PickCube-v1`` should run offline (CPU sim, ``render_backend="none"``),
    but ``TurnFaucet-v1`` declares ``asset_download_ids=["partnet_mobility_faucet"]`` (a runtime
    download) and offers only sparse reward; ManiSkill 3 has no ``LiftCube`` (a ManiSkill 2 task).
    Defaults: ``obs_mode="state"``, ``pd_ee_delta_pos`` control (``pd_ee_delta_pose`` for
    TurnFaucet, the paper's 4/4/7 action dims), 200-frame episodes (the paper's table),
    success-terminations ignored (episodes end by time limit, as the paper's success-rate protocol
    assumes).  Untested here.

Seeding: ``make_env(name, seed)`` seeds the action/observation spaces at once and the env's RNG at
the first ``reset()`` that gives no seed; ``reset(seed=s)`` reseeds as Gymnasium specifies (for
DMC: a fresh task ``RandomState(s)``, so the same seed gives the same initial state).
"""
from __future__ import annotations

import difflib
import importlib
import importlib.util
import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

PREFIXES = ("dmc", "gym", "myo", "hb", "ms")
DEFAULT_ACTION_REPEAT = {"dmc": 2, "gym": 1, "myo": 2, "hb": 2, "ms": 2}
DMC_EPISODE_FRAMES = 1000
_UNBOUNDED = 1e6  # |action bound| above this counts as "no bound" (dm_control lqr uses 1e10)

_OPTIONAL = {  # prefix -> (module to import, how to install, default gym.make kwargs)
    "myo": ("myosuite", "pip install myosuite==3.0.0", {"max_episode_steps": 100}),
    "hb": ("humanoid_bench",
           "HumanoidBench is not on PyPI: clone its source repository "
           "(carlosferrazza/humanoid-bench on GitHub) and run `pip install -e .` inside it", {}),
    "ms": ("mani_skill.envs", "pip install mani-skill", {}),
}
_ALIASES = {
    "myo": {"key-turn-hard": "myoHandKeyTurnRandom-v0",
            "pen-twirl-hard": "myoHandPenTwirlRandom-v0"},
    "ms": {"lift-cube": "LiftCube-v1", "pick-cube": "PickCube-v1", "turn-faucet": "TurnFaucet-v1",
           "LiftCube": "LiftCube-v1", "PickCube": "PickCube-v1", "TurnFaucet": "TurnFaucet-v1"},
    "hb": {},
}
# Paper tasks of the optional suites (appendix "Environments"), listed even when not installed.
_PAPER_IDS = {
    "myo": ["myoHandKeyTurnRandom-v0", "myoHandPenTwirlRandom-v0"],
    "hb": ["h1-balance_simple-v0", "h1-balance_hard-v0", "h1-run-v0", "h1-hurdle-v0", "h1-reach-v0",
           "h1-sit_hard-v0", "h1-slide-v0", "h1hand-bookshelf_simple-v0", "h1-basketball-v0",
           "h1-door-v0", "h1hand-spoon-v0"],
    "ms": ["LiftCube-v1", "PickCube-v1", "TurnFaucet-v1"],
}
_GYM_CLASSIC_CONTINUOUS = ("Pendulum-v1", "MountainCarContinuous-v0")


# ----------------------------------------------------------------------------- observations
class _Flattener:
    """Dict of arrays -> one float32 vector; key order and slices fixed once at construction."""

    def __init__(self, shapes):
        self.slices, start = [], 0
        for key, shape in shapes.items():
            size = int(np.prod(shape, dtype=np.int64))
            self.slices.append((key, start, start + size, len(shape) > 1))
            start += size
        self.dim = start

    def __call__(self, obs):
        out = np.empty(self.dim, dtype=np.float32)
        for key, a, b, multi in self.slices:
            out[a:b] = obs[key].ravel() if multi else obs[key]
        return out


def _to_float32(obs):
    return np.asarray(obs, dtype=np.float32)


def _flat_box(parts, dim):
    """One float32 Box over the flattened ``parts`` that keeps their bounds (infinite where a part
    is not a Box, or its bound does not fit float32)."""
    lows, highs = [], []
    for part in parts:
        size = int(np.prod(part.shape, dtype=np.int64))
        if isinstance(part, spaces.Box):
            lows.append(np.asarray(part.low, dtype=np.float64).reshape(-1))
            highs.append(np.asarray(part.high, dtype=np.float64).reshape(-1))
        else:
            lows.append(np.full(size, -np.inf))
            highs.append(np.full(size, np.inf))
    low, high = np.concatenate(lows), np.concatenate(highs)
    big = np.finfo(np.float32).max
    low = np.where(np.abs(low) > big, -np.inf, low).astype(np.float32)
    high = np.where(np.abs(high) > big, np.inf, high).astype(np.float32)
    assert low.shape == (dim,), (low.shape, dim)
    return spaces.Box(low, high, (dim,), np.float32)


# ----------------------------------------------------------------------------- dm_control
class DMCEnv(gym.Env):
    """Minimal dm_control -> Gymnasium adapter: native actions, one frame a step, truncation."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, domain, task, seed=None, max_frames=DMC_EPISODE_FRAMES, render_mode=None):
        from dm_control import suite
        self._env = suite.load(domain, task, task_kwargs={"random": seed})
        self._physics = self._env.physics
        if domain == "quadruped":
            _no_gl_contexts_if_headless(self._physics)
        self._flatten = _Flattener({k: v.shape for k, v in self._env.observation_spec().items()})
        aspec = self._env.action_spec()
        self.action_space = spaces.Box(aspec.minimum.astype(np.float64),
                                       aspec.maximum.astype(np.float64), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self._flatten.dim,), np.float32)
        self.max_frames, self.render_mode = int(max_frames), render_mode
        self._frames, self._done = 0, True

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:  # same seed -> same task RandomState -> same initial state
            self._env.task._random = np.random.RandomState(seed)
        self._frames, self._done = 0, False
        return self._flatten(self._env.reset().observation), {}

    def step(self, action):
        if self._done:
            raise RuntimeError("DMCEnv.step() after the episode ended: call reset() first")
        ts = self._env.step(action)
        self._frames += 1
        truncated = self._done = ts.last() or self._frames >= self.max_frames
        return self._flatten(ts.observation), ts.reward or 0.0, False, truncated, {}

    def render(self):
        return self._physics.render(height=240, width=320, camera_id=0)


def _no_gl_contexts_if_headless(physics):
    """quadruped-escape re-uploads its height field to ``physics.contexts`` at reset, which raises
    when MuJoCo cannot render (``MUJOCO_GL=disable``, no display).  Give that one physics object a
    class whose ``contexts`` is None when no context can be made, as if it had never rendered."""
    cls = type(physics)
    original = cls.contexts.fget

    def contexts(self):
        try:
            return original(self)
        except Exception:  # dm_control raises RuntimeError / backend-specific errors
            return None

    physics.__class__ = type(cls.__name__, (cls,), {"contexts": property(contexts)})


# ----------------------------------------------------------------------------- the wrapper
class RoserEnv(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Action rescaling to [-1, 1], action repeat, float32 observations and step counts (§1).

    ``RecordConstructorArgs`` records the constructor arguments in the env spec, so that
    ``gymnasium.make(env.spec)`` (and gymnasium's ``check_env``) can rebuild the wrapped env.
    The observation space keeps the inner env's bounds (Pendulum's are finite), flattened.
    """

    def __init__(self, env, name, action_repeat, seed=None, max_episode_frames=None):
        gym.utils.RecordConstructorArgs.__init__(self, name=name, action_repeat=action_repeat, seed=seed,
                                                 max_episode_frames=max_episode_frames)
        super().__init__(env)
        if not isinstance(env.action_space, spaces.Box):
            raise ValueError(f"{name!r} has action space {env.action_space}; roser_lib needs a "
                             "continuous Box action space")
        if int(action_repeat) < 1:
            raise ValueError(f"action_repeat must be >= 1, got {action_repeat!r}")
        self.name, self.action_repeat = name, int(action_repeat)
        self.max_episode_frames = max_episode_frames
        low = env.action_space.low.astype(np.float64)
        high = env.action_space.high.astype(np.float64)
        bounded = np.isfinite(low) & np.isfinite(high) & (np.maximum(-low, high) < _UNBOUNDED)
        self._scale = np.where(bounded, (high - low) / 2.0, 1.0)
        self._bias = np.where(bounded, (high + low) / 2.0, 0.0)
        self._identity = bool(np.all(self._scale == 1.0) and np.all(self._bias == 0.0))
        self._act_dtype = env.action_space.dtype
        self.action_space = spaces.Box(-1.0, 1.0, env.action_space.shape, np.float32)
        obs_space = env.observation_space
        if isinstance(obs_space, spaces.Dict):
            self._obs_fn = _Flattener({k: s.shape for k, s in obs_space.spaces.items()})
            self.observation_space = _flat_box(list(obs_space.spaces.values()), self._obs_fn.dim)
        elif isinstance(obs_space, spaces.Box):
            self._obs_fn = None if obs_space.dtype == np.float32 else _to_float32
            self.observation_space = _flat_box([obs_space], int(np.prod(obs_space.shape)))
        else:
            raise ValueError(f"{name!r} has observation space {obs_space}; need Box or Dict")
        self._episode_frames = 0
        self._pending_seed = seed
        if seed is not None:
            self.action_space.seed(seed)
            self.observation_space.seed(seed)

    def native_action(self, action):
        """Map an action in [-1, 1] linearly onto the env's own bounds (-1 -> low, +1 -> high)."""
        a = np.asarray(action, dtype=np.float64).clip(-1.0, 1.0)
        if not self._identity:
            a = a * self._scale + self._bias
        return a.astype(self._act_dtype, copy=False)

    def _obs(self, obs):
        if self._obs_fn is not None:
            obs = self._obs_fn(obs)
        return obs if obs.ndim == 1 else obs.reshape(-1)

    def reset(self, *, seed=None, options=None):
        if seed is None:
            seed, self._pending_seed = self._pending_seed, None
        else:
            self._pending_seed = None
        obs, info = self.env.reset(seed=seed, options=options)
        self._episode_frames = 0
        info = dict(info, env_steps=0, episode_env_steps=0)
        _success(info)
        return self._obs(obs), info

    def step(self, action):
        a = self.native_action(action)
        total, frames, env = 0.0, 0, self.env
        for _ in range(self.action_repeat):
            obs, reward, terminated, truncated, info = env.step(a)
            total += float(reward)
            frames += 1
            if terminated or truncated:
                break
        self._episode_frames += frames
        info["env_steps"] = frames
        info["episode_env_steps"] = self._episode_frames
        _success(info)
        return self._obs(obs), total, bool(terminated), bool(truncated), info


def _success(info):
    key = "success" if "success" in info else "solved" if "solved" in info else None
    if key is not None:
        info["success"] = float(np.asarray(info[key]).any())


# ----------------------------------------------------------------------------- names
def _dmc_tasks():
    from dm_control import suite
    return {f"{d}-{t}": (d, t) for d, t in suite.ALL_TASKS}


def _gym_known():
    mujoco = [k for k, s in gym.registry.items()
              if k.endswith("-v5") and str(s.entry_point).startswith("gymnasium.envs.mujoco")]
    return sorted(mujoco) + list(_GYM_CLASSIC_CONTINUOUS)


def list_envs(suite=None):
    """Known names as rows ``{"name", "suite", "available"}`` (``pandas.DataFrame(list_envs())``).

    ``gym:`` also accepts any other id registered in Gymnasium; optional suites are listed with
    ``available`` telling whether their package is importable.
    """
    rows = [{"name": f"dmc:{n}", "suite": "dmc", "available": True} for n in _dmc_tasks()]
    rows += [{"name": f"gym:{n}", "suite": "gym", "available": True} for n in _gym_known()]
    for prefix, ids in _PAPER_IDS.items():
        ok = _available(prefix)
        names = ids + [a for a in _ALIASES[prefix] if "-" in a]
        rows += [{"name": f"{prefix}:{n}", "suite": prefix, "available": ok} for n in names]
    if suite is not None:
        if suite not in PREFIXES:
            raise ValueError(f"unknown suite {suite!r}; valid suites: {', '.join(PREFIXES)}")
        rows = [r for r in rows if r["suite"] == suite]
    return rows


def _available(prefix):
    module = _OPTIONAL[prefix][0].split(".")[0]
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def _unknown(name, candidates):
    close = difflib.get_close_matches(name, list(dict.fromkeys(candidates)), n=5, cutoff=0.5)
    hint = f"; did you mean: {', '.join(close)}?" if close else "; see roser_lib.envs.list_envs()"
    return ValueError(f"unknown environment {name!r}{hint}")


def _import_optional(prefix):
    module, how, _ = _OPTIONAL[prefix]
    try:
        importlib.import_module(module)
    except ImportError as err:
        raise ImportError(f"'{prefix}:' environments need the package {module.split('.')[0]!r}, "
                          f"which is not importable ({err}). Install it with: {how}") from err


# ----------------------------------------------------------------------------- public API
def make_env(name, seed=None, action_repeat=None, **kwargs):
    """Build ``name`` (``"dmc:cartpole-swingup"``, ``"gym:HalfCheetah-v5"``, ``"myo:..."``, ...).

    ``action_repeat`` defaults per suite (DMC 2, Gym 1, MyoSuite/HumanoidBench/ManiSkill 2).
    Extra keyword arguments go to ``gym.make`` (non-DMC) or ``DMCEnv`` (``render_mode``).
    Raises ValueError for unknown names (with close matches) and ImportError for missing suites.
    """
    prefix, sep, ident = str(name).partition(":")
    if not sep or prefix not in PREFIXES:
        close = difflib.get_close_matches(str(name), [r["name"] for r in list_envs()], n=3,
                                          cutoff=0.4)
        raise ValueError(f"unknown environment prefix in {name!r}; valid prefixes: "
                         + ", ".join(f"{p}:" for p in PREFIXES)
                         + (f" (close names: {', '.join(close)})" if close else ""))
    repeat = DEFAULT_ACTION_REPEAT[prefix] if action_repeat is None else action_repeat
    if prefix == "dmc":
        tasks = _dmc_tasks()
        if ident not in tasks:
            raise _unknown(name, [f"dmc:{n}" for n in tasks])
        env = DMCEnv(*tasks[ident], seed=seed, **kwargs)
        return RoserEnv(env, name, repeat, seed, max_episode_frames=env.max_frames)
    if prefix != "gym":
        _import_optional(prefix)
        ident = _ALIASES[prefix].get(ident, ident)
        kwargs = {**_OPTIONAL[prefix][2], **kwargs}
        if prefix == "ms":
            control = "pd_ee_delta_pose" if "Faucet" in ident else "pd_ee_delta_pos"
            kwargs = {"obs_mode": "state", "render_backend": "none", "max_episode_steps": 200,
                      "control_mode": control, **kwargs}
    if ident not in gym.registry:
        raise _unknown(name, [f"{prefix}:{k}" for k in gym.registry]
                       + [r["name"] for r in list_envs()])
    env = gym.make(ident, disable_env_checker=True, **kwargs)
    if prefix == "ms":
        from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper
        env = CPUGymWrapper(env, ignore_terminations=True)
    limit = kwargs.get("max_episode_steps") or (env.spec.max_episode_steps if env.spec else None)
    return RoserEnv(env, name, repeat, seed, max_episode_frames=limit)


def episode_agent_steps(env):
    """Episode length in agent steps: ceil(frames per episode / action repeat) (DMC: 500)."""
    try:
        frames = env.get_wrapper_attr("max_episode_frames")
        repeat = env.get_wrapper_attr("action_repeat")
    except AttributeError:
        frames, repeat = (env.spec.max_episode_steps if env.spec else None), 1
    if not frames:
        raise ValueError(f"{env} has no time limit, so its episode length is unknown")
    return math.ceil(frames / repeat)


def discount_heuristic(episode_length):
    """TD-MPC2's γ = clip((L/5 − 1)/(L/5), 0.95, 0.995), L in agent steps (spec §1)."""
    if episode_length <= 0:
        raise ValueError(f"episode_length must be positive, got {episode_length!r}")
    horizon = episode_length / 5.0
    return float(np.clip((horizon - 1.0) / horizon, 0.95, 0.995))
