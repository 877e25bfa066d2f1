"""The paired tests without SciPy give SciPy's p-values (``scipy.stats`` defaults)."""

import numpy as np
import pytest

from world.sim.stats import ttest_rel, wilcoxon

scipy_stats = pytest.importorskip("scipy.stats")


@pytest.mark.parametrize("n", [5, 8, 20, 50, 51, 100])
@pytest.mark.parametrize("shift", [0.0, 0.3, 2.0])
def test_matches_scipy(n, shift):
    rng = np.random.default_rng(n)
    x = rng.normal(size=n)
    y = x - shift + rng.normal(size=n)
    t, p = ttest_rel(x, y)
    ref = scipy_stats.ttest_rel(x, y)
    assert t == pytest.approx(ref.statistic, rel=1e-12)
    assert p == pytest.approx(ref.pvalue, rel=1e-10)
    assert wilcoxon(x, y) == pytest.approx(scipy_stats.wilcoxon(x, y).pvalue, rel=1e-10)


def test_ties_and_zeros_take_the_normal_approximation_with_the_tie_correction():
    rng = np.random.default_rng(3)
    x = np.round(rng.normal(size=100), 1)
    y = np.round(rng.normal(size=100) + 0.2, 1)
    y[:5] = x[:5]  # zero differences are dropped
    assert wilcoxon(x, y) == pytest.approx(scipy_stats.wilcoxon(x, y).pvalue, rel=1e-10)
