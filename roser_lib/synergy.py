"""Synergy tools over the component lattice: interactions, deltas, Shapley values, sign maps.

Why: the paper's claim is about how components combine (OS, R, ER; refinements R★, U2P), and
no evaluation library measures that. A *corner* of the lattice is a set of components; S(C) is
an aggregate (IQM by default) of the scores of the method whose components are exactly C.
Everything here is a linear contrast of corners, so one bootstrap serves all of it:

* interaction   I(A, B | base) = S(base+A+B) - S(base+A) - S(base+B) + S(base)
* add-one       S(base+c) - S(base);   leave-one-out   S(full) - S(full - c)
* stack excess  [S(stack) - S(base)] - sum_c [S(base+c) - S(base)]   (= I(A, B) for 2 components)
* Shapley       phi_c = sum_{T without c} |T|!(n-|T|-1)!/n! [S(T+c) - S(T)]  (needs every corner)

Inputs are rliable score dicts ``{method: (runs, tasks)}``; method names are parsed into
components (``components_of``) or given explicitly. Intervals come from
``stats.bootstrap_statistic`` (rliable's bootstrap; paired task bootstrap for one-run tables).
A needed corner that has no results is a ``ValueError`` naming it, never a NaN.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd

from roser_lib import stats

BASES = ("SAC", "DDPG")
ALIASES = {"Naive Stack": ("OS", "R", "ER"), "ROSER": ("OS", "R★", "ER(U2P)"),
           "ROSER(P)": ("OS", "R★", "ER")}
TOKENS = {"ER(P)": "ER", "U2P": "ER(U2P)", "R*": "R★", "Rstar": "R★"}


def components_of(name: str) -> frozenset:
    """Components of a method name: ``"SAC+OS+R★"`` -> {OS, R★}; ``"SAC"`` -> {}; aliases
    ``Naive Stack`` = {OS, R, ER}, ``ROSER`` = {OS, R★, ER(U2P)} (algorithms.md §8)."""
    parts = [p.strip() for p in name.split("+")]
    if parts[0] in BASES:
        parts = parts[1:]
    comps: set[str] = set()
    for p in parts:
        comps |= set(ALIASES[p]) if p in ALIASES else ({TOKENS.get(p, p)} if p else set())
    return frozenset(comps)


def fmt(corner) -> str:
    return "∅" if not corner else "+".join(sorted(corner))


def lattice(scores: dict, components: dict | None = None) -> dict:
    """Map corner (frozenset) -> method name; ``components`` overrides name parsing."""
    components = components or {}
    out: dict = {}
    for method in scores:
        corner = frozenset(components.get(method, components_of(method)))
        if corner in out:
            raise ValueError(f"methods {out[corner]!r} and {method!r} both have components "
                             f"{fmt(corner)}; pass components= to tell them apart")
        out[corner] = method
    return out


def _method(lat: dict, corner) -> str:
    corner = frozenset(corner)
    if corner not in lat:
        raise ValueError(f"needs S({fmt(corner)}): no method has exactly these components; the "
                         f"results have corners {sorted(fmt(c) for c in lat)}")
    return lat[corner]


def default_players(lat: dict) -> frozenset:
    """Components that appear as single-component corners (OS, R, ER for the paper)."""
    players = frozenset().union(*[c for c in lat if len(c) == 1])
    if not players:
        raise ValueError("no single-component corner in the results; pass players= explicitly")
    return players


def fast_aggregate(aggregate: str, arrays) -> "callable":
    """rliable's aggregate for one (runs, tasks) array, as the vectorised formula of
    ``stats.VECTORISED`` (scipy's trim_mean wrapper costs ~5 ms a call, x methods x reps in a
    runs bootstrap). Checked against rliable's own function on every array given."""
    ref, vec = stats.aggregate_func(aggregate), stats.VECTORISED[aggregate]

    def f(x):
        return float(vec(np.asarray(x, float)[..., None])[0])

    for a in arrays:
        if not np.isclose(f(a), ref(a), rtol=1e-9, atol=1e-12):
            raise AssertionError(f"vectorised {aggregate} {f(a)} != rliable's {ref(a)}")
    return f


