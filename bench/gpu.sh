#!/usr/bin/env bash
# bench/gpu.sh: the GPU checks of issue 8 in one prepared script (target: under 8 minutes on one H100).
#
#  1. the CUDA tests (tests/test_vectorised.py -k cuda; they skip without a GPU);
#  2. a short seeded run on CUDA against the same run on CPU: sac at demo scale on gym:Pendulum-v1,
#     3 seeds vectorised, 4000 agent steps; the two devices draw different replay/noise streams, so
#     the check is statistical: final eval returns and mean critic losses (over seeds and log steps)
#     must agree within 3 pooled standard errors;
#  3. a CUDA resume: a vectorised roser run interrupted at a checkpoint and resumed finishes with
#     two segments and the uninterrupted run's log rows;
#  4. paper-scale agent steps/s for sac and roser at K = 1 and K = 5 with dmc:dog-run's dimensions
#     (obs 223, act 38), on a synthetic 10k-transition buffer: per agent step one act, one buffer
#     write, agent.replay_ratio updates and (roser) the encoder bursts of rep.update_every steps.
# Results: bench/results/gpu.json (with the provenance manifest). The issue's goal: roser at K = 5
# at 1000 agent steps/s in total (200 per seed).
#
#   bash bench/gpu.sh                         # on a machine with a GPU
#   GPU_BENCH_DEVICE=cpu GPU_BENCH_QUICK=1 bash bench/gpu.sh   # check the script's parts on a CPU (numbers meaningless)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
export MUJOCO_GL=disable TQDM_DISABLE=1 ROSER_MODE=smoke PYTHONPATH=${PYTHONPATH:-}:$(pwd)
DEVICE=${GPU_BENCH_DEVICE:-cuda}
QUICK=${GPU_BENCH_QUICK:-0}
JSON=${GPU_BENCH_JSON:-bench/results/$([ "$QUICK" = 1 ] && echo quick/)gpu.json}
START=$(date +%s)

if [ "$DEVICE" = cuda ]; then
  "$PY" -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 'no CUDA device: run on a GPU machine, or GPU_BENCH_DEVICE=cpu')"
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv || true
fi

echo "== 1. CUDA tests"
TESTS_RC=0
timeout 240 "$PY" -m pytest tests/test_vectorised.py -q -p no:cacheprovider -k cuda -rs || TESTS_RC=$?

echo "== 2-4. CUDA vs CPU run, CUDA resume, paper-scale steps/s"
timeout 420 "$PY" - "$DEVICE" "$QUICK" "$JSON" "$TESTS_RC" <<'PYEOF'
import json, math, os, statistics, sys, tempfile, time
from pathlib import Path

import numpy as np
import torch

from roser_lib.agent import Agent
from roser_lib.config import preset, with_overrides
from roser_lib.provenance import manifest, write_json
from roser_lib.trainer import train

device, quick, json_path, tests_rc = sys.argv[1], sys.argv[2] == "1", Path(sys.argv[3]), int(sys.argv[4])
torch.set_num_threads(1)
started = time.perf_counter()
result = {"device": device, "quick": quick, "cuda_tests_exit_code": tests_rc,
          "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None}
sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)


def save():
    result["bench_wall_s"] = time.perf_counter() - started
    write_json(json_path, manifest(command="bash bench/gpu.sh", **result))


