"""Network link model: what our own link layer does to every message on a link.

Pure and seeded: time is an input in *link time* [s] (the owning shell's clock) and every draw
comes from the ``numpy.random.Generator`` passed in.  Per message, in this fixed order:

1. the Gilbert–Elliott chain takes one step (even when a partition then drops the message),
2. a message sent inside a partition ``t_start <= t_send < t_end`` is dropped,
3. the burst channel drops it with the loss probability of the chain's new state,
4. it is dropped independently with probability ``loss_p``,
5. a survivor gets a delay ``delay_s + jitter`` clipped at 0 (counted in ``clipped``), and with
   probability ``reorder_p`` an extra ``reorder_delay_s`` so that later messages overtake it,
6. with probability ``duplicate_p`` a copy is delivered too, with its own delay draw.

A feature whose probability (or scale) is zero draws nothing; ``LinkModelConfig()`` is a
perfect link.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable
from dataclasses import dataclass, fields
from typing import Any, Generic, Literal, TypeVar, get_args

import numpy as np

JitterKind = Literal["none", "uniform", "normal", "exponential"]
T = TypeVar("T")
_DELAYS = ("delay_s", "jitter_scale_s", "reorder_delay_s")
_PROBABILITIES = ("loss_p", "duplicate_p", "reorder_p")
_GE_PROBABILITIES = ("p_good_to_bad", "p_bad_to_good", "loss_in_good", "loss_in_bad")


@dataclass(frozen=True, slots=True)
class LinkModelConfig:
    """Parameters of one link direction (times [s]); the defaults give a perfect link.

    ``jitter`` is added to ``delay_s``: ``"uniform"`` on ±``jitter_scale_s``, ``"normal"`` with
    std ``jitter_scale_s``, ``"exponential"`` with mean ``jitter_scale_s``.  ``p_good_to_bad``,
    ``p_bad_to_good``: Gilbert–Elliott transitions per message (mean burst ``1 / p_bad_to_good``
    messages with the default ``loss_in_*``).  ``partitions``: half-open intervals of link time
    in which every message sent is dropped.
    """

    delay_s: float = 0.0
    jitter: JitterKind = "none"
    jitter_scale_s: float = 0.0
    loss_p: float = 0.0
    p_good_to_bad: float = 0.0
    p_bad_to_good: float = 1.0
    loss_in_good: float = 0.0
    loss_in_bad: float = 1.0
    duplicate_p: float = 0.0
    reorder_p: float = 0.0
    reorder_delay_s: float = 0.0
    partitions: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.jitter not in get_args(JitterKind):
            raise ValueError(f"jitter = {self.jitter!r}: expected one of {get_args(JitterKind)}")
        for name in _DELAYS:
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} = {value!r}: expected a finite number >= 0")
        for name in (*_PROBABILITIES, *_GE_PROBABILITIES):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} = {value!r}: expected a probability in [0, 1]")
        for t_start, t_end in self.partitions:
            if not t_end > t_start:
                entry = f"partitions entry ({t_start!r}, {t_end!r})"
                raise ValueError(f"{entry}: expected t_end > t_start")

    @property
    def is_perfect(self) -> bool:
        """True if the link delivers every message once, immediately, in order."""
        no_jitter = self.jitter == "none" or self.jitter_scale_s == 0.0
        no_loss = not any((self.loss_p, self.p_good_to_bad, self.loss_in_good))
        no_extras = not any((self.duplicate_p, self.reorder_p, self.partitions))
        return self.delay_s == 0.0 and no_jitter and no_loss and no_extras


@dataclass(frozen=True, slots=True)
class LinkCounters:
    """Snapshot of a link's counters: ``delivered`` includes duplicates, so it equals
    ``sent - dropped_* + duplicated``; ``total_delay_s`` [s] sums the delays of deliveries."""

    sent: int = 0
    delivered: int = 0
    dropped_loss: int = 0
    dropped_burst: int = 0
    dropped_partition: int = 0
    duplicated: int = 0
    reordered: int = 0
    delayed: int = 0
    clipped: int = 0
    total_delay_s: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """Counters by name, for run records."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def dropped(self) -> int:
        """Messages dropped for any reason (loss, burst, partition)."""
        return self.dropped_loss + self.dropped_burst + self.dropped_partition


def summed(counters: Iterable[LinkCounters]) -> LinkCounters:
    """The counters of several links (one per instance of a link), field by field."""
    cs, zero = list(counters), LinkCounters()
    return LinkCounters(
        *(sum((getattr(c, f.name) for c in cs), getattr(zero, f.name)) for f in fields(zero))
    )


