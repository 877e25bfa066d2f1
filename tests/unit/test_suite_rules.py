"""The suite's rule for fleets (tests/conftest.py): a fleet flown by a test without a marker,
or a large one under ``small_fleet``, is refused with the marker to use."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from tests.conftest import SMALL_FLEET_N, _refusal


@dataclass
class Item:
    nodeid: str
    markers: tuple[str, ...]

    def get_closest_marker(self, name: str) -> object | None:
        return name if name in self.markers else None


def test_a_fleet_test_may_fly_any_fleet() -> None:
    assert _refusal(Item("t::a", ("fleet",)), 50) is None  # type: ignore[arg-type]


def test_a_small_fleet_test_may_fly_up_to_three_agents() -> None:
    assert _refusal(Item("t::b", ("small_fleet",)), SMALL_FLEET_N) is None  # type: ignore[arg-type]
    why = _refusal(Item("t::b", ("small_fleet",)), SMALL_FLEET_N + 1)  # type: ignore[arg-type]
    assert why is not None and "t::b" in why and "flies 4 agents" in why and "fleet" in why


def test_an_unmarked_test_is_told_which_markers_there_are() -> None:
    why = _refusal(Item("t::c", ()), 2)  # type: ignore[arg-type]
    assert why is not None and "t::c" in why and "pytest.mark.fleet or small_fleet" in why


def test_starting_a_fleet_in_an_unmarked_test_fails_before_anything_starts(tmp_path) -> None:
    from deploy.launch.up import Fleet
    from tests.integration.conftest import fleet_config

    fleet = Fleet(fleet_config(2), tmp_path / "run", recording=False)
    with pytest.raises(AssertionError, match=r"mark it @pytest\.mark\.fleet or small_fleet"):
        fleet.start()
    assert not fleet.sup.children  # nothing was started
