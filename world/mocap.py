"""Motion-capture sample model (pure): what the lab's mocap system does to true positions.

No clocks, sockets or threads: the capture time ``t`` [s, mission clock] and the generator are
inputs. Positions are [m; world frame ENU: x east, y north, z up].

One *frame* captures every tracked vehicle at the same instant ``t``. Per frame, in this fixed
order (so that a run is a function of the seed and the sequence of frames):

1. if ``noise_std_m > 0``: one draw of shape ``(n, 3)`` from N(0, noise_std_m^2) is added to the
   true positions (isotropic: independent per axis, vehicle and frame);
2. if ``dropout_p > 0``: one draw of ``n`` uniforms on [0, 1); vehicle j's sample is lost when
   its uniform is ``< dropout_p`` (independent per vehicle and frame);
3. the kept samples are released at ``t + latency_s`` (the system's fixed processing latency).

A zero parameter draws nothing, so the default :class:`MocapParams` is an ideal mocap that
touches no random numbers. The network link the released samples then cross is modelled
separately (:mod:`deploy.base.linkmodel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deploy.base.linkmodel import link_rng

RNG_STREAM = 1000
"""Stream tag of the mocap generator; distinct from the link indices of ``deploy.base.config``."""


@dataclass(frozen=True, slots=True)
class MocapParams:
    """Impairments of the mocap system.

    Attributes:
        noise_std_m: standard deviation of the position noise per axis [m], >= 0.
        dropout_p: probability that one vehicle's sample of a frame is lost, in [0, 1].
        latency_s: delay from capture to release [s], >= 0.
    """

    noise_std_m: float = 0.0
    dropout_p: float = 0.0
    latency_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("noise_std_m", "latency_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"MocapParams.{name} = {value!r}: expected a finite number >= 0")
        if not 0.0 <= self.dropout_p <= 1.0:
            raise ValueError(f"MocapParams.dropout_p = {self.dropout_p!r}: expected [0, 1]")


@dataclass(frozen=True, slots=True)
class MocapFrame:
    """The outcome of one capture.

    Attributes:
        t: capture time [s].
        t_release: when the kept samples leave the mocap system [s] (``t + latency_s``).
        kept: ``(n,)`` booleans, False where the sample was dropped.
        positions: ``(n, 3)`` measured positions [m; world ENU] (rows of dropped samples hold
            the noisy value too and are to be ignored).
    """

    t: float
    t_release: float
    kept: np.ndarray
    positions: np.ndarray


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
