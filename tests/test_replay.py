"""Behaviour tests for roser_lib.replay (spec §4 windows, §6 ER, §7 U2P), seed-vectorised (issue 8).

Every random draw comes from seeded per-member generators, so every test is deterministic; the
chi-square thresholds (p > 1e-3) would be failed by any systematic error in the sampling
distribution at these sizes.  The parity tests check the property the vectorised trainer relies
on: member k of a K-member buffer draws exactly what a one-member buffer with k's data and k's
generator seed draws.
"""
import io

import numpy as np
import pytest
import torch
from scipy.stats import chisquare

from roser_lib.replay import (Batch, ReplayBuffer, WindowBatch, beta_schedule, laber_subsample,
                              lap_priority, per_priority, relo_priority, u2p_alpha)

OBS, ACT = 3, 2
MEMBER = 1000.0     # member k's transitions carry the value c + MEMBER * k, so leaks show


def _gens(*seeds):
    return [torch.Generator().manual_seed(s) for s in seeds]


def _buf(capacity, K=1, prioritised=True, seeds=None):
    seeds = range(100, 100 + K) if seeds is None else seeds
    return ReplayBuffer(OBS, ACT, capacity, n_members=K, prioritised=prioritised, generators=_gens(*seeds))


def _add(buf, c, term=False, trunc=False, ep=0, step=0):
    """One transition per member; member k's contents encode v = c + MEMBER*k (obs[0]=v,
    next_obs[0]=v+.5, action=[v, -v], reward=v).  term/trunc/ep/step: scalar or one per member."""
    K = buf.n_members
    per = lambda x: np.broadcast_to(np.asarray(x), (K,))
    v = c + MEMBER * np.arange(K, dtype=np.float32)
    ep, step = per(ep).astype(np.float32), per(step).astype(np.float32)
    buf.add(np.stack([v, ep, step], 1), np.stack([v, -v], 1), torch.tensor(v),
            torch.tensor(np.stack([v + 0.5, ep, step + 1.0], 1)), per(term).copy(), per(trunc).copy())


def _filled(n, capacity=None, K=1, prioritised=True, seeds=None):
    buf = _buf(capacity or n, K, prioritised, seeds)
    for c in range(n):
        _add(buf, c)
    return buf