# ---- 2. a short seeded run on CUDA against CPU: statistics must agree
steps = 600 if quick else 4000
seeds = [0, 1, 2]
stats = {}
for dev in ("cpu", device):
    cfg = preset("sac", "demo", env="gym:Pendulum-v1", total_agent_steps=steps, warmup_steps=min(1000, steps // 3),
                 eval_every=steps // 2, eval_episodes=3, log_every=100, **{"run.device": dev})
    t0 = time.perf_counter()
    runs = train(cfg, progress=False, seeds=seeds)
    wall = time.perf_counter() - t0
    final = [float(r.metric("eval_return").value.iloc[-1]) for r in runs]
    loss = [float(r.metric("critic_loss").value.mean()) for r in runs]
    finite = all(np.isfinite(r.log.value).all() for r in runs)
    stats[dev] = {"final_eval_return": final, "mean_critic_loss": loss, "wall_s": wall, "finite": finite}
    if dev == device:
        break


def agree(a, b):
    """|mean(a) - mean(b)| within 3 pooled standard errors (and finite)."""
    se = math.sqrt(statistics.variance(a) / len(a) + statistics.variance(b) / len(b))
    return abs(statistics.mean(a) - statistics.mean(b)) <= 3 * se + 1e-9, abs(statistics.mean(a) - statistics.mean(b)), se


checks = {}
for key in ("final_eval_return", "mean_critic_loss"):
    ok, diff, se = agree(stats["cpu"][key], stats[device][key])
    checks[key] = {"agree": ok, "mean_difference": diff, "pooled_se": se}
result["cuda_vs_cpu_run"] = {"preset": "sac", "scale": "demo", "env": "gym:Pendulum-v1", "agent_steps": steps,
                             "seeds": seeds, "runs": stats, "checks": checks,
                             "pass": all(c["agree"] for c in checks.values()) and stats[device]["finite"]}
print("cuda vs cpu:", json.dumps(checks), flush=True)
save()

# ---- 3. CUDA resume of a vectorised run
with tempfile.TemporaryDirectory() as tmp:
    cfg = preset("roser", "smoke", env="gym:Pendulum-v1", total_agent_steps=400, checkpoint_every=100,
                 **{"run.device": device})
    full = train(cfg, out_dir=Path(tmp) / "full", progress=False, seeds=[0, 1])
    train(cfg, out_dir=Path(tmp) / "resumed", progress=False, seeds=[0, 1], _interrupt_at=300)
    had_checkpoint = (Path(tmp) / "resumed" / "checkpoint.pt").exists()
    resumed = train(cfg, out_dir=Path(tmp) / "resumed", progress=False, seeds=[0, 1])
    man = json.loads((Path(tmp) / "resumed" / "seed0" / "manifest.json").read_text())
    timing = {"steps_per_second", "cpu_seconds"}
    same_rows = all(
        a.log[~a.log.metric.isin(timing)][["metric", "agent_step"]].reset_index(drop=True).equals(
            b.log[~b.log.metric.isin(timing)][["metric", "agent_step"]].reset_index(drop=True))
        for a, b in zip(full, resumed))
    result["cuda_resume"] = {"checkpoint_written": had_checkpoint, "segments": man["segments"],
                             "manifest_device": man["device"], "same_log_rows": same_rows,
                             "pass": had_checkpoint and man["segments"] == 2 and same_rows}
print("resume:", result["cuda_resume"], flush=True)
save()

# ---- 4. paper-scale agent steps/s, dog-run dimensions, synthetic buffer
OBS, ACT, FILL = 223, 38, 10_000
rows = []
for name in ("sac", "roser"):
    for k in (1, 5):
        cfg = preset(name, "paper", env="dmc:dog-run", **{"run.device": device})
        if quick:  # CPU check of the code path only: small networks
            cfg = with_overrides(cfg, {"net.critic_hidden": 32, "net.actor_hidden": 32, "agent.batch_size": 32,
                                       "rep.hidden": 32, "rep.zs_dim": 16, "rep.za_dim": 16, "rep.zsa_dim": 16,
                                       "rep.batch_size": 32, "rep.update_every": 20})
        dev = torch.device(device)
        agent = Agent(cfg, OBS, ACT, 0.99, dev, seeds=list(range(k)))
        buf = agent.make_buffer(FILL + 2000)
        g = torch.Generator().manual_seed(0)
        for i in range(FILL):
            buf.add(torch.randn(k, OBS, generator=g), torch.rand(k, ACT, generator=g) * 2 - 1,
                    torch.randn(k, generator=g), torch.randn(k, OBS, generator=g),
                    torch.zeros(k, dtype=torch.bool), torch.full((k,), i % 500 == 499))
        total, t = 500_000, 250_000
        every = cfg.rep.update_every

        def agent_step(i):
            obs = torch.randn(k, OBS, generator=g).numpy()
            agent.observe(obs)
            action = agent.act(obs)
            buf.add(obs, action, np.zeros(k, np.float32), obs, np.zeros(k, bool), np.zeros(k, bool))
            if agent.uses_rep and i % every == 0:
                agent.encoder_burst(buf, cfg.rep.burst_updates)
            for _ in range(cfg.agent.replay_ratio):
                agent.update(buf, t, total)

        n_steps = (40 if quick else 2 * every) if agent.uses_rep else (20 if quick else 300)
        for i in range(1, 6):  # warm-up: allocator, cuBLAS handles, first kernels
            agent_step(i)
        sync()
        t0 = time.perf_counter()
        for i in range(1, n_steps + 1):
            agent_step(i)
        sync()
        wall = time.perf_counter() - t0
        rows.append({"preset": name, "K": k, "timed_agent_steps": n_steps, "per_seed_sps": n_steps / wall,
                     "total_sps": k * n_steps / wall, "replay_ratio": cfg.agent.replay_ratio,
                     "encoder_updates_per_step": cfg.rep.replay_ratio if agent.uses_rep else 0,
                     "peak_cuda_mb": torch.cuda.max_memory_allocated() / 2**20 if device == "cuda" else None})
        print(rows[-1], flush=True)
        del agent, buf
        if device == "cuda":
            torch.cuda.empty_cache()
            torch.cuda.reset_peak_memory_stats()
        save()
result["paper_scale_sps"] = {"obs_dim": OBS, "act_dim": ACT, "filled_transitions": FILL, "rows": rows}
roser5 = [r for r in rows if r["preset"] == "roser" and r["K"] == 5]
result["goal"] = {"text": "paper-scale roser at K = 5: >= 1000 agent steps/s in total (200 per seed) on one H100",
                  "measured_total_sps": roser5[0]["total_sps"] if roser5 else None,
                  "met": bool(roser5 and roser5[0]["total_sps"] >= 1000)}
save()
print(f"wrote {json_path}")
PYEOF
echo "bench/gpu.sh done in $(( $(date +%s) - START )) s"
