"""Explorers: ipywidgets controls over the book's components, each with a static figure.

Why: a schedule, a sampling distribution or a reward code is easier to understand by moving a
slider than by reading a formula. Every explorer calls the library's own functions
(``replay.u2p_alpha``, ``ReplayBuffer`` sampling and IS weights, ``encoder.two_hot``,
``networks.RSNorm``, ``paper``/``synergy``), so what it shows is what training does.

Each explorer comes in two parts:

* ``*_figure(...)``: a static matplotlib figure for given control values, whose title says what
  the control shows. The rendered book shows these (widgets render there with saved state only,
  book spec), and the tests check them.
* ``*_explorer()``: an ``ipywidgets.interactive`` that redraws the figure when a control moves;
  live only when the page runs in Jupyter (``make lab``).
"""
from __future__ import annotations

import inspect
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import torch

from . import paper, plots, synergy
from .encoder import reward_bins, symlog, two_hot
from .networks import RSNorm
from .replay import ReplayBuffer, u2p_alpha

__all__ = ["u2p_curve", "u2p_figure", "u2p_explorer", "sampling_distribution", "sampling_figure",
           "sampling_explorer", "two_hot_code", "two_hot_figure", "two_hot_explorer", "rsnorm_trace",
           "rsnorm_figure", "rsnorm_explorer", "interaction_sources", "interaction_table", "STACKS",
           "interaction_figure", "interaction_explorer"]


def _ipywidgets():
    import ipywidgets  # imported here: roser_lib itself must not need it
    return ipywidgets


def _show(fig) -> None:
    """Draw a figure as the output of an interactive (and free it)."""
    from IPython.display import display
    display(fig)
    plt.close(fig)


# ------------------------------------------------------------------------------------- U2P
def u2p_curve(total: int, warmup: int, start_frac: float = 0.2, end_frac: float = 0.8,
              alpha_final: float = 0.4, points: int = 401) -> pd.DataFrame:
    """The priority exponent the agent uses at each agent step: ``u2p_alpha`` of the learning-phase
    step ``t - warmup`` with ``T = total - warmup`` (spec §7); NaN during the warm-up (no updates)."""
    if not 0 <= warmup < total:
        raise ValueError(f"need 0 <= warmup < total, got warmup={warmup!r}, total={total!r}")
    steps = np.unique(np.linspace(0, total, points).round().astype(int))
    alpha = [u2p_alpha(t - warmup, total - warmup, alpha_final, start_frac, end_frac)
             if t > warmup else np.nan for t in steps]
    return pd.DataFrame({"agent_step": steps, "alpha": alpha})


def u2p_figure(total: int = 100_000, warmup: int = 5_000, start_frac: float = 0.2,
               end_frac: float = 0.8, alpha_final: float = 0.4):
    """U2P's exponent against agent steps, with the warm-up and the ramp's ends marked."""
    curve = u2p_curve(total, warmup, start_frac, end_frac, alpha_final)
    learn = total - warmup
    t_start, t_end = warmup + start_frac * learn, warmup + end_frac * learn
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.axvspan(0, warmup, color="0.9", label="warm-up (random actions, no updates)")
    ax.plot(curve.agent_step, curve.alpha, color=plots.method_color("ROSER"), lw=2,
            label=r"U2P $\alpha(t)$")
    for x, name in ((t_start, r"$t_\mathrm{start}$"), (t_end, r"$t_\mathrm{end}$")):
        ax.axvline(x, color="0.4", ls=":", lw=1)
        ax.annotate(name, (x, alpha_final * 1.02), ha="center", va="bottom", fontsize=9)
    ax.set(xlabel="agent step", ylabel=r"priority exponent $\alpha$", xlim=(0, total),
           ylim=(-0.02, max(alpha_final, 0.05) * 1.18),
           title=(f"U2P: T = {total:,} agent steps, warm-up {warmup:,}, ramp {start_frac:g}-{end_frac:g} "
                  f"of the learning phase, " + r"$\alpha_F$" + f" = {alpha_final:g}"))
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return fig