def _counts(buf, n_draws, alpha, chunk=20_000):
    counts = np.zeros((buf.n_members, len(buf)))
    for _ in range(n_draws // chunk):
        b = buf.sample(chunk, alpha)
        for k in range(buf.n_members):
            counts[k] += np.bincount(b.idx[k].numpy(), minlength=len(buf))
    return counts


def _exact_p(prio, alpha):
    w = np.asarray(prio, np.float64) ** alpha
    return w / w.sum()


# ------------------------------------------------------------------ prioritised sampling
def test_prioritised_frequencies_match_exact_probabilities_per_member_for_changing_alpha():
    K, n = 2, 20
    buf = _filled(n, K=K)
    rng = np.random.default_rng(1)
    prio = np.stack([rng.permutation(np.linspace(0.05, 7.0, n)), rng.uniform(0.1, 3.0, n)])
    buf.update_priorities(torch.arange(n).repeat(K, 1), torch.tensor(prio))
    # alpha changes between calls on the same buffer, then priorities change and alpha changes again
    for phase in range(2):
        for alpha in ((0.0, 0.4, 1.0) if phase == 0 else (1.0, 0.0, 0.4)):
            draws = 200_000
            counts = _counts(buf, draws, alpha)
            for k in range(K):
                p = _exact_p(prio[k], alpha)
                assert chisquare(counts[k], draws * p).pvalue > 1e-3, (phase, alpha, k)
            b = buf.sample(512, alpha)
            assert b.prob.dtype == torch.float64 and b.prob.shape == (K, 512)
            for k in range(K):
                np.testing.assert_allclose(b.prob[k].numpy(), _exact_p(prio[k], alpha)[b.idx[k].numpy()],
                                           rtol=1e-12)
        prio = prio[:, ::-1].copy() * 3.0
        buf.update_priorities(torch.arange(n).repeat(K, 1), torch.tensor(prio))


def test_one_alpha_per_member():
    K, n = 3, 12
    buf = _filled(n, K=K)
    prio = np.random.default_rng(2).uniform(0.05, 5.0, (K, n))
    buf.update_priorities(torch.arange(n).repeat(K, 1), torch.tensor(prio))
    alphas = [0.0, 0.4, 1.0]
    counts = _counts(buf, 200_000, alphas)
    for k, a in enumerate(alphas):
        assert chisquare(counts[k], 200_000 * _exact_p(prio[k], a)).pvalue > 1e-3, k
    b = buf.sample(256, torch.tensor(alphas, dtype=torch.float64))
    for k, a in enumerate(alphas):
        np.testing.assert_allclose(b.prob[k].numpy(), _exact_p(prio[k], a)[b.idx[k].numpy()], rtol=1e-12)
    with pytest.raises(ValueError, match="one per member"):
        buf.sample(4, [0.4, 0.4])
    with pytest.raises(ValueError, match="alpha"):
        buf.sample(4, -0.1)


def test_uniform_buffer_ignores_alpha_and_has_no_prob():
    buf = _filled(20, K=2, prioritised=False)
    buf.update_priorities(torch.arange(20).repeat(2, 1), torch.linspace(0.1, 9, 20).repeat(2, 1))
    counts = _counts(buf, 200_000, alpha=1.0)
    for k in range(2):
        assert chisquare(counts[k]).pvalue > 1e-3
    b = buf.sample(8, 0.4)
    assert b.prob is None and b.idx.shape == (2, 8) and b.obs.shape == (2, 8, OBS)


def test_zero_priority_never_drawn_and_all_zero_names_the_member():
    buf = _filled(5, K=2)
    buf.update_priorities(torch.tensor([[0, 3], [1, 1]]), torch.tensor([[0.0, 0.0], [0.0, 0.0]]))
    idx = buf.sample(50_000, 0.7).idx
    assert not bool(torch.isin(idx[0], torch.tensor([0, 3])).any())
    assert not bool((idx[1] == 1).any()) and bool(torch.isin(idx[1], torch.tensor([0, 3])).any())
    buf.update_priorities(torch.arange(5)[None].repeat(2, 1), torch.tensor([[1.0] * 5, [0.0] * 5]))
    with pytest.raises(ValueError, match=r"member\(s\) \[1\] are zero"):
        buf.sample(4, 0.5)
    assert buf.sample(4, [0.5, 0.0]).idx.shape == (2, 4)    # member 1 uniform still works


def test_is_weights_hand_computed_per_member():
    buf = _filled(4, K=2)
    prob = torch.tensor([[0.1, 0.2, 0.3, 0.4], [0.25, 0.05, 0.25, 0.5]], dtype=torch.float64)
    w = buf.is_weights(prob, beta=0.5)
    assert w.dtype == torch.float32 and w.shape == (2, 4)
    for k in range(2):
        raw = (4 * prob[k].numpy()) ** -0.5              # row 0: [1.5811, 1.1180, 0.9129, 0.7906]
        np.testing.assert_allclose(w[k].numpy(), raw / raw.max(), rtol=1e-6)   # each member's own max
    np.testing.assert_allclose(w[:, 0].numpy(), [1.0, 1.0 / 5 ** 0.5], rtol=1e-6)  # row 1's max is at P=0.05
    # uniform prob 1/N gives all-ones weights for any beta
    assert torch.equal(buf.is_weights(torch.full((2, 3), 0.25, dtype=torch.float64), 1.0), torch.ones(2, 3))
    with pytest.raises(ValueError, match="prob must have shape"):
        buf.is_weights(prob[0], 0.5)


def test_running_max_priority_per_member_including_overwrite_and_no_leak():
    buf = _buf(4, K=2)
    assert buf.max_priority.tolist() == [1.0, 1.0]
    _add(buf, 0)
    _add(buf, 1)
    assert buf._priority[:, :2].tolist() == [[1.0, 1.0], [1.0, 1.0]]
    buf.update_priorities(torch.tensor([[0, 1], [0, 1]]), torch.tensor([[0.3, 5.0], [0.7, 0.2]]))
    assert buf.max_priority.tolist() == [5.0, 1.0]       # member 1 never saw more than 1
    buf.update_priorities(torch.tensor([[1], [0]]), torch.tensor([[0.2], [0.9]]))   # running max
    assert buf.max_priority.tolist() == [5.0, 1.0]
    _add(buf, 2)
    assert buf._priority[:, 2].tolist() == [5.0, 1.0]
    buf.update_priorities(torch.tensor([[2], [2]]), torch.tensor([[8.0], [0.0]]))
    _add(buf, 3)
    _add(buf, 4)    # overwrites physical slot 0 (priorities were 0.3 / 0.9)
    np.testing.assert_allclose(buf._priority.numpy(), [[8.0, 0.2, 8.0, 8.0], [1.0, 0.2, 0.0, 1.0]])
    # prob reflects the overwritten slot's new priority, per member
    b = buf.sample(1000, 1.0)
    for k in range(2):
        np.testing.assert_allclose(b.prob[k].numpy(), (buf._priority[k] / buf._priority[k].sum())[b.idx[k]].numpy())


def test_update_priorities_validates_and_keeps_members_apart():
    buf = _filled(3, K=2)
    with pytest.raises(ValueError, match="idx"):
        buf.update_priorities(torch.tensor([[3], [0]]), torch.tensor([[1.0], [1.0]]))
    with pytest.raises(ValueError, match="priorities"):
        buf.update_priorities(torch.tensor([[0], [0]]), torch.tensor([[-1.0], [1.0]]))
    with pytest.raises(ValueError, match="priorities"):
        buf.update_priorities(torch.tensor([[0], [0]]), torch.tensor([[1.0], [float("nan")]]))
    with pytest.raises(ValueError, match="n_members=2"):
        buf.update_priorities(torch.tensor([0]), torch.tensor([1.0]))
    with pytest.raises(ValueError, match="shape"):
        buf.update_priorities(torch.tensor([[0, 1], [0, 1]]), torch.tensor([[1.0], [1.0]]))
    # last write wins within a member; the same slot of the other member is its own
    buf.update_priorities(torch.tensor([[1, 1], [1, 2]]), torch.tensor([[2.0, 3.0], [4.0, 5.0]]))
    assert buf._priority.tolist() == [[1.0, 3.0, 1.0], [1.0, 4.0, 5.0]]


# ------------------------------------------------------------------ parity: member k == a K=1 buffer
def _parity_setup(K=3, n=900, capacity=700):
    """A K-member buffer and K one-member buffers with member k's data and generator seed.
    Different truncation patterns and priorities per member; the buffer wraps (n > capacity)."""
    seeds = [31 + 7 * k for k in range(K)]
    big = _buf(capacity, K, seeds=seeds)
    singles = [_buf(capacity, 1, seeds=[s]) for s in seeds]
    rng = np.random.default_rng(3)
    ep_len = [9, 13, 6]
    for c in range(n):
        trunc = np.array([(c + 1) % ep_len[k % 3] == 0 for k in range(K)])
        term = np.array([c % 17 == 5 and k == 1 for k in range(K)])
        obs, act = rng.normal(size=(K, OBS)), rng.normal(size=(K, ACT))
        rew, nxt = rng.normal(size=K), rng.normal(size=(K, OBS))
        big.add(obs, act, rew, nxt, term, trunc)
        for k, s in enumerate(singles):
            s.add(obs[k:k + 1], act[k:k + 1], rew[k:k + 1], nxt[k:k + 1], term[k:k + 1], trunc[k:k + 1])
    return big, singles


def _assert_batch_rows_equal(b, singles_batches):
    for k, s in enumerate(singles_batches):
        for f in ("obs", "action", "reward", "next_obs", "terminated", "idx", "prob"):
            x, y = getattr(b, f), getattr(s, f)
            if x is None or y is None:
                assert x is None and y is None, f
            else:
                assert torch.equal(x[k], y[0]), (f, k)


def test_member_k_draws_exactly_what_a_one_member_buffer_draws():
    big, singles = _parity_setup()
    K, n = big.n_members, len(big)
    prio = torch.rand(K, n, generator=torch.Generator().manual_seed(5), dtype=torch.float64) * 4 + 0.01
    big.update_priorities(torch.arange(n).repeat(K, 1), prio)
    for k, s in enumerate(singles):
        s.update_priorities(torch.arange(n)[None], prio[k:k + 1])
    for step in range(4):
        for alpha in (0.0, 0.4, 1.0, [0.4, 0.0, 1.0]):
            b = big.sample(64, alpha)
            sb = [s.sample(64, alpha[k] if isinstance(alpha, list) else alpha) for k, s in enumerate(singles)]
            _assert_batch_rows_equal(b, sb)
            w = big.is_weights(b.prob, 0.6)
            for k, s in enumerate(singles):
                assert torch.equal(w[k], s.is_weights(sb[k].prob, 0.6)[0])
        # priorities written from each member's own TD errors (a PER update)
        td = torch.rand(K, 64, generator=torch.Generator().manual_seed(step), dtype=torch.float64) * 3
        big.update_priorities(b.idx, per_priority(td))
        for k, s in enumerate(singles):
            s.update_priorities(sb[k].idx, per_priority(td[k:k + 1]))
        # uniform large batch + LaBER sub-sample with the same generators
        u = big.sample_uniform_indices(256)
        big_batch = big.gather(u)
        td_big = big_batch.reward.abs() + big_batch.obs[..., 0].abs()   # any per-sample |delta|
        pos, lw = laber_subsample(td_big, 64, big.generators)
        sub = big_batch.subset(pos)
        for k, s in enumerate(singles):
            uk = s.sample_uniform_indices(256)
            assert torch.equal(u[k], uk[0])
            gk = s.gather(uk)
            pk, wk = laber_subsample(gk.reward.abs() + gk.obs[..., 0].abs(), 64, s.generators)
            assert torch.equal(pos[k], pk[0]) and torch.equal(lw[k], wk[0])
            assert torch.equal(sub.obs[k], gk.subset(pk).obs[0]) and torch.equal(sub.idx[k], gk.idx[0][pk[0]])
        # windows: per-member truncations, the member's own generator
        wb = big.sample_windows(32, 5)
        for k, s in enumerate(singles):
            ws = s.sample_windows(32, 5)
            for f in ("obs", "action", "reward", "next_obs", "terminated"):
                assert torch.equal(getattr(wb, f)[k], getattr(ws, f)[0]), (f, k)
        _extend(big, singles, step)     # the write head moves on: one more transition each
    assert big.max_priority.tolist() == [s.max_priority.item() for s in singles]


def _extend(big, singles, c):
    K = big.n_members
    rng = np.random.default_rng(100 + c)
    obs, act, rew, nxt = rng.normal(size=(K, OBS)), rng.normal(size=(K, ACT)), rng.normal(size=K), rng.normal(size=(K, OBS))
    term, trunc = np.zeros(K, bool), np.arange(K) == c % K
    big.add(obs, act, rew, nxt, term, trunc)
    for k, s in enumerate(singles):
        s.add(obs[k:k + 1], act[k:k + 1], rew[k:k + 1], nxt[k:k + 1], term[k:k + 1], trunc[k:k + 1])


# ------------------------------------------------------------------ schedules and priorities
def test_u2p_alpha_spec_points_continuity_monotone_and_validation():
    T = 100_000
    assert u2p_alpha(0, T) == 0.0
    assert u2p_alpha(20_000, T) == 0.0
    assert u2p_alpha(35_000, T) == pytest.approx(0.175, abs=1e-12)
    assert u2p_alpha(50_000, T) == pytest.approx(0.3, abs=1e-12)
    assert u2p_alpha(80_000, T) == pytest.approx(0.4, abs=1e-12)
    assert u2p_alpha(T, T) == pytest.approx(0.4)
    for edge in (20_000, 80_000):
        assert abs(u2p_alpha(edge - 1e-3, T) - u2p_alpha(edge + 1e-3, T)) < 1e-6
    vals = [u2p_alpha(t, T) for t in np.linspace(-10, T + 10, 2001)]
    assert all(b >= a for a, b in zip(vals, vals[1:]))
    for kwargs, bad in (({"start_frac": 0.8, "end_frac": 0.8}, "start_frac"),
                        ({"start_frac": 0.9, "end_frac": 0.2}, "start_frac"),
                        ({"alpha_final": -0.1}, "alpha_final"),
                        ({"end_frac": 1.5}, "end_frac")):
        with pytest.raises(ValueError, match=bad):
            u2p_alpha(1, T, **kwargs)
    for total in (0, -5):
        with pytest.raises(ValueError, match="total"):
            u2p_alpha(1, total)


def test_beta_schedule():
    assert beta_schedule(0, 1000) == pytest.approx(0.4)
    assert beta_schedule(500, 1000) == pytest.approx(0.7)
    assert beta_schedule(1000, 1000) == pytest.approx(1.0)
    assert beta_schedule(5000, 1000) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="total"):
        beta_schedule(1, 0)


