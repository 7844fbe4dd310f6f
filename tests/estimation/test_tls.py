"""Total least squares (``--estimator tls``, :mod:`ident.estimation.tls`).

The one-parameter case has a closed form: the orthogonal regression through the origin
(Deming regression with equal error variances) of ``b ≈ a x`` minimises
``Σ (b_i − a_i x)² / (1 + x²)``, whose minimiser is
``x = (s_bb − s_aa + √((s_bb − s_aa)² + 4 s_ab²)) / (2 s_ab)`` with ``s_uv = Σ u_i v_i``
(Van Huffel & Vandewalle 1991, section 1.3). The per-joint scaled solve divides each joint's rows
by its scale and every column of ``[Y τ]`` by its norm, so it equals that closed form of the
scaled columns, mapped back. The covariance is the first-order asymptotic one: over independent
draws of an errors-in-variables problem with equal error variances, the spread of the estimate
must match the reported σ within the sampling error of a standard deviation from ``N`` draws
(relative ``1/√(2N)``; the band is five of those).
"""

from __future__ import annotations

import numpy as np
import pytest

from ident.errors import IdentifiabilityError
from ident.estimation.least_squares import JointFactor
from ident.estimation.tls import augmented, solve, tls

EPS = np.finfo(float).eps


def deming(a: np.ndarray, b: np.ndarray) -> float:
    """The closed-form orthogonal regression through the origin (module docstring)."""
    saa, sbb, sab = a @ a, b @ b, a @ b
    return float((sbb - saa + np.sqrt((sbb - saa) ** 2 + 4 * sab**2)) / (2 * sab))


def test_one_parameter_tls_is_the_closed_form() -> None:
    rng = np.random.default_rng(1)
    a0 = rng.uniform(1, 3, 200)
    a, b = a0 + 0.1 * rng.standard_normal(200), 0.7 * a0 + 0.1 * rng.standard_normal(200)
    x, _, _, _ = solve(np.column_stack([a, b]), 200)
    assert x[0] == pytest.approx(deming(a, b), rel=1e3 * EPS)
    assert x[0] != pytest.approx(float(a @ b / (a @ a)), rel=1e-3)  # not least squares


def test_the_scaled_solve_of_joint_factors_is_the_closed_form_of_the_scaled_columns() -> None:
    rng = np.random.default_rng(2)
    a0 = rng.uniform(1, 3, (2, 150))  # two joints' rows of one parameter
    a = a0 + 0.05 * rng.standard_normal(a0.shape)
    b = 4.0 * a0 + 0.3 * rng.standard_normal(a0.shape)
    scales = [0.5, 2.0]
    factors = []
    for j in range(2):
        f = JointFactor.empty(1)
        f.add(a[j][:, None], b[j])
        factors.append(f)
    beta, cov, root, _ = tls(factors, scales)
    aw = np.concatenate([a[j] / scales[j] for j in range(2)])
    bw = np.concatenate([b[j] / scales[j] for j in range(2)])
    na, nb = np.linalg.norm(aw), np.linalg.norm(bw)
    assert beta[0] == pytest.approx(deming(aw / na, bw / nb) * nb / na, rel=1e4 * EPS)
    assert np.allclose(np.triu(augmented(factors[0]))[:1, :1] ** 2, a[0] @ a[0], rtol=1e4 * EPS)
    assert cov.shape == (1, 1) and cov[0, 0] > 0


def test_the_tls_sigma_matches_the_spread_over_draws() -> None:
    rng = np.random.default_rng(3)
    m, draws, x_true, noise = 400, 400, np.array([0.8, -1.5]), 0.05
    a0 = rng.standard_normal((m, 2))
    b0 = a0 @ x_true
    estimates, sigmas = [], []
    for _ in range(draws):
        c = np.column_stack([a0, b0]) + noise * rng.standard_normal((m, 3))
        x, r_inv, sigma_sq, _ = solve(np.linalg.qr(c, mode="r"), m)
        estimates.append(x)
        sigmas.append(np.sqrt(np.diag(sigma_sq * (1 + x @ x) * (r_inv @ r_inv.T))))
    spread = np.std(estimates, axis=0, ddof=1)
    reported = np.sqrt(np.mean(np.square(sigmas), axis=0))
    assert np.all(np.abs(spread / reported - 1) < 5 / np.sqrt(2 * draws)), (spread, reported)
    assert np.all(np.abs(np.mean(estimates, axis=0) - x_true) < 5 * reported / np.sqrt(draws))  # consistent


def test_no_unique_solution_is_an_identifiability_error() -> None:
    c = np.column_stack([np.zeros(10), np.ones(10)])  # a regressor column of zeros: no TLS solution
    with pytest.raises(IdentifiabilityError, match="no unique solution"):
        solve(c, 10)