def u2p_explorer():
    """Sliders for T, warm-up, the ramp fractions and alpha_F over :func:`u2p_figure`."""
    w = _ipywidgets()
    style = {"description_width": "initial"}
    total = w.IntSlider(100_000, min=2_000, max=1_000_000, step=1_000, description="T (agent steps)", style=style)
    warmup = w.IntSlider(5_000, min=0, max=50_000, step=500, description="warm-up", style=style)
    ramp = w.FloatRangeSlider(value=(0.2, 0.8), min=0.0, max=1.0, step=0.05, description="start/end fraction", style=style)
    alpha = w.FloatSlider(0.4, min=0.0, max=1.0, step=0.05, description="alpha_F", style=style)

    def draw(total, warmup, ramp, alpha_final):
        if warmup >= total:
            print(f"warm-up ({warmup}) must be shorter than the run ({total})")
            return
        if ramp[0] >= ramp[1]:
            print("the start fraction must be below the end fraction")
            return
        _show(u2p_figure(total, warmup, ramp[0], ramp[1], alpha_final))

    return w.interactive(draw, total=total, warmup=warmup, ramp=ramp, alpha_final=alpha)


# ------------------------------------------------------------------------- prioritised sampling
def _member_axis() -> bool:
    """Whether this ReplayBuffer carries a leading member axis (seed-vectorised API)."""
    return "n_members" in inspect.signature(ReplayBuffer).parameters


def sampling_distribution(priorities, alpha: float, beta: float, draws: int = 20_000,
                          seed: int = 0) -> pd.DataFrame:
    """Per stored transition: its raw priority, the exact P(i) and IS weight the library's
    ``ReplayBuffer`` gives it under exponent ``alpha`` and IS exponent ``beta``, and the share of
    ``draws`` samples that hit it.

    The buffer holds one transition per priority; ``P(i)`` is the ``prob`` the buffer reports for
    its samples (checked against ``p_i^alpha / sum_k p_k^alpha``), the weight is
    ``ReplayBuffer.is_weights`` over a batch holding every transition once.
    """
    p = torch.as_tensor(np.asarray(priorities, float), dtype=torch.float64)
    if p.dim() != 1 or len(p) < 2 or not bool((p > 0).all()):
        raise ValueError(f"priorities must be a 1-d array of >= 2 positive numbers, got {priorities!r}")
    n, vec = len(p), _member_axis()
    gen = torch.Generator().manual_seed(seed)
    buf = (ReplayBuffer(1, 1, n, n_members=1, prioritised=True, generators=[gen]) if vec
           else ReplayBuffer(1, 1, n, prioritised=True))
    if not vec:
        torch.manual_seed(seed)
    lead = (1,) if vec else ()
    for i in range(n):
        x = torch.full(lead + (1,), float(i))
        buf.add(x, x, torch.zeros(lead), x, torch.zeros(lead), torch.zeros(lead))
    idx = torch.arange(n).reshape(lead + (n,))
    buf.update_priorities(idx, p.reshape(lead + (n,)))
    batch = buf.sample(draws, alpha=alpha)
    got_idx, got_prob = batch.idx.reshape(-1).numpy(), batch.prob.reshape(-1).numpy()
    prob = np.full(n, np.nan)
    prob[got_idx] = got_prob
    expected = (p ** alpha / (p ** alpha).sum()).numpy()
    seen = ~np.isnan(prob)
    if not np.allclose(prob[seen], expected[seen], rtol=1e-9, atol=0):
        raise AssertionError("ReplayBuffer's P(i) differs from p_i^alpha / sum p^alpha")
    prob[~seen] = expected[~seen]  # never drawn: P(i) < ~1/draws, from the formula the buffer passed
    weights = buf.is_weights(torch.as_tensor(prob).reshape(lead + (n,)), beta).reshape(-1).numpy()
    hits = np.bincount(got_idx, minlength=n) / draws
    return pd.DataFrame({"priority": p.numpy(), "prob": prob, "uniform": 1.0 / n,
                         "is_weight": weights, "drawn_share": hits})


def _example_priorities(n: int = 24, spread: float = 1.0, seed: int = 0) -> np.ndarray:
    """Log-normal raw priorities (TD errors and ReLo's reducible losses are heavy-tailed)."""
    return np.sort(np.random.default_rng(seed).lognormal(0.0, spread, n))[::-1] + 1e-3