def test_priority_functions():
    td = torch.tensor([0.0, 0.5, -2.0, 3.0], requires_grad=True)
    assert torch.allclose(per_priority(td), torch.tensor([1e-6, 0.5 + 1e-6, 2 + 1e-6, 3 + 1e-6]))
    assert torch.equal(lap_priority(td), torch.tensor([1.0, 1.0, 2.0, 3.0]))
    assert per_priority(td.view(2, 2)).shape == (2, 2)    # works on (K, B) too
    lo = torch.tensor([1.0, 0.2, 3.0, 0.5], requires_grad=True)
    lh = torch.tensor([0.4, 0.7, 3.0, -0.5])
    pr = relo_priority(lo, lh)
    assert not pr.requires_grad
    assert torch.allclose(pr, torch.tensor([0.6 + 0.01, 0.01, 0.01, 1.0 + 0.01]))
    with pytest.raises(ValueError, match="shape"):
        relo_priority(lo, lh[:2])


# ------------------------------------------------------------------ LaBER (spec §6)
def test_laber_subsample_distribution_and_weights_per_member():
    """Sub-sample frequencies are proportional to |delta| per member, weights are mean(p)/p_i, and
    the weighted sub-sample reproduces the uniform large batch (E[count_i w_i]/B = 1/M)."""
    M, B = 12, 200_000
    g = torch.Generator().manual_seed(3)
    td = torch.stack([torch.rand(M, generator=g) * 4, -torch.linspace(0.1, 6.0, M)])   # sign ignored
    pos, w = laber_subsample(td, B, _gens(0, 1))
    assert pos.shape == (2, B) and pos.dtype == torch.int64 and w.shape == (2, B) and w.dtype == torch.float32
    for k in range(2):
        p = td[k].double().abs().numpy() + 1e-12
        counts = np.bincount(pos[k].numpy(), minlength=M)
        assert chisquare(counts, B * p / p.sum()).pvalue > 1e-3, k
        np.testing.assert_allclose(w[k].numpy(), (p.mean() / p)[pos[k].numpy()], rtol=1e-6)
        weighted = np.bincount(pos[k].numpy(), weights=w[k].double().numpy(), minlength=M) / B
        P = p / p.sum()
        sd = (p.mean() / p) * np.sqrt(P * (1 - P) / B)     # std of count_i w_i / B
        assert np.all(np.abs(weighted - 1 / M) < 5 * sd), k
    # a member's draw depends only on its own row and generator
    pos2, _ = laber_subsample(torch.stack([td[0], torch.ones(M)]), 1000, _gens(0, 9))
    assert torch.equal(pos2[0], laber_subsample(td[:1], 1000, _gens(0))[0][0])
    # weights by hand: mean(p) = 3 for |delta| = [1, 2, 3, 6]
    pos, w = laber_subsample(torch.tensor([[1.0, 2.0, 3.0, 6.0]]), 8, _gens(0))
    np.testing.assert_allclose(w[0].numpy(), (3.0 / torch.tensor([1.0, 2.0, 3.0, 6.0]))[pos[0]].numpy(), rtol=1e-6)
    pos, w = laber_subsample(torch.zeros(2, 5), 4, _gens(0, 1))        # all-zero still works
    assert torch.allclose(w, torch.ones(2, 4))
    with pytest.raises(ValueError, match="one generator per member"):
        laber_subsample(td, 4, _gens(0))
    with pytest.raises(ValueError, match="shape"):
        laber_subsample(td[0], 4, _gens(0))


