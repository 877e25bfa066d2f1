"""A starved machine on demand (``circumnav faults --pauses``, docs/FAULTS.md): the fleet's
process groups stopped (SIGSTOP) in spells, then let go (SIGCONT).  Every group stopped is let
go at the end, also on an error; the suite's own process is spared."""

from __future__ import annotations

import contextlib
import os
import random
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass

ENV = "CIRCUMNAV_FAULT_PAUSES"  # SHARE,MIN_S,MAX_S: the suite's pauses (the CLI's --pauses)


@dataclass(frozen=True, slots=True)
class PauseModel:
    """Each spell stops every process group with probability ``share`` for a duration drawn
    uniformly in [``min_s``, ``max_s``] s, then runs all of them for another such draw."""

    share: float
    min_s: float
    max_s: float
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.share <= 1.0:
            raise ValueError(f"share = {self.share!r}: expected a number in (0, 1]")
        if not 0.0 < self.min_s <= self.max_s:
            raise ValueError(
                f"min_s = {self.min_s!r}, max_s = {self.max_s!r}: expected 0 < min_s <= max_s [s]"
            )
        if self.max_s > 1.0:
            raise ValueError(
                f"max_s = {self.max_s!r}: expected at most 1 s (longer "
                "pauses trip the readiness and stop deadlines, not the mission)"
            )

    @classmethod
    def parse(cls, text: str, seed: int = 0) -> PauseModel:
        """``"SHARE,MIN_S,MAX_S"``, e.g. ``"0.3,0.01,0.08"``."""
        parts = [p.strip() for p in text.split(",")]
        try:
            share, lo, hi = (float(p) for p in parts)
        except ValueError:
            raise ValueError(
                f"{text!r}: expected SHARE,MIN_S,MAX_S, three numbers such as 0.3,0.01,0.08"
            ) from None
        return cls(share, lo, hi, seed)


def from_env() -> PauseModel | None:
    """The pauses the environment asks for (``CIRCUMNAV_FAULT_PAUSES``), or None."""
    text = os.environ.get(ENV, "").strip()
    if not text:
        return None
    try:
        return PauseModel.parse(text)
    except ValueError as exc:
        raise ValueError(f"{ENV}: {exc}") from None


class Pauses:
    """Pause the process groups ``groups()`` returns (read at every spell) per ``model``."""

    def __init__(self, model: PauseModel, groups: Callable[[], list[int]]) -> None:
        self.model, self.groups = model, groups
        self.spells = 0
        self.paused_s = 0.0  # Σ over stopped groups of the spell's length
        self._rng = random.Random(model.seed)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pauses", daemon=True)
        self._stopped: set[int] = set()
        self._lock = threading.Lock()

    def __enter__(self) -> Pauses:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0 + self.model.max_s)
        self._release()  # whatever the thread did or did not get to

    def summary(self) -> str:
        """What the run met, for its row's notes."""
        m = self.model
        return (
            f"paused: each process with p = {m.share:g} in spells of {1e3 * m.min_s:.0f}-"
            f"{1e3 * m.max_s:.0f} ms ({self.spells} spells, {self.paused_s:.1f} process-seconds)"
        )

    def _release(self) -> None:
        with self._lock:
            for pgid in self._stopped:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(pgid, signal.SIGCONT)
            self._stopped.clear()

    def _run(self) -> None:
        m, rng = self.model, self._rng
        try:
            while not self._stop.is_set():
                chosen = [g for g in self.groups() if rng.random() < m.share]
                spell = rng.uniform(m.min_s, m.max_s)
                with self._lock:
                    for g in chosen:
                        with contextlib.suppress(ProcessLookupError, PermissionError):
                            os.killpg(g, signal.SIGSTOP)
                            self._stopped.add(g)
                    n = len(self._stopped)
                self._stop.wait(spell)
                self._release()
                self.spells += 1
                self.paused_s += n * spell
                self._stop.wait(rng.uniform(m.min_s, m.max_s))
        finally:
            self._release()