def sampling_figure(alpha: float = 0.6, beta: float = 0.4, spread: float = 1.0, n: int = 24):
    """P(i) per transition (sorted by priority) against uniform, and the IS weights."""
    df = sampling_distribution(_example_priorities(n, spread), alpha, beta)
    x = np.arange(len(df))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax.bar(x, df["prob"], color=plots.method_color("SAC+ER"), label=r"$P(i)$ (ReplayBuffer)")
    ax.plot(x, df["drawn_share"], "k.", ms=4, label="share of 20k draws")
    ax.axhline(1 / len(df), color="0.3", ls="--", lw=1, label="uniform 1/N")
    ax.set(xlabel="transition (highest priority first)", ylabel="sampling probability",
           title=rf"P(i) $\propto p_i^\alpha$, $\alpha$ = {alpha:g}")
    ax.legend(fontsize=8)
    bx.bar(x, df["is_weight"], color="0.55")
    bx.set(xlabel="transition (highest priority first)", ylabel="IS weight (max 1)", ylim=(0, 1.05),
           title=rf"$w_i = (N P(i))^{{-\beta}} / \max w$, $\beta$ = {beta:g}")
    fig.suptitle(f"Prioritised sampling of {len(df)} stored transitions (log-normal priorities, spread {spread:g})",
                 fontsize=10)
    fig.tight_layout()
    return fig


def sampling_explorer():
    """Sliders for alpha, beta and the priority spread over :func:`sampling_figure`."""
    w = _ipywidgets()
    return w.interactive(lambda alpha, beta, spread: _show(sampling_figure(alpha, beta, spread)),
                         alpha=w.FloatSlider(0.6, min=0.0, max=1.0, step=0.05, description="alpha"),
                         beta=w.FloatSlider(0.4, min=0.0, max=1.0, step=0.05, description="beta"),
                         spread=w.FloatSlider(1.0, min=0.1, max=2.5, step=0.1, description="spread"))


# ------------------------------------------------------------------------------- two-hot code
def two_hot_code(reward: float, n_bins: int = 65, reward_range: float = 10.0) -> pd.DataFrame:
    """The encoder's reward target: bin locations and ``encoder.two_hot`` mass for one reward."""
    bins = reward_bins(n_bins, reward_range).double()
    mass = two_hot(torch.tensor([float(reward)], dtype=torch.float64), bins)[0]
    return pd.DataFrame({"bin": bins.numpy(), "mass": mass.numpy()})


def two_hot_figure(reward: float = 1.7, n_bins: int = 65, reward_range: float = 10.0):
    """Where the bins lie (symexp spacing) and the two masses a reward puts on them."""
    code = two_hot_code(reward, n_bins, reward_range)
    decoded = float((code["bin"] * code["mass"]).sum())
    hot = code[code["mass"] > 0]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax.plot(code.index, code["bin"], ".", color="0.5", ms=4)
    ax.plot(hot.index, hot["bin"], "o", color=plots.method_color("SAC+R"))
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set(xlabel="bin index", ylabel="bin location (reward)",
           title=f"{n_bins} bins at symexp(linspace(-{reward_range:g}, {reward_range:g}))")
    lo, hi = max(hot.index.min() - 3, 0), min(hot.index.max() + 3, len(code) - 1)
    near = code.loc[lo:hi]
    bx.bar(near.index, near["mass"], color=plots.method_color("SAC+R"))
    bx.set_xticks(near.index, [f"{b:.3g}" for b in near["bin"]], rotation=45, fontsize=7)
    bx.set(xlabel="bin location (reward)", ylabel="two-hot mass", ylim=(0, 1.1),
           title=f"reward {reward:g} -> decoded {decoded:.4g} (symlog {float(symlog(torch.tensor(reward))):.3g})")
    fig.tight_layout()
    return fig


def two_hot_explorer():
    """A reward slider (and the bin count and range) over :func:`two_hot_figure`."""
    w = _ipywidgets()
    return w.interactive(lambda reward, n_bins, reward_range: _show(two_hot_figure(reward, n_bins, reward_range)),
                         reward=w.FloatSlider(1.7, min=-50.0, max=50.0, step=0.1, description="reward"),
                         n_bins=w.IntSlider(65, min=5, max=129, step=2, description="bins"),
                         reward_range=w.FloatSlider(10.0, min=1.0, max=20.0, step=0.5, description="range"))


# ------------------------------------------------------------------------------------ RSNorm
def rsnorm_trace(steps: int = 500, scale: float = 10.0, drift: float = 5.0, noise: float = 1.0,
                 seed: int = 0) -> pd.DataFrame:
    """Feed a drifting 1-d observation stream to ``networks.RSNorm`` one observation at a time
    (as the trainer does) and record its running mean and std and the normalised observation."""
    if steps < 2:
        raise ValueError(f"steps must be >= 2, got {steps!r}")
    rng = np.random.default_rng(seed)
    t = np.arange(steps)
    raw = scale * (1.0 + drift * t / steps) + noise * scale * rng.standard_normal(steps)
    norm = RSNorm(1)
    rows = []
    with torch.inference_mode():
        for x in torch.as_tensor(raw, dtype=torch.float32).reshape(-1, 1, 1):
            normed = float(norm(x))  # what the agent sees: the statistics before this update
            norm.update(x[0])
            rows.append((float(norm.mean.reshape(-1)[0]), float(norm.var.reshape(-1)[0]) ** 0.5, normed))
    mean, std, normed = map(np.array, zip(*rows))
    return pd.DataFrame({"step": t, "raw": raw, "running_mean": mean, "running_std": std,
                         "normalised": normed})