# ------------------------------------------------------------------ windows (spec §4)
def _build_episodes(buf, lengths, ends):
    """Per member k, add episodes lengths[k] with ends[k] in {'trunc', 'term', 'both', 'open'};
    every member's lengths sum to the same total.  Returns flags[k][c] = (term, trunc, ep)."""
    K = buf.n_members
    flags = [[] for _ in range(K)]
    for k in range(K):
        for ep, (L, end) in enumerate(zip(lengths[k], ends[k])):
            for s in range(L):
                last = s == L - 1
                flags[k].append((last and end in ("term", "both"), last and end in ("trunc", "both"), ep, s))
    total = len(flags[0])
    assert all(len(f) == total for f in flags)
    for c in range(total):
        _add(buf, c, [flags[k][c][0] for k in range(K)], [flags[k][c][1] for k in range(K)],
             [flags[k][c][2] for k in range(K)], [flags[k][c][3] for k in range(K)])
    return flags


def _reference_starts(flags, first, H):
    """Counters of valid window starts among stored counters first..len(flags)-1 (brute force)."""
    last = len(flags) - 1
    return {j for j in range(first, last - H + 2)
            if not any(flags[i][1] and not flags[i][0] for i in range(j, j + H - 1))}


def _check_windows(buf, flags, first, H, draws=6000):
    wb = buf.sample_windows(draws, H)
    assert isinstance(wb, WindowBatch)
    K = buf.n_members
    assert wb.obs.shape == (K, draws, H, OBS) and wb.terminated.shape == (K, draws, H)
    out = []
    for k in range(K):
        c = (wb.obs[k, :, :, 0] - MEMBER * k).long()              # member k's own transitions only
        # consecutive transitions, fields aligned (encoded counter everywhere)
        assert torch.equal(c, c[:, :1] + torch.arange(H))
        v = c.float() + MEMBER * k
        assert torch.equal(wb.reward[k], v) and torch.equal(wb.action[k, :, :, 0], v)
        assert torch.equal(wb.next_obs[k, :, :, 0], v + 0.5)
        assert int(c.min()) >= first and int(c.max()) <= len(flags[k]) - 1    # never past the write head
        term = torch.tensor([f[0] for f in flags[k]], dtype=torch.float32)
        assert torch.equal(wb.terminated[k], term[c])
        for row in c.tolist():
            for i in row[:-1]:
                assert not (flags[k][i][1] and not flags[k][i][0]), f"member {k}: window crosses a truncation"
        assert set(c[:, 0].tolist()) == _reference_starts(flags[k], first, H)   # every start reachable
        out.append(c)
    return wb, out


