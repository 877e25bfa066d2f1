"""The paired t-test and Wilcoxon's signed-rank test, two-sided, as ``scipy.stats.ttest_rel``
and ``wilcoxon`` (defaults) compute them, without SciPy (its import costs about a second).
"""

import math
from collections.abc import Sequence

import numpy as np


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 10_000):
        for num in (
            m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1)),
        ):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-16:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """The regularized incomplete beta function I_x(a, b), 0 <= x <= 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    ln_front = (
        math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    )
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(ln_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(ln_front) * _betacf(b, a, 1.0 - x) / b


def ttest_rel(x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    """(t, two-sided p) of the paired t-test of ``x`` against ``y``."""
    d = np.asarray(x, dtype=float) - np.asarray(y, dtype=float)
    n = d.size
    sd = float(d.std(ddof=1))
    t = float(d.mean()) / (sd / math.sqrt(n)) if sd > 0 else math.copysign(math.inf, d.mean())
    df = n - 1.0
    p = betainc(0.5 * df, 0.5, df / (df + t * t)) if math.isfinite(t) else 0.0
    return t, min(1.0, p)


def _exact_counts(n: int) -> np.ndarray:
    """How many subsets of {1..n} have each sum 0..n(n+1)/2 (the null law of R+)."""
    counts = np.zeros(n * (n + 1) // 2 + 1)
    counts[0] = 1.0
    for k in range(1, n + 1):
        counts[k:] = counts[k:] + counts[:-k].copy()
    return counts


def wilcoxon(x: Sequence[float], y: Sequence[float]) -> float:
    """Two-sided p of Wilcoxon's signed-rank test of ``x`` against ``y``: zero differences
    dropped; the exact law of R+ for at most 50 pairs without ties or zeros, else the normal
    approximation with the tie correction and no continuity correction."""
    d = np.asarray(x, dtype=float) - np.asarray(y, dtype=float)
    pairs = d.size
    zeros = int(np.count_nonzero(d == 0))
    d = d[d != 0]
    n = d.size
    if n == 0:
        return math.nan
    _, inverse, ties = np.unique(np.abs(d), return_inverse=True, return_counts=True)
    ranks = (np.cumsum(ties) - 0.5 * (ties - 1))[inverse]  # 1-based, ties averaged
    r_plus = float(ranks[d > 0].sum())
    if pairs <= 50 and zeros == 0 and max(ties) == 1:
        pmf = _exact_counts(n) / 2.0**n
        sf = float(pmf[math.floor(r_plus) :].sum())
        cdf = float(pmf[: math.ceil(r_plus) + 1].sum())
        return min(1.0, 2.0 * min(sf, cdf))
    mean = n * (n + 1) / 4.0
    se = math.sqrt((n * (n + 1) * (2 * n + 1) - float(np.sum(ties**3 - ties)) / 2.0) / 24.0)
    z = (r_plus - mean) / se
    return math.erfc(abs(z) / math.sqrt(2.0))
