"""The vehicles' models in the config: ``vehicles.model`` / ``vehicles.models``,
``[vehicles.multicopter]``, ``[vehicles.wind]`` as the world builds them (world.parts), and the
check that a real vehicle's start keeps ``vehicles.start_separation_m`` from other starts."""

from __future__ import annotations

import math

import pytest

from deploy.base.config import ConfigError, dump_config, load_config, parse_config
from world.parts import vehicle_params, vehicle_wind

REAL = '[[vehicles.real]]\nagent = 5\nuri = "udpout:127.0.0.1:14600"\n'


def test_a_model_per_vehicle_and_the_multicopter_table():
    cfg = load_config(
        overrides={
            "vehicles.models": '{3 = "multicopter"}',
            "vehicles.multicopter.jerk": "8.0",
            "vehicles.wind.gust_std_m_s": "0.4",
        }
    )
    assert [vehicle_params(cfg, i).model for i in (1, 2, 3)] == [
        "second_order",
        "second_order",
        "multicopter",
    ]
    assert vehicle_params(cfg, 3).multicopter.jerk == 8.0
    assert vehicle_params(cfg, 3).multicopter.acc_hor == 3.0  # MPC_ACC_HOR
    assert vehicle_wind(cfg, 1) is None  # only the multicopter feels the wind
    assert vehicle_wind(cfg, 3) is not None
    assert parse_config(dump_config(cfg)) == cfg


def test_wind_is_seeded_per_agent_and_reproducible():
    cfg = load_config(
        overrides={
            "vehicles.model": "multicopter",
            "vehicles.wind.speed_m_s": "2.0",
            "vehicles.wind.direction_deg": "90",
            "vehicles.wind.gust_std_m_s": "0.5",
            "vehicles.wind.seed": "4",
        }
    )
    a, b, c = vehicle_wind(cfg, 1), vehicle_wind(cfg, 1), vehicle_wind(cfg, 2)
    assert a is not None and b is not None and c is not None
    wa = [a.step(0.005) for _ in range(50)]
    assert wa == [b.step(0.005) for _ in range(50)]
    assert wa != [c.step(0.005) for _ in range(50)]
    assert a.params.steady == pytest.approx((0.0, 2.0, 0.0), abs=1e-12)  # toward north
    assert vehicle_wind(load_config(overrides={"vehicles.model": "multicopter"}), 1) is None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[vehicles]\nmodels = {9 = "multicopter"}\n', 'vehicles.models.9 = "multicopter"'),
        ('[vehicles]\nmodels = {x = "multicopter"}\n', 'vehicles.models.x = "multicopter"'),
        ('[vehicles]\nmodels = {5 = "multicopter"}\n' + REAL, "vehicles.models.5"),
        ('[vehicles]\nmodels = {1 = "rotor"}\n', 'vehicles.models.1 = "rotor": expected one of'),
        ("[vehicles.multicopter]\njerk = 0.0\n", "vehicles.multicopter.jerk = 0.0: expected"),
        ("[vehicles.multicopter]\ntilt_max_deg = 95.0\n", "tilt_max_deg = 95.0: expected"),
        ("[vehicles.wind]\ngust_tau_s = -1.0\n", "vehicles.wind.gust_tau_s = -1.0: expected"),
        ("[vehicles.wind]\ngusts = 1.0\n", "vehicles.wind.gusts"),
    ],
)
def test_bad_vehicle_models_name_the_key(text, message):
    with pytest.raises(ConfigError, match=message.replace(".", r"\.").replace("{", r"\{")):
        parse_config(text)


def test_a_real_start_near_another_start_is_an_error_naming_it():
    """The seeded starts (seed 1, n = 5) put agent 4 at about (2.418, -0.808)."""
    near = REAL + "start = [2.2, -1.0]\n"
    with pytest.raises(ConfigError) as err:
        parse_config(near)
    text = str(err.value)
    assert text.startswith("vehicles.real[0].start = [2.2, -1.0]: expected a start at least")
    assert "vehicles.start_separation_m = 0.5 m from agent 4's start [2.418, -0.808]" in text
    assert "(it is 0.290 m away)" in text
    parse_config(REAL + "start = [0.0, 0.0]\n")  # at the target: far from every start
    parse_config(near + "[vehicles]\nstart_separation_m = 0.2\n")  # a looser separation
    parse_config(REAL)  # no start given, none in initial.positions: nothing to check


def test_a_real_start_from_initial_positions_is_checked():
    positions = "[initial]\npositions = [[2, 0], [0, 2], [-2, 0], [0, -2], [2.2, 0.1]]\n"
    with pytest.raises(ConfigError, match=r"initial\.positions\[4\] = \[2\.2, 0\.1\]: expected"):
        parse_config(positions + REAL)
    parse_config(positions)  # emulated vehicles may start close: only real ones are checked
    far = "[initial]\npositions = [[2, 0], [0, 2], [-2, 0], [0, -2], [1.5, -1.5]]\n"
    cfg = parse_config(far + REAL)
    assert math.dist(cfg.initial.positions[4], cfg.initial.positions[3]) > 0.5