def test_windows_respect_each_members_truncations_allow_termination_and_reach_every_start():
    lengths = [[7, 3, 12, 1, 5, 9, 2, 6, 4], [10, 10, 10, 10, 9], [4, 8, 2, 11, 6, 7, 11]]
    ends = [["trunc", "term", "trunc", "term", "both", "term", "trunc", "trunc", "open"],
            ["trunc", "term", "trunc", "term", "open"],
            ["term", "trunc", "trunc", "term", "both", "trunc", "open"]]
    buf = _buf(100, K=3, prioritised=False)
    flags = _build_episodes(buf, lengths, ends)
    wb, cs = _check_windows(buf, flags, 0, 5)
    for k in range(3):
        ep = wb.obs[k, :, :, 1]
        crossed = (ep[:, 1:] != ep[:, :-1]).any(1)
        # windows that change episode do so only right after a termination of that member
        assert bool(crossed.any())
        for row, cr in zip(cs[k].tolist(), crossed.tolist()):
            if cr:
                assert any(flags[k][i][0] for i in row[:-1])
    # the members' valid starts really differ (member 1's truncation at 9 is not member 0's)
    starts = [set(c[:, 0].tolist()) for c in cs]
    assert starts[0] != starts[1] != starts[2]
    # horizon 1: every stored transition is a valid start
    _check_windows(buf, flags, 0, 1)


