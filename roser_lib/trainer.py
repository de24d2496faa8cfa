"""The training loop: acting, replay, updates, evaluation, logging, checkpoint and resume.

Seed vectorisation: ``train(cfg, out_dir, seeds=[0, 1, 2, 3, 4])`` trains K seeds of one config in
one process (one :class:`~roser_lib.agent.Agent` with K members, one replay buffer with a K axis,
K environments that step together). Seed ``s`` writes ``out_dir/seed{s}/`` exactly as a single run
writes its folder (``config.json`` with ``run.seed = s``, ``log.csv`` with its own seed column,
``manifest.json``), so the sweep, the reports and the chapters cannot tell the difference.
``seeds=None`` is one run of ``cfg.run.seed`` written to ``out_dir`` itself, through the same code
with K = 1. A K-seed run equals K single runs of the same seeds (on CPU, update by update to float
rounding, which a long run amplifies, and a prioritised draw at a CDF boundary can turn into a
different batch: ``tests/test_vectorised.py``). Each seed's state and folder files are ``roser_lib.run_seeds``, the
evaluation ``roser_lib.evaluation``; this module is the loop, its checkpoints and reading runs back.

Numbered details (the book's implementation-details boxes cite these):

1. Step units. ``t`` counts agent steps (policy decisions); env steps (simulator frames) are
   summed from ``info["env_steps"]``, per seed. Every log row carries both.
2. Warm-up. The first ``agent.warmup_steps`` actions are uniform in [-1, 1] (from the seed's own
   numpy RNG); learning starts after.
3. RSNorm sees exactly the observations the agent acts on in training (warm-up included).
4. Truncation vs termination. The buffer stores both flags; only termination stops bootstrapping,
   and a truncated transition keeps the real final observation as ``next_obs``.
5. R schedule. Every ``rep.update_every`` agent steps after warm-up: hard target copy, then a burst
   of ``rep.update_every * rep.replay_ratio`` encoder updates (the paper: 250 x 1), then
   ``agent.replay_ratio`` RL updates per step.
6. Evaluation. Deterministic policy (``tanh(mean)``) on a separate env per seed whose episode ``k``
   of evaluation ``i`` is reset with seed ``seed + 10_000 + i * eval_episodes + k``.
7. Resume. Checkpoints are written at the first *safe point* after every ``run.checkpoint_every``
   agent steps or ``run.checkpoint_minutes`` of wall time, and when SIGINT/SIGTERM asks to stop: a step at which every seed's episode has just ended (every step that ends a DMC
   episode; with K > 1 on tasks that terminate early, only when all seeds end together), before
   the next reset seeds are drawn. Training episodes are reset with seeds drawn from each seed's
   own RNG, so a resumed run repeats the uninterrupted one exactly on CPU. A K-seed run keeps one
   checkpoint, ``out_dir/checkpoint.pt``, holding all K members. Checkpoints hold plain data only
   (tensors, numbers, strings, lists, dicts) and are read with ``weights_only=True`` onto the CPU,
   then copied to the device (RNG states stay CPU byte tensors, as ``set_state`` requires). Wall
   and CPU time accumulate over the segments of a resumed run (``manifest.json``: ``wall_time_s``,
   ``cpu_time_s``, ``segments``; for K seeds the time of the whole process, ``vectorised_seeds``).
8. A seed that diverges (a non-finite action, loss, Q value or return, or a simulator failure) is
   *retired* when K > 1: its ``failed.json`` is written at once, nothing more is logged or evaluated
   for it, its env idles, and its replay priorities are held finite (``Agent.retire``). Members share
   no state, so the other seeds' runs are bit-identical to the run without the divergence
   (``tests/test_retire.py``); they finish with manifests, then :class:`~roser_lib.safety.
   SeedsDiverged` (exit 3) names what failed. A resumed run keeps a seed retired whose folder holds
   ``failed.json`` of the same config. With K = 1 a divergence stops the run, as it always did.
"""
from __future__ import annotations

