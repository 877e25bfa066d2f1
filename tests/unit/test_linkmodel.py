"""Unit tests of deploy.base.linkmodel (pure, seeded).

Statistical checks use a fixed seed, so they are deterministic; the tolerances are still chosen
so that the checks would pass for almost every seed: each is 5 standard deviations of the
estimator (a two-sided miss probability of about 6e-7 per check), with the standard deviation
derived in the test from the binomial / geometric / Markov-chain variance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from deploy.base.linkmodel import (
    DelayLine,
    LinkCounters,
    LinkModel,
    LinkModelConfig,
    link_rng,
    summed,
)

N_SIGMA = 5.0


def make(seed: int = 7, **kwargs: object) -> LinkModel:
    return LinkModel(LinkModelConfig(**kwargs), np.random.default_rng(seed))  # type: ignore[arg-type]


def send_many(link: LinkModel, n: int, dt: float = 0.001) -> list[list[float]]:
    return [link.transmit(k * dt) for k in range(n)]


def binomial_tol(p: float, n: int) -> float:
    """5 sigma of a binomial proportion estimated from n independent trials."""
    return N_SIGMA * math.sqrt(p * (1.0 - p) / n)


# --------------------------------------------------------------------------- configuration


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"delay_s": -0.1}, "delay_s"),
        ({"jitter_scale_s": -1e-3}, "jitter_scale_s"),
        ({"reorder_delay_s": float("nan")}, "reorder_delay_s"),
        ({"jitter": "gamma"}, "jitter"),
        ({"loss_p": 1.5}, "loss_p"),
        ({"p_good_to_bad": -0.1}, "p_good_to_bad"),
        ({"loss_in_bad": 2.0}, "loss_in_bad"),
        ({"duplicate_p": -1.0}, "duplicate_p"),
        ({"reorder_p": 1.01}, "reorder_p"),
        ({"partitions": ((2.0, 2.0),)}, "t_end > t_start"),
        ({"partitions": ((3.0, 1.0),)}, "t_end > t_start"),
    ],
)
def test_bad_config_rejected(kwargs: dict[str, object], fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        LinkModelConfig(**kwargs)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- perfect link


def test_default_is_perfect_and_draws_nothing() -> None:
    rng = np.random.default_rng(1)
    before = rng.bit_generator.state
    link = LinkModel(LinkModelConfig(), rng)
    assert LinkModelConfig().is_perfect
    times = [0.0, 0.5, 0.5, 1.25, 7.0]
    assert [link.transmit(t) for t in times] == [[t] for t in times]
    assert rng.bit_generator.state == before
    c = link.counters
    assert (c.sent, c.delivered, c.delayed, c.total_delay_s) == (5, 5, 0, 0.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"delay_s": 0.01},
        {"jitter": "normal", "jitter_scale_s": 0.01},
        {"loss_p": 0.1},
        {"p_good_to_bad": 0.1},
        {"loss_in_good": 0.1},
        {"duplicate_p": 0.1},
        {"reorder_p": 0.1},
        {"partitions": ((0.0, 1.0),)},
    ],
)
def test_any_impairment_is_not_perfect(kwargs: dict[str, object]) -> None:
    assert not LinkModelConfig(**kwargs).is_perfect  # type: ignore[arg-type]


def test_fixed_delay_counts() -> None:
    link = make(delay_s=0.02)
    assert link.transmit(1.0) == [pytest.approx(1.02)]
    assert link.transmit(2.0) == [pytest.approx(2.02)]
    c = link.counters
    assert (c.sent, c.delivered, c.delayed) == (2, 2, 2)
    assert c.total_delay_s == pytest.approx(0.04)


# --------------------------------------------------------------------------- independent loss


@pytest.mark.parametrize("p", [0.02, 0.1, 0.5])
def test_independent_loss_rate(p: float) -> None:
    n = 20_000
    link = make(loss_p=p)
    out = send_many(link, n)
    lost = sum(1 for d in out if not d)
    assert abs(lost / n - p) < binomial_tol(p, n)
    c = link.counters
    assert c.dropped_loss == lost and c.delivered == n - lost and c.sent == n
    assert c.dropped_burst == c.dropped_partition == 0


def test_loss_one_drops_everything() -> None:
    link = make(loss_p=1.0)
    assert all(d == [] for d in send_many(link, 100))


# --------------------------------------------------------------------------- Gilbert–Elliott


def ge_loss_tol(p_gb: float, p_bg: float, p_loss: float, n: int) -> float:
    """5 sigma bound for a loss rate estimated from n messages of a Gilbert–Elliott channel.

    Losses are correlated through the two-state chain whose second eigenvalue is
    lam = 1 - p_gb - p_bg; the lag-k autocorrelation of the loss indicator is at most lam**k, so
    the variance of the mean is at most p(1-p)/n * (1 + lam) / (1 - lam).
    """
    lam = 1.0 - p_gb - p_bg
    return N_SIGMA * math.sqrt(p_loss * (1 - p_loss) / n * (1 + lam) / (1 - lam))


def burst_lengths(lost: list[bool]) -> list[int]:
    runs, k = [], 0
    for x in lost:
        if x:
            k += 1
        elif k:
            runs.append(k)
            k = 0
    return runs


def test_gilbert_elliott_burst_length_and_stationary_loss() -> None:
    p_gb, p_bg, n = 0.05, 0.25, 50_000
    link = make(p_good_to_bad=p_gb, p_bad_to_good=p_bg, loss_in_good=0.0, loss_in_bad=1.0)
    lost = [not d for d in send_many(link, n)]
    pi_bad = p_gb / (p_gb + p_bg)  # stationary probability of the bad state
    assert abs(sum(lost) / n - pi_bad) < ge_loss_tol(p_gb, p_bg, pi_bad, n)
    runs = burst_lengths(lost)
    # Sojourns in the bad state are geometric with mean 1/p_bg and variance (1-p_bg)/p_bg^2.
    mean, var = 1.0 / p_bg, (1.0 - p_bg) / p_bg**2
    assert abs(np.mean(runs) - mean) < N_SIGMA * math.sqrt(var / len(runs))
    assert link.counters.dropped_burst == sum(lost)
    assert link.counters.dropped_loss == 0


def test_gilbert_elliott_leaky_states_stationary_loss() -> None:
    p_gb, p_bg, lg, lb, n = 0.02, 0.1, 0.01, 0.6, 60_000
    link = make(p_good_to_bad=p_gb, p_bad_to_good=p_bg, loss_in_good=lg, loss_in_bad=lb)
    lost = sum(1 for d in send_many(link, n) if not d)
    pi_bad = p_gb / (p_gb + p_bg)
    expected = (1 - pi_bad) * lg + pi_bad * lb
    assert abs(lost / n - expected) < ge_loss_tol(p_gb, p_bg, expected, n)


def test_gilbert_elliott_advances_once_per_message_even_in_partition() -> None:
    # p = 1 both ways: the state flips on every message (good -> bad first), so with
    # loss_in_bad = 1 every odd-numbered message (1st, 3rd, ...) is lost by the burst channel.
    link = make(p_good_to_bad=1.0, p_bad_to_good=1.0, partitions=((2.5, 4.5),))
    out = [link.transmit(float(k)) for k in range(8)]
    assert [bool(d) for d in out] == [False, True, False, False, False, True, False, True]
    c = link.counters
    assert (c.dropped_burst, c.dropped_partition, c.delivered) == (3, 2, 3)


# --------------------------------------------------------------------------- jitter


def rel_std_tol(kurtosis: float, n: int) -> float:
    """5 sigma of the relative error of a sample std: sd(s)/sigma ~ sqrt((kurtosis-1)/(4n))."""
    return N_SIGMA * math.sqrt((kurtosis - 1.0) / (4.0 * n))


@pytest.mark.parametrize(
    ("kind", "mean_extra", "std_factor", "kurtosis"),
    [
        ("uniform", 0.0, 1.0 / math.sqrt(3.0), 1.8),
        ("normal", 0.0, 1.0, 3.0),
        ("exponential", 1.0, 1.0, 9.0),
    ],
)
def test_jitter_mean_and_std(
    kind: str, mean_extra: float, std_factor: float, kurtosis: float
) -> None:
    # delay_s = 10 * scale: clipping (a normal draw below -10 sigma) never happens.
    d0, s, n = 0.05, 0.005, 20_000
    link = make(delay_s=d0, jitter=kind, jitter_scale_s=s)
    delays = np.array([ts[0] - k * 0.001 for k, ts in enumerate(send_many(link, n))])
    mean, std = d0 + mean_extra * s, std_factor * s
    assert abs(delays.mean() - mean) < N_SIGMA * std / math.sqrt(n)
    assert abs(delays.std(ddof=1) / std - 1.0) < rel_std_tol(kurtosis, n)
    assert link.counters.clipped == 0
    assert link.counters.total_delay_s == pytest.approx(delays.sum(), rel=1e-9)


def test_negative_delays_are_clipped_to_zero() -> None:
    n = 10_000
    link = make(delay_s=0.0, jitter="normal", jitter_scale_s=0.01)
    out = send_many(link, n)
    delays = [ts[0] - k * 0.001 for k, ts in enumerate(out)]
    assert min(delays) >= -1e-15
    c = link.counters
    # Half of N(0, s) is negative: binomial with p = 1/2.
    assert abs(c.clipped / n - 0.5) < binomial_tol(0.5, n)
    assert c.delayed == n - c.clipped


# --------------------------------------------------------------------------- duplication


def test_duplication_rate_and_own_delay_draw() -> None:
    p, n = 0.2, 20_000
    link = make(duplicate_p=p, delay_s=0.05, jitter="uniform", jitter_scale_s=0.01)
    out = send_many(link, n)
    doubles = [ts for ts in out if len(ts) == 2]
    assert all(1 <= len(ts) <= 2 for ts in out)
    assert abs(len(doubles) / n - p) < binomial_tol(p, n)
    assert all(ts[0] <= ts[1] for ts in doubles)
    # The copy has its own draw: the two deliveries (almost surely) differ.
    assert sum(1 for ts in doubles if ts[0] != ts[1]) == len(doubles)
    c = link.counters
    assert c.duplicated == len(doubles) and c.delivered == n + len(doubles)


# --------------------------------------------------------------------------- reordering


def test_reordering_lets_later_messages_overtake() -> None:
    # One message per ms, 10 ms delay, a held-back message waits 4.5 ms more: it is overtaken by
    # exactly the next 4 messages unless one of those is held back too.
    p, n, dt = 0.1, 20_000, 0.001
    line: DelayLine[int] = DelayLine(make(delay_s=0.010, reorder_p=p, reorder_delay_s=0.0045))
    order: list[int] = []
    for k in range(n):
        line.push(k * dt, k)
        order.extend(line.pop_due(k * dt))
    order.extend(line.pop_due(math.inf))
    assert sorted(order) == list(range(n))  # nothing lost, nothing duplicated
    assert order != list(range(n))
    c = line.model.counters
    assert abs(c.reordered / n - p) < binomial_tol(p, n)
    pos = {k: i for i, k in enumerate(order)}
    overtaken = [k for k in range(n - 1) if pos[k] > pos[k + 1]]
    # Message k is overtaken by k+1 iff k is held back and k+1 is not.
    assert abs(len(overtaken) / n - p * (1 - p)) < binomial_tol(p * (1 - p), n)


# --------------------------------------------------------------------------- partitions


def test_partition_drops_exactly_in_half_open_interval() -> None:
    link = make(partitions=((1.0, 2.0), (5.0, 5.5)))
    cases = {
        0.0: True,
        0.999999: True,
        1.0: False,
        1.5: False,
        1.999999: False,
        2.0: True,
        4.99: True,
        5.0: False,
        5.49: False,
        5.5: True,
        9.0: True,
    }
    for t, delivered in cases.items():
        assert bool(link.transmit(t)) is delivered, t
    assert link.counters.dropped_partition == sum(1 for v in cases.values() if not v)


# --------------------------------------------------------------------------- determinism


IMPAIRED = {
    "delay_s": 0.01,
    "jitter": "exponential",
    "jitter_scale_s": 0.003,
    "loss_p": 0.05,
    "p_good_to_bad": 0.02,
    "p_bad_to_good": 0.3,
    "duplicate_p": 0.05,
    "reorder_p": 0.05,
    "reorder_delay_s": 0.02,
    "partitions": ((0.5, 0.7),),
}


def test_same_seed_same_behaviour() -> None:
    a, b, c = make(3, **IMPAIRED), make(3, **IMPAIRED), make(4, **IMPAIRED)
    out_a, out_b, out_c = send_many(a, 2000), send_many(b, 2000), send_many(c, 2000)
    assert out_a == out_b and a.counters == b.counters
    assert out_a != out_c


def test_counters_balance_and_as_dict() -> None:
    link = make(**IMPAIRED)
    out = send_many(link, 5000)
    c = link.counters
    assert c.delivered == sum(len(d) for d in out)
    assert c.delivered == (
        c.sent - c.dropped_loss - c.dropped_burst - c.dropped_partition + c.duplicated
    )
    assert min(c.dropped_loss, c.dropped_burst, c.dropped_partition, c.duplicated) > 0
    d = c.as_dict()
    assert d["sent"] == 5000 and set(d) == set(LinkCounters.__dataclass_fields__)
    with pytest.raises(AttributeError):
        c.sent = 0  # type: ignore[misc]


def test_link_rng_streams_are_independent_and_reproducible() -> None:
    assert link_rng(1, 0, 3).random() == link_rng(1, 0, 3).random()
    assert link_rng(1, 0, 3).random() != link_rng(1, 0, 4).random()
    assert link_rng(1, 0, 3).random() != link_rng(2, 0, 3).random()


# --------------------------------------------------------------------------- delay line


def test_delay_line_ties_pop_in_push_order_and_next_due() -> None:
    line: DelayLine[str] = DelayLine(make(delay_s=0.5))
    assert line.next_due() is None
    for name in ("a", "b", "c"):
        line.push(1.0, name)
    line.push(0.75, "early")
    assert len(line) == 4
    assert line.next_due() == pytest.approx(1.25)
    assert line.pop_due(1.24) == []
    assert line.pop_due(1.25) == ["early"]
    assert line.pop_due(1.5) == ["a", "b", "c"]
    assert line.next_due() is None and len(line) == 0


def test_delay_line_lost_items_never_come_out() -> None:
    line: DelayLine[int] = DelayLine(make(partitions=((1.0, 2.0),)))
    queued = [line.push(t, i) for i, t in enumerate([0.5, 1.0, 1.5, 2.0])]
    assert queued == [1, 0, 0, 1]
    assert line.pop_due(10.0) == [0, 3]


def test_several_links_counters_sum_field_by_field():
    a = LinkCounters(sent=5, delivered=4, dropped_loss=1, total_delay_s=0.25)
    b = LinkCounters(sent=3, delivered=1, dropped_burst=1, dropped_partition=1, total_delay_s=0.5)
    total = summed([a, b])
    assert total == LinkCounters(
        sent=8,
        delivered=5,
        dropped_loss=1,
        dropped_burst=1,
        dropped_partition=1,
        total_delay_s=0.75,
    )
    assert total.dropped == 3 and a.dropped == 1
    assert summed([]) == LinkCounters()