def test_windows_never_straddle_the_wrap_seam():
    lengths = [[9, 4, 11, 6, 8, 3, 10, 7, 5, 12], [20, 15, 25, 15]]      # 75 transitions each
    ends = [["term", "trunc", "term", "term", "trunc", "both", "term", "term", "trunc", "open"],
            ["trunc", "trunc", "term", "open"]]
    total = 75
    for cap in (30, 25, 75, 40):                         # seam at different write positions
        buf = _buf(cap, K=2)
        flags = _build_episodes(buf, lengths, ends)
        assert len(buf) == cap
        _check_windows(buf, flags, total - cap, 5)


def test_window_cache_invalidates_on_add():
    buf = _buf(50, K=2)
    flags = _build_episodes(buf, [[6], [6]], [["open"], ["open"]])
    _check_windows(buf, flags, 0, 3, draws=2000)
    s1 = buf._valid_window_starts(3)
    assert buf._valid_window_starts(3) is s1             # cached between calls without adds
    _add(buf, 6, trunc=[True, False])                    # only member 0 truncates here
    _add(buf, 7, ep=[1, 0], step=[0, 7])
    flags[0] += [(False, True, 0, 6), (False, False, 1, 0)]
    flags[1] += [(False, False, 0, 6), (False, False, 0, 7)]
    _, cs = _check_windows(buf, flags, 0, 3, draws=3000)  # member 0: starts 5, 6 would cross it
    assert 5 not in set(cs[0][:, 0].tolist()) and 5 in set(cs[1][:, 0].tolist())
    with pytest.raises(ValueError, match="horizon"):
        buf.sample_windows(4, 60)


