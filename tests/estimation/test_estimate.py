"""Least-squares estimation (:mod:`ident.estimation.least_squares`) against direct solutions and known truth.

* The chunked per-joint QR accumulation gives the same OLS estimate as ``numpy.linalg.lstsq``
  on the whole stacked matrix, and the same residuals.
* With per-joint noise levels that differ by 20x, WLS recovers the noise levels as weights and
  its covariance is honest: over 200 seeded repetitions the truth lies within ±3σ for ≥ 99 %
  of the parameter estimates, and the normalised errors have unit variance.
* Data that cannot separate two parameters raises an error naming them.
"""

from __future__ import annotations

import numpy as np
import pytest

from ident.errors import IdentifiabilityError
from ident.estimation.least_squares import Accumulator, solve

DOF, P = 3, 6
NAMES = tuple(f"b{k}" for k in range(P))
JOINTS = ("j1", "j2", "j3")


def _data(rng: np.random.Generator, n: int, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    yb = rng.normal(size=(n, DOF, P)) * np.array([1.0, 3.0, 0.2, 1.0, 5.0, 0.5])
    beta = rng.uniform(1.0, 3.0, P)
    tau = yb @ beta + rng.normal(size=(n, DOF)) * sigma
    return yb, tau, beta


def _fit(yb: np.ndarray, tau: np.ndarray, estimator: str, chunk: int = 97):
    acc = Accumulator(NAMES, JOINTS)
    for s in range(0, len(tau), chunk):
        acc.add(yb[s : s + chunk], tau[s : s + chunk])
    return solve(acc, estimator)


def test_chunked_ols_equals_lstsq() -> None:
    rng = np.random.default_rng(1)
    yb, tau, _ = _data(rng, 1000, np.array([0.1, 0.1, 0.1]))
    est = _fit(yb, tau, "ols")
    ref, *_ = np.linalg.lstsq(yb.reshape(-1, P), tau.reshape(-1), rcond=None)
    np.testing.assert_allclose(est.values, ref, rtol=1e-10, atol=1e-12)
    res = tau - yb @ ref
    for j, name in enumerate(JOINTS):
        assert est.residual_rms[name] == pytest.approx(np.sqrt(np.mean(res[:, j] ** 2)), rel=1e-8)
    assert est.relative_error_percent == pytest.approx(100 * np.linalg.norm(res) / np.linalg.norm(tau), rel=1e-8)
    assert est.cond == pytest.approx(np.linalg.cond(yb.reshape(-1, P)), rel=1e-8)
    assert est.samples == 1000


def test_wls_weights_and_honest_uncertainty() -> None:
    sigma = np.array([0.05, 1.0, 0.2])
    z_scores = []
    for seed in range(200):
        yb, tau, beta = _data(np.random.default_rng(seed), 400, sigma)
        est = _fit(yb, tau, "wls")
        z_scores.append((est.values - beta) / est.std)
    z = np.concatenate(z_scores)
    assert np.mean(np.abs(z) <= 3) >= 0.99
    assert np.var(z) == pytest.approx(1.0, abs=0.1)
    weights = np.array([est.weights[j] for j in JOINTS])
    np.testing.assert_allclose(weights, sigma, rtol=0.15)


def test_wls_beats_ols_with_unequal_noise() -> None:
    sigma = np.array([0.01, 2.0, 0.01])
    err_ols, err_wls = [], []
    for seed in range(30):
        yb, tau, beta = _data(np.random.default_rng(100 + seed), 300, sigma)
        err_ols.append(np.linalg.norm(_fit(yb, tau, "ols").values - beta))
        err_wls.append(np.linalg.norm(_fit(yb, tau, "wls").values - beta))
    assert np.mean(err_wls) < 0.5 * np.mean(err_ols)


def test_unexciting_data_names_the_parameters() -> None:
    rng = np.random.default_rng(3)
    yb, tau, _ = _data(rng, 200, np.array([0.1, 0.1, 0.1]))
    yb[..., 4] = 2.0 * yb[..., 1]  # b1 and b4 cannot be told apart
    with pytest.raises(IdentifiabilityError, match=r"b[14]"):
        _fit(yb, tau, "ols")


def test_too_few_samples() -> None:
    rng = np.random.default_rng(4)
    yb, tau, _ = _data(rng, 1, np.array([0.1, 0.1, 0.1]))
    with pytest.raises(IdentifiabilityError, match="record more data"):
        _fit(yb, tau, "ols")


def test_unfiltered_relative_error_from_the_factors() -> None:
    """The error against a second torque signal is computed from ``R`` and ``Y^T tau_raw``."""
    rng = np.random.default_rng(5)
    yb, tau, _ = _data(rng, 500, np.array([0.1, 0.1, 0.1]))
    tau_raw = tau + rng.normal(size=tau.shape)
    acc = Accumulator(NAMES, JOINTS)
    for s in range(0, 500, 64):
        acc.add(yb[s : s + 64], tau[s : s + 64], tau_raw=tau_raw[s : s + 64])
    est = solve(acc)
    direct = 100 * np.linalg.norm(tau_raw - yb @ est.values) / np.linalg.norm(tau_raw)
    assert est.relative_error_unfiltered_percent == pytest.approx(direct, rel=1e-9)
