"""Motion-capture sample model (pure): what the lab's mocap does to true positions [m; ENU].

Per frame (every vehicle at one instant ``t``), in this fixed order so a run is a function of
the seed: noise N(0, noise_std_m^2) of shape ``(n, 3)``, then ``n`` uniforms for the dropouts
(a sample is lost when its uniform is ``< dropout_p``), then release at ``t + latency_s``.  A
zero parameter draws nothing, so the default is an ideal mocap."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deploy.base.linkmodel import link_rng
from world.numbers import check_number

RNG_STREAM = 1000
"""Stream tag of the mocap generator; distinct from the link indices of ``deploy.base.config``."""


@dataclass(frozen=True, slots=True)
class MocapParams:
    """Impairments of the mocap system."""

    noise_std_m: float = 0.0  # position noise per axis [m], >= 0
    dropout_p: float = 0.0  # probability that a vehicle's sample of a frame is lost
    latency_s: float = 0.0  # capture to release [s], >= 0

    def __post_init__(self) -> None:
        check_number("MocapParams", "noise_std_m", self.noise_std_m, zero=True)
        check_number("MocapParams", "latency_s", self.latency_s, zero=True)
        if not 0.0 <= self.dropout_p <= 1.0:
            raise ValueError(f"MocapParams.dropout_p = {self.dropout_p!r}: expected [0, 1]")


@dataclass(frozen=True, slots=True)
class MocapFrame:
    """The outcome of one capture."""

    t: float  # capture time [s]
    t_release: float  # when the kept samples leave the mocap system [s]
    kept: np.ndarray  # (n,) booleans, False where the sample was dropped
    positions: np.ndarray  # (n, 3) measured positions [m; world ENU] (ignore dropped rows)


def mocap_rng(seed: int) -> np.random.Generator:
    """The generator of one mocap system, derived from the run's ``seed``."""
    return link_rng(seed, RNG_STREAM)


def capture(
    t: float, true_positions: np.ndarray, params: MocapParams, rng: np.random.Generator
) -> MocapFrame:
    """One frame at capture time ``t`` [s] of the ``(n, 3)`` true positions [m; world ENU]."""
    truth = np.asarray(true_positions, dtype=float)
    if truth.ndim != 2 or truth.shape[1] != 3:
        raise ValueError(f"true_positions must have shape (n, 3), got {truth.shape}")
    n = truth.shape[0]
    if params.noise_std_m > 0.0:
        measured = truth + rng.normal(0.0, params.noise_std_m, size=(n, 3))
    else:
        measured = truth.copy()
    p = params.dropout_p
    kept = rng.random(n) >= p if p > 0.0 else np.ones(n, dtype=bool)
    return MocapFrame(t, t + params.latency_s, kept, measured)