def contrast(scores: dict, weights: dict, aggregate: str = "IQM", reps: int | None = None,
             seed: int = 0, bootstrap: str = "auto") -> dict:
    """sum_m w_m S(m) for methods m, with a 95% bootstrap CI (paired in task mode)."""
    names = stats._require(scores, list(weights))
    arrays, mode = stats.check_scores({m: scores[m] for m in names}, bootstrap)
    f, reps = stats.aggregate_func(aggregate), stats.default_reps(reps)
    if mode == "runs":
        f = fast_aggregate(aggregate, arrays.values())
    w = [float(weights[m]) for m in names]
    est, lo, hi = stats.bootstrap_statistic(
        [arrays[m] for m in names], lambda *xs: sum(wi * f(x) for wi, x in zip(w, xs)),
        mode, reps, seed, stacked=lambda d: [np.dot(w, stats.VECTORISED[aggregate](d))])
    terms = " ".join(f"{'+' if wi > 0 else '-'}{abs(wi):g}·S({m})" for m, wi in zip(names, w))
    note = stats.ONE_RUN_NOTE if all(a.shape[0] == 1 for a in arrays.values()) else ""
    return dict(estimate=est[0], ci_low=lo[0], ci_high=hi[0], significant=bool(lo[0] > 0 or hi[0] < 0),
                aggregate=aggregate, reps=reps, bootstrap=mode, terms=terms, note=note)


def _corner_weights(lat: dict, corner_weights: dict) -> dict:
    weights: dict = {}
    for corner, w in corner_weights.items():
        m = _method(lat, corner)
        weights[m] = weights.get(m, 0.0) + w
    return {m: w for m, w in weights.items() if w != 0}


def interaction(scores: dict, a: str, b: str, base=(), components: dict | None = None,
                **kw) -> dict:
    """I(A, B) = S(base+A+B) - S(base+A) - S(base+B) + S(base); > 0 means super-additive."""
    lat, base = lattice(scores, components), frozenset(base)
    out = contrast(scores, _corner_weights(lat, {base | {a, b}: 1, base | {a}: -1,
                                                 base | {b}: -1, base: 1}), **kw)
    return dict(a=a, b=b, base=fmt(base), **out)


def stack_excess(scores: dict, stack, base=(), components: dict | None = None,
                 **kw) -> pd.DataFrame:
    """Joint gain of a stack vs the sum of its single-component gains (rows: joint gain, sum of
    single gains, excess). Excess > 0: the stack is super-additive over ``base``."""
    lat, base, stack = lattice(scores, components), frozenset(base), frozenset(stack)
    players = sorted(stack - base)
    if len(players) < 2:
        raise ValueError(f"stack {fmt(stack)} adds {players} to base {fmt(base)}; need >= 2")
    joint = {stack: 1, base: -1}
    singles = {base: -len(players)} | {base | {p}: 1 for p in players}
    excess = {stack: 1, base: len(players) - 1} | {base | {p}: -1 for p in players}
    rows = []
    for label, cw in [("joint gain", joint), ("sum of single gains", singles), ("excess", excess)]:
        rows.append(dict(quantity=label, stack=fmt(stack), base=fmt(base),
                         **contrast(scores, _corner_weights(lat, cw), **kw)))
    return pd.DataFrame(rows)


def _deltas(scores, lat, pairs, kind, strict, kw) -> pd.DataFrame:
    rows = []
    for comp, plus, minus in pairs:
        try:
            out = contrast(scores, _corner_weights(lat, {plus: 1, minus: -1}), **kw)
            rows.append(dict(component=comp, kind=kind, status="ok", **out))
        except ValueError as err:
            if strict:
                raise
            rows.append(dict(component=comp, kind=kind, status=f"not computable: {err}",
                             estimate=np.nan, ci_low=np.nan, ci_high=np.nan))
    return pd.DataFrame(rows)


def add_one_deltas(scores: dict, base=(), players=None, components: dict | None = None,
                   strict: bool = False, **kw) -> pd.DataFrame:
    """S(base+c) - S(base) per component; missing corners give a ``status`` row (or raise)."""
    lat, base = lattice(scores, components), frozenset(base)
    players = sorted(frozenset(players) if players else default_players(lat) - base)
    return _deltas(scores, lat, [(c, base | {c}, base) for c in players], "add-one", strict, kw)


def leave_one_out_deltas(scores: dict, full=None, players=None, components: dict | None = None,
                         strict: bool = False, **kw) -> pd.DataFrame:
    """S(full) - S(full - c) per component (how much the full stack loses without c)."""
    lat = lattice(scores, components)
    full = frozenset(full) if full is not None else default_players(lat)
    players = sorted(frozenset(players) if players else full)
    return _deltas(scores, lat, [(c, full, full - {c}) for c in players], "leave-one-out",
                   strict, kw)


