"""An agent's clock synchronised to the world's (which stamps poses and bearings): Cristian's
algorithm with NTP's minimum-delay filter.  Pure: :func:`agent.process.sync_clock` takes the
samples.  A round trip sent at local ``sent``, read by the world at ``server`` and received at
``received`` gives θ = server − (sent + received)/2 with |error| ≤ (received − sent)/2, so the
shortest round trip bounds the error best.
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
    """The offset θ [s] to add to the local clock, its error bound [s], of how many samples."""

    offset: float
    error_bound: float
    samples: int


def _valid(s: ClockSample) -> bool:
    return all(math.isfinite(v) for v in (s.sent, s.server, s.received)) and s.rtt >= 0.0


def estimate(samples: Iterable[ClockSample], max_rtt: float) -> ClockEstimate | None:
    """θ from the fastest valid round trip, or None if none was faster than ``max_rtt`` [s]."""
    valid = [s for s in samples if _valid(s)]
    best = min(valid, key=lambda s: s.rtt, default=None)
    if best is None or best.rtt > max_rtt:
        return None
    return ClockEstimate(best.offset, 0.5 * best.rtt, len(valid))


WINDOW = 32  # round trips the in-flight filter chooses from


class ClockTracker:
    """θ kept up to date in flight (``clock.resync_s``; start-up round trips are slow while a
    fleet starts): the fastest of the last :data:`WINDOW` trusted round trips, approached at
    most ``slew_rate`` < 1 s/s, so that mission time never jumps nor runs back.  ``offset`` is
    called with non-decreasing local times."""

    def __init__(
        self,
        start: ClockEstimate | None,
        samples: Iterable[ClockSample],
        max_rtt: float,
        slew_rate: float,
    ) -> None:
        if not 0.0 < slew_rate < 1.0:
            raise ValueError(f"slew_rate = {slew_rate}: expected a rate in (0, 1) [s/s]")
        self.max_rtt, self.slew_rate = max_rtt, slew_rate
        self._recent: list[ClockSample] = []
        self._applied = start.offset if start is not None else 0.0
        self.error_bound = start.error_bound if start is not None else math.inf
        self.target = self._applied  # the offset the slew approaches
        self._t: float | None = None
        self.accepted = self.rejected = 0
        self.slewed = 0.0  # total |change| of the applied offset [s]
        for s in samples:
            self._keep(s)

    def add(self, sample: ClockSample) -> bool:
        """One more round trip; True if it was trusted (valid, within ``max_rtt``)."""
        ok = self._keep(sample)
        self.accepted += int(ok)
        self.rejected += int(not ok)
        return ok

    def _keep(self, s: ClockSample) -> bool:
        if not (_valid(s) and s.rtt <= self.max_rtt):
            return False
        self._recent.append(s)
        del self._recent[:-WINDOW]
        best = min(self._recent, key=lambda r: r.rtt)
        self.target, self.error_bound = best.offset, 0.5 * best.rtt
        return True

    def offset(self, local: float) -> float:
        """θ to add to the local clock at local time ``local`` [s]."""
        if self._t is not None and self._applied != self.target:
            room = self.slew_rate * max(local - self._t, 0.0)
            move = max(-room, min(room, self.target - self._applied))
            self._applied += move
            self.slewed += abs(move)
        self._t = local
        return self._applied
