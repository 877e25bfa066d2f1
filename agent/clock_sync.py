"""An agent's clock synchronised to the world's: Cristian's algorithm with NTP's minimum-delay
filter.  Pure: the samples are given; :func:`agent.process.sync_clock` takes them.

Why it matters (docs/FAULTS.md, clock offsets): the world stamps mocap poses and answers the
bearing sensor with its mission clock, and every agent's row carries the agent's own clock.
An agent whose clock runs δ ahead dead-reckons its own pose δ too far, turns its tangential
command by ω·δ and orbits at another radius, and its neighbours' (12) mixes clocks: at δ = 60
ms the formation was biased by up to 0.36 rad.

One sample is a round trip to the world's clock queryable: the request leaves at local time
``sent``, the world reads its clock (``server``) and the reply arrives at ``received``.  If
the two legs take equally long, the world's clock minus the local one is

    θ = server − (sent + received) / 2,         |error| ≤ (received − sent) / 2,

so the sample with the shortest round trip bounds the error best (NTP's clock filter keeps
the same one).  On loopback a round trip takes ~0.3-1 ms: θ within ~0.5 ms.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ClockSample:
    """One round trip [s]: local send time, the world's clock in the reply, local arrival."""

    sent: float
    server: float
    received: float

    @property
    def rtt(self) -> float:
        return self.received - self.sent

    @property
    def offset(self) -> float:
        """θ = server − midpoint: add it to the local clock to read the world's."""
        return self.server - 0.5 * (self.sent + self.received)


@dataclass(frozen=True, slots=True)
class ClockEstimate:
    """The offset θ [s] to add to the local clock, its error bound (half the round trip)
    [s], and how many samples it was chosen from."""

    offset: float
    error_bound: float
    samples: int


def estimate(samples: Iterable[ClockSample], max_rtt: float) -> ClockEstimate | None:
    """θ from the fastest valid round trip, or None if no round trip was faster than
    ``max_rtt`` [s] (then the clock is left alone: a slow path bounds nothing useful)."""
    valid = [
        s
        for s in samples
        if all(math.isfinite(v) for v in (s.sent, s.server, s.received)) and s.rtt >= 0.0
    ]
    best = min(valid, key=lambda s: s.rtt, default=None)
    if best is None or best.rtt > max_rtt:
        return None
    return ClockEstimate(best.offset, 0.5 * best.rtt, len(valid))
