"""The compiled engine for Section VII-A: ``run_circle`` and ``run_many`` call one native kernel
(its source and what it models: ``world.sim.kernel``; how it is compiled, kept and loaded:
``world.sim.native``)."""

import math
from typing import Any

import numpy as np

from world.sim.layout import LOG_COLUMNS, RULE_A, RULE_B, STATS, WORK_EXTRA, WORK_PER_AGENT
from world.sim.native import kernel

__all__ = ["RULE_A", "RULE_B", "STATS", "run_circle", "run_many"]


def _c(a: Any) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _call(thetas, om0s, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log):  # type: ignore[no-untyped-def]
    th, om = _c(thetas), _c(om0s)
    runs, n = th.shape if th.ndim == 2 else (1, th.shape[0])
    if om.shape != th.shape:
        raise ValueError(f"om0s: shape {om.shape}, expected the shape of thetas {th.shape}")
    ka, gamma = _c(ka), _c(gamma)
    if ka.shape != (7,) or gamma.shape != (n,):
        raise ValueError(f"ka, gamma: shapes {ka.shape}, {gamma.shape}, expected (7,), ({n},)")
    work, stats = np.empty(WORK_PER_AGENT * n + WORK_EXTRA), np.empty((runs, STATS))
    scalars = (float(kappa), float(alpha), int(rule), float(horizon), float(min_dwell))
    kernel()(
        runs, n, th.ctypes.data, om.ctypes.data, *scalars, int(bool(at_once)),
        ka.ctypes.data, gamma.ctypes.data, log.shape[0], log.ctypes.data,
        work.ctypes.data, stats.ctypes.data,
    )  # fmt: skip
    return stats


def run_circle(theta0, om0, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log_cap):  # type: ignore[no-untyped-def]
    """One run from the t = 0 snapshot whose rows carry ω = ``om0`` (``at_once``: every first
    access reads it, else each reads the uploads before it).  Returns stats[STATS] and the first
    ``log_cap`` accesses as (t, agent, beta_hat, tau_next), NaN past the last."""
    log = np.full((log_cap, LOG_COLUMNS), math.nan)
    stats = _call(theta0, om0, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log)
    return stats[0], log


def run_many(thetas, om0s, *args):  # type: ignore[no-untyped-def]
    """stats[r, STATS] of the runs from ``thetas[r]`` with snapshot ω ``om0s[r]``; ``args``
    as for ``run_circle``, without ``log_cap``."""
    th = _c(thetas)
    if th.ndim != 2:
        raise ValueError(f"thetas: {th.ndim} dimensions, expected 2 (runs x N)")
    return _call(th, om0s, *args, np.empty((0, LOG_COLUMNS)))
