"""Fixtures that run whole fleets of real OS processes on loopback."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import psutil
import pytest

from agent.core.geometry import TWO_PI
from deploy.base.config import DeployConfig, load_config
from deploy.base.ports import free_port, free_udp_block, loopback_overrides  # noqa: F401


def fleet_config(n: int = 5, **overrides: str) -> DeployConfig:
    """A loopback fleet on per-test ports; ``overrides`` are dotted config keys."""
    base = loopback_overrides(n)
    base.update({k.replace("__", "."): v for k, v in overrides.items()})
    return load_config(None, base)


@pytest.fixture
def run_dir(tmp_path: Path) -> Iterator[Path]:
    yield tmp_path / "run"


def thread_names(pid: int) -> list[str]:
    """Names of process ``pid``'s threads (Zenoh's are ``app-0``, ``rx-1``, ...)."""
    names = []
    for t in psutil.Process(pid).threads():
        with open(f"/proc/{pid}/task/{t.id}/comm") as fh:
            names.append(fh.read().strip())
    return names


T = TypeVar("T")
REFLIGHTS = 2
"""A fleet test's flight that missed its formation on a starved machine is flown again at
most this many times (the fault suite's rule for a flight on a starved machine)."""


def formation_error(
    obs: Any, n: int, t_from: float, t_to: float = float("inf")
) -> tuple[float, float]:
    """Largest |distance - D*| [m, D* = 1] and |gap - 2π/n| [rad] the observer saw after
    ``t_from`` (and up to ``t_to``)."""
    tail = [s for s in obs.series() if t_from < s[0] <= t_to]
    if not tail:
        return float("inf"), float("inf")
    dist = max(abs(d) for _, ds, _ in tail for d in ds)
    ang = max(abs(b - TWO_PI / n) for _, _, bs in tail for b in bs)
    return dist, ang


def fly_until_judged(
    fly: Callable[[Path], T],
    missed: Callable[[T], bool],
    world_of: Callable[[T], dict[str, Any]],
    run_dir: Path,
    ready_at_of: Callable[[T], float] = lambda _: math.nan,
) -> tuple[T, list[str]]:
    """``fly(run_dir)``, flown again (in ``run_dir`` + "-again<k>", after a quiet wait) while
    it ``missed`` its mission on a starved machine (:func:`deploy.faults.starved`, from the
    world's metrics ``world_of``, the mission time the fleet was ready at ``ready_at_of`` and
    the hypervisor's share): a miss on a machine that kept up stands, as does a pass.  Returns
    the last flight and why each earlier one was flown again (for the assertion's message)."""
    from deploy import faults

    def flight(where: Path) -> tuple[T, float | None]:
        t0, s0 = time.monotonic(), faults.steal_s()
        made = fly(where)
        return made, faults.stolen_pct(s0, faults.steal_s(), time.monotonic() - t0)

    def why_again(flown: tuple[T, float | None]) -> str | None:
        made, steal = flown
        stall = faults.starved(world_of(made), steal, ready_at_of(made))
        return None if stall is None or not missed(made) else stall

    (made, _), earlier = faults.again_while(
        flight,
        why_again,
        lambda k: run_dir if k == 0 else run_dir.with_name(f"{run_dir.name}-again{k}"),
        REFLIGHTS,
        lambda: faults.wait_for_quiet(),
    )
    return made, [
        f"flight {k} missed on a starved machine ({stall}); then {waited}"
        for k, (stall, waited) in enumerate(earlier, start=1)
    ]