import os
import random
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from .agent import Agent, check_seeds, resolve_device
from .config import Config, validate
from .envs import discount_heuristic, episode_agent_steps, make_env
# evaluate and LOG_COLUMNS are re-exported: chapters, exercises and tests import them from here
from .evaluation import evaluate, evaluate_members  # noqa: F401
from .locks import RunLock
from .policy import load_agent, save_agent
from . import rundir
from .rundir import (AGENT, FAILED, LOG_COLUMNS, RunFolderError, check_finished, prepare_run_folder,  # noqa: F401
                     read_config, read_json, read_log, write_failed)
from .run_seeds import (LogRows, SeedState, close_logs, failed_here, open_logs, run_folders, seed_config, step_envs,
                        write_configs, write_logs, write_manifests)
from .safety import (CheckpointClock, DivergedError, Interrupted, SeedsDiverged, StopSignals, nonfinite_members,
                     nonfinite_rows)

CHECKPOINT = "checkpoint.pt"


@dataclass
class Run:
    """What :func:`train` returns: the config, the long-format log and the trained agent.

    For a K-seed run every seed's Run shares the one K-member agent; ``extra["member"]`` is this
    seed's row in it."""

    config: Config
    log: pd.DataFrame
    agent: Agent
    out_dir: Path | None = None
    wall_time_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def metric(self, name: str) -> pd.DataFrame:
        return self.log[self.log.metric == name]


def progress_disabled() -> bool:
    """tqdm ignores TQDM_DISABLE whenever ``disable=`` is passed, so honour it here (builds set it)."""
    return os.environ.get("TQDM_DISABLE", "").strip().lower() in {"1", "true", "yes", "on"}


