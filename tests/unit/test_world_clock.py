"""The world follows the fleet's wall clock when it steps (world.parts.reanchor).

Found by a CI run on 2026-12-18: the virtual machine's wall clock came back seconds ahead of
its monotonic clock, the world (scheduled on the monotonic clock) kept stamping poses 0.3-7 s
behind every other process, and the agents flew their dead reckoning off the circle."""

import pytest

from deploy.base.session import CLOCK_STEP_S
from world.parts import reanchor

DT = 0.005


def mission_of_tick(t0: float, offset: float, k: int) -> float:
    return t0 + offset + k * DT


def test_no_step_within_the_threshold() -> None:
    """NTP slews (at most 0.5 ms/s) and clock-reading jitter leave the schedule alone."""
    t0, offset = 100.0, -90.0
    mono = 130.0
    wall = mono + offset + 0.9 * CLOCK_STEP_S
    assert reanchor(t0, offset, mono, wall) == (t0, offset, 0.0)


@pytest.mark.parametrize("step", [0.3, 7.0, -0.05, -2.0])
def test_a_step_moves_the_schedule_not_the_ticks_mission_times(step: float) -> None:
    t0, offset, k = 100.0, -90.0, 5000
    mono = t0 + k * DT + 0.001  # tick k + 1 not yet due
    new_t0, new_offset, seen = reanchor(t0, offset, mono, mono + offset + step)
    assert seen == pytest.approx(step)
    # mission time now reads the wall clock again
    assert mono + new_offset == pytest.approx(mono + offset + step)
    # the ticks already taken keep their mission times (stamps stay consistent)
    assert mission_of_tick(new_t0, new_offset, k) == pytest.approx(mission_of_tick(t0, offset, k))
    # forward: the gap's ticks are due at once (catch-up / skip); back: the next tick waits
    # until the wall clock has come back
    next_due = new_t0 + (k + 1) * DT
    if step > 0:
        assert int((mono - new_t0) / DT) - k == pytest.approx(step / DT, abs=1)
    else:
        assert next_due - mono == pytest.approx(-step + DT - 0.001)
    # and once followed, the same clocks give no further step
    assert reanchor(new_t0, new_offset, mono, mono + offset + step)[2] == 0.0


def test_the_fleet_clock_follows_a_wall_clock_step(monkeypatch: pytest.MonkeyPatch) -> None:
    """The radio's clock (deploy.base.session.FleetClock): smooth on the monotonic clock, and on
    the wall clock again as soon as the two part by more than CLOCK_STEP_S."""
    import time

    from deploy.base.session import FleetClock, MissionClock

    wall, mono = [1000.0], [50.0]
    monkeypatch.setattr(time, "time", lambda: wall[0])
    monkeypatch.setattr(time, "monotonic", lambda: mono[0])
    clock = FleetClock(MissionClock(epoch=990.0))
    assert clock() == pytest.approx(10.0)
    mono[0] += 1.0
    wall[0] += 1.0 + 0.5 * CLOCK_STEP_S  # reading jitter / slew: the monotonic time stands
    assert clock() == pytest.approx(11.0) and clock.steps == 0
    wall[0] += 7.0  # the VM was suspended: the wall clock comes back 7 s ahead
    assert clock() == pytest.approx(18.0 + 0.5 * CLOCK_STEP_S) and clock.steps == 1
    mono[0] += 0.5
    wall[0] += 0.5
    assert clock() == pytest.approx(18.5 + 0.5 * CLOCK_STEP_S) and clock.steps == 1
    assert clock.step_max == pytest.approx(7.0, abs=CLOCK_STEP_S)


def test_a_process_preempted_between_its_clock_reads_sees_no_step(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A stall between the monotonic and the wall-clock reading is not a step of the wall
    clock: the fleet clock (and the world, through the same deploy.base.session.read_clocks) must
    not follow it, or it jumps ahead by the stall and back at the next read.  A CI run on
    2026-12-19 counted 4 such "steps" in the world and 6 in the radio in one starved run."""
    import time

    from deploy.base.session import CLOCK_READ_S, FleetClock, MissionClock, read_clocks

    true_mono = [50.0]
    offset = 1000.0 - 50.0  # wall = monotonic + offset: the wall clock never steps here
    reads: list[float] = []

    def monotonic() -> float:
        reads.append(true_mono[0])
        return true_mono[0]

    def wall() -> float:
        true_mono[0] += stall[0]  # the process is preempted right after reading the wall
        return true_mono[0] - stall[0] + offset

    stall = [0.0]
    monkeypatch.setattr(time, "monotonic", monotonic)
    monkeypatch.setattr(time, "time", wall)
    clock = FleetClock(MissionClock(epoch=990.0))
    stall[0] = 0.010  # 10 ms preemption between the reads
    assert read_clocks(time.time) is None
    clock()
    assert clock.steps == 0
    stall[0] = 0.0
    # and it reads the true time (the wall clock's), not the wall clock plus a stall
    assert clock() == pytest.approx(true_mono[0] + offset - 990.0) and clock.steps == 0
    # a tight pair still tells a real step
    stall[0] = 0.2 * CLOCK_READ_S
    offset += 0.3
    clock()
    assert clock.steps == 1 and clock.step_max == pytest.approx(0.3, abs=CLOCK_READ_S)
