"""Unit tests of the pure sensor models: world.mocap (noise, dropout, latency) and
world.bearing_sensor (eq. (6) plus rotation noise).

Statistical checks use fixed seeds, so they are deterministic; the tolerances are still set so
that they would pass for almost every seed: each is 5 standard errors of the estimator (a
two-sided miss probability of about 6e-7 per check), the standard error derived in the test:
sigma / sqrt(N) for a mean, sigma / sqrt(2 N) for a standard deviation of Gaussian data,
sqrt(p (1 - p) / N) for a proportion, 1 / sqrt(N) for a correlation coefficient near 0.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from world.bearing_sensor import (
    UndefinedBearing,
    bearing_rng,
    measure,
    true_bearing,
)
from world.mocap import MocapParams, capture, mocap_rng

N_SIGMA = 5.0


def truth(n: int) -> np.ndarray:
    """n distinct true positions [m; world ENU]."""
    k = np.arange(n, dtype=float)
    return np.stack([np.cos(k), np.sin(k) * 2.0, 1.0 + 0.01 * k], axis=1)


def frames(params: MocapParams, n: int, count: int, seed: int = 3) -> list:
    rng = mocap_rng(seed)
    pos = truth(n)
    return [capture(0.01 * j, pos, params, rng) for j in range(count)]


# --------------------------------------------------------------------------- mocap: parameters


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"noise_std_m": -0.1}, "noise_std_m"),
        ({"noise_std_m": math.nan}, "noise_std_m"),
        ({"latency_s": -1e-3}, "latency_s"),
        ({"latency_s": math.inf}, "latency_s"),
        ({"dropout_p": 1.5}, "dropout_p"),
        ({"dropout_p": -0.01}, "dropout_p"),
    ],
)
def test_bad_params_rejected(kwargs: dict[str, float], fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        MocapParams(**kwargs)


def test_positions_must_be_n_by_3() -> None:
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        capture(0.0, np.zeros((4, 2)), MocapParams(), mocap_rng(1))


# --------------------------------------------------------------------------- mocap: ideal


def test_ideal_mocap_is_exact_and_draws_nothing() -> None:
    rng = mocap_rng(5)
    before = rng.bit_generator.state
    pos = truth(7)
    frame = capture(2.5, pos, MocapParams(), rng)
    assert rng.bit_generator.state == before
    assert frame.t == frame.t_release == 2.5
    assert frame.kept.tolist() == [True] * 7
    np.testing.assert_array_equal(frame.positions, pos)
    assert frame.positions is not pos  # the caller may reuse its buffer


# --------------------------------------------------------------------------- mocap: noise


@pytest.mark.parametrize("std", [0.001, 0.02, 0.5])
def test_noise_is_zero_mean_gaussian_with_the_configured_std(std: float) -> None:
    n, count = 50, 400  # 20 000 samples per axis
    pos = truth(n)
    err = np.stack([f.positions - pos for f in frames(MocapParams(noise_std_m=std), n, count)])
    err = err.reshape(-1, 3)
    samples = err.shape[0]
    for axis in range(3):
        e = err[:, axis]
        assert abs(e.mean()) < N_SIGMA * std / math.sqrt(samples)
        assert abs(e.std(ddof=1) - std) < N_SIGMA * std / math.sqrt(2 * samples)
    # independent axes: correlation coefficients near 0
    corr = np.corrcoef(err.T)
    for a, b in ((0, 1), (0, 2), (1, 2)):
        assert abs(corr[a, b]) < N_SIGMA / math.sqrt(samples)


def test_noise_is_independent_between_frames() -> None:
    n, count = 10, 2000
    pos = truth(n)
    err = np.stack(
        [f.positions[:, 0] - pos[:, 0] for f in frames(MocapParams(noise_std_m=0.1), n, count)]
    )
    lag1 = np.corrcoef(err[:-1].ravel(), err[1:].ravel())[0, 1]
    assert abs(lag1) < N_SIGMA / math.sqrt(err[:-1].size)


# --------------------------------------------------------------------------- mocap: dropout


@pytest.mark.parametrize("p", [0.05, 0.3, 0.9])
def test_dropout_rate(p: float) -> None:
    n, count = 50, 400
    kept = np.stack([f.kept for f in frames(MocapParams(dropout_p=p), n, count)])
    trials = kept.size
    assert abs((1.0 - kept.mean()) - p) < N_SIGMA * math.sqrt(p * (1 - p) / trials)
    # each vehicle is dropped at the same rate (no vehicle is favoured)
    per_vehicle = 1.0 - kept.mean(axis=0)
    assert np.all(np.abs(per_vehicle - p) < N_SIGMA * math.sqrt(p * (1 - p) / count))


@pytest.mark.parametrize(("p", "expected"), [(0.0, True), (1.0, False)])
def test_dropout_extremes(p: float, expected: bool) -> None:
    for f in frames(MocapParams(dropout_p=p), 5, 50):
        assert f.kept.tolist() == [expected] * 5


def test_dropout_does_not_touch_the_positions() -> None:
    pos = truth(6)
    for f in frames(MocapParams(dropout_p=0.5), 6, 20):
        np.testing.assert_array_equal(f.positions, pos)


# --------------------------------------------------------------------------- mocap: latency


@pytest.mark.parametrize(
    ("t", "latency", "release"),
    [(0.0, 0.0, 0.0), (1.0, 0.005, 1.005), (12.34, 0.25, 12.59), (-3.0, 0.1, -2.9)],
)
def test_latency_sets_the_release_time(t: float, latency: float, release: float) -> None:
    frame = capture(t, truth(3), MocapParams(latency_s=latency), mocap_rng(1))
    assert frame.t == t
    assert frame.t_release == pytest.approx(release, abs=1e-12)


def test_latency_draws_nothing() -> None:
    rng = mocap_rng(2)
    before = rng.bit_generator.state
    capture(1.0, truth(4), MocapParams(latency_s=0.3), rng)
    assert rng.bit_generator.state == before


# --------------------------------------------------------------------------- mocap: determinism


def test_same_seed_same_frames_and_other_seed_other_frames() -> None:
    params = MocapParams(noise_std_m=0.01, dropout_p=0.2, latency_s=0.01)
    a, b, c = (
        frames(params, 8, 30, seed=11),
        frames(params, 8, 30, seed=11),
        frames(params, 8, 30, seed=12),
    )
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa.positions, fb.positions)
        np.testing.assert_array_equal(fa.kept, fb.kept)
    assert any(not np.array_equal(fa.positions, fc.positions) for fa, fc in zip(a, c))


def test_draw_order_is_noise_then_dropout() -> None:
    """The documented order: one (n, 3) normal draw, then n uniforms."""
    params = MocapParams(noise_std_m=0.2, dropout_p=0.4)
    pos = truth(5)
    frame = capture(0.0, pos, params, mocap_rng(9))
    ref = mocap_rng(9)
    noise = ref.normal(0.0, 0.2, size=(5, 3))
    u = ref.random(5)
    np.testing.assert_array_equal(frame.positions, pos + noise)
    np.testing.assert_array_equal(frame.kept, u >= 0.4)


# --------------------------------------------------------------------------- bearing sensor


@pytest.mark.parametrize(
    ("target", "y", "phi"),
    [
        ((0.0, 0.0), (2.0, 0.0), (-1.0, 0.0)),
        ((0.0, 0.0), (0.0, -3.0), (0.0, 1.0)),
        ((0.0, 0.0), (1.0, 1.0), (-math.sqrt(0.5), -math.sqrt(0.5))),
        ((1.0, 2.0), (4.0, 6.0), (-0.6, -0.8)),
        ((-5.0, 1.0), (-5.0, 1.5), (0.0, -1.0)),
    ],
)
def test_true_bearing_is_eq_6(
    target: tuple[float, float], y: tuple[float, float], phi: tuple[float, float]
) -> None:
    got = true_bearing(target, y)
    assert got == pytest.approx(phi, abs=1e-15)
    assert math.hypot(*got) == pytest.approx(1.0, abs=1e-15)


def test_bearing_at_the_target_is_undefined() -> None:
    with pytest.raises(UndefinedBearing):
        true_bearing((1.0, 1.0), (1.0, 1.0))


@pytest.mark.parametrize("std", [-0.1, math.nan, math.inf])
def test_bad_bearing_noise_rejected(std: float) -> None:
    with pytest.raises(ValueError, match="noise_std_rad"):
        measure((0.0, 0.0), (1.0, 0.0), std, bearing_rng(1, 1))


def test_noiseless_bearing_is_exact_and_draws_nothing() -> None:
    rng = bearing_rng(4, 2)
    before = rng.bit_generator.state
    assert measure((0.0, 0.0), (3.0, 4.0), 0.0, rng) == true_bearing((0.0, 0.0), (3.0, 4.0))
    assert rng.bit_generator.state == before


@pytest.mark.parametrize("std", [0.01, 0.2])
def test_bearing_noise_is_a_gaussian_rotation(std: float) -> None:
    target, y = (0.5, -1.0), (2.0, 1.0)
    phi = true_bearing(target, y)
    rng = bearing_rng(7, 3)
    count = 20000
    angles = []
    for _ in range(count):
        m = measure(target, y, std, rng)
        assert math.hypot(*m) == pytest.approx(1.0, abs=1e-12)
        # signed angle from phi to m
        angles.append(math.atan2(phi[0] * m[1] - phi[1] * m[0], phi[0] * m[0] + phi[1] * m[1]))
    a = np.array(angles)
    assert abs(a.mean()) < N_SIGMA * std / math.sqrt(count)
    assert abs(a.std(ddof=1) - std) < N_SIGMA * std / math.sqrt(2 * count)


def test_bearing_generators_are_per_agent_and_seeded() -> None:
    def seq(seed: int, agent: int) -> list[tuple[float, float]]:
        rng = bearing_rng(seed, agent)
        return [measure((0.0, 0.0), (1.0, 0.0), 0.1, rng) for _ in range(5)]

    assert seq(1, 1) == seq(1, 1)
    assert seq(1, 1) != seq(1, 2)
    assert seq(1, 1) != seq(2, 1)


# --------------------------------------------------------------------------- purity


def test_sensor_models_load_no_transport() -> None:
    code = (
        "import sys, json, world.mocap, world.bearing_sensor\n"
        "print(json.dumps(sorted(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    mods = set(json.loads(out.stdout))
    forbidden = ("zenoh", "pymavlink", "socket", "selectors", "msgpack", "rerun")
    bad = {m for m in mods if m.split(".")[0] in forbidden}
    assert not bad, f"the sensor models imported {sorted(bad)}"