def complete_sublattices(scores: dict, components: dict | None = None, base=()) -> list:
    """Maximal player sets P whose every corner base+T (T subset of P) has results."""
    lat, base = lattice(scores, components), frozenset(base)
    cands = sorted(frozenset().union(*[c - base for c in lat if c >= base]))
    complete = [frozenset(p) for r in range(1, len(cands) + 1)
                for p in itertools.combinations(cands, r)
                if all(base | set(t) in lat for k in range(r + 1)
                       for t in itertools.combinations(p, k))]
    return sorted([p for p in complete if not any(p < q for q in complete)],
                  key=lambda p: (-len(p), sorted(p)))


def shapley_values(scores: dict, players=None, base=(), components: dict | None = None,
                   **kw) -> pd.DataFrame:
    """Shapley value of each player over the corners base+T; needs every corner (else error)."""
    lat, base = lattice(scores, components), frozenset(base)
    players = sorted(frozenset(players) if players else default_players(lat))
    n = len(players)
    missing = [fmt(base | set(t)) for k in range(n + 1) for t in itertools.combinations(players, k)
               if base | set(t) not in lat]
    if missing:
        raise ValueError(f"Shapley values over {players} need every corner; missing S(.) for "
                         f"{missing}. Complete sub-lattices here: "
                         f"{[sorted(p) for p in complete_sublattices(scores, components, base)]}")
    rows = []
    for c in players:
        others = [p for p in players if p != c]
        cw: dict = {}
        for k in range(n):
            w = math.factorial(k) * math.factorial(n - k - 1) / math.factorial(n)
            for t in itertools.combinations(others, k):
                cw[base | set(t) | {c}] = cw.get(base | set(t) | {c}, 0) + w
                cw[base | set(t)] = cw.get(base | set(t), 0) - w
        rows.append(dict(component=c, **contrast(scores, _corner_weights(lat, cw), **kw)))
    return pd.DataFrame(rows)


def sign_map(scores: dict, reference: str, methods=None, tasks=None, reps: int | None = None,
             seed: int = 0) -> pd.DataFrame:
    """Per task: delta = mean score of method - mean score of reference, its sign, and evidence.

    With >= 2 runs on both sides the per-task 95% CI (rliable, over runs) says whether the sign
    is resolved; with one run the ``evidence`` column says "single run: sign only".
    """
    methods = [m for m in (methods or scores) if m != reference]
    stats._require(scores, [reference, *methods])
    ref = np.asarray(scores[reference], float)
    tasks = list(tasks) if tasks is not None else [f"task{i}" for i in range(ref.shape[1])]
    rows = []
    for m in methods:
        arrays, _ = stats.check_scores({m: scores[m], reference: ref}, "tasks")
        x = arrays[m]
        delta = x.mean(0) - ref.mean(0)
        if x.shape[0] >= 2 and ref.shape[0] >= 2:
            _, lo, hi = stats.bootstrap_statistic([x, ref], lambda a, b: a.mean(0) - b.mean(0),
                                                  "runs", stats.default_reps(reps), seed)
            evidence = np.where((lo > 0) | (hi < 0), "CI excludes 0", "CI includes 0")
        else:
            lo = hi = np.full_like(delta, np.nan)
            evidence = np.full(delta.shape, "single run: sign only", dtype=object)
        rows.append(pd.DataFrame(dict(task=tasks, method=m, reference=reference, delta=delta,
                                      sign=np.sign(delta).astype(int), ci_low=lo, ci_high=hi,
                                      evidence=evidence)))
    return pd.concat(rows, ignore_index=True)


def task_contrast(scores: dict, corner_weights: dict, tasks=None,
                  components: dict | None = None) -> pd.DataFrame:
    """A corner contrast task by task (mean over runs): where is a stack super-additive?"""
    lat = lattice(scores, components)
    weights = _corner_weights(lat, corner_weights)
    value = sum(w * np.asarray(scores[m], float).mean(0) for m, w in weights.items())
    tasks = list(tasks) if tasks is not None else [f"task{i}" for i in range(len(value))]
    return pd.DataFrame(dict(task=tasks, value=value, sign=np.sign(value).astype(int)))