# ------------------------------------------------------------------ storage
def test_circular_overwrite_gather_subset_and_shapes():
    buf = _filled(8, capacity=5, K=2)
    assert len(buf) == 5
    assert buf._obs[:, :, 0].tolist() == [[5.0, 6.0, 7.0, 3.0, 4.0], [1005.0, 1006.0, 1007.0, 1003.0, 1004.0]]
    b = buf.gather(torch.tensor([[0, 3], [3, 4]]))
    assert isinstance(b, Batch) and b.prob is None
    assert b.obs[..., 0].tolist() == [[5.0, 3.0], [1003.0, 1004.0]]
    assert b.next_obs[..., 0].tolist() == [[5.5, 3.5], [1003.5, 1004.5]]
    assert b.terminated.dtype == torch.float32 and b.terminated.shape == (2, 2)
    sub = b.subset(torch.tensor([[1, 1, 0], [0, 0, 0]]))
    assert sub.obs[..., 0].tolist() == [[3.0, 3.0, 5.0], [1003.0] * 3] and sub.idx.tolist() == [[3, 3, 0], [3, 3, 3]]
    idx = buf.sample_uniform_indices(10_000)
    assert idx.dtype == torch.int64 and idx.shape == (2, 10_000)
    assert set(idx[0].tolist()) == set(idx[1].tolist()) == set(range(5))
    assert buf.memory_bytes() == 2 * 5 * (2 * OBS * 4 + ACT * 4 + 4 + 1 + 1 + 8)
    with pytest.raises(ValueError, match=r"obs must have shape \(2, 3\)"):
        buf.add(np.zeros((2, OBS + 1)), np.zeros((2, ACT)), np.zeros(2), np.zeros((2, OBS)), [False] * 2, [False] * 2)
    with pytest.raises(ValueError, match="reward"):
        buf.add(np.zeros((2, OBS)), np.zeros((2, ACT)), 0.0, np.zeros((2, OBS)), [False] * 2, [False] * 2)
    with pytest.raises(ValueError, match="idx"):
        buf.gather(torch.tensor([[0], [5]]))
    with pytest.raises(ValueError, match="empty"):
        _buf(3).sample(2)


