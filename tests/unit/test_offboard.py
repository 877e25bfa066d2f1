"""Unit tests of world.offboard (every transition, watchdog timing, acks) and world.frames."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from world import frames
from world.offboard import (
    Arm,
    Disarm,
    FlightMode,
    GuidanceKind,
    Land,
    LandDetected,
    Latch,
    MavResult,
    OffboardParams,
    OffboardState,
    Phase,
    SetMode,
    SetpointReceived,
    Tick,
    guidance,
    handle,
    is_fresh,
    tick_due,
    vehicle_setpoint,
)
from world.vehicle import (
    HoldSetpoint,
    IdleSetpoint,
    LandSetpoint,
    PositionSetpoint,
    VehicleParams,
    VehicleState,
    VelocitySetpoint,
    is_landed,
)
from world.vehicle import step as vehicle_step

V = VelocitySetpoint((0.5, 0.0, 0.0))
OFFB = (6, 0)
POSCTL = (3, 0)
LOITER = (4, 3)
LAND = (4, 6)


def feed(events, state=None):
    """Run events through the machine; returns (state, list of acks of the commands)."""
    state = state or OffboardState()
    acks = []
    for ev in events:
        state, ack = handle(state, ev)
        if ack is not None:
            acks.append(ack)
    return state, acks


def sp(t):
    return SetpointReceived(t, V)


# Prefixes that put the machine in each phase at t = 10 s, setpoint last received at 10 s.
PREFIX = {
    "disarmed": [],
    "disarmed_offboard_fresh": [sp(10.0), SetMode(10.0, *OFFB)],
    "armed": [Arm(10.0)],
    "offboard": [sp(10.0), SetMode(10.0, *OFFB), Arm(10.0)],
    "hold": [sp(9.0), SetMode(9.0, *OFFB), Arm(9.0), Tick(9.5), sp(10.0), Tick(10.5)],
    "landing": [Arm(10.0), Land(10.0)],
    "watchdog_landing": [sp(8.0), SetMode(8.0, *OFFB), Arm(8.0), Tick(10.0)],
}


def at(name):
    state, acks = feed(PREFIX[name])
    assert all(a is MavResult.ACCEPTED for a in acks), (name, acks)
    return state


def test_prefixes_reach_their_phase():
    expected = {
        "disarmed": Phase.DISARMED,
        "disarmed_offboard_fresh": Phase.DISARMED,
        "armed": Phase.ARMED,
        "offboard": Phase.OFFBOARD,
        "hold": Phase.HOLD,
        "landing": Phase.LANDING,
        "watchdog_landing": Phase.LANDING,
    }
    for name, phase in expected.items():
        assert at(name).phase is phase, name


# (start, event, expected phase, expected ack, expected mode or None to skip)
TRANSITIONS = [
    # Arm
    ("disarmed", Arm(10.1), Phase.ARMED, MavResult.ACCEPTED, FlightMode.POSCTL),
    ("disarmed_offboard_fresh", Arm(10.1), Phase.OFFBOARD, MavResult.ACCEPTED, None),
    ("disarmed_offboard_fresh", Arm(10.5), Phase.DISARMED, MavResult.TEMPORARILY_REJECTED, None),
    ("armed", Arm(10.1), Phase.ARMED, MavResult.ACCEPTED, None),
    ("offboard", Arm(10.1), Phase.OFFBOARD, MavResult.ACCEPTED, None),
    ("landing", Arm(10.1), Phase.LANDING, MavResult.ACCEPTED, None),
    # Disarm, from every phase
    ("disarmed", Disarm(10.1), Phase.DISARMED, MavResult.ACCEPTED, None),
    ("armed", Disarm(10.1), Phase.DISARMED, MavResult.ACCEPTED, None),
    ("offboard", Disarm(10.1), Phase.DISARMED, MavResult.ACCEPTED, FlightMode.OFFBOARD),
    ("hold", Disarm(10.6), Phase.DISARMED, MavResult.ACCEPTED, None),
    ("landing", Disarm(10.1), Phase.DISARMED, MavResult.ACCEPTED, None),
    # SetMode OFFBOARD: needs a setpoint younger than 0.5 s
    ("disarmed", SetMode(10.1, *OFFB), Phase.DISARMED, MavResult.TEMPORARILY_REJECTED, None),
    ("armed", SetMode(10.1, *OFFB), Phase.ARMED, MavResult.TEMPORARILY_REJECTED, None),
    ("disarmed_offboard_fresh", SetMode(10.49, *OFFB), Phase.DISARMED, MavResult.ACCEPTED, None),
    ("hold", SetMode(10.6, *OFFB), Phase.HOLD, MavResult.TEMPORARILY_REJECTED, None),
    ("watchdog_landing", SetMode(10.1, *OFFB), Phase.LANDING, MavResult.TEMPORARILY_REJECTED, None),
    # SetMode other supported modes
    ("offboard", SetMode(10.1, *POSCTL), Phase.ARMED, MavResult.ACCEPTED, FlightMode.POSCTL),
    ("offboard", SetMode(10.1, *LOITER), Phase.ARMED, MavResult.ACCEPTED, FlightMode.AUTO_LOITER),
    ("hold", SetMode(10.6, *POSCTL), Phase.ARMED, MavResult.ACCEPTED, FlightMode.POSCTL),
    ("landing", SetMode(10.1, *POSCTL), Phase.ARMED, MavResult.ACCEPTED, FlightMode.POSCTL),
    ("armed", SetMode(10.1, *LAND), Phase.LANDING, MavResult.ACCEPTED, FlightMode.AUTO_LAND),
    ("disarmed", SetMode(10.1, *POSCTL), Phase.DISARMED, MavResult.ACCEPTED, FlightMode.POSCTL),
    # unsupported PX4 modes
    ("armed", SetMode(10.1, 5, 0), Phase.ARMED, MavResult.DENIED, FlightMode.POSCTL),  # ACRO
    ("offboard", SetMode(10.1, 4, 4), Phase.OFFBOARD, MavResult.DENIED, None),  # MISSION
    ("offboard", SetMode(10.1, 6, 1), Phase.OFFBOARD, MavResult.DENIED, None),
    ("disarmed", SetMode(10.1, 0, 0), Phase.DISARMED, MavResult.DENIED, None),
    # Land
    ("armed", Land(10.1), Phase.LANDING, MavResult.ACCEPTED, FlightMode.AUTO_LAND),
    ("offboard", Land(10.1), Phase.LANDING, MavResult.ACCEPTED, FlightMode.AUTO_LAND),
    ("hold", Land(10.6), Phase.LANDING, MavResult.ACCEPTED, FlightMode.AUTO_LAND),
    ("disarmed", Land(10.1), Phase.DISARMED, MavResult.ACCEPTED, FlightMode.AUTO_LAND),
    # setpoints
    ("hold", sp(10.6), Phase.OFFBOARD, None, FlightMode.OFFBOARD),  # resume
    ("landing", sp(10.1), Phase.LANDING, None, None),  # landing is sticky
    ("watchdog_landing", sp(10.1), Phase.LANDING, None, None),
    ("armed", sp(10.1), Phase.ARMED, None, None),
    ("disarmed", sp(10.1), Phase.DISARMED, None, None),
    # watchdog ticks
    ("offboard", Tick(10.49), Phase.OFFBOARD, None, None),
    ("offboard", Tick(10.5), Phase.HOLD, None, FlightMode.OFFBOARD),
    ("hold", Tick(11.99), Phase.HOLD, None, None),
    ("hold", Tick(12.0), Phase.LANDING, None, FlightMode.OFFBOARD),
    ("offboard", Tick(12.5), Phase.LANDING, None, None),  # a sparse tick does both
    ("armed", Tick(99.0), Phase.ARMED, None, None),
    ("disarmed_offboard_fresh", Tick(99.0), Phase.DISARMED, None, None),
    ("landing", Tick(99.0), Phase.LANDING, None, None),
    # land detection
    ("landing", LandDetected(11.0), Phase.DISARMED, None, FlightMode.AUTO_LAND),
    ("watchdog_landing", LandDetected(11.0), Phase.DISARMED, None, FlightMode.AUTO_LAND),
    ("offboard", LandDetected(10.1), Phase.OFFBOARD, None, None),
    ("armed", LandDetected(10.1), Phase.ARMED, None, None),
]


@pytest.mark.parametrize(
    ("start", "event", "phase", "ack", "mode"),
    TRANSITIONS,
    ids=[f"{s}-{type(e).__name__}-{i}" for i, (s, e, *_) in enumerate(TRANSITIONS)],
)
def test_transition(start, event, phase, ack, mode):
    before = at(start)
    after, got = handle(before, event)
    assert after.phase is phase
    assert got == ack
    if mode is not None:
        assert after.mode is mode
    assert (after.epoch != before.epoch) == (after.phase is not before.phase)
    if ack is not None:
        c0, c1 = before.counters, after.counters
        assert c1.commands == c0.commands + 1
        assert c1.denied == c0.denied + (ack is not MavResult.ACCEPTED)


REPORTED = [
    ("disarmed", FlightMode.POSCTL, False),
    ("disarmed_offboard_fresh", FlightMode.OFFBOARD, False),
    ("offboard", FlightMode.OFFBOARD, True),
    ("hold", FlightMode.AUTO_LOITER, True),
    ("watchdog_landing", FlightMode.AUTO_LAND, True),
    ("landing", FlightMode.AUTO_LAND, True),
]


@pytest.mark.parametrize(("start", "mode", "armed"), REPORTED)
def test_reported_mode_and_armed(start, mode, armed):
    s = at(start)
    assert s.reported_mode is mode
    assert s.armed is armed


@pytest.mark.parametrize("dt", [0.005, 0.004, 0.0033])
def test_watchdog_timings_within_one_step(dt):
    """Setpoints stop at t = 1 s; HOLD must start in [1.5, 1.5 + dt), LANDING in [3, 3 + dt)."""
    state, _ = feed([sp(0.9), SetMode(0.9, *OFFB), Arm(0.9), sp(1.0)])
    t, t_hold, t_land = 1.0, None, None
    while t < 4.0:
        t += dt
        state, _ = handle(state, Tick(t))
        if t_hold is None and state.phase is Phase.HOLD:
            t_hold = t
        if t_land is None and state.phase is Phase.LANDING:
            t_land = t
    assert t_hold is not None and 1.5 <= t_hold < 1.5 + dt + 1e-9
    assert t_land is not None and 3.0 <= t_land < 3.0 + dt + 1e-9
    assert state.counters.watchdog_holds == 1
    assert state.counters.watchdog_lands == 1


@pytest.mark.parametrize("name", sorted(PREFIX))
@pytest.mark.parametrize("params", [OffboardParams(), OffboardParams(0.2, 1.0)])
def test_no_tick_before_tick_due_changes_the_state(name, params):
    """The world steps its vehicles' watchdog only from ``tick_due`` on: a Tick before it must
    return the very same state, and a Tick at the first change must not come before it."""
    state = OffboardState()
    for ev in PREFIX[name]:
        state, _ = handle(state, ev, params)
    due = tick_due(state, params)
    first_change = None
    for k in range(0, 40001):  # 10 s .. 14 s in 0.1 ms
        t = 10.0 + k * 1e-4
        if handle(state, Tick(t), params)[0] is not state:
            first_change = t
            break
    if first_change is None:
        assert due == math.inf or due > 14.0
    else:
        assert due <= first_change <= due + 2e-4  # never late; early by rounding only
    for t in (10.0, 10.1, due - 1e-6):
        if t < due:
            assert handle(state, Tick(t), params)[0] is state


def test_custom_timeouts():
    p = OffboardParams(hold_timeout=0.2, land_timeout=1.0)
    state = OffboardState()
    for ev in [sp(0.0), SetMode(0.0, *OFFB), Arm(0.0)]:
        state, _ = handle(state, ev, p)
    assert handle(state, Tick(0.19), p)[0].phase is Phase.OFFBOARD
    assert handle(state, Tick(0.2), p)[0].phase is Phase.HOLD
    assert handle(state, Tick(1.0), p)[0].phase is Phase.LANDING
    with pytest.raises(ValueError):
        OffboardParams(hold_timeout=2.0, land_timeout=1.0)


def test_freshness_is_strict_at_the_timeout():
    state, _ = feed([sp(1.0)])
    assert is_fresh(state, 1.499)
    assert not is_fresh(state, 1.5)
    assert not is_fresh(OffboardState(), 0.0)


def test_counters_over_a_session():
    events = [
        SetMode(0.0, *OFFB),  # rejected: no setpoint
        sp(0.1),
        sp(0.2),
        SetMode(0.2, *OFFB),
        Arm(0.2),
        SetMode(0.3, 5, 0),  # denied: ACRO
        Tick(0.8),  # hold
        sp(0.9),  # resume
        Tick(3.0),  # hold and land in one tick
        LandDetected(3.5),
    ]
    state, acks = feed(events)
    assert acks == [
        MavResult.TEMPORARILY_REJECTED,
        MavResult.ACCEPTED,
        MavResult.ACCEPTED,
        MavResult.DENIED,
    ]
    c = state.counters
    assert (c.setpoints, c.commands, c.denied) == (3, 4, 2)
    assert (c.watchdog_holds, c.watchdog_lands) == (2, 1)
    assert state.phase is Phase.DISARMED
    assert state.mode is FlightMode.AUTO_LAND
    # after a landing OFFBOARD must be requested again: arming now just lands again
    state, acks = feed([Arm(4.0)], state)
    assert acks == [MavResult.ACCEPTED] and state.phase is Phase.LANDING


def test_unknown_event_is_a_bug():
    with pytest.raises(TypeError):
        handle(OffboardState(), object())  # type: ignore[arg-type]


# --- guidance and latching ----------------------------------------------------------------


def test_guidance_per_phase():
    assert guidance(at("disarmed")).kind is GuidanceKind.IDLE
    assert guidance(at("armed")).kind is GuidanceKind.HOLD
    assert guidance(at("hold")).kind is GuidanceKind.HOLD
    assert guidance(at("landing")).kind is GuidanceKind.LAND
    g = guidance(at("offboard"))
    assert g.kind is GuidanceKind.TRACK and g.setpoint == V


def test_vehicle_setpoint_latches_per_episode():
    s1 = VehicleState((1.0, 2.0, 1.0), (0.5, 0.0, 0.0))
    s2 = VehicleState((1.5, 2.0, 1.0))
    hold = at("hold")
    g = guidance(hold)
    sp1, latch = vehicle_setpoint(g, s1, None)
    assert sp1 == HoldSetpoint((1.0, 2.0, 1.0))
    assert vehicle_setpoint(g, s2, latch) == (sp1, latch)  # same episode: kept
    landing, _ = handle(hold, Tick(12.0))
    sp2, latch2 = vehicle_setpoint(guidance(landing), s2, latch)  # new episode
    assert sp2 == LandSetpoint((1.5, 2.0))
    assert latch2 == Latch(GuidanceKind.LAND, landing.epoch, sp2)
    resumed, _ = handle(hold, sp(10.6))
    sp3, latch3 = vehicle_setpoint(guidance(resumed), s2, latch)
    assert sp3 == V and latch3 is None
    assert vehicle_setpoint(guidance(at("disarmed")), s2, latch) == (IdleSetpoint(), None)
    # a hold after a hold (ARMED -> watchdog) re-latches because the epoch differs
    again = OffboardState(phase=Phase.HOLD, epoch=hold.epoch + 2)
    sp4, _ = vehicle_setpoint(guidance(again), s2, latch)
    assert sp4 == HoldSetpoint(s2.position)


@pytest.mark.parametrize("model", ["single_integrator", "second_order"])
def test_machine_and_dynamics_fly_hold_land_and_disarm(model):
    """The pure parts composed as the shell composes them, on a virtual clock."""
    params = VehicleParams(model=model)
    dt = 0.005
    vstate = VehicleState((0.0, 0.0, 0.5))
    state, acks = feed([sp(0.0), SetMode(0.0, *OFFB), Arm(0.0)])
    assert acks == [MavResult.ACCEPTED, MavResult.ACCEPTED]
    latch = None
    phases: dict[Phase, float] = {}
    for k in range(round(5.0 / dt)):
        t = k * dt
        if k < 200 and k % 10 == 0:  # 20 Hz stream for 1 s; the last one at t = 0.95 s
            state, _ = handle(state, SetpointReceived(t, VelocitySetpoint((1.0, 0.0, 0.0))))
        state, _ = handle(state, Tick(t))
        phases.setdefault(state.phase, t)
        setpoint, latch = vehicle_setpoint(guidance(state), vstate, latch)
        vstate = vehicle_step(vstate, setpoint, dt, params)
        if state.phase is Phase.LANDING and is_landed(vstate):
            state, _ = handle(state, LandDetected(t + dt))
            phases.setdefault(state.phase, t + dt)
    last_sp = 0.95
    assert phases[Phase.HOLD] == pytest.approx(last_sp + 0.5, abs=dt + 1e-9)
    assert phases[Phase.LANDING] == pytest.approx(last_sp + 2.0, abs=dt + 1e-9)
    assert phases[Phase.DISARMED] == pytest.approx(last_sp + 2.0 + 1.0, abs=0.3)
    assert state.phase is Phase.DISARMED
    assert vstate.position[2] == 0.0
    # flew east at 1 m/s until the hold at 1.45 s (the second-order loop lags by ~tau_v)
    if model == "single_integrator":
        assert vstate.position[0] == pytest.approx(1.45, abs=dt + 1e-9)  # 1 m/s x (1 step)
    else:
        assert 1.2 < vstate.position[0] < 1.45
    assert vstate.position[1] == pytest.approx(0.0, abs=1e-12)


def test_position_setpoints_are_tracked():
    state, _ = feed([SetpointReceived(0.0, PositionSetpoint((1.0, 1.0, 1.0)))])
    state, _ = feed([SetMode(0.1, *OFFB), Arm(0.1)], state)
    g = guidance(state)
    assert g.kind is GuidanceKind.TRACK and g.setpoint == PositionSetpoint((1.0, 1.0, 1.0))


# --- frames -------------------------------------------------------------------------------


def test_mav_result_values_match_mavlink():
    for r in MavResult:
        assert int(r) == getattr(mavlink2, f"MAV_RESULT_{r.name}")


def test_mode_flag_constants_match_mavlink():
    for name in dir(frames):
        if name.startswith("MAV_MODE_FLAG_"):
            assert getattr(frames, name) == getattr(mavlink2, name), name


@pytest.mark.parametrize(
    ("mode", "name"),
    [
        (FlightMode.POSCTL, "POSCTL"),
        (FlightMode.OFFBOARD, "OFFBOARD"),
        (FlightMode.AUTO_LOITER, "LOITER"),
        (FlightMode.AUTO_LAND, "LAND"),
    ],
)
@pytest.mark.parametrize("armed", [False, True])
def test_px4_mode_encoding_matches_pymavlink(mode, name, armed):
    main, sub = mode.value
    custom = frames.encode_custom_mode(main, sub)
    base = frames.encode_base_mode(armed, main)
    assert custom == (main << 16) | (sub << 24)
    assert mavutil.interpret_px4_mode(base, custom) == name
    assert bool(base & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED) is armed
    assert base & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    # base_mode flags as in pymavlink's PX4 mode table
    assert base & ~mavlink2.MAV_MODE_FLAG_SAFETY_ARMED == mavutil.px4_map[name][0] | (
        mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED if name == "POSCTL" else 0
    )


def test_custom_mode_range_is_checked():
    with pytest.raises(ValueError):
        frames.encode_custom_mode(256, 0)


def test_pure_modules_load_no_transport():
    code = (
        "import sys, world.frames, world.offboard, world.vehicle; "
        "print(sorted(m for m in ('pymavlink', 'socket', 'select', 'zenoh') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", sorted(PREFIX))
def test_a_setpoint_changes_only_what_it_should(name):
    """A setpoint changes the last setpoint, its time and the setpoint count (and resumes a
    HOLD), nothing else."""
    from dataclasses import replace

    state = at(name)
    new, ack = handle(state, sp(10.25))
    c = replace(state.counters, setpoints=state.counters.setpoints + 1)
    expected = replace(state, last_setpoint=V, last_setpoint_t=10.25, counters=c)
    if expected.phase is Phase.HOLD:
        expected = replace(expected, phase=Phase.OFFBOARD, epoch=expected.epoch + 1)
    assert ack is None and new == expected
