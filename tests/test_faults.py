"""The comms fault models do what they say, measured on the channel's own output.

Each test drives :class:`comms.faults.Channel` with every aircraft publishing every
tick and measures what the receivers actually hold: loss rate, burst lengths, delays,
reordering, rate, partitions, silence, scopes. Batch-run checks (through shoal's
runner, from the written log) are in tests/test_dropout_batch.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from comms import faults as fm

DT = 0.05


def run_channel(spec: fm.FaultSpec, n: int = 12, ticks: int = 400, receivers=None, record=True):
    """Publish every tick; return the channel and per-tick held ticks (T, R, N)."""
    rec = np.arange(n) if receivers is None else np.asarray(receivers)
    ch = fm.Channel(spec, n, rec, DT, record=record)
    held = []
    for k in range(ticks):
        t = k * DT
        ch.publish(k, t, np.ones(n, bool))
        ch.deliver(t)
        held.append(ch.held.copy())
    return ch, np.array(held)


def offdiag(n: int, rec=None) -> np.ndarray:
    rec = np.arange(n) if rec is None else np.asarray(rec)
    return rec[:, None] != np.arange(n)[None, :]


def test_no_fault_delivers_every_message_at_once():
    ch, held = run_channel(fm.FaultSpec())
    k = np.arange(held.shape[0])[:, None, None]
    od = offdiag(12)
    assert np.all(held[:, od] == np.broadcast_to(k, held.shape)[:, od])
    c = ch.counters
    assert c.published == 400 * 12 * 11 and c.delivered == c.published and c.as_dict()["loss_rate"] == 0


@pytest.mark.parametrize("p", [0.05, 0.3, 0.7])
def test_independent_loss_rate(p):
    ch, _ = run_channel(fm.FaultSpec(seed=4, rules=(fm.Loss(p),)), n=20, ticks=500)
    c = ch.counters
    rate = c.dropped_loss / c.published
    sd = np.sqrt(p * (1 - p) / c.published)
    assert abs(rate - p) < 5 * sd + 1e-9
    # independent: a drop says nothing about the next message of the link
    drops = np.array(ch.drop_log)[:, offdiag(20)]
    after_drop = drops[1:][drops[:-1]].mean()
    assert abs(after_drop - p) < 0.02


def test_burst_loss_rate_and_burst_length():
    rule = fm.BurstLoss(p_enter=0.05, p_exit=0.25)
    ch, _ = run_channel(fm.FaultSpec(seed=9, rules=(rule,)), n=16, ticks=2000)
    drops = np.array(ch.drop_log)[:, offdiag(16)]  # (T, links)
    rate = drops.mean()
    assert abs(rate - rule.mean_loss) < 0.01, (rate, rule.mean_loss)  # 0.1667
    lengths = []
    for link in drops.T:
        edges = np.diff(np.concatenate(([0], link.astype(int), [0])))
        lengths += list(np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1))
    mean_burst = np.mean(lengths)
    assert abs(mean_burst - 1 / rule.p_exit) < 0.15, mean_burst  # 4 messages
    # geometric burst lengths: P(length == 1) = p_exit
    assert abs(np.mean(np.asarray(lengths) == 1) - rule.p_exit) < 0.02
    # and bursty: a drop is followed by a drop far more often than the mean rate says
    assert drops[1:][drops[:-1]].mean() > 0.7


def test_fixed_delay_is_delivered_that_much_later():
    ch, held = run_channel(fm.FaultSpec(rules=(fm.Delay(delay_s=0.25),)), n=6, ticks=100)
    lag = 5  # 0.25 s / 0.05 s
    od = offdiag(6)
    for k in range(lag, 100):
        assert np.all(held[k][od] == k - lag)
    assert np.all(held[lag - 1][od] == -1)
    assert ch.counters.delivered == ch.counters.published - 6 * 5 * lag  # the last ones in flight


@pytest.mark.parametrize("dist", ["uniform", "normal"])
def test_delay_distribution_and_reordering(dist):
    rule = fm.Delay(delay_s=0.1, jitter_s=0.15, distribution=dist)
    ch, held = run_channel(fm.FaultSpec(seed=2, rules=(rule,)), n=10, ticks=600)
    d = np.asarray(ch.counters.delays_s)
    assert d.min() >= 0.1 - 1e-12 and d.max() <= rule.max_s + 1e-12
    if dist == "uniform":
        assert abs(d.mean() - 0.175) < 0.003 and abs(d.std() - 0.15 / np.sqrt(12)) < 0.003
    else:  # |N(0, s)| clipped at 3 s: mean ~ s sqrt(2 / pi)
        assert abs(d.mean() - (0.1 + 0.15 * np.sqrt(2 / np.pi))) < 0.004
    # jitter larger than a tick reorders: some messages arrive after a newer one and are discarded,
    # and what a receiver holds never goes back in time
    assert ch.counters.discarded_old > 0
    assert np.all(np.diff(held, axis=0) >= 0)


def test_fifo_delay_never_reorders():
    rule = fm.Delay(delay_s=0.1, jitter_s=0.08, reorder=False)
    ch, _ = run_channel(fm.FaultSpec(seed=2, rules=(rule,)), n=10, ticks=600)
    assert ch.counters.discarded_old == 0


def test_rate_limit():
    ch, held = run_channel(fm.FaultSpec(rules=(fm.RateLimit(hz=4.0),)), n=5, ticks=400)  # 20 s at 20 Hz
    per_link = ch.counters.delivered / (5 * 4)
    assert abs(per_link - 4.0 * 20.0) <= 1
    gaps = np.diff(np.unique(held[:, 0, 1]))
    assert np.all(gaps == 5)  # every 0.25 s


def test_partition_window():
    part = fm.Partition(sides=((0, 1, 2), (3, 4, 5)), from_s=5.0, until_s=10.0)
    ch, held = run_channel(fm.FaultSpec(rules=(part,)), n=6, ticks=300)
    k_from, k_until = 100, 200
    # across sides: frozen at the last tick before the window during it, then fresh again
    assert np.all(held[k_from:k_until, 0, 3] == k_from - 1)
    assert np.all(held[k_from:k_until, 4, 2] == k_from - 1)
    assert held[k_until, 0, 3] == k_until
    # within a side: unaffected
    assert np.all(held[k_from:k_until, 0, 1] == np.arange(k_from, k_until))


def test_silent_aircraft_and_scopes():
    rules = (fm.Silent(aircraft=(3,), from_s=2.0),
             fm.Loss(p=1.0, scope=fm.Scope(pairs=((1, 0),))),  # link 1 -> 0 only
             fm.Loss(p=1.0, scope=fm.Scope(senders=(5,), receivers=(4,), until_s=1.0)))
    ch, held = run_channel(fm.FaultSpec(rules=rules), n=6, ticks=100)
    others = np.array([0, 1, 2, 4, 5])
    assert np.all(held[40:, others, 3] == 39)  # nobody hears 3 after t = 2 s
    assert np.all(held[:, 0, 1] == -1)  # 0 never hears 1
    assert np.all(held[:, 2, 1] == np.arange(100))  # 2 hears 1
    assert np.all(held[:20, 4, 5] == -1) and held[20, 4, 5] == 20  # 4 hears 5 from t = 1 s
    assert ch.counters.dropped_silent == 60 * 5


def test_decisions_do_not_depend_on_how_receivers_are_split():
    """A SITL host applies the channel to its own aircraft only: same faults as the whole."""
    spec = fm.FaultSpec(seed=11, rules=(fm.Loss(0.2), fm.BurstLoss(0.1, 0.3),
                                        fm.Delay(0.05, 0.1, "normal")))
    _, whole = run_channel(spec, n=9, ticks=200, record=False)
    for part in ([0, 4, 8], [1, 2], [3, 5, 6, 7]):
        _, sub = run_channel(spec, n=9, ticks=200, receivers=part, record=False)
        assert np.array_equal(sub, whole[:, part, :])


def test_seed_changes_the_draws_and_repeats_them():
    a = run_channel(fm.FaultSpec(seed=1, rules=(fm.Loss(0.3),)), record=False)[1]
    b = run_channel(fm.FaultSpec(seed=1, rules=(fm.Loss(0.3),)), record=False)[1]
    c = run_channel(fm.FaultSpec(seed=2, rules=(fm.Loss(0.3),)), record=False)[1]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_uniform_draws_are_uniform():
    u = fm.uniform(5, 0, 0, np.arange(300), np.arange(300), 17)
    assert u.min() >= 0 and u.max() < 1
    hist, _ = np.histogram(u, bins=10, range=(0, 1))
    assert np.all(np.abs(hist / u.size - 0.1) < 0.01)


def test_the_loss_rate_combines_the_rules_as_independent_losses():
    from comms.faults import BurstLoss, Delay, FaultSpec, Loss

    spec = FaultSpec(rules=(Loss(p=0.3), Delay(delay_s=0.1), BurstLoss(p_enter=0.1, p_exit=0.4)))
    # burst loss at its stationary rate 0.1 / 0.5 = 0.2; kept = 0.7 x 0.8
    assert spec.link_loss_p == pytest.approx(1 - 0.7 * 0.8)
    assert FaultSpec().link_loss_p == 0.0