def rsnorm_figure(steps: int = 500, scale: float = 10.0, drift: float = 5.0, noise: float = 1.0):
    """Raw observations with RSNorm's running mean ± std, and what the network receives."""
    df = rsnorm_trace(steps, scale, drift, noise)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax.plot(df.step, df.raw, ".", color="0.7", ms=2, label="raw observation")
    ax.plot(df.step, df.running_mean, color=plots.method_color("SAC+OS"), label="running mean")
    ax.fill_between(df.step, df.running_mean - df.running_std, df.running_mean + df.running_std,
                    color=plots.method_color("SAC+OS"), alpha=0.2, label="± running std")
    ax.set(xlabel="agent step", ylabel="observation", title=f"RSNorm statistics (scale {scale:g}, drift {drift:g})")
    ax.legend(fontsize=8)
    bx.plot(df.step[1:], df.normalised[1:], ".", color=plots.method_color("SAC+OS"), ms=2)
    bx.axhline(0, color="0.3", lw=1)
    bx.set(xlabel="agent step", ylabel="normalised", title="what the networks see: (x - mean) / std")
    fig.tight_layout()
    return fig


def rsnorm_explorer():
    """Sliders for the stream's scale, drift and noise over :func:`rsnorm_figure`."""
    w = _ipywidgets()
    return w.interactive(lambda scale, drift, noise: _show(rsnorm_figure(500, scale, drift, noise)),
                         # FloatSlider, not FloatLogSlider: an executed FloatLogSlider interactive stalled nbclient
                         scale=w.FloatSlider(10.0, min=0.1, max=1000.0, step=0.1, description="scale"),
                         drift=w.FloatSlider(5.0, min=0.0, max=20.0, step=0.5, description="drift"),
                         noise=w.FloatSlider(1.0, min=0.0, max=3.0, step=0.1, description="noise"))


# ------------------------------------------------------------------------- interactions
def _single_components(methods) -> list[str]:
    """The single components a set of method (or preset) names covers (``SAC+OS`` -> ``OS``), if
    SAC is there; none without it, since every gain is measured from SAC."""
    lat = synergy.lattice(dict.fromkeys(plots.display_name(m) for m in methods))
    return sorted(c for corner in lat if len(corner) == 1 for c in corner) if frozenset() in lat else []


def _study_paths() -> dict[str, Path]:
    runs = paper.repo_root() / "data" / "runs"
    return {p.parent.name: p for p in sorted(runs.glob("*/results.csv"))} if runs.is_dir() else {}


def _study_coverage(path: Path) -> tuple[list[str], list[str]]:
    """The method (preset) names of a study's ``results.csv`` and the tasks every one of them has
    runs on: while a grid is still running its finished cells cover the tasks unevenly, and a
    per-task gain needs each method on the task."""
    cells = pd.read_csv(path, usecols=["exp_name", "env_name"]).drop_duplicates()
    methods = sorted(cells["exp_name"].unique())
    shared = cells.groupby("env_name", sort=False)["exp_name"].nunique()
    return methods, [e for e in dict.fromkeys(cells["env_name"]) if shared[e] == len(methods)]


def _makes_interaction_table(methods) -> bool:
    """SAC and at least two single-component methods: the least an interaction table needs."""
    return len(_single_components(methods)) >= 2


def interaction_sources() -> list[str]:
    """``"paper"`` plus every study under ``data/runs/`` whose ``results.csv`` has SAC and at least
    two single-component methods on a task they all share, the least an interaction table needs;
    a study still running its grid joins the list when its cells land."""
    def ready(path):
        methods, tasks = _study_coverage(path)
        return _makes_interaction_table(methods) and bool(tasks)
    return ["paper", *[name for name, path in _study_paths().items() if ready(path)]]


