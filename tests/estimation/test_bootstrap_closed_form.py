"""The moving-block bootstrap's covariance against its closed form.

For a model with one constant column (``tau_t = beta + e_t``, the estimate the sample mean) and
a log of ``n = k b`` samples, one draw of the moving-block bootstrap (Künsch 1989) takes ``k``
blocks of ``b`` consecutive samples whose starts are independent and uniform over the
``n − b + 1`` possible ones, so its estimate is the mean of ``k`` independent block means
``B_s``: the bootstrap variance is exactly ``Var*(mean*) = Var_s(B_s) / k`` (``Var_s`` the
variance over the starts, ddof 0), with no Monte Carlo in the formula. The library's estimate
(the sample variance of ``D`` draws) must lie within 5 of its own standard deviations of it;
that standard deviation is also exact: ``sqrt((μ₄ − σ⁴ (D − 3)/(D − 1)) / D)`` with ``σ²`` and
``μ₄`` the variance and fourth central moment of the mean of ``k`` independent ``B_s``.

The data have a large disturbance in the log's first samples, which blocks cover less often
than the others (``t + 1`` starts instead of ``b``): the mean of the draws is then off the
estimate by a known amount (``E*(mean*) − mean``, also exact), so a covariance of the draws
that is not centred on their mean is too large by its square, and the check sees it (the test
states that premise). The samples are autocorrelated, so blocks of one sample give another
closed form, far outside the band as well (premise stated too).
"""

from __future__ import annotations

import numpy as np
import pytest

from ident.logs.processing import Rows
from ident.estimation.bootstrap import bootstrap_covariance, log_segments
from ident.estimation.uncertainty import JointWeights, UncertaintySettings

N, BLOCK, DRAWS = 240, 12, 4000


def data() -> np.ndarray:
    """AR(1) noise (ρ = 0.9) with a disturbance of 15 in the first 4 samples."""
    rng = np.random.default_rng(20)
    e = rng.standard_normal(N)
    x = np.empty(N)
    x[0] = e[0]
    for t in range(1, N):
        x[t] = 0.9 * x[t - 1] + e[t]
    x[:4] += 15.0
    return x


def block_means(x: np.ndarray, b: int) -> np.ndarray:
    """Means of the ``n − b + 1`` blocks of ``b`` consecutive samples."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    return (c[b:] - c[:-b]) / b


def closed_form(x: np.ndarray, b: int, draws: int) -> tuple[float, float, float]:
    """Exact bootstrap variance of the mean for blocks of ``b`` (``len(x)`` a multiple of ``b``),
    the standard deviation of its estimate from ``draws`` draws, and ``E*(mean*) − mean``."""
    k = len(x) // b
    means = block_means(x, b)
    d = means - means.mean()
    var_b, mu4_b = np.mean(d**2), np.mean(d**4)
    var = var_b / k
    mu4 = (k * mu4_b + 3 * k * (k - 1) * var_b**2) / k**4  # of the mean of k independent block means
    sd = np.sqrt((mu4 - var**2 * (draws - 3) / (draws - 1)) / draws)
    return float(var), float(sd), float(means.mean() - x.mean())


def library_variance(x: np.ndarray, b: int, draws: int, seed: int) -> tuple[float, dict]:
    """The bootstrap variance of the mean as :func:`ident.estimation.bootstrap.bootstrap_covariance` computes
    it, and what it records."""
    n = len(x)
    yb, keep = np.ones((n, 1, 1)), np.ones((n, 1), dtype=bool)
    beta = np.array([x.mean()])
    r_inv = np.array([[1.0 / np.sqrt(n)]])  # the QR factor of a column of n ones is sqrt(n)

    def replay(push) -> None:
        for s in range(0, n, 50):  # in chunks, as a log is read
            sl = slice(s, s + 50)
            push(Rows(np.arange(n)[sl], np.arange(n)[sl].astype(float), yb[sl], x[sl, None], x[sl, None], keep[sl], False))

    segments = [log_segments(replay, JointWeights(np.ones(1)), 1, beta, r_inv)]
    settings = UncertaintySettings("bootstrap", draws=draws, seed=seed, block_s=float(b))
    unc = bootstrap_covariance(settings, segments, [b], 1, [1.0], r_inv)
    return float(unc.covariance[0, 0]), unc.details


def test_premises_the_check_can_see_both_mistakes() -> None:
    x = data()
    var, sd, offset = closed_form(x, BLOCK, DRAWS)
    assert offset**2 > 15 * sd  # an uncentred covariance is off by offset² (23 sd)
    var_1, _, _ = closed_form(x, 1, DRAWS)
    assert abs(var_1 - var) > 15 * sd  # blocks of one sample give another variance (30 sd)


@pytest.mark.parametrize("seed", [0, 1])
def test_bootstrap_variance_of_the_mean_equals_its_closed_form(seed: int) -> None:
    x = data()
    var, sd, _ = closed_form(x, BLOCK, DRAWS)
    got, details = library_variance(x, BLOCK, DRAWS, seed)
    assert abs(got - var) <= 5 * sd, f"bootstrap variance {got:.5g}, closed form {var:.5g} ± {sd:.2g}"
    assert details["block_samples"] == [BLOCK] and details["failed_draws"] == 0
