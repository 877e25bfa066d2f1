"""Supervision of a running fleet, as systemd or supervisord would do it (``[supervision]``).

:class:`RestartBudget` is the pure rule for one role: the back-off before a restart and the
limit of restarts per minute.  :class:`Watch` applies it without blocking its caller
(``Fleet.pump``): a child that exited on its own (not :attr:`Child.deliberate`) is restarted
when due and probed on later polls.  A role that cannot be brought back (over its budget, not
ready again in time; with ``restart = false`` any role but an agent) sets :attr:`Watch.failed`,
which ends the run.  Each death and restart goes to the child's log, ``logs/launcher.log``,
``echo`` (the launcher's stdout) and ``metrics.json``'s ``supervision``.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from deploy.base.config import SupervisionSection
from deploy.launch.supervise import Child, SupervisorError

WINDOW_S: Final = 60.0  # the window of ``max_restarts_per_min`` [s]


@dataclass(slots=True)
class RestartBudget:
    """When to start a dead role again (pure; times [s] on any one clock).  The first restart
    within :data:`WINDOW_S` waits ``backoff_s``, each further one twice the one before, up to
    ``backoff_max_s``; a death when ``max_per_min`` restarts were already granted within the
    window gets none."""

    backoff_s: float
    backoff_max_s: float
    max_per_min: int
    granted: list[float] = field(default_factory=list)  # times of the restarts granted

    @classmethod
    def of(cls, policy: SupervisionSection) -> RestartBudget:
        return cls(policy.backoff_s, policy.backoff_max_s, policy.max_restarts_per_min)

    def on_death(self, t: float) -> float | None:
        """The delay [s] before restarting a role that died at ``t``, or None: over budget."""
        self.granted = [g for g in self.granted if t - g < WINDOW_S]
        if len(self.granted) >= self.max_per_min:
            return None
        delay = min(self.backoff_s * 2.0 ** len(self.granted), self.backoff_max_s)
        self.granted.append(t)
        return delay


@dataclass(eq=False)
class Watch:
    """Watches ``children`` (a live mapping: children added later are watched too).

    ``ready(name, child)`` makes the readiness probe of a (re)started child; ``mission_time()``
    stamps the records."""

    policy: SupervisionSection
    children: Mapping[str, Child]
    ready: Callable[[str, Child], Callable[[], bool]]
    mission_time: Callable[[], float]
    log_path: Path
    ready_timeout_s: float
    echo: Callable[[str], None] = field(default=lambda _line: None)
    deaths: list[dict[str, Any]] = field(default_factory=list)
    restarts: list[dict[str, Any]] = field(default_factory=list)
    failed: str | None = None
    stopping: bool = False
    left_out: set[str] = field(default_factory=set)  # agents dead for good (restart = false)
    _budgets: dict[str, RestartBudget] = field(default_factory=dict)
    _due: dict[str, float] = field(default_factory=dict)  # name -> monotonic restart time
    # name -> (readiness probe, monotonic restart time) of a restarted child not yet ready
    _starting: dict[str, tuple[Callable[[], bool], float]] = field(default_factory=dict)

    def poll(self) -> None:
        """Look at every child once; start a restart that is due; never waits."""
        if self.stopping or self.failed is not None:
            return
        now = time.monotonic()
        for name, child in list(self.children.items()):
            if name in self.left_out:
                continue
            if name in self._due:
                if now >= self._due[name]:
                    self._respawn(name, child, now)
            elif child.returncode is not None and not child.deliberate:
                self._on_death(name, child, now)
            elif name in self._starting:
                self._check_ready(name, child, now)
            if self.failed is not None:
                return

    def pending(self) -> list[str]:
        """Roles dead or starting again now."""
        return sorted({*self._due, *self._starting})

    def _on_death(self, name: str, child: Child, now: float) -> None:
        code = child.returncode
        self._starting.pop(name, None)
        self.deaths.append({"t": self._t(), "role": name, "code": code})
        what = f"{name} (pid {child.pid}) died with exit code {code}"
        if not self.policy.restart:
            if not name.startswith("agent-"):  # the run can go on without an agent only
                self._fail(child, f"{what}; supervision.restart = false: the run cannot go on")
            else:
                self.left_out.add(name)
                self._say(child, f"{what}; not restarted (supervision.restart = false)")
            return
        budget = self._budgets.setdefault(name, RestartBudget.of(self.policy))
        if (delay := budget.on_death(now)) is None:
            over = f"more than {self.policy.max_restarts_per_min} times within {WINDOW_S:.0f} s"
            self._fail(child, f"{what}: it died {over} (supervision.max_restarts_per_min)")
            return
        self._due[name] = now + delay
        self._say(child, f"{what}; restart {len(budget.granted)} in {delay:.2f} s")

    def _respawn(self, name: str, child: Child, now: float) -> None:
        del self._due[name]
        try:
            child.restart()
        except SupervisorError as exc:
            self._fail(child, f"{name} could not be restarted: {exc}")
            return
        self._starting[name] = (self.ready(name, child), now)

    def _check_ready(self, name: str, child: Child, now: float) -> None:
        probe, since = self._starting[name]
        if probe():
            del self._starting[name]
            took = now - since
            self.restarts.append(
                {"t": self._t(), "role": name, "pid": child.pid, "ready_s": round(took, 3)}
            )
            self._say(child, f"{name} restarted (pid {child.pid}), ready in {took:.2f} s")
        elif now >= since + self.ready_timeout_s:
            why = f"{name} was restarted but not ready again within {self.ready_timeout_s:.0f} s"
            self._fail(child, why)

    def _fail(self, child: Child, text: str) -> None:
        self.failed = text
        self._say(child, f"{text}; ending the run")

    def _t(self) -> float:
        return round(self.mission_time(), 3)

    def _say(self, child: Child, text: str) -> None:
        stamped = f"t = {self.mission_time():.1f} s: {text}"
        child.note(stamped)
        line = f"supervisor: {stamped}"
        with contextlib.suppress(OSError), self.log_path.open("a") as log:
            log.write(line + "\n")
        self.echo(line)

    def summary(self) -> str:
        """The progress line's part: deaths and restarts so far, who is down ("" if none)."""
        if not self.deaths:
            return ""
        down = self.pending() + sorted(self.left_out)
        return f"  deaths {len(self.deaths)} restarts {len(self.restarts)}" + (
            f" (down: {', '.join(down)})" if down else ""
        )

    def as_dict(self) -> dict[str, Any]:
        """``metrics.json``'s ``supervision``."""
        return {
            "restart": self.policy.restart,
            "deaths": self.deaths,
            "restarts": self.restarts,
            "left_out": sorted(self.left_out),
            "failed": self.failed,
        }
