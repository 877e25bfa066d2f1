"""Suite-wide rule: the fleets whose checks need the machine fly one at a time.

The suite runs on pytest-xdist workers (``-n auto --dist loadgroup``, the README's test
command).  A test that flies a fleet of real processes (``deploy.launch.up.Fleet`` or
``circumnav up``) says which kind:

- ``fleet``: its checks hang on the machine keeping up (formation, recovery times, access
  rates of the fault scenarios).  These join the xdist group ``fleet``: one worker flies them
  in turn, so no two of them share the machine's cores.
- ``small_fleet``: at most 3 agents, and checks that do not hang on timing (security, the
  supervisor's restarts, the recording's contents, a bench's smoke run).  They fly on the
  other workers, beside at most one ``fleet`` test.

A ``Fleet`` started by a test with neither marker, or by a ``small_fleet`` test with more
than 3 agents (in the test or in one of its fixtures), fails at once, naming the markers;
``circumnav up`` run as a subprocess cannot be seen here, and those tests are marked by hand.
"""

from __future__ import annotations

from typing import Any

import pytest

FLEET_GROUP = "fleet"
SMALL_FLEET_N = 3
_running: list[pytest.Item] = []  # the test being set up, run or torn down


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("fleet") is not None:
            item.add_marker(pytest.mark.xdist_group(FLEET_GROUP))


def _refusal(item: pytest.Item, n: int) -> str | None:
    """Why ``item`` may not start a fleet of ``n`` agents, or None."""
    if item.get_closest_marker("fleet") is not None:
        return None
    if item.get_closest_marker("small_fleet") is None:
        return f"{item.nodeid} flies a fleet: mark it @pytest.mark.fleet or small_fleet"
    if n > SMALL_FLEET_N:
        return (
            f"{item.nodeid} is marked small_fleet but flies {n} agents (at most "
            f"{SMALL_FLEET_N}): mark it @pytest.mark.fleet"
        )
    return None


def pytest_configure(config: pytest.Config) -> None:
    from deploy.launch.up import Fleet

    start = Fleet.start

    def guarded(self: Any) -> None:
        why = _refusal(_running[-1], self.cfg.fleet.n) if _running else None
        if why is not None:
            raise AssertionError(why)
        start(self)

    Fleet.start = guarded  # type: ignore[method-assign]


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    _running[:] = [item]