def seed_everything(seed: int) -> None:
    """Seed the global RNGs. Training draws nothing from them (every stream is per seed), this only
    makes any other use repeatable."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


# ------------------------------------------------------------------ checkpoints
def load_checkpoint(path: Path, configs: list[Config], seeds: list[int]) -> dict:
    """Read a trainer checkpoint with :func:`roser_lib.rundir.load_checkpoint` (CPU,
    ``weights_only=True``, the project's format tag) and check that it belongs to these configs
    and seeds. The caller copies tensors to the device (module/optimiser ``load_state_dict`` do);
    RNG states stay on the CPU, which is what ``torch.set_rng_state`` needs."""
    try:
        ckpt = rundir.load_checkpoint(path)
        saved_configs, saved_seeds = ckpt["configs"], ckpt["seeds"]
    except (ValueError, KeyError) as err:  # truncated, corrupt, old or foreign file: say which and what to do
        raise ValueError(f"{path} is not a readable roser_lib checkpoint ({type(err).__name__}: "
                         f"{err})") from err
    if list(saved_seeds) != list(seeds):
        raise ValueError(f"{path} was written for seeds {list(saved_seeds)}, not {list(seeds)}: a checkpoint "
                         f"resumes only the seeds it was written with (sweep: the same --seeds; other seeds "
                         f"of the cell need another --root), or use another --out or resume=False")
    if saved_configs != [c.to_dict() for c in configs]:
        raise ValueError(f"{path} was written by a different config; use another --out or resume=False")
    return ckpt


def _metric_rows(metrics: dict[str, torch.Tensor]) -> dict[str, list[float]]:
    """Every metric as one float per seed, with one device->host transfer."""
    if not metrics:
        return {}
    names = list(metrics)
    values = torch.stack([metrics[n].detach().to("cpu", torch.float64) for n in names]).tolist()
    return dict(zip(names, values))


# A stop signal waits at most this many agent steps for a safe point (always found within one DMC
# episode); past it the run stops without a new checkpoint and resumes from the previous one.
STOP_WAIT_STEPS = 1_000


def train(config: Config, out_dir: str | Path | None = None, resume: bool = True, progress: bool = True,
          seeds: list[int] | None = None, force: bool = False, _interrupt_at: int | None = None) -> Run | list[Run]:
    """Train as ``config`` says and return a :class:`Run` (``seeds=None``) or one Run per seed.

    The config is validated first (:func:`roser_lib.config.validate`). With ``out_dir``, each run
    folder is locked (:class:`roser_lib.locks.RunLock`) and checked (:func:`roser_lib.rundir.
    prepare_run_folder`): a finished run of the same config is skipped (its Run is loaded back,
    ``extra["skipped"]``); a run of another config, or a failed one, is refused unless
    ``force=True`` deletes it first. While training: ``log.csv`` grows every ``run.log_every``
    steps; a non-finite loss, Q value, action or return stops the run with :class:`~roser_lib.
    safety.DivergedError` and ``failed.json`` (no manifest); SIGINT/SIGTERM write a checkpoint at
    the next safe point and raise :class:`~roser_lib.safety.Interrupted` (exit code 130/143);
    checkpoints also follow ``run.checkpoint_minutes``. A finished run keeps ``agent.pt``
    (:func:`roser_lib.policy.load_agent`).
    """
    validate(config)
    single = seeds is None
    seed_list = check_seeds([config.run.seed] if single else seeds)
    if out_dir is None:
        return _train(config, None, resume, progress, seeds, _interrupt_at, StopSignals(enabled=False))
    out = Path(out_dir)
    folders = run_folders(out, seed_list, single)
    configs = [seed_config(config, s) for s in seed_list]
    with ExitStack() as stack:
        for folder in folders:  # one writer per run folder (a sweep locks the cell above them)
            stack.enter_context(RunLock(folder))
        if force:
            (out / CHECKPOINT).unlink(missing_ok=True)
        # A K-seed run that retired a diverged seed resumes with it retired (failed.json, same config)
        resumable = resume and not force and not single and (out / CHECKPOINT).exists()
        states = ["retired" if resumable and failed_here(f, c) else prepare_run_folder(f, c, force=force, resume=resume)
                  for f, c in zip(folders, configs)]
        if all(state == "retired" for state in states):
            prepare_run_folder(folders[0], configs[0])  # raises: every seed of it failed
        if all(state == "finished" for state in states):
            print(f"{out}: a finished run of this config is already there; skipped (force=True / --force retrains it)")
            runs = [finished_run_of(f, c) for f, c in zip(folders, configs)]
            return runs[0] if single else runs
        done = [s for s, state in zip(seed_list, states) if state == "finished"]
        if done:
            raise RunFolderError(f"{out}: seeds {done} already finished there; train only the others "
                                 f"(seeds={[s for s in seed_list if s not in done]}) or pass force=True")
        stop = stack.enter_context(StopSignals())
        try:
            return _train(config, out, resume, progress, seeds, _interrupt_at, stop)
        except SeedsDiverged:  # the diverged seeds wrote failed.json when they were retired
            raise
        except DivergedError as err:
            k = err.details["member"] or 0
            write_failed(folders[k], configs[k], err)
            raise


def finished_run_of(folder: Path, cfg: Config) -> Run:
    """The Run of a finished folder, read back (log checked against the manifest, agent.pt when kept)."""
    log = check_finished(folder)
    agent = load_agent(folder).agent if (folder / AGENT).exists() else None
    wall = read_json(folder / "manifest.json").get("wall_time_s", 0.0)
    return Run(cfg, log, agent, folder, wall, {"skipped": True})


def _train(config: Config, out_dir: Path | None, resume: bool, progress: bool, seeds: list[int] | None,
           _interrupt_at: int | None, stop: StopSignals) -> Run | list[Run]:
    """The training loop of :func:`train` (folders already locked and checked).

    ``seeds=None``: one run of ``config.run.seed``; with ``out_dir`` it writes ``log.csv``,
    ``config.json``, ``manifest.json`` and checkpoints there. ``seeds=[s0, s1, ...]``: the K seeds
    trained together in this process; seed ``s`` writes ``out_dir/seed{s}/`` as a single run
    writes its folder, and the one checkpoint of all K is ``out_dir/checkpoint.pt``. A run resumes
    from its checkpoint when one exists (``resume=True``). ``_interrupt_at`` stops the loop at
    that agent step without final writes; tests use it to simulate a crash.
    """
    cfg = config
    single = seeds is None
    seeds = check_seeds([cfg.run.seed] if single else seeds)
    k = len(seeds)
    out = Path(out_dir) if out_dir is not None else None
    ckpt_path = out / CHECKPOINT if out is not None else None
    device = resolve_device(cfg.run.device)
    if device.type == "cpu" and cfg.run.cpu_threads > 0:
        torch.set_num_threads(cfg.run.cpu_threads)
    seed_everything(seeds[0])
    configs = [seed_config(cfg, s) for s in seeds]
    members = [SeedState(c, folder, make_env(cfg.run.env, c.run.seed, action_repeat=cfg.run.action_repeat),
                     make_env(cfg.run.env, c.run.seed + 10_000, action_repeat=cfg.run.action_repeat),
                     np.random.default_rng(c.run.seed), LogRows(c))
               for c, folder in zip(configs, run_folders(out, seeds, single))]
    env0 = members[0].env
    obs_dim, act_dim = env0.observation_space.shape[0], env0.action_space.shape[0]
    discount = cfg.agent.discount if cfg.agent.discount is not None else discount_heuristic(episode_agent_steps(env0))
    agent = Agent(cfg, obs_dim, act_dim, discount, device, seeds=seeds)
    total = cfg.run.total_agent_steps
    buffer = agent.make_buffer(min(cfg.agent.buffer_size, total))
    t = eval_index = last_ckpt = 0
    prior_wall = prior_cpu = 0.0  # time spent in earlier segments of a resumed run
    segments = 1
    metrics: dict = {}

    if ckpt_path is not None and resume and ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path, configs, seeds)
        agent.load_state_dict(ckpt["agent"])
        buffer.load_state_dict(ckpt["buffer"])
        for m, saved in zip(members, ckpt["members"]):
            m.rng.bit_generator.state = saved["rng"]
            m.env_steps = saved["env_steps"]
            m.log = LogRows(m.cfg, rows=[tuple(r) for r in saved["log_rows"]])
        t, eval_index, last_ckpt = ckpt["t"], ckpt["eval_index"], ckpt["t"]
        metrics = {name: v.to(device) for name, v in ckpt["metrics"].items()}  # latest values, first-seen order
        prior_wall, prior_cpu = ckpt["elapsed_wall_s"], ckpt["elapsed_cpu_s"]
        segments = ckpt["segments"] + 1
        for m, c in zip(members, configs):  # retired before this segment (train() accepted their failed.json)
            m.retired = m.folder is not None and failed_here(m.folder, c)
    retired_errors = {m.cfg.run.seed: read_json(m.folder / FAILED).get("error", "diverged")
                      for m in members if m.retired}
    for i, m in enumerate(members):
        if m.retired:
            agent.retire(i)

    def retire(errors: list[DivergedError]) -> None:
        """Retire each member that diverged: failed.json now, nothing more logged or evaluated for it,
        its env idle. The others train on exactly as before (members share no state). Raises the
        error when no seed is left, or when no single member is to blame."""
        for err in errors:
            if err.details["member"] is None:
                raise err
        for err in errors:
            m = members[err.details["member"]]
            write_logs([m])  # its rows so far, the non-finite one included
            m.retired = True
            agent.retire(err.details["member"])
            retired_errors[m.cfg.run.seed] = str(err)
            if m.folder is not None:
                write_failed(m.folder, m.cfg, err)
            left = [x.cfg.run.seed for x in members if not x.retired]
            if left:
                tqdm.write(f"{err}: seed {m.cfg.run.seed} is retired (failed.json), seeds {left} train on",
                           file=sys.stderr)
        if errors and all(m.retired for m in members):
            raise errors[0]

    write_configs(members)
    open_logs(members)
    clock = CheckpointClock(cfg.run.checkpoint_every, cfg.run.checkpoint_minutes, step=t)

    def checkpoint() -> None:
        rundir.save_checkpoint(ckpt_path, {
            "configs": [c.to_dict() for c in configs], "seeds": seeds, "agent": agent.state_dict(),
            "buffer": buffer.state_dict(), "t": t, "eval_index": eval_index, "segments": segments,
            "members": [{"rng": m.rng.bit_generator.state, "env_steps": m.env_steps, "log_rows": m.log.rows}
                        for m in members],
            "metrics": {name: v.detach().cpu() for name, v in metrics.items()},
            "elapsed_wall_s": prior_wall + time.perf_counter() - start_time,
            "elapsed_cpu_s": prior_cpu + time.process_time() - start_cpu})
        write_logs(members)

    for m in members:
        m.obs, _ = m.env.reset(seed=int(m.rng.integers(2**31)))
    start_time, start_cpu, start_t = time.perf_counter(), time.process_time(), t
    label = f"s{seeds[0]}" if k == 1 else f"{k} seeds"
    bar = tqdm(total=total, initial=t, desc=f"{cfg.run.exp_name} {cfg.run.env} {label}", unit="step",
               disable=not progress or progress_disabled(), mininterval=1.0)

    def runs(extra: dict) -> Run | list[Run]:
        wall = prior_wall + time.perf_counter() - start_time
        out_runs = [Run(m.cfg, m.log.frame(), agent, m.folder, wall,
                        {**extra, "env_steps": m.env_steps, "member": i, "seeds": seeds})
                    for i, m in enumerate(members)]
        return out_runs[0] if single else out_runs

    stop_at = None  # agent step at which a stop signal arrived

    def retired_members() -> list[int]:
        return [i for i, m in enumerate(members) if m.retired]

    while t < total:
        if _interrupt_at is not None and t >= _interrupt_at:
            bar.close()
            close_logs(members)
            return runs({"interrupted": True})
        obs = np.stack([m.obs for m in members])
        agent.observe(obs)
        if t < cfg.agent.warmup_steps:
            action = np.stack([m.rng.uniform(-1.0, 1.0, act_dim).astype(np.float32) for m in members])
        else:
            action = agent.act(obs)
            retire(nonfinite_rows("action", action, t, seeds, skip=retired_members()))  # before the simulator
        action[retired_members()] = 0.0  # a retired seed's row is never stepped: finite, to be safe
        steps, physics_errors = step_envs(members, action, t, seeds)
        retire(physics_errors)
        next_obs = np.stack([s[0] for s in steps])
        reward = np.array([s[1] for s in steps], dtype=np.float32)
        terminated = np.array([s[2] for s in steps], dtype=bool)
        truncated = np.array([s[3] for s in steps], dtype=bool)
        buffer.add(obs, action, reward, next_obs, terminated, truncated)
        for m, (_, r, _, _, info) in zip(members, steps):
            if m.retired:
                continue
            m.ep_return += float(r)
            m.env_steps += int(info.get("env_steps", 1))
        t += 1
        bar.update(1)

        if t >= cfg.agent.warmup_steps:
            if agent.uses_rep and (t - cfg.agent.warmup_steps) % cfg.rep.update_every == 0:
                metrics.update(agent.encoder_burst(buffer, cfg.rep.burst_updates))
            for _ in range(cfg.agent.replay_ratio):
                metrics.update(agent.update(buffer, t, total))

        if t % cfg.run.log_every == 0:
            rows = _metric_rows(metrics)
            sps = (t - start_t) / max(time.perf_counter() - start_time, 1e-9)  # agent steps/s of each seed
            cpu = prior_cpu + time.process_time() - start_cpu  # steadier than wall on a shared machine
            for i, m in enumerate(members):
                if m.retired:
                    continue
                for name, values in rows.items():
                    m.log.add(name, m.env_steps, t, values[i])
                m.log.add("steps_per_second", m.env_steps, t, sps)
                m.log.add("cpu_seconds", m.env_steps, t, cpu)
            write_logs(members)  # the rows reach log.csv (and TensorBoard) now, not at the next checkpoint
            retire(nonfinite_members({name: np.asarray(v) for name, v in rows.items()}, t, seeds,
                                     skip=retired_members()))
        if t % cfg.run.eval_every == 0 or t == total:
            results = evaluate_members(agent, [None if m.retired else m.eval_env for m in members],
                                       cfg.run.eval_episodes,
                                       [m.cfg.run.seed + 10_000 + eval_index * cfg.run.eval_episodes for m in members])
            eval_index += 1
            for m, result in zip(members, results):
                for name, value in (result or {}).items():
                    m.log.add(name, m.env_steps, t, value)
            write_logs(members)
            returns = np.array([np.nan if r is None else r["eval_return"] for r in results])
            retire(nonfinite_members({"eval_return": returns}, t, seeds, skip=retired_members()))
            bar.set_postfix(eval_return=f"{np.nanmean(returns[~np.array([m.retired for m in members])]):.1f}",
                            refresh=False)

        done = terminated | truncated  # a retired seed's idle row counts as ended: safe points never wait for it
        retire(nonfinite_rows("train_return", np.array([m.ep_return if e else 0.0 for m, e in zip(members, done)]),
                              t, seeds, skip=retired_members()))
        for m, ended in zip(members, done):
            if ended and not m.retired:
                m.log.add("train_return", m.env_steps, t, m.ep_return)
                m.ep_return = 0.0
        if stop.requested and stop_at is None:
            stop_at = t
        if ckpt_path is not None and done.all() and t < total and (clock.due(t) or stop.requested):
            checkpoint()  # a safe point: every seed between two episodes
            last_ckpt = t
            clock.mark(t)
            if stop.requested:
                bar.close()
                close_logs(members)
                raise Interrupted(stop.signum, t, out)
        if stop.requested and t - stop_at >= STOP_WAIT_STEPS:
            bar.close()
            close_logs(members)
            raise Interrupted(stop.signum, t, out, note=f" (no safe point within {STOP_WAIT_STEPS} agent steps: "
                                                        f"it resumes from the checkpoint of step {last_ckpt})")
        for m, ended, o in zip(members, done, next_obs):
            if not m.retired:
                m.obs = m.env.reset(seed=int(m.rng.integers(2**31)))[0] if ended else o
    bar.close()
    wall = prior_wall + time.perf_counter() - start_time  # all segments of a resumed run
    cpu = prior_cpu + time.process_time() - start_cpu
    finished = [m for m in members if not m.retired]
    if out is not None:
        write_logs(members)
        close_logs(members)
        for i, m in enumerate(members):  # what acting needs, kept (roser_lib.policy.load_agent)
            if not m.retired:
                save_agent(m.folder / AGENT, agent, member=i)
        write_manifests(finished, wall_time_s=wall, cpu_time_s=cpu, segments=segments, agent_steps=t,
                        device=str(device), parameter_counts=agent.parameter_counts(),
                        buffer_bytes=buffer.memory_bytes() // k, vectorised_seeds=seeds)
        ckpt_path.unlink(missing_ok=True)
    if retired_errors:
        done_runs = [r for r, m in zip(runs({"discount": discount}), members) if not m.retired]
        raise SeedsDiverged(retired_errors, [m.cfg.run.seed for m in finished], done_runs)
    return runs({"discount": discount})


def finished_run(out_dir: str | Path, cfg: Config) -> bool:
    """True when ``out_dir`` holds a finished run of ``cfg``; a finished run of another config is an
    error (reusing it would mix old and new results), an unfinished or absent one is False."""
    path = Path(out_dir) / "manifest.json"
    if not path.exists():
        return False
    done = read_json(path).get("config_hash")
    if done != cfg.hash():
        raise ValueError(f"{out_dir} holds a finished run of another config (hash {done}, now {cfg.hash()}); "
                         f"delete it to regenerate it, or write elsewhere")
    return True


def load_run(out_dir: str | Path) -> tuple[Config, pd.DataFrame]:
    """Read a finished run's config and log back (with a clear error for a foreign folder)."""
    out = Path(out_dir)
    cfg_path, log_path = out / "config.json", out / "log.csv"
    if not cfg_path.exists() or not log_path.exists():
        raise FileNotFoundError(f"{out} is not a roser_lib run folder (needs config.json and log.csv)")
    return read_config(cfg_path), read_log(log_path)  # errors name the file