def test_generators_are_validated_and_default_to_one_per_member():
    with pytest.raises(ValueError, match="one generator per member"):
        ReplayBuffer(OBS, ACT, 4, n_members=3, generators=_gens(0, 1))
    with pytest.raises(ValueError, match="torch.Generator"):
        ReplayBuffer(OBS, ACT, 4, n_members=1, generators=[0])
    with pytest.raises(ValueError, match="n_members"):
        ReplayBuffer(OBS, ACT, 4, n_members=0)
    buf = ReplayBuffer(OBS, ACT, 4, n_members=2)
    assert len(buf.generators) == 2 and buf.generators[0] is not buf.generators[1]


def test_state_dict_round_trip_reproduces_the_next_draws():
    buf = _buf(30, K=2, seeds=[7, 8])
    _build_episodes(buf, [[9, 8, 12, 7], [10, 10, 10, 6]], [["term", "trunc", "trunc", "open"]] * 2)
    buf.update_priorities(torch.arange(0, 30, 3).repeat(2, 1),
                          torch.rand(2, 10, generator=torch.Generator().manual_seed(1)) * 5 + 2)
    buf.sample(16, 0.4)                                  # the generators have moved on
    f = io.BytesIO()
    torch.save(buf.state_dict(), f)                      # survives a checkpoint file
    f.seek(0)
    new = _buf(30, K=2, seeds=[70, 80])                  # other seeds: the state must override them
    new.load_state_dict(torch.load(f, weights_only=True))
    assert torch.equal(new.max_priority, buf.max_priority) and len(new) == len(buf)

    def draw(b):
        s, w = b.sample(64, 0.4), b.sample_windows(32, 5)
        pos, lw = laber_subsample(s.prob, 8, b.generators)
        return s.idx, s.prob, s.obs, w.obs, b.sample(16).idx, b.sample_uniform_indices(8), pos, lw

    for x, y in zip(draw(buf), draw(new)):
        assert torch.equal(x, y)
    for b in (buf, new):                                 # same write head after resume
        _add(b, 999)
    for x, y in zip(draw(buf), draw(new)):
        assert torch.equal(x, y)
    partial = _filled(4, capacity=10, K=2)               # not-yet-full buffer round trip
    again = _buf(10, K=2)
    again.load_state_dict(partial.state_dict())
    _add(again, 4)
    assert again._obs[:, :5, 0].tolist() == [[0, 1, 2, 3, 4], [1000, 1001, 1002, 1003, 1004]]
    with pytest.raises(ValueError, match="capacity"):
        _buf(11, K=2).load_state_dict(partial.state_dict())
    with pytest.raises(ValueError, match="n_members"):
        _buf(10, K=3).load_state_dict(partial.state_dict())
