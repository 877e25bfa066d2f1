"""The live progress line of ``circumnav up`` (no processes: the launcher's observer is fed
poses directly)."""

import math
import time

from deploy.base import wire
from deploy.base.config import load_config
from deploy.launch.up import Fleet


def fleet_at(tmp_path, t, angles):
    f = Fleet(load_config(None, {"fleet.n": str(len(angles))}), tmp_path / "run")
    f.epoch = time.time() - t  # mission time t now
    for k in range(3):
        for i, a in enumerate(angles, start=1):
            f.observer.on_pose(wire.Pose(i, t - 0.1 * k, math.cos(a), math.sin(a), 1.0, 100 - k))
    return f


def test_the_progress_line_says_when_the_ring_is_wound(tmp_path):
    # N = 4 with winding 2 (agents 1 and 3 on one point, as consensus leaves a wound ring)
    line = fleet_at(tmp_path, 10.0, [math.pi, 0.0, math.pi, 0.0]).progress_line()
    assert "RING WOUND (m = 2" in line and "max|beta-2pi*m/N| = 0.000" in line


def test_an_ordered_ring_is_not_flagged(tmp_path):
    line = fleet_at(tmp_path, 10.0, [0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi]).progress_line()
    assert "WOUND" not in line and "max|beta-2pi*m/N| = 0.000" in line


def test_the_progress_line_compares_poses_of_one_instant(tmp_path):
    """A square turning at 1.8 rad/s whose vehicle 1 reports 30 ms out of phase with the others
    and last reported 60 ms ago: the nearest poses would make the ring look up to 0.1 rad
    off; interpolated at the latest common instant it is exact (to the chord: < 1e-3 rad)."""
    t, w = 10.0, 1.8
    f = Fleet(load_config(None, {"fleet.n": "4"}), tmp_path / "run")
    f.epoch = time.time() - t
    for k in range(100, -1, -1):
        tk = round(t - 0.01 * k, 2)
        for i in range(1, 5):
            if i == 1 and (k < 6 or k % 5 != 3):
                continue  # vehicle 1: every 50 ms like the rest, 30 ms later, and late now
            a = 0.5 * math.pi * (i - 1) + w * tk
            f.observer.on_pose(wire.Pose(i, tk, math.cos(a), math.sin(a), 1.0, 1000 - k))
    assert abs(f.observer.common_time() - (t - 0.08)) < 1e-9
    assert "max|beta-2pi*m/N| = 0.000" in f.progress_line()
    _, beta = f.observer.snapshot(t - 0.5)
    assert max(abs(b - 0.5 * math.pi) for b in beta) < 1e-3
    assert "waiting for poses" in Fleet(load_config(None, {}), tmp_path / "r2").progress_line()


def test_the_closing_line_says_when_the_fleet_converged_or_that_it_had_not() -> None:
    from deploy.launch.up import _since

    assert _since(20.737337890424534) == "converged from t = 20.7 s"
    assert _since(float("nan")) == _since(None) == "not converged by the end"
