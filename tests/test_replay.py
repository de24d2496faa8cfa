"""Behaviour tests for roser_lib.replay (spec §4 windows, §6 ER, §7 U2P).

Every statistical test uses a fixed torch seed, so it is deterministic; the chi-square thresholds
(p > 1e-3) would be failed by any systematic error in the sampling distribution at these sizes.
"""
import io

import numpy as np
import pytest
import torch
from scipy.stats import chisquare

from roser_lib.replay import (Batch, ReplayBuffer, WindowBatch, beta_schedule, laber_subsample,
                              lap_priority, per_priority, relo_priority, u2p_alpha)

OBS, ACT = 3, 2


def _add(buf, c, term=False, trunc=False, ep=0, step=0):
    """Transition whose contents encode its insertion counter c (obs[0]=c, next_obs[0]=c+.5)."""
    buf.add(np.array([c, ep, step], np.float32), np.array([c, -c], np.float32), float(c),
            torch.tensor([c + 0.5, ep, step + 1.0]), term, trunc)


def _filled(n, capacity=None, prioritised=True):
    buf = ReplayBuffer(OBS, ACT, capacity or n, prioritised=prioritised)
    for c in range(n):
        _add(buf, c)
    return buf


def _counts(buf, n_draws, alpha, chunk=20_000):
    counts = np.zeros(len(buf))
    for _ in range(n_draws // chunk):
        b = buf.sample(chunk, alpha)
        counts += np.bincount(b.idx.numpy(), minlength=len(buf))
    return counts


def _exact_p(prio, alpha):
    w = np.asarray(prio, np.float64) ** alpha
    return w / w.sum()


# ------------------------------------------------------------------ prioritised sampling
def test_prioritised_frequencies_match_exact_probabilities_for_changing_alpha():
    torch.manual_seed(0)
    buf = _filled(20)
    prio = np.linspace(0.05, 7.0, 20)
    np.random.default_rng(1).shuffle(prio)
    buf.update_priorities(torch.arange(20), torch.tensor(prio))
    # alpha changes between calls on the same buffer, then priorities change and alpha changes again
    for phase in range(2):
        for alpha in ((0.0, 0.4, 1.0) if phase == 0 else (1.0, 0.0, 0.4)):
            n = 200_000
            counts = _counts(buf, n, alpha)
            p = _exact_p(prio, alpha)
            assert chisquare(counts, n * p).pvalue > 1e-3, (phase, alpha)
            b = buf.sample(512, alpha)
            assert b.prob.dtype == torch.float64
            np.testing.assert_allclose(b.prob.numpy(), p[b.idx.numpy()], rtol=1e-12)
        prio = prio[::-1].copy() * 3.0
        buf.update_priorities(torch.arange(20), torch.tensor(prio))


def test_uniform_buffer_ignores_alpha_and_has_no_prob():
    torch.manual_seed(1)
    buf = _filled(20, prioritised=False)
    buf.update_priorities(torch.arange(20), torch.linspace(0.1, 9, 20))
    counts = _counts(buf, 200_000, alpha=1.0)
    assert chisquare(counts).pvalue > 1e-3
    assert buf.sample(8, 0.4).prob is None


def test_zero_priority_never_drawn_and_all_zero_is_an_error():
    torch.manual_seed(2)
    buf = _filled(5)
    buf.update_priorities(torch.tensor([0, 3]), torch.tensor([0.0, 0.0]))
    idx = buf.sample(50_000, 0.7).idx
    assert not bool(torch.isin(idx, torch.tensor([0, 3])).any())
    buf.update_priorities(torch.arange(5), torch.zeros(5))
    with pytest.raises(ValueError, match="zero"):
        buf.sample(4, 0.5)
    assert buf.sample(4, 0.0).idx.numel() == 4           # uniform still works


def test_is_weights_hand_computed():
    buf = _filled(4)
    prob = torch.tensor([0.1, 0.2, 0.3, 0.4], dtype=torch.float64)
    w = buf.is_weights(prob, beta=0.5)
    raw = (4 * np.array([0.1, 0.2, 0.3, 0.4])) ** -0.5    # [1.5811, 1.1180, 0.9129, 0.7906]
    assert w.dtype == torch.float32
    np.testing.assert_allclose(w.numpy(), raw / raw.max(), rtol=1e-6)
    np.testing.assert_allclose(w.numpy()[0], 1.0)
    # uniform prob 1/N gives all-ones weights for any beta
    assert torch.allclose(buf.is_weights(torch.full((3,), 0.25, dtype=torch.float64), 1.0),
                          torch.ones(3))


def test_new_transitions_get_running_max_priority_including_overwrite():
    buf = ReplayBuffer(OBS, ACT, 4, prioritised=True)
    assert buf.max_priority == 1.0
    _add(buf, 0)
    _add(buf, 1)
    assert buf._priority[:2].tolist() == [1.0, 1.0]
    buf.update_priorities(torch.tensor([0, 1]), torch.tensor([0.3, 5.0]))
    assert buf.max_priority == 5.0
    buf.update_priorities(torch.tensor([1]), torch.tensor([0.2]))   # max is a running max
    assert buf.max_priority == 5.0
    _add(buf, 2)
    assert buf._priority[2].item() == 5.0
    buf.update_priorities(torch.tensor([2]), torch.tensor([8.0]))
    _add(buf, 3)
    _add(buf, 4)    # overwrites physical slot 0 (priority was 0.3)
    assert buf._priority.tolist() == pytest.approx([8.0, 0.2, 8.0, 8.0])
    # prob reflects the overwritten slot's new priority
    b = buf.sample(1000, 1.0)
    np.testing.assert_allclose(b.prob.numpy(), (buf._priority / buf._priority.sum())[b.idx].numpy())


def test_update_priorities_validates():
    buf = _filled(3)
    with pytest.raises(ValueError, match="idx"):
        buf.update_priorities(torch.tensor([3]), torch.tensor([1.0]))
    with pytest.raises(ValueError, match="priorities"):
        buf.update_priorities(torch.tensor([0]), torch.tensor([-1.0]))
    with pytest.raises(ValueError, match="priorities"):
        buf.update_priorities(torch.tensor([0]), torch.tensor([float("nan")]))
    buf.update_priorities(torch.tensor([1, 1]), torch.tensor([2.0, 3.0]))    # last write wins
    assert buf._priority[1].item() == 3.0


# ------------------------------------------------------------------ schedules and priorities
def test_u2p_alpha_spec_points_continuity_monotone_and_validation():
    T = 100_000
    assert u2p_alpha(0, T) == 0.0
    assert u2p_alpha(20_000, T) == 0.0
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
    lo = torch.tensor([1.0, 0.2, 3.0, 0.5], requires_grad=True)
    lh = torch.tensor([0.4, 0.7, 3.0, -0.5])
    pr = relo_priority(lo, lh)
    assert not pr.requires_grad
    assert torch.allclose(pr, torch.tensor([0.6 + 0.01, 0.01, 0.01, 1.0 + 0.01]))
    with pytest.raises(ValueError, match="shape"):
        relo_priority(lo, lh[:2])


def test_laber_weights_by_hand_and_frequencies():
    td = torch.tensor([1.0, 2.0, 3.0, 6.0])
    pos, w = laber_subsample(td, 8, generator=torch.Generator().manual_seed(0))
    assert pos.shape == (8,) and w.dtype == torch.float32
    hand = {0: 3.0 / 1.0, 1: 3.0 / 2.0, 2: 3.0 / 3.0, 3: 3.0 / 6.0}    # mean(p) = 3
    np.testing.assert_allclose(w.numpy(), [hand[i] for i in pos.tolist()], rtol=1e-6)
    torch.manual_seed(3)                                                   # global RNG path
    td = torch.rand(12) * 4
    pos, _ = laber_subsample(td, 200_000)
    counts = np.bincount(pos.numpy(), minlength=12)
    p = td.double().numpy() / td.double().sum().item()
    assert chisquare(counts, 200_000 * p).pvalue > 1e-3
    pos, w = laber_subsample(torch.zeros(5), 4)                            # all-zero still works
    assert torch.allclose(w, torch.ones(4))


# ------------------------------------------------------------------ windows (spec §4)
def _build_episodes(buf, lengths, ends):
    """Add episodes; ends[k] in {'trunc', 'term', 'both', 'open'}. Returns per-counter flags."""
    flags, c = [], 0
    for ep, (L, end) in enumerate(zip(lengths, ends)):
        for s in range(L):
            last = s == L - 1
            term = last and end in ("term", "both")
            trunc = last and end in ("trunc", "both")
            _add(buf, c, term, trunc, ep, s)
            flags.append((term, trunc, ep))
            c += 1
    return flags


def _reference_starts(flags, first, H):
    """Counters of valid window starts among stored counters first..len(flags)-1 (brute force)."""
    last = len(flags) - 1
    out = set()
    for j in range(first, last - H + 2):
        if not any(flags[k][1] and not flags[k][0] for k in range(j, j + H - 1)):
            out.add(j)
    return out


def _check_windows(buf, flags, first, H, draws=6000):
    wb = buf.sample_windows(draws, H)
    assert isinstance(wb, WindowBatch)
    assert wb.obs.shape == (draws, H, OBS) and wb.terminated.shape == (draws, H)
    c = wb.obs[:, :, 0].long()
    # consecutive transitions, fields aligned (encoded counter everywhere)
    assert torch.equal(c, c[:, :1] + torch.arange(H))
    assert torch.equal(wb.reward, c.float()) and torch.equal(wb.action[:, :, 0], c.float())
    assert torch.equal(wb.next_obs[:, :, 0], c.float() + 0.5)
    assert int(c.min()) >= first and int(c.max()) <= len(flags) - 1    # never past the write head
    term = torch.tensor([f[0] for f in flags], dtype=torch.float32)
    assert torch.equal(wb.terminated, term[c])
    for row in c.tolist():
        for k in row[:-1]:
            assert not (flags[k][1] and not flags[k][0]), "window crosses a truncation"
    assert set(c[:, 0].tolist()) == _reference_starts(flags, first, H)   # every start reachable
    return wb, c


def test_windows_respect_truncation_allow_termination_and_reach_every_start():
    torch.manual_seed(4)
    lengths = [7, 3, 12, 1, 5, 9, 2, 6, 4]
    ends = ["trunc", "term", "trunc", "term", "both", "term", "trunc", "trunc", "open"]
    buf = ReplayBuffer(OBS, ACT, 100, prioritised=False)
    flags = _build_episodes(buf, lengths, ends)
    wb, c = _check_windows(buf, flags, 0, 5)
    ep = wb.obs[:, :, 1]
    crossed = (ep[:, 1:] != ep[:, :-1]).any(1)
    # windows that change episode do so only right after a termination
    assert bool(crossed.any())
    for row, cr in zip(c.tolist(), crossed.tolist()):
        if cr:
            assert any(flags[k][0] for k in row[:-1])
    term_before_end = (wb.terminated[:, :-1] == 1).any(1)
    assert bool((term_before_end & crossed).any())
    # horizon 1: every stored transition is a valid start
    _check_windows(buf, flags, 0, 1)


def test_windows_never_straddle_the_wrap_seam():
    torch.manual_seed(5)
    lengths = [9, 4, 11, 6, 8, 3, 10, 7, 5, 12]          # 75 transitions
    ends = ["term", "trunc", "term", "term", "trunc", "both", "term", "term", "trunc", "open"]
    total = sum(lengths)
    for cap in (30, 25, 75, 40):                         # seam at different write positions
        buf = ReplayBuffer(OBS, ACT, cap, prioritised=True)
        flags = _build_episodes(buf, lengths, ends)
        assert len(buf) == cap
        _check_windows(buf, flags, total - cap, 5)


def test_window_cache_invalidates_on_add():
    torch.manual_seed(6)
    buf = ReplayBuffer(OBS, ACT, 50)
    flags = _build_episodes(buf, [6], ["open"])
    _check_windows(buf, flags, 0, 3, draws=2000)
    s1 = buf._valid_window_starts(3)
    assert buf._valid_window_starts(3) is s1             # cached between calls without adds
    _add(buf, 6, trunc=True)
    flags.append((False, True, 0))
    _add(buf, 7, ep=1)
    flags.append((False, False, 1))
    _check_windows(buf, flags, 0, 3, draws=3000)         # starts 5 and 6 would cross the truncation
    with pytest.raises(ValueError, match="horizon"):
        buf.sample_windows(4, 60)


# ------------------------------------------------------------------ storage
def test_circular_overwrite_and_gather():
    buf = _filled(8, capacity=5)
    assert len(buf) == 5
    assert buf._obs[:, 0].tolist() == [5.0, 6.0, 7.0, 3.0, 4.0]
    b = buf.gather(torch.tensor([0, 3]))
    assert isinstance(b, Batch) and b.prob is None
    assert b.obs[:, 0].tolist() == [5.0, 3.0] and b.next_obs[:, 0].tolist() == [5.5, 3.5]
    assert b.terminated.dtype == torch.float32
    idx = buf.sample_uniform_indices(10_000)
    assert idx.dtype == torch.int64 and set(idx.tolist()) == set(range(5))
    assert buf.memory_bytes() == 5 * (2 * OBS * 4 + ACT * 4 + 4 + 1 + 1 + 8)
    with pytest.raises(ValueError, match="obs"):
        buf.add(np.zeros(OBS + 1), np.zeros(ACT), 0.0, np.zeros(OBS), False, False)
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(OBS, ACT, 3).sample(2)


def test_state_dict_round_trip_reproduces_samples():
    torch.manual_seed(7)
    buf = ReplayBuffer(OBS, ACT, 30, prioritised=True)
    flags = _build_episodes(buf, [9, 8, 12, 7], ["term", "trunc", "trunc", "open"])
    buf.update_priorities(torch.arange(0, 30, 3), torch.rand(10) * 5 + 2)
    f = io.BytesIO()
    torch.save(buf.state_dict(), f)                      # survives a checkpoint file
    f.seek(0)
    new = ReplayBuffer(OBS, ACT, 30, prioritised=True)
    new.load_state_dict(torch.load(f, weights_only=True))
    assert new.max_priority == buf.max_priority and len(new) == len(buf)

    def draw(b):
        torch.manual_seed(11)
        s, w = b.sample(64, 0.4), b.sample_windows(32, 5)
        return s.idx, s.prob, s.obs, w.obs, b.sample(16).idx

    for x, y in zip(draw(buf), draw(new)):
        assert torch.equal(x, y)
    for b in (buf, new):                                 # same write head after resume
        _add(b, 999)
    for x, y in zip(draw(buf), draw(new)):
        assert torch.equal(x, y)
    partial = _filled(4, capacity=10)                    # not-yet-full buffer round trip
    again = ReplayBuffer(OBS, ACT, 10, prioritised=True)
    again.load_state_dict(partial.state_dict())
    _add(again, 4)
    assert again._obs[:5, 0].tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(OBS, ACT, 11).load_state_dict(partial.state_dict())