def _scores(source: str) -> tuple[dict, list[str], str]:
    """Score matrices ``{paper method name: (runs, tasks)}``, task names, and the score's unit."""
    if source == "paper":
        scores, tasks = paper.paper_scores(normalised=True)
        return scores, tasks, "normalised score (paper table, mean of 8 seeds)"
    paths = _study_paths()
    if source not in paths:
        raise ValueError(f"unknown source {source!r}; valid: {interaction_sources()}")
    methods, envs = _study_coverage(paths[source])
    if not (_makes_interaction_table(methods) and envs):
        raise ValueError(f"study {source!r} has methods {methods} on shared tasks {envs}: an interaction table "
                         f"needs SAC and >= 2 single-component methods (SAC+OS, SAC+R, SAC+ER) on a task they "
                         f"all have; ready sources: {interaction_sources()}")
    from . import stats
    results = pd.read_csv(paths[source])
    raw, envs = stats.score_matrix(results, stats.normaliser_table({e: 1.0 for e in envs}), envs=envs)
    scores = {plots.display_name(m): v for m, v in raw.items()}
    return scores, envs, f"final eval_return (study {source}, mean over seeds; the tasks all its methods have)"


STACKS = ("Naive Stack", "ROSER")  # drawn as joint gains when the source has them


def interaction_table(source: str = "paper") -> pd.DataFrame:
    """Per task: each single component's gain over SAC, the joint gain of each stack in
    ``STACKS`` the source has, the naive stack's sum of single gains and its excess (joint minus
    sum; > 0: the components help each other), all from ``synergy.task_contrast`` on the lattice
    of the source's methods."""
    scores, tasks, _ = _scores(source)
    singles = _single_components(scores)
    if len(singles) < 2:
        raise ValueError(f"{source} needs >= 2 single-component methods (SAC+OS, ...); has {singles}")
    gain = lambda corner: synergy.task_contrast(scores, {corner: 1, frozenset(): -1}, tasks)["value"]
    out = pd.DataFrame({"task": tasks})
    for c in singles:
        out[f"gain {c}"] = gain(frozenset({c})).to_numpy()
    for stack in STACKS:
        if stack in scores:
            out[f"joint gain {stack}"] = gain(synergy.components_of(stack)).to_numpy()
    if "Naive Stack" in scores:
        naive = synergy.components_of("Naive Stack")
        out["sum of singles"] = out[[f"gain {c}" for c in singles if c in naive]].sum(axis=1)
        out["excess Naive Stack"] = out["joint gain Naive Stack"] - out["sum of singles"]
    return out


def interaction_figure(source: str = "paper", sort_by: str = "task"):
    """Per task: stacked single-component gains over SAC and each stack's joint gain; a stack
    left of the bars' end helps less than its parts add up to (sub-additive)."""
    table = interaction_table(source)
    if sort_by != "task":
        if sort_by not in table.columns:
            raise ValueError(f"sort_by={sort_by!r}; valid: {['task', *table.columns[1:]]}")
        table = table.sort_values(sort_by, ascending=False)
    unit = _scores(source)[2]
    singles = [c for c in table.columns if c.startswith("gain ")]
    y = np.arange(len(table))
    fig, ax = plt.subplots(figsize=(8, 0.32 * len(table) + 1.8))
    pos, neg = np.zeros(len(table)), np.zeros(len(table))
    for c in singles:
        v = table[c].to_numpy()
        ax.barh(y, v, left=np.where(v >= 0, pos, neg), height=0.6, label=f"SAC+{c[5:]} - SAC",
                color=plots.method_color("SAC+" + c[5:]))
        pos, neg = pos + np.clip(v, 0, None), neg + np.clip(v, None, 0)
    for stack, marker in zip(STACKS, "D*"):
        if f"joint gain {stack}" in table:
            ax.plot(table[f"joint gain {stack}"], y, marker, color=plots.method_color(stack), mec="k",
                    ms=7, ls="none", label=f"{stack} - SAC")
    ax.axvline(0, color="0.3", lw=1)
    ax.set_yticks(y, table["task"], fontsize=8)
    ax.invert_yaxis()
    ax.set(xlabel=f"gain over SAC ({unit})",
           title="Single-component gains (bars, stacked) against the stacks' joint gains (markers)")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def interaction_explorer():
    """Menus for the data source (the paper or a study) and the sort order over :func:`interaction_figure`."""
    w = _ipywidgets()
    source = w.Dropdown(options=interaction_sources(), description="source")
    sort_by = w.Dropdown(options=["task", "excess Naive Stack", "joint gain ROSER", "joint gain Naive Stack"],
                         description="sort by")
    return w.interactive(lambda source, sort_by: _show(interaction_figure(source, sort_by)),
                         source=source, sort_by=sort_by)
