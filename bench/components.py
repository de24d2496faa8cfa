"""What each preset costs: ms per update, steps per second, parameters, memory, at demo and paper scale.

For every preset in ``roser_lib.config.PRESETS``, at each scale, on CPU (and CUDA when torch sees
one), in a fresh subprocess per (preset, scale, device) so that ``ru_maxrss`` is that preset's own
high-water mark, with ``torch.set_num_threads(1)`` (one core):

* ``update_ms``: one ``Agent.update`` (batch sampling included), median over single timed calls
  on a buffer filled with synthetic transitions (random observations, episodes truncated every
  500 steps, random priorities), at agent step ``t = 0.9 T`` so that U2P's exponent is at its final
  value. Demo scale: dims of ``dmc:cheetah-run`` (17/6), 50k transitions (the buffer a 50k-step demo
  run fills). Paper scale: dims of ``dmc:dog-run`` (223/38), ``--paper-fill`` transitions (the
  agent is built directly; the environment is never stepped).
* ``encoder_ms`` (R presets): one encoder update, timed as a burst (``Agent.encoder_burst``) / its
  length. The trainer runs ``rep.update_every * rep.replay_ratio`` encoder updates every
  ``rep.update_every`` agent steps (paper 1 per agent step on average, demo 0.5), so
  ``learn_ms_per_step = agent.replay_ratio * update_ms + rep.replay_ratio * encoder_ms``.
* ``train_sps`` (demo only): agent steps per second of a short real ``train`` run on
  ``dmc:cheetah-run`` (the preset's own warm-up, then ``--run-steps`` learning steps; only the
  learning phase is timed, from the run's own ``steps_per_second`` log rows). Paper scale is too
  slow to train on a CPU, so it gets update timings only.
* parameter counts (``Agent.parameter_counts``, checked against ``roser_lib.params``), the bytes
  of the agent's state (parameters, targets, optimiser moments), peak RSS of the subprocess
  (``ru_maxrss``; on CUDA ``torch.cuda.max_memory_allocated``) and the replay buffer's bytes at the
  configured capacity (bytes per slot from ``ReplayBuffer.memory_bytes`` of a 1-slot buffer,
  times capacity: nothing that size is allocated).

A second table times replay sampling alone against the number of stored transitions N (uniform,
and prioritised with new priorities written before every draw, as every ER update does), because
the buffer recomputes a float64 cumulative sum over all N items whenever priorities change.

``--roser-50k`` checks the issue's requirement that a 50k-agent-step ``roser`` run at demo scale
finishes in under 15 minutes on one core (``dmc:cartpole-swingup``), and adds its wall time and
final evaluation return to the same JSON.

    MUJOCO_GL=disable TQDM_DISABLE=1 .venv/bin/python bench/components.py
    ... bench/components.py --presets sac roser --scales demo
    ... bench/components.py --roser-50k
    ... bench/components.py --quick
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_common import md_table, merge_rows, train_phases

HERE = Path(__file__).resolve().parent
SCALE_DIMS = {"demo": ("dmc:cheetah-run", None, None), "paper": ("dmc:dog-run", 223, 38)}
EPISODE = 500  # agent steps per DMC episode at action repeat 2 (truncation marks in the synthetic buffer)
ROSER_LIMIT_S = 15 * 60


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


# ------------------------------------------------------------------------------ subprocess side
def _synthetic_state(n: int, obs_dim: int, act_dim: int, capacity: int, prioritised: bool) -> dict:
    """A filled one-member replay state in ``ReplayBuffer.state_dict`` format (member axis first)."""
    import torch
    g = torch.Generator().manual_seed(0)
    truncated = torch.zeros(1, n, dtype=torch.bool)
    truncated[:, EPISODE - 1::EPISODE] = True
    return {"obs": torch.randn(1, n, obs_dim, generator=g), "next_obs": torch.randn(1, n, obs_dim, generator=g),
            "action": torch.rand(1, n, act_dim, generator=g) * 2 - 1, "reward": torch.rand(1, n, generator=g),
            "terminated": torch.zeros(1, n, dtype=torch.bool), "truncated": truncated,
            "priority": (torch.rand(1, n, generator=g, dtype=torch.float64) * 2 + 0.01),
            "obs_dim": obs_dim, "act_dim": act_dim, "capacity": capacity, "prioritised": prioritised,
            "n_members": 1, "ptr": n % capacity, "size": n,
            "max_priority": torch.tensor([2.01], dtype=torch.float64),
            "generator_states": [torch.Generator().manual_seed(1).get_state()],
            "zero_priority_written": False}


def _sync(device) -> None:
    import torch
    if device.type == "cuda":
        torch.cuda.synchronize()


def _time_calls(fn, device, warmup: int, min_iters: int, min_s: float, max_iters: int) -> dict:
    for _ in range(warmup):
        fn()
    _sync(device)
    times, cpu0, start = [], time.process_time(), time.perf_counter()
    while len(times) < max_iters and (len(times) < min_iters or time.perf_counter() - start < min_s):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    cpu = time.process_time() - cpu0
    return {"median_ms": 1e3 * statistics.median(times), "mean_ms": 1e3 * statistics.fmean(times),
            "cpu_ms": 1e3 * cpu / len(times), "iters": len(times)}


def worker(name: str, scale: str, device_name: str, a: argparse.Namespace) -> dict:
    import torch

    from roser_lib.agent import Agent, resolve_device
    from roser_lib.config import preset, with_overrides
    from roser_lib.envs import make_env
    from roser_lib.params import expected_counts
    from roser_lib.replay import ReplayBuffer

    torch.set_num_threads(1)
    device = resolve_device(device_name)
    rss_import = _maxrss_mb()
    env_name, obs_dim, act_dim = SCALE_DIMS[scale]
    cfg = preset(name, scale, env=env_name, **{"run.device": device_name, "run.cpu_threads": 1})
    out = {"preset": name, "scale": scale, "device": str(device), "env_dims_of": env_name, "rss_import_mb": rss_import}
    if obs_dim is None:
        probe = make_env(env_name, 0)
        obs_dim, act_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
        probe.close()
    out.update(obs_dim=obs_dim, act_dim=act_dim, replay_ratio=cfg.agent.replay_ratio, batch_size=cfg.agent.batch_size)

    if scale == "demo" and a.run_steps > 0:  # a short real run; the preset's own warm-up, then run_steps learning steps
        warm = cfg.agent.warmup_steps
        total = warm + a.run_steps
        rc = with_overrides(cfg, {"run.total_agent_steps": total, "run.eval_every": 10**9, "run.eval_episodes": 1,
                                  "run.log_every": math.gcd(warm, total), "run.checkpoint_every": 10**9})
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats()
        run, wall, cpu = train_phases(rc, warm, total)
        out.update(train_sps=a.run_steps / wall, train_cpu_sps=a.run_steps / cpu if cpu else None,
                   train_ms_per_step=1e3 * wall / a.run_steps, train_cpu_ms_per_step=1e3 * cpu / a.run_steps if cpu else None,
                   train_warmup_steps=warm, train_learning_steps=a.run_steps, train_wall_s=run.wall_time_s,
                   peak_rss_train_mb=_maxrss_mb())
        if device.type == "cuda":
            out["peak_cuda_train_mb"] = torch.cuda.max_memory_allocated() / 2**20
        del run

    fill = min(cfg.agent.buffer_size, cfg.run.total_agent_steps) if scale == "demo" else a.paper_fill
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    agent = Agent(cfg, obs_dim, act_dim, 0.99, device)
    buffer = agent.make_buffer(fill)
    state = _synthetic_state(fill, obs_dim, act_dim, fill, cfg.prioritised)
    buffer.load_state_dict(state)
    del state
    total = cfg.run.total_agent_steps
    t = int(0.9 * total)
    it = a.iters[scale]
    out["update"] = _time_calls(lambda: agent.update(buffer, t, total), device, *it)
    out["update"]["priority_alpha"] = agent.priority_alpha(t, total)
    out["update_ms"] = out["update"]["median_ms"]
    if agent.uses_rep:
        burst = a.burst[scale]
        agent.encoder_burst(buffer, 2)
        _sync(device)
        cpu0, t0 = time.process_time(), time.perf_counter()
        agent.encoder_burst(buffer, burst)
        _sync(device)
        out["encoder_ms"] = 1e3 * (time.perf_counter() - t0) / burst
        out["encoder_cpu_ms"] = 1e3 * (time.process_time() - cpu0) / burst
        out["encoder_burst_len_timed"] = burst
    rep_ratio = cfg.rep.replay_ratio if agent.uses_rep else 0.0
    out["learn_ms_per_step"] = cfg.agent.replay_ratio * out["update_ms"] + rep_ratio * out.get("encoder_ms", 0.0)
    out["learn_cpu_ms_per_step"] = (cfg.agent.replay_ratio * out["update"]["cpu_ms"]
                                    + rep_ratio * out.get("encoder_cpu_ms", 0.0))
    counts = agent.parameter_counts()
    expected = expected_counts(cfg, obs_dim, act_dim)
    out["params"] = counts
    out["params_total"] = sum(counts.values())
    out["params_match_formula"] = counts == expected
    out["agent_state_mb"] = sum(v.numel() * v.element_size() for v in _tensors(agent.state_dict())) / 2**20
    slot = ReplayBuffer(obs_dim, act_dim, 1, prioritised=cfg.prioritised).memory_bytes()
    out.update(buffer_bytes_per_slot=slot, buffer_capacity=cfg.agent.buffer_size,
               buffer_mb_at_capacity=slot * cfg.agent.buffer_size / 2**20, filled_transitions=fill,
               filled_buffer_mb=buffer.memory_bytes() / 2**20)
    if scale == "demo":
        eff = min(cfg.agent.buffer_size, cfg.run.total_agent_steps)
        out["buffer_mb_demo_run"] = slot * eff / 2**20  # train() caps capacity at the run length
    out["peak_rss_mb"] = _maxrss_mb()
    if device.type == "cuda":
        out["peak_cuda_mb"] = torch.cuda.max_memory_allocated() / 2**20
    return out


def _tensors(obj):
    import torch
    if isinstance(obj, torch.Tensor):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _tensors(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from _tensors(v)


def sampling_worker(sizes: list[int], a: argparse.Namespace) -> list[dict]:
    """Replay sampling alone vs N: uniform draws, and prioritised draws after a priority write."""
    import torch

    from roser_lib.replay import ReplayBuffer
    torch.set_num_threads(1)
    dev = torch.device("cpu")
    obs_dim, act_dim, batch = 17, 6, 256
    rows = []
    for n in sizes:
        buf = ReplayBuffer(obs_dim, act_dim, n, prioritised=True)
        buf.load_state_dict(_synthetic_state(n, obs_dim, act_dim, n, True))
        idx = torch.randint(0, n, (1, batch))
        prio = torch.rand(1, batch, dtype=torch.float64) + 0.01

        def prioritised():
            buf.update_priorities(idx, prio)
            buf.sample(batch, alpha=0.4)
        rows.append({"N": n, "uniform_sample_ms": _time_calls(lambda: buf.sample(batch, 0.0), dev, 5, 50, 0.5, 2000)["median_ms"],
                     "update_priorities_ms": _time_calls(lambda: buf.update_priorities(idx, prio), dev, 5, 50, 0.5, 2000)["median_ms"],
                     "write_then_prioritised_sample_ms": _time_calls(prioritised, dev, 3, 20, 1.0, 500)["median_ms"]})
        del buf
    return rows


# ------------------------------------------------------------------------------ parent side
def _spawn(args: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "out.json"
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "disable"), "TQDM_DISABLE": "1"}
        proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), *args, "--_result", str(path)],
                              env=env, capture_output=True, text=True)
        if proc.returncode != 0 or not path.exists():
            return {"error": (proc.stderr or proc.stdout)[-2000:], "returncode": proc.returncode}
        return json.loads(path.read_text())


def _tuning_args(a: argparse.Namespace) -> list[str]:
    return ["--run-steps", str(a.run_steps), "--paper-fill", str(a.paper_fill)] + (["--quick"] if a.quick else [])


def markdown(result: dict) -> str:
    parts = [f"# Component costs\n\n`{result['command']}`\n\ncommit `{result['git_commit']}`, "
             f"{result['hardware']['processor']} ({result['hardware']['cpu_count']} cores, shared), torch threads 1, "
             f"created {result['created']}, load average at start/end {result['loadavg_start'][0]:.1f}/"
             f"{result['loadavg_end'][0]:.1f}\n"]
    rows = result.get("presets", [])
    for scale in ("demo", "paper"):
        for device in sorted({r.get("device", "cpu") for r in rows if r.get("scale") == scale}):
            sel = [r for r in rows if r.get("scale") == scale and r.get("device") == device and "error" not in r]
            if not sel:
                continue
            d = sel[0]
            head = (f"\n## {scale} scale, {device} (dims of {d['env_dims_of']}: obs {d['obs_dim']}, act {d['act_dim']}; "
                    f"batch {d['batch_size']}, replay ratio {d['replay_ratio']}; update timed on "
                    f"{d['filled_transitions']} stored transitions; measured at commit "
                    f"{', '.join(sorted({str(r.get('git_commit') or result['git_commit'])[:12] for r in sel}))}, "
                    f"{min(str(r.get('created') or result['created']) for r in sel)[:10]})\n")
            table = []
            for r in sel:
                p = r["params"]
                table.append({"preset": r["preset"], "update ms": r["update_ms"], "encoder ms": r.get("encoder_ms"),
                              "learn ms/step": r["learn_ms_per_step"],
                              "learn CPU ms/step": r["learn_cpu_ms_per_step"],
                              "train steps/s": r.get("train_sps"), "train ms/step": r.get("train_ms_per_step"),
                              "train CPU ms/step": r.get("train_cpu_ms_per_step"),
                              "actor": p["actor"], "critic": p["critic"], "encoder": p.get("encoder"),
                              "agent state MB": r["agent_state_mb"], "RSS import MB": r["rss_import_mb"],
                              "peak RSS MB": r.get("peak_rss_train_mb", r["peak_rss_mb"]) if scale == "demo" else r["peak_rss_mb"],
                              "buffer MB @capacity": r["buffer_mb_at_capacity"],
                              "capacity": r["buffer_capacity"]})
            cols = ["preset", "update ms", "encoder ms", "learn ms/step", "learn CPU ms/step"] + (
                ["train steps/s", "train ms/step", "train CPU ms/step"] if scale == "demo" else []) + [
                "actor", "critic", "encoder", "agent state MB", "RSS import MB", "peak RSS MB", "buffer MB @capacity", "capacity"]
            parts.append(head + "\n" + md_table(table, cols) + "\n")
    errors = [r for r in rows if "error" in r]
    if errors:
        parts.append("\n## Failed\n\n" + "\n".join(f"* {r['preset']} {r['scale']} {r['device']}: "
                                                   f"`{r['error'].strip().splitlines()[-1]}`" for r in errors) + "\n")
    if result.get("sampling"):
        parts.append("\n## Replay sampling alone vs stored transitions N (obs 17, act 6, batch 256, CPU; measured at "
                     f"commit {str(result.get('sampling_commit') or result['git_commit'])[:12]})\n\n"
                     + md_table(result["sampling"], ["N", "uniform_sample_ms", "update_priorities_ms",
                                                     "write_then_prioritised_sample_ms"]) + "\n")
    r50 = result.get("roser_50k")
    if r50:
        cpu_s = r50.get("cpu_time_s")
        table = {"wall min": r50["wall_time_s"] / 60, "wall ms/step": r50["ms_per_agent_step"],
                 "CPU min": cpu_s / 60 if cpu_s else None,
                 "CPU ms/step": 1e3 * cpu_s / r50["agent_steps"] if cpu_s else None,
                 "final eval return": r50["final_eval_return"], "last-3 eval mean": r50["last3_eval_mean"],
                 "wall < 15 min": "PASS" if r50["under_15_min"] else "FAIL",
                 "CPU < 15 min": None if not cpu_s else "PASS" if cpu_s < ROSER_LIMIT_S else "FAIL"}
        parts.append(f"\n## roser, demo scale, {r50['env']}, {r50['agent_steps']} agent steps, torch threads 1\n\n"
                     + md_table([table], list(table))
                     + f"\n\n`{r50['command']}`, load average at start/end {r50['loadavg_start'][0]:.1f}/"
                       f"{r50['loadavg_end'][0]:.1f}" + (f". Note: {r50['note']}" if r50.get("note") else "") + "\n")
    parts.append("\nColumns: *update ms* = one `Agent.update` incl. sampling (median wall time of single calls); "
                 "*encoder ms* = one encoder update (R presets; the trainer runs rep.replay_ratio per agent step on average: 1 at paper scale, 0.5 at demo); "
                 "*learn ms/step* = agent.replay_ratio x update + rep.replay_ratio x encoder (wall); *learn CPU ms/step* = the same from "
                 "process CPU time (mean per call), the steadier figure on a shared machine; *train steps/s*, "
                 "*train ms/step*, *train CPU ms/step* = learning phase of a short real run on dmc:cheetah-run "
                 "(env, acting, RSNorm, replay writes and updates, no evaluation); *agent state MB* = parameters, "
                 "targets and optimiser moments; *RSS import MB* = ru_maxrss after importing torch and roser_lib; *peak RSS* = ru_maxrss of the preset's own subprocess (demo: "
                 "during the real run; paper: after filling the synthetic buffer, whose contents are briefly held "
                 "twice while loading); *buffer MB @capacity* = bytes per slot x configured capacity (demo runs "
                 "allocate min(capacity, run length) slots).\n")
    return "".join(parts)


def run_roser_50k(a: argparse.Namespace, command: str) -> dict:
    import torch

    from roser_lib.config import preset
    from roser_lib.trainer import finished_run, load_run, train
    torch.set_num_threads(1)
    steps = 500 if a.quick else 50_000
    extra = {"agent.warmup_steps": 100, "run.eval_every": 250, "run.eval_episodes": 1} if a.quick else {}
    cfg = preset("roser", "demo", env="dmc:cartpole-swingup", seed=0, total_agent_steps=steps,
                 **{"run.cpu_threads": 1, **extra})
    out = HERE / "results" / ("quick" if a.quick else "") / "roser_50k"
    load0 = os.getloadavg()
    reused = finished_run(out, cfg)
    log = load_run(out)[1] if reused else train(cfg, out_dir=out, progress=not a.quick).log
    man = json.loads((out / "manifest.json").read_text())  # wall and CPU time over all segments
    ev = log[log.metric == "eval_return"].sort_values("agent_step").value.to_numpy(dtype=float)
    wall = float(man["wall_time_s"])
    return {"command": command, "env": cfg.run.env, "agent_steps": int(man["agent_steps"]),
            "env_steps": int(man["env_steps"]), "wall_time_s": wall, "cpu_time_s": man.get("cpu_time_s"),
            "segments": man.get("segments"),  # None: a manifest from before the trainer recorded them
            "ms_per_agent_step": 1e3 * wall / int(man["agent_steps"]), "final_eval_return": float(ev[-1]),
            "last3_eval_mean": float(ev[-3:].mean()), "eval_returns": ev.tolist(),
            "under_15_min": wall < ROSER_LIMIT_S and not a.quick, "reused": reused,
            "run_dir": str(out.relative_to(HERE.parent)),
            "config_hash": cfg.hash(), "torch_threads": 1, "loadavg_start": load0, "loadavg_end": os.getloadavg()}


def main(argv: list[str] | None = None) -> int:
    from roser_lib.config import PRESETS
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--presets", nargs="+", default=None, help=f"default: all {len(PRESETS)}")
    p.add_argument("--scales", nargs="+", default=["demo", "paper"], choices=["demo", "paper"])
    p.add_argument("--devices", nargs="+", default=["auto"], help="auto = cpu, plus cuda when available")
    p.add_argument("--run-steps", type=int, default=1000, help="learning steps of the short demo run (0: skip)")
    p.add_argument("--paper-fill", type=int, default=100_000, help="stored transitions for paper-scale updates")
    p.add_argument("--sampling-sizes", nargs="*", type=int, default=[10_000, 100_000, 1_000_000])
    p.add_argument("--json", type=Path, default=None, help="default bench/results/components.json")
    p.add_argument("--roser-50k", action="store_true", help="only the 50k-step roser demo run (merged into the JSON)")
    p.add_argument("--quick", action="store_true", help="seconds-long sanity run")
    p.add_argument("--render", action="store_true", help="only rewrite the Markdown from the existing JSON")
    p.add_argument("--_worker", nargs=3, metavar=("PRESET", "SCALE", "DEVICE"), help=argparse.SUPPRESS)
    p.add_argument("--_sampling", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--_result", type=Path, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    # (warm-up calls, min timed calls, min seconds, max calls) and encoder burst lengths per scale
    a.iters = {"demo": (5, 30, 2.0, 500), "paper": (1, 3, 4.0, 20)}
    a.burst = {"demo": 50, "paper": 2}
    if a.quick:
        a.iters = {"demo": (1, 3, 0.0, 3), "paper": (1, 2, 0.0, 2)}
        a.burst = {"demo": 3, "paper": 1}
        a.run_steps = min(a.run_steps, 100)
        a.paper_fill = min(a.paper_fill, 2_000)
    if a._worker:
        from roser_lib.provenance import write_json
        write_json(a._result, worker(*a._worker, a))
        return 0
    if a._sampling:
        from roser_lib.provenance import write_json
        write_json(a._result, {"rows": sampling_worker(a.sampling_sizes, a)})
        return 0

    from tqdm.auto import tqdm

    from roser_lib.provenance import atomic_write_text, manifest, write_json
    command = " ".join(["bench/components.py", *map(shlex.quote, sys.argv[1:] if argv is None else argv)])
    json_path = a.json or HERE / "results" / ("quick" if a.quick else "") / "components.json"
    previous = json.loads(json_path.read_text()) if json_path.exists() else {}

    if a.render:
        atomic_write_text(json_path.with_suffix(".md"), markdown(previous))
        print(markdown(previous))
        return 0
    if a.roser_50k:
        r50 = run_roser_50k(a, command)
        result = previous or manifest(command=command, presets=[], loadavg_start=os.getloadavg(),
                                      loadavg_end=os.getloadavg())
        result["roser_50k"] = r50
        write_json(json_path, result)
        atomic_write_text(json_path.with_suffix(".md"), markdown(result))
        print(markdown(result))
        return 0

    import torch
    presets = a.presets or (["sac", "roser", "sac+er"] if a.quick else list(PRESETS))
    bad = [n for n in presets if n not in PRESETS]
    if bad:
        raise SystemExit(f"unknown preset(s) {bad}; valid: {', '.join(PRESETS)}")
    devices = []
    for d in a.devices:
        devices += (["cpu"] + (["cuda"] if torch.cuda.is_available() else [])) if d == "auto" else [d]
    load0, start = os.getloadavg(), time.perf_counter()
    jobs = [(n, s, d) for s in a.scales for d in devices for n in presets]
    rows = []
    for n, s, d in tqdm(jobs, desc="components", unit="preset"):
        r = _spawn(["--_worker", n, s, d, *_tuning_args(a)])
        if "error" in r:
            r.update(preset=n, scale=s, device=d)
        rows.append(r)
        tqdm.write(f"{s:5s} {d:4s} {n:22s} " + (f"ERROR {r['error'].strip().splitlines()[-1]}" if "error" in r else
                   f"update {r['update_ms']:8.2f} ms  encoder {r.get('encoder_ms', 0):8.2f} ms  "
                   f"train {r.get('train_sps', float('nan')):6.1f} steps/s  peak RSS {r['peak_rss_mb']:.0f} MB"))
    rows = merge_rows(rows, previous, "presets", key=lambda r: (r["preset"], r["scale"], r["device"]))
    sampling = previous.get("sampling")  # kept, with its commit, when not rerun (--sampling-sizes with no value)
    sampling_commit = previous.get("sampling_commit", previous.get("git_commit"))
    if a.sampling_sizes:
        sizes = [min(x, 20_000) for x in a.sampling_sizes[:1]] if a.quick else a.sampling_sizes
        res = _spawn(["--_sampling", "--sampling-sizes", *map(str, sizes)])
        sampling, sampling_commit = res.get("rows", []), None
        if "error" in res:
            tqdm.write(f"sampling ERROR {res['error'].strip().splitlines()[-1]}")
    result = manifest(command=command, settings={
        "torch_threads": 1, "demo_dims_of": "dmc:cheetah-run", "paper_dims": "dmc:dog-run (223/38)",
        "run_learning_steps": a.run_steps, "paper_fill": a.paper_fill, "update_timing_t_frac": 0.9,
        "timing_iters": a.iters, "encoder_burst_timed": a.burst, "quick": a.quick},
        presets=rows, sampling=sampling, sampling_commit=sampling_commit, total_wall_time_s=time.perf_counter() - start,
        loadavg_start=load0, loadavg_end=os.getloadavg())
    if "roser_50k" in previous:
        result["roser_50k"] = previous["roser_50k"]
    write_json(json_path, result)
    atomic_write_text(json_path.with_suffix(".md"), markdown(result))
    print(markdown(result))
    print(f"wrote {json_path} and {json_path.with_suffix('.md')}")
    return 1 if any("error" in r for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
