"""Data-driven block length of the block bootstrap: Politis & White's rule.

D. N. Politis and H. White, "Automatic block-length selection for the dependent bootstrap",
Econometric Reviews 23(1), 2004, with the correction of A. Patton, D. N. Politis and H. White,
Econometric Reviews 28(4), 2009. For a stationary series ``x_1..x_n`` with autocovariances
``γ(k)`` (divided by ``n``) and autocorrelations ``ρ(k)``:

* the bandwidth ``m̂`` is the smallest positive ``m`` after which ``K_n = max(5, ⌈√log10 n⌉)``
  consecutive autocorrelations ``ρ(m+1) .. ρ(m+K_n)`` all lie within ``±2 √(log10 n / n)``
  (searched up to ``⌈√n⌉ + K_n``), and ``M = min(2 m̂, ⌈√n⌉ + K_n)``;
* with the flat-top lag window ``λ(t) = min(1, 2 (1 − |t|))`` on ``|t| ≤ 1``,
  ``G = Σ_{|k|≤M} λ(k/M) |k| γ(k)`` and ``σ² = Σ_{|k|≤M} λ(k/M) γ(k)`` (the long-run variance);
* the circular (and moving) block bootstrap's ``D = (4/3) σ⁴`` and
  ``b = (2 G² / D)^{1/3} n^{1/3}``, at most ``⌈min(3 √n, n / 3)⌉`` and at least 1.

Written here from the papers (a few lines of numpy) rather than imported from ``arch``, whose
import pulls in pandas, statsmodels and matplotlib (longer than the whole σ step:
``bench/startup.py`` measures start-up). ``arch.bootstrap.optimal_block_length`` implements the same rule with its
own sample autocorrelations (over the overlapping parts) and counts the ``K_n`` lags from ``m̂``
rather than ``m̂ + 1``; ``tests/estimation/test_block_length.py`` checks this one against the closed form
of an AR(1) series and against ``arch``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

#: Fewest observations the rule accepts (its bandwidth search needs ``K_n`` ≥ 5 lags and more).
MIN_OBSERVATIONS = 11


def circular_block_length(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Politis–White optimal block length of the circular/moving-block bootstrap, per column.

    Parameters
    ----------
    x
        ``(n,)`` or ``(n, k)`` finite observations, ``n ≥`` :data:`MIN_OBSERVATIONS`.

    Returns
    -------
    ndarray
        ``(k,)`` block lengths in observations (real numbers ≥ 1; round up to use them).
        A constant column gets 1.

    Raises
    ------
    ValueError
        Fewer than :data:`MIN_OBSERVATIONS` rows, or values that are not finite.
    """
    data = np.asarray(x, dtype=float)
    data = data[:, None] if data.ndim == 1 else data
    n = data.shape[0]
    if n < MIN_OBSERVATIONS:
        raise ValueError(f"{n} observations: the Politis–White block length needs at least {MIN_OBSERVATIONS}")
    if not np.isfinite(data).all():
        raise ValueError("the series for the Politis–White block length has values that are not finite")
    return np.array([_column(data[:, j]) for j in range(data.shape[1])])


def _column(x: NDArray[np.float64]) -> float:
    n = len(x)
    k_n = max(5, math.ceil(math.sqrt(math.log10(n))))
    m_max = math.ceil(math.sqrt(n)) + k_n
    b_max = math.ceil(min(3 * math.sqrt(n), n / 3))
    e = x - x.mean()
    lags = min(m_max + k_n, n - 1)
    gamma = np.array([e[k:] @ e[: n - k] for k in range(lags + 1)]) / n
    if gamma[0] <= 0:
        return 1.0
    inside = np.abs(gamma[1:] / gamma[0]) < 2 * math.sqrt(math.log10(n) / n)  # inside[k-1]: ρ(k)
    m_hat = next((m for m in range(1, m_max + 1) if m + k_n <= lags and inside[m:m + k_n].all()), m_max)
    big_m = max(1, min(2 * m_hat, m_max))
    k = np.arange(1, min(big_m, lags) + 1)
    window = np.minimum(1.0, 2.0 * (1.0 - k / big_m))
    g = 2.0 * np.sum(window * k * gamma[k])
    long_run = gamma[0] + 2.0 * np.sum(window * gamma[k])
    if long_run <= 0 or g == 0:
        return 1.0
    b = (2.0 * g**2 / ((4.0 / 3.0) * long_run**2)) ** (1.0 / 3.0) * n ** (1.0 / 3.0)
    return float(min(max(b, 1.0), b_max))
