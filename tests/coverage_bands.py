"""The upper side of coverage checks: whitened errors that fall inside ±kσ too often (σ too large).

Whitened errors ``L⁻¹(estimate − truth)`` (``L Lᵀ`` the reported covariance) are independent
standard normals when the covariance is right, so their count within ±k is Binomial(n, p_k)
and a count above the central binomial interval of probability ``1 − α`` (``ALPHA``, shared with the calibration tests; ``scipy.stats.binom``) means σ too large beyond what the
sampling explains. Tests whose lower side is a documented share (e.g. ≥ 95 % within ±3σ) add
this upper side, so an inflated σ fails too.
"""

from __future__ import annotations

from math import erf, sqrt

import numpy as np
import scipy.stats
from numpy.typing import NDArray

#: Probability that a right σ fails a coverage check by chance (per check; Bonferroni inside).
ALPHA = 1e-4
#: The ±kσ levels the coverage checks count at.
LEVELS = (1.0, 2.0, 3.0)
#: Share of a standard normal within ±k: 68.27 %, 95.45 %, 99.73 %.
NORMAL_RATE = {k: erf(k / sqrt(2.0)) for k in LEVELS}


def whitened(values: NDArray[np.float64], truth: NDArray[np.float64], covariance: NDArray[np.float64]
             ) -> NDArray[np.float64]:
    """``L⁻¹(values − truth)`` with ``L`` the Cholesky factor of ``covariance``."""
    return np.linalg.solve(np.linalg.cholesky(covariance), values - truth)


def too_wide(w: NDArray[np.float64], levels: tuple[float, ...] = (1.0, 2.0)) -> list[str]:
    """One message per level at which more of the whitened errors ``w`` lie within ±k than the
    central binomial interval of the normal rate allows (Bonferroni over the levels)."""
    a = np.abs(np.ravel(w))
    out = []
    for k in levels:
        _, hi = scipy.stats.binom.interval(1.0 - ALPHA / len(levels), len(a), NORMAL_RATE[k])
        if np.sum(a <= k) > hi:
            out.append(f"{100 * np.mean(a <= k):.2f} % of {len(a)} whitened errors within ±{k:g}σ, "
                       f"expected {100 * NORMAL_RATE[k]:.2f} % (at most {100 * hi / len(a):.2f} %): σ too large")
    return out
