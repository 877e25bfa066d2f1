"""The pose-noise estimate behind Rule C's noise-aware dead band (C5')."""

import math

import numpy as np
import pytest

from agent.core.noise import PoseNoise


def circle_poses(sigma, seconds=30.0, rate=100.0, omega=1.8, seed=0):
    """(t, y) at ``rate`` Hz along the unit circle at ``omega`` rad/s, with white noise."""
    rng = np.random.default_rng(seed)
    for k in range(int(seconds * rate)):
        t = k / rate
        nx, ny = rng.normal(0.0, sigma, 2) if sigma > 0 else (0.0, 0.0)
        yield t, (math.cos(omega * t) + nx, math.sin(omega * t) + ny)


@pytest.mark.parametrize("sigma", [0.003, 0.01, 0.03])
def test_the_noise_of_poses_on_the_circle_is_recovered(sigma):
    est = PoseNoise()
    for t, y in circle_poses(sigma):
        est.add(t, y)
    # the estimate averages ~1/weight = 200 residuals: its relative std is about
    # 1/sqrt(2 * 200) = 5 %, so 15 % is three of them
    assert est.std == pytest.approx(sigma, rel=0.15)


def test_ideal_poses_read_as_the_curvature_alone():
    est = PoseNoise()
    for t, y in circle_poses(0.0):
        est.add(t, y)
    # omega^2 D* dt^2 / 2 = 0.16 mm of residual per axis at most: far below any real noise
    assert est.std < 2e-4


def test_dropouts_and_out_of_order_poses_do_not_inflate_it():
    est = PoseNoise()
    for t, y in circle_poses(0.005):
        if 10.0 <= t < 11.0 or 20.0 <= t < 20.5:
            continue  # gaps of 1 s and 0.5 s: the arc across them is not a straight line
        est.add(t, y)
        est.add(t - 0.005, (0.0, 0.0))  # older than the last: ignored
    assert est.std == pytest.approx(0.005, rel=0.15)


def test_nothing_is_known_before_three_poses():
    est = PoseNoise()
    est.add(0.0, (1.0, 0.0))
    est.add(0.01, (1.0, 0.5))
    assert est.std == 0.0 and est.samples == 0
