"""A mixed fleet of real processes: agents 1-4 on vehicles the world emulates, agent 5 on one a
separate ``circumnav vehicle`` process serves through ``[[vehicles.real]]``, every pose from the
vehicles' own LOCAL_POSITION_NED (``vehicles.pose_source = "telemetry"``); the fleet forms the
same polygon as an emulated one (``circumnav bench vehicles --only served`` is the 150 s flight
of multicopters, this the short one of point vehicles)."""

from __future__ import annotations

import math

import pytest

from deploy.bench.vehicles import Row, config, radii, served_vehicle
from deploy.launch.up import Fleet
from tests.integration.conftest import fly_until_judged, formation_error

pytestmark = [pytest.mark.integration, pytest.mark.fleet]
MISSION_S = 15.0
"""The flight [mission s]: at κ = 1, α = 0.5 from radii 1.2-2.0 m the fault suite's fleet is
formed within 10 % by about 6 s, so the last 5 s lie in the steady state."""
TAIL_S = 5.0  # the formation is judged over the last TAIL_S [s]
ROW = Row(
    "single_integrator",
    "velocity",
    {
        "vehicles.model": "single_integrator",
        "fleet.kappa": "1.0",
        "fleet.alpha": "0.5",
        "initial.radius_min": "1.2",
        "initial.radius_max": "2.0",
        "initial.seed": "18",  # the fault suite's: the starts 0.55 rad apart, 0.66 m at least
    },
    served=True,
)


def test_a_vehicle_served_by_its_own_process_flies_in_formation(tmp_path) -> None:
    def fly(run_dir):
        cfg = config(ROW)  # fresh ports for every flight
        with served_vehicle(cfg, run_dir.parent / f"{run_dir.name}-vehicle"):
            with Fleet(cfg, run_dir, recording=False) as fleet:
                while fleet.mission_time() < MISSION_S:
                    fleet.pump(0.5)
                codes = fleet.stop()
                metrics = fleet.write_results(codes)
        return cfg, run_dir, codes, metrics, fleet.observer

    def missed(flown) -> bool:
        *_, obs = flown
        d, b = formation_error(obs, 5, MISSION_S - TAIL_S)
        return d > 0.05 or b > 0.10 * 2.0 * math.pi / 5

    flown, again = fly_until_judged(
        fly,
        missed,
        lambda f: f[3]["processes"].get("world", {}).get("main", {}),
        tmp_path / "run",
        lambda f: f[3]["ready_at_s"],
    )
    cfg, _, codes, metrics, obs = flown
    assert all(c == 0 for c in codes.values()), codes
    (real,) = cfg.vehicles.real
    assert real.agent == 5 and cfg.vehicles.pose_source == "telemetry"
    world = metrics["processes"]["world"]["main"]
    assert world["vehicles.emulated"] == 4, world  # the 5th is not the world's
    status = metrics["processes"]["radio-radio0"]["vehicles"]["5"]["status"]
    assert status["armed"] and status["mode"] == "OFFBOARD" and status["link_ok"], status
    d, b = formation_error(obs, 5, MISSION_S - TAIL_S)  # the fault suite's tolerances
    print(f"formation over the last {TAIL_S} s: |d - D*| <= {d:.4f} m, |beta - 2pi/5| <= {b:.4f}")
    assert d <= 0.05 and b <= 0.10 * 2.0 * math.pi / 5, (d, b, again)
    r = radii(obs.poses, (cfg.target.x, cfg.target.y), MISSION_S - TAIL_S)
    print("mean radii over the last 5 s:", r)  # all five, the served one included, judged above
