"""``circumnav bench vehicles`` without flying: its rows, and the gusts' floor (what the
vehicles' own loop leaves of the gusts when it follows the ideal circle)."""

from __future__ import annotations

import math

from deploy.base.config import load_config
from deploy.bench import vehicles as bv


def test_the_rows_cover_each_model_in_each_mode_and_the_served_fleets() -> None:
    rows = [(r.model, r.mode) for r in bv.plan()]
    assert ("multicopter+steady_wind", "position_velocity") in rows
    assert len(rows) == 2 * len(bv.MODELS) + len(bv.SERVED)
    only = bv.plan(["multicopter+wind/position_velocity", "served"])
    assert [r.served for r in only] == [False, True, True]


def rms(values: dict[int, float]) -> float:
    return math.sqrt(sum(v * v for v in values.values()) / len(values))


def test_the_gust_floor_is_the_vehicles_own_loop_in_the_gusts() -> None:
    calm = load_config(None, bv.MODELS["multicopter+steady_wind"])
    assert bv.gust_floor(calm, 10.0, 5.0) == {}  # a steady wind leaves no floor
    gusty = load_config(None, bv.MODELS["multicopter+wind"])
    floor = bv.gust_floor(gusty, 40.0, 20.0)
    assert sorted(floor) == [1, 2, 3, 4, 5]
    assert 0.0 < rms(floor) < 0.05  # gusts of 0.3 m/s: centimetres, not decimetres
    stiff = load_config(
        None, {**bv.MODELS["multicopter+wind"], "vehicles.multicopter.kp_xy": "1.9"}
    )
    assert rms(bv.gust_floor(stiff, 40.0, 20.0)) < 0.75 * rms(floor)  # the same gusts
    points = load_config(None, {**bv.WIND, "vehicles.model": "second_order"})
    assert bv.gust_floor(points, 10.0, 5.0) == {}  # only multicopters feel the wind
