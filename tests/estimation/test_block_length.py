"""Politis–White block length (:mod:`ident.estimation.block_length`) against the closed form of an AR(1)
series and against an independent implementation (``arch.bootstrap.optimal_block_length``).

For ``x_t = φ x_{t−1} + e_t`` the autocovariances are ``γ(k) ∝ φ^|k| / (1 − φ²)``, so
``G / σ² = Σ|k|γ(k) / Σγ(k) = 2φ / (1 − φ²)`` and the circular bootstrap's optimal block length
is ``b* = (2 G² / ((4/3) σ⁴))^{1/3} n^{1/3} = (6 φ² / (1 − φ²)²)^{1/3} n^{1/3}`` (Politis & White
2004, eq. 9 with ``D_CB = (4/3) σ⁴``). The estimate converges to it at a rate slower than
``n^{-1/2}``: over 5 series of 100 000 samples the medians measured 0.96–1.12 of ``b*``; the test
allows 20 %. ``arch`` counts the bandwidth's lags from ``m̂`` instead of ``m̂ + 1`` and estimates
autocorrelations over the overlapping parts only; on the same long series the two agreed within
2.5 % (measured); the test allows 5 %.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from ident.estimation.block_length import MIN_OBSERVATIONS, circular_block_length

N = 100_000


def ar1(phi: float, seed: int, n: int = N) -> np.ndarray:
    e = np.random.default_rng(seed).standard_normal(n + 1000)
    return scipy.signal.lfilter([1.0], [1.0, -phi], e)[1000:]  # 1000 samples of burn-in dropped


@pytest.mark.parametrize("phi", [0.3, 0.6, 0.9])
def test_ar1_block_length_near_closed_form(phi: float) -> None:
    exact = (6 * phi**2 / (1 - phi**2) ** 2) ** (1 / 3) * N ** (1 / 3)
    estimates = circular_block_length(np.column_stack([ar1(phi, seed) for seed in range(5)]))
    assert np.median(estimates) == pytest.approx(exact, rel=0.2)


@pytest.mark.parametrize("phi", [0.3, 0.6, 0.9])
def test_agrees_with_arch_on_long_series(phi: float) -> None:
    from arch.bootstrap import optimal_block_length

    x = ar1(phi, 7)
    assert circular_block_length(x)[0] == pytest.approx(optimal_block_length(x)["circular"].iloc[0], rel=0.05)


def test_edge_cases() -> None:
    rng = np.random.default_rng(0)
    white = circular_block_length(rng.standard_normal((5000, 2)))
    assert np.all((white >= 1) & (white < 5))  # b* = 0 for white noise: the floor of one observation
    assert circular_block_length(np.ones(50))[0] == 1.0
    short = rng.standard_normal(MIN_OBSERVATIONS - 1)
    with pytest.raises(ValueError, match="at least 11"):
        circular_block_length(short)
    bad = rng.standard_normal(100)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        circular_block_length(bad)
    assert circular_block_length(ar1(0.9, 1, 2000)[:, None]).shape == (1,)
