"""The live progress line of ``circumnav up`` (no processes: the launcher's observer is fed
poses directly)."""

import math
import time

from deploy import wire
from deploy.config import load_config
from deploy.up import Fleet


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
