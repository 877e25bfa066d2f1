"""``circumnav bench vehicles`` without flying: its rows, and the gusts' floor (what the
vehicles' own loop leaves of the gusts when it follows the ideal circle)."""

from __future__ import annotations

import json
import math

import pytest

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


def test_virtual_rows_fly_on_the_virtual_clock_with_the_overrides(tmp_path, capsys) -> None:
    from deploy.faults.virtual import VirtualFleet

    out = tmp_path / "bench.json"
    only = ["multicopter/position_velocity", "served"]
    sets = ["vehicles.integrated_pose_s=0"]
    assert bv.main(out, 8.0, 2.0, only, VirtualFleet, sets) == 0
    (row,) = json.loads(out.read_text())["rows"]  # no served row on the virtual clock
    assert row["clock"] == "virtual" and row["mode"] == "position_velocity"
    assert row["overrides"]["vehicles.integrated_pose_s"] == "0"
    assert sorted(row["mean_radius_m"]) == ["1", "2", "3", "4", "5"]
    assert 0.0 <= row["angle_error_pct"] < 100.0 and row["angle_rms_rad"] >= 0.0
    ring = row["ring"]  # the default start (seed 1) keeps its winding, no two vehicles touch
    assert ring["winding_initial"] == ring["winding_final"] == 1
    assert 0.05 < ring["closest_m"] < 2.0 and len(ring["closest_pair"]) == 2
    assert "on the virtual clock" in capsys.readouterr().out


def test_bad_bench_arguments_name_what_was_expected(tmp_path) -> None:
    from deploy.faults.virtual import VirtualFleet

    with pytest.raises(SystemExit, match="--set: override 'kappa': expected KEY=VALUE"):
        bv.main(tmp_path / "b.json", 8.0, 2.0, ["multicopter"], None, ["kappa"])
    with pytest.raises(SystemExit, match=r"no served row"):
        bv.main(tmp_path / "b.json", 8.0, 2.0, ["served"], VirtualFleet, [])


def test_the_angle_figures_are_the_worst_agents_bias_and_spread() -> None:
    slot = 2.0 * math.pi / 5

    class Series:  # angles of a ring of 5: agent 1 ahead by 0.01 rad, agent 2 behind, ±0.02
        def series(self):
            out = []
            for k in range(100):
                wobble = 0.02 if k % 2 else -0.02
                beta = [slot + 0.01, slot - 0.01 + wobble, slot, slot, slot - wobble]
                out.append((float(k), [0.0] * 5, beta))
            return out

    got = bv.angle_figures(Series(), t_from=50.0)  # type: ignore[arg-type]
    assert got["angle_error_pct"] == pytest.approx(100.0 * 0.01 / slot)
    assert got["angle_rms_rad"] == pytest.approx(math.hypot(0.01, 0.02))
    assert math.isnan(bv.angle_figures(Series(), t_from=1e3)["angle_error_pct"])  # type: ignore[arg-type]
