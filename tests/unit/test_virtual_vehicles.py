"""The virtual-clock fleet (deploy/faults/virtual.py) with the vehicles' own parts: each agent's
model, the wind on the multicopters, and the radio's Commander for a radio not in velocity
mode (its MAVLink frames decoded by the vehicle's decoder); and the all-multicopter fleet
holding D* and 2π/N there, calm and in a steady wind (docs/VEHICLES.md)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from deploy.base.config import DeployConfig, load_config
from deploy.faults.virtual import VirtualFleet
from world import vehicle
from world.parts import vehicle_wind

MULTICOPTER = {"vehicles.model": "multicopter"}
STEADY_WIND = {"vehicles.wind.speed_m_s": "1.0", "vehicles.wind.direction_deg": "30"}


def fleet(sets: dict[str, str], until: float) -> VirtualFleet:
    f = VirtualFleet(load_config(None, sets))
    f.run(until)
    return f


def test_a_velocity_radio_sends_velocities_as_before() -> None:
    f = fleet({}, 2.0)  # the default fleet: second-order vehicles, velocity setpoints
    assert f.radio.commanders == {}
    for c in f.world.crafts.values():
        assert isinstance(c.offboard.last_setpoint, vehicle.VelocitySetpoint)
        assert c.wind is None and c.params.model == "second_order"


def test_a_position_velocity_radio_flies_the_commanders_goal() -> None:
    f = fleet(MULTICOPTER, 0.1)
    assert sorted(f.radio.commanders) == [1, 2, 3, 4, 5]
    for i, c in f.world.crafts.items():
        cmd = f.radio.commanders[i]
        assert cmd.mode == "position_velocity" and cmd.goal_enu is not None
        sp = c.offboard.last_setpoint
        assert isinstance(sp, vehicle.PositionSetpoint) and sp.velocity != (0.0, 0.0, 0.0)
        # the goal was anchored at the vehicle's LOCAL_POSITION_NED (before t = 0, where the
        # agents hover): 0.1 s into the first commands the vehicle is still within 3 cm of it
        assert math.dist(cmd.goal_enu[:2], c.state.position[:2]) < 0.03
        assert math.dist(sp.position, cmd.goal_enu) < 0.02  # the frame sent last (float32)


def test_wind_blows_on_the_multicopters_only_seeded_per_agent() -> None:
    sets = {"vehicles.models.3": "multicopter", **STEADY_WIND, "vehicles.wind.gust_std_m_s": "0.3"}
    f = fleet(sets, 1.0)
    assert [i for i, c in f.world.crafts.items() if c.wind is not None] == [3]
    gusts = vehicle_wind(f.cfg, 3)
    assert gusts is not None
    for _ in range(f.world.k):  # the world stepped craft 3's wind once per tick
        gusts.step(f.world.dt)
    assert f.world.crafts[3].wind is not None and f.world.crafts[3].wind.gust == gusts.gust
    again = fleet(sets, 1.0)  # a run is a function of (config, seed)
    assert again.world.crafts[3].state == f.world.crafts[3].state


def converged(cfg: DeployConfig, until: float) -> tuple[dict[str, float], list[float]]:
    f = VirtualFleet(cfg)
    f.run(until)
    obs = f.observer
    radii = []
    for ps in obs.poses.values():
        r = [math.hypot(x - cfg.target.x, y - cfg.target.y) for t, x, y in ps if t >= until - 30]
        radii.append(sum(r) / len(r))
    return obs.convergence(), radii


@pytest.mark.parametrize("wind", [{}, STEADY_WIND], ids=["calm", "steady wind"])
def test_multicopters_under_position_feed_forward_hold_the_circle_and_the_angles(wind) -> None:
    # The lead cancels the loop's phase (the radius) and the gain its speed-up (the rate (12)
    # assumes): in 150 s the angles settle within 1 % of 2π/N, which an unscaled command
    # never did (a ±0.02 rad ripple), and each vehicle's mean radius over the last 30 s is
    # within 0.5 % of D* (the position loop's tracking left: 0.1-0.3 %); the integrator
    # rejects a steady wind.
    cfg = load_config(None, {**MULTICOPTER, **wind})
    assert cfg.setpoint_mode(1) == "position_velocity"
    times, radii = converged(cfg, 150.0)
    assert times["t_angles_s"] < 140.0 and times["t_distance_s"] < 140.0
    assert max(abs(r - cfg.fleet.d_star) for r in radii) < 0.005 * cfg.fleet.d_star


def test_the_virtual_radio_follows_the_radios_mode() -> None:
    cfg = load_config(None, MULTICOPTER)
    radios = tuple(dataclasses.replace(r, mode="velocity") for r in cfg.radios)
    f = VirtualFleet(dataclasses.replace(cfg, radios=radios))
    assert f.radio.commanders == {}


def test_multicopters_in_gusts_hold_the_circle_on_the_integrated_pose() -> None:
    # 0.3 m/s gusts per axis (τ = 2 s) on top of the steady wind: the law runs on the integral
    # of its own velocity pulled toward the measured pose, and each command gets the pose error
    # over vehicles.tracking_integral_s (agent/tracking.py), which attenuates the gusts'
    # tracking error at ω*; each vehicle's mean radius over the last 30 s stays within 0.6 % of
    # D* (this flight without the correction: 0.74 %; on the measured pose: 1.9 %).  The
    # virtual clock makes the flight a function of (config, seed).
    gusts = {**MULTICOPTER, **STEADY_WIND, "vehicles.wind.gust_std_m_s": "0.3"}
    cfg = load_config(None, {**gusts, "vehicles.wind.seed": "7"})
    assert cfg.vehicles.integrated_pose_s > 0.0 and cfg.vehicles.tracking_integral_s > 0.0
    _, radii = converged(cfg, 150.0)
    assert max(abs(r - cfg.fleet.d_star) for r in radii) < 0.006 * cfg.fleet.d_star