class LinkModel:
    """One link direction: decides, per message, if and when it is delivered."""

    __slots__ = ("_bad", "_cfg", "_ge", "_n", "_perfect", "_rng")

    def __init__(self, config: LinkModelConfig, rng: np.random.Generator) -> None:
        self._cfg = config
        self._rng = rng
        self._perfect = config.is_perfect
        self._ge = config.p_good_to_bad > 0.0 or config.loss_in_good > 0.0
        self._bad = False  # Gilbert–Elliott state; the chain starts in the good state
        self._n: dict[str, Any] = LinkCounters().as_dict()  # the counters, by name

    @property
    def counters(self) -> LinkCounters:
        """A frozen snapshot of the counters."""
        return LinkCounters(**self._n)

    def transmit(self, t_send: float) -> list[float]:
        """Delivery times [s, link time] of a message sent at ``t_send``, ascending; [] if lost."""
        n = self._n
        n["sent"] += 1
        if self._perfect:
            n["delivered"] += 1
            return [t_send]
        cfg, rng = self._cfg, self._rng
        burst_lost = self._ge_step()
        if any(t0 <= t_send < t1 for t0, t1 in cfg.partitions):
            n["dropped_partition"] += 1
            return []
        if burst_lost:
            n["dropped_burst"] += 1
            return []
        if cfg.loss_p > 0.0 and rng.random() < cfg.loss_p:
            n["dropped_loss"] += 1
            return []
        delay = self._draw_delay()
        if cfg.reorder_p > 0.0 and rng.random() < cfg.reorder_p:
            n["reordered"] += 1
            delay += cfg.reorder_delay_s
        delays = [delay]
        if cfg.duplicate_p > 0.0 and rng.random() < cfg.duplicate_p:
            n["duplicated"] += 1
            delays.append(self._draw_delay())
            delays.sort()
        for d in delays:
            n["delivered"] += 1
            n["total_delay_s"] += d
            if d > 0.0:
                n["delayed"] += 1
        return [t_send + d for d in delays]

    def _ge_step(self) -> bool:
        """Advance the Gilbert–Elliott chain one message; True if the burst channel loses it."""
        if not self._ge:
            return False
        cfg, rng = self._cfg, self._rng
        p_leave = cfg.p_bad_to_good if self._bad else cfg.p_good_to_bad
        if p_leave > 0.0 and rng.random() < p_leave:
            self._bad = not self._bad
        p_loss = cfg.loss_in_bad if self._bad else cfg.loss_in_good
        if p_loss >= 1.0:
            return True
        return p_loss > 0.0 and bool(rng.random() < p_loss)

    def _draw_delay(self) -> float:
        """``delay_s`` plus one jitter draw, clipped at 0 [s]."""
        cfg = self._cfg
        scale = cfg.jitter_scale_s
        if cfg.jitter == "none" or scale == 0.0:
            return cfg.delay_s
        if cfg.jitter == "uniform":
            jitter = float(self._rng.uniform(-scale, scale))
        elif cfg.jitter == "normal":
            jitter = float(self._rng.normal(0.0, scale))
        else:
            jitter = float(self._rng.exponential(scale))
        delay = cfg.delay_s + jitter
        if delay < 0.0:
            self._n["clipped"] += 1
            return 0.0
        return delay


class DelayLine(Generic[T]):
    """A link with its queue: items pushed at a send time come out when they are due, those
    due at the same time in push order (a heap keyed by ``(time, sequence)``)."""

    __slots__ = ("_heap", "_model", "_seq")

    def __init__(self, model: LinkModel) -> None:
        self._model = model
        self._heap: list[tuple[float, int, T]] = []
        self._seq = 0

    @property
    def model(self) -> LinkModel:
        return self._model

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, t_send: float, item: T) -> int:
        """Send ``item`` at ``t_send`` [s]; returns how many copies were queued (0 if lost)."""
        times = self._model.transmit(t_send)
        for t in times:
            heapq.heappush(self._heap, (t, self._seq, item))
            self._seq += 1
        return len(times)

    def pop_due(self, now: float) -> list[T]:
        """Remove and return every item due at or before ``now`` [s], in delivery order."""
        heap, out = self._heap, []
        while heap and heap[0][0] <= now:
            out.append(heapq.heappop(heap)[2])
        return out

    def next_due(self) -> float | None:
        """Delivery time [s] of the next queued item, or None if the line is empty."""
        return self._heap[0][0] if self._heap else None


def link_rng(seed: int, *stream: int) -> np.random.Generator:
    """Independent generator for one link instance, e.g. ``link_rng(seed, link_index, agent)``."""
    return np.random.default_rng(np.random.SeedSequence((seed, *stream)))
