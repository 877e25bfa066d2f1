"""Suite-wide rule: whole fleets fly one at a time.

The suite runs on pytest-xdist workers (``-n auto --dist loadgroup``, the README's test
command).  A test that flies a whole fleet of real processes (``deploy.launch.up.Fleet`` or
``circumnav up``) carries the ``fleet`` marker, and every such test joins the xdist group
``fleet``: one worker flies them in turn, so two fleets never share the machine's cores, while
the other workers run the rest.  A ``Fleet`` started by a test without the marker (in the test or
in one of its fixtures) fails at once, naming the marker; ``circumnav up`` run as a subprocess
cannot be seen here, and those tests are marked by hand.
"""

from __future__ import annotations

from typing import Any

import pytest

FLEET_GROUP = "fleet"
_running: list[pytest.Item] = []  # the test being set up, run or torn down


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("fleet") is not None:
            item.add_marker(pytest.mark.xdist_group(FLEET_GROUP))


def pytest_configure(config: pytest.Config) -> None:
    from deploy.launch.up import Fleet

    start = Fleet.start

    def guarded(self: Any) -> None:
        item = _running[-1] if _running else None
        if item is not None and item.get_closest_marker("fleet") is None:
            raise AssertionError(
                f"{item.nodeid} flies a fleet: mark it @pytest.mark.fleet "
                f"(fleets fly one at a time, in the suite's xdist group {FLEET_GROUP!r})"
            )
        start(self)

    Fleet.start = guarded  # type: ignore[method-assign]


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    _running[:] = [item]
