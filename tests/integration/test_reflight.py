"""``fly_until_judged``, the fleet tests' rule for a flight that missed on a starved machine
(the fault suite's): flown again after a quiet wait; a pass stands, and
so does a miss on a machine that kept up."""

from __future__ import annotations

import pytest

from deploy import faults
from tests.integration.conftest import REFLIGHTS, fly_until_judged

QUIET = {"tick.ticks": 6000, "tick.overruns": 3, "tick.late_mean_ms": 0.2}
STARVED = {"tick.ticks": 6000, "tick.overruns": 900, "tick.late_mean_ms": 2.2}  # CI, 12-20


@pytest.mark.parametrize(
    ("flights", "flown"),
    [
        ([("pass", STARVED)], 1),  # a pass stands, starved or not
        ([("miss", QUIET)], 1),  # a miss on a machine that kept up stands
        ([("miss", STARVED), ("pass", QUIET)], 2),
        ([("miss", STARVED)] * 5, REFLIGHTS + 1),  # no flight left: the last is kept
    ],
)
def test_a_flight_that_missed_on_a_starved_machine_is_flown_again(
    tmp_path, monkeypatch, flights, flown
):
    monkeypatch.setattr(faults, "wait_for_quiet", lambda: "quiet after 2 s")
    dirs = []

    def fly(run_dir):
        dirs.append(run_dir)
        return flights[len(dirs) - 1]

    made, why = fly_until_judged(fly, lambda m: m[0] == "miss", lambda m: m[1], tmp_path / "run")
    assert len(dirs) == flown and made is flights[flown - 1]
    assert dirs == [tmp_path / "run"] + [tmp_path / f"run-again{k}" for k in range(1, flown)]
    assert len(why) == flown - 1
    assert all(
        "missed on a starved machine (machine starved (900 of" in w
        and w.endswith("then quiet after 2 s")
        for w in why
    )


def test_a_miss_after_a_start_up_that_did_not_keep_up_is_flown_again(tmp_path, monkeypatch):
    monkeypatch.setattr(faults, "wait_for_quiet", lambda: "quiet after 2 s")
    flights = [("miss", QUIET, 6.1), ("miss", QUIET, -2.3)]  # (outcome, world, ready at [s])
    dirs = []

    def fly(run_dir):
        dirs.append(run_dir)
        return flights[len(dirs) - 1]

    made, why = fly_until_judged(
        fly, lambda m: m[0] == "miss", lambda m: m[1], tmp_path / "run", lambda m: m[2]
    )
    assert made is flights[1] and len(dirs) == 2  # the second miss, on time, stands
    (again,) = why
    assert again.startswith(
        "flight 1 missed on a starved machine (the fleet was ready 6.1 s after t = 0 (its "
        "start-up starved)"
    )
