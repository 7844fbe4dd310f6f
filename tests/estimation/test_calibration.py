"""Calibration of the reported standard deviations: Monte Carlo coverage at ±1σ, ±2σ and ±3σ.

A σ that is right on average can still be wrong in the way a user meets it, so these tests count,
over many independent noise draws with known truth, how often ``|estimate − truth| ≤ k σ`` for
``k = 1, 2, 3``, and compare with the normal rates 68.27 %, 95.45 % and 99.73 %.

Statistics. With Gaussian noise and a calibrated estimator ``z = (estimate − truth) / σ`` is
standard normal (for OLS, Student's t with 594 or more degrees of freedom in the tests expected
to pass: its rates differ from the normal ones by less than 0.05 percentage points, far inside
the bands below). Over ``N``
independent draws the number of draws with ``|z| ≤ k`` is then Binomial(N, p_k). Each test
makes ``m`` such comparisons (one per parameter, or per pooled statistic, and level) and accepts
a count inside the central binomial interval of probability ``1 − α/m`` (exact, from
``scipy.stats.binom``; Bonferroni), ``α = 1e-4``: a calibrated σ fails a test with probability
at most 1e-4 (the seeds are fixed, so a run is reproducible). For 3000 draws and 18 comparisons the
accepted ±1σ band is 64.4..72.1 %, for 1500 draws and 21 comparisons 62.7..73.7 %; σ scaled by 0.8 or by 1.25 moves the ±1σ rate by about
11 points, and every test checks on its own draws that it would reject those two scalings.

* Estimator level (:class:`ident.estimation.least_squares.Accumulator` and :func:`ident.estimation.least_squares.solve`):
  synthetic regressors with correlated columns of unequal scale (so that a transposed
  covariance ``R⁻ᵀR⁻¹`` differs from ``R⁻¹R⁻ᵀ``), white noise of known level; per-parameter
  coverage for OLS (equal noise on every joint, σ = 0.3 so that a covariance without the
  residual variance ``σ²`` is 3.3 times too wide) and WLS (noise levels 0.05, 1 and 0.2).
* End to end (:func:`ident.estimation.fit.fit` on logs simulated with the bundled 2-DOF pick-and-place
  model, viscous friction, so the model class matches exactly): per-parameter coverage, and the
  coverage of the whitened errors ``L⁻¹(estimate − truth)`` (``L Lᵀ`` the reported covariance),
  whose components are independent standard normals when the covariance is right, so that they
  can be pooled over parameters and draws into one binomial count that tests the whole matrix.
  Without filtering (OLS and WLS) the coverage is right. With the 10 Hz low-pass and
  decimation to 2.5 samples per cut-off period (the library's default rule today) it is not,
  and that test is marked as a known failure: the decimated filtered residuals stay correlated
  (lag-1 autocorrelation 0.32 for white torque noise) while the covariance treats the rows as
  independent, so σ comes out about 15 % too small (whitened errors: variance 1.40, 60.9 %
  within ±1σ). Decimating to 2 samples per period is not a full cure (lag-1 autocorrelation
  0.10; variance 1.10, 65.8 % within ±1σ over 3500 whitened errors, at the edge of the band),
  so no test asserts it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.stats
from numpy.typing import NDArray

from ident import base_parameters, build_regressor, load_model
from ident.estimation.least_squares import Accumulator, solve
from ident.estimation.first_pass import LogData
from ident.estimation.fit import fit
from ident.logs.processing import Processing
from ident.motion.simulate import Noise, measure, simulate
from ident.motion.trajectory import Multisine
from ident.estimation.uncertainty import UncertaintySettings

from coverage_bands import ALPHA, LEVELS, NORMAL_RATE

PICK_AND_PLACE = Path(__file__).resolve().parents[2] / "datasets" / "pick_and_place_2dof" / "model.yaml"


def coverage_problems(z: NDArray[np.float64], names: tuple[str, ...]) -> list[str]:
    """Columns of ``z`` (draws × statistics) whose ±1/2/3 coverage leaves the binomial band.

    Parameters
    ----------
    z
        Normalised errors, one row per independent draw, one column per statistic.
    names
        Column names, for the messages.

    Returns
    -------
    list of str
        One message per (column, level) outside the central binomial interval of probability
        ``1 − ALPHA / (columns · levels)``; empty if the coverage is consistent with N(0, 1).
    """
    n, m = z.shape
    problems = []
    for k in LEVELS:
        p = NORMAL_RATE[k]
        lo, hi = scipy.stats.binom.interval(1.0 - ALPHA / (m * len(LEVELS)), n, p)
        for name, count in zip(names, np.sum(np.abs(z) <= k, axis=0)):
            if not lo <= count <= hi:
                problems.append(f"{name}: {100 * count / n:.2f} % within ±{k:g}σ, expected {100 * p:.2f} % "
                                f"(accepted {100 * lo / n:.2f}..{100 * hi / n:.2f} % over {n} draws)")
    return problems


def assert_calibrated(z: NDArray[np.float64], names: tuple[str, ...]) -> None:
    """Coverage consistent with N(0, 1), and a check sensitive enough to reject σ × 0.8 and σ × 1.25."""
    problems = coverage_problems(z, names)
    assert not problems, "\n".join(problems)
    for scale in (0.8, 1.25):  # the same draws with a mis-scaled σ must fail
        assert coverage_problems(z / scale, names), f"the check would not notice σ scaled by {scale}"


# --- estimator level ---------------------------------------------------------------------------

DOF, P = 3, 6
NAMES = tuple(f"b{k}" for k in range(P))
JOINTS = ("j1", "j2", "j3")
#: Column mixing: correlated columns of unequal scale (condition number about 20).
MIX = np.array([
    [1.0, 0.9, 0.0, 0.5, 0.0, 0.0],
    [0.0, 0.5, 0.8, 0.0, 0.0, 0.3],
    [0.0, 0.0, 0.3, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 2.0, 1.5, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.4, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
])
SAMPLES = 200  # per draw: 600 rows for 6 parameters
DRAWS = 3000


def synthetic_z(estimator: str, sigma: NDArray[np.float64], seed: int) -> NDArray[np.float64]:
    """``(estimate − truth) / std`` over :data:`DRAWS` independent synthetic data sets."""
    rng = np.random.default_rng(seed)
    beta = rng.uniform(1.0, 3.0, P)
    z = np.empty((DRAWS, P))
    for d in range(DRAWS):
        yb = rng.normal(size=(SAMPLES, DOF, P)) @ MIX
        tau = yb @ beta + rng.normal(size=(SAMPLES, DOF)) * sigma
        acc = Accumulator(NAMES, JOINTS)
        for s in range(0, SAMPLES, 97):  # chunked, as a log is read
            acc.add(yb[s : s + 97], tau[s : s + 97])
        est = solve(acc, estimator)
        z[d] = (est.values - beta) / est.std
    return z


def test_transposed_covariance_would_differ() -> None:
    """Premise of the estimator-level tests: with these columns ``R⁻ᵀR⁻¹`` and ``R⁻¹R⁻ᵀ`` give
    standard deviations that differ by more than a factor 1.5 for some parameter."""
    yb = np.random.default_rng(0).normal(size=(SAMPLES * DOF, P)) @ MIX
    r = np.linalg.qr(yb, mode="r")
    r_inv = np.linalg.inv(r)  # a 6 x 6 triangle, to state the premise; the library never does this
    ratio = np.sqrt(np.diag(r_inv.T @ r_inv) / np.diag(r_inv @ r_inv.T))
    assert ratio.max() > 1.5 and ratio.min() < 1 / 1.5, ratio


def test_ols_sigma_calibrated() -> None:
    """OLS, the default estimator: equal white noise σ = 0.3 on every joint."""
    assert_calibrated(synthetic_z("ols", np.full(DOF, 0.3), seed=11), NAMES)


def test_wls_sigma_calibrated() -> None:
    """WLS with noise levels 0.05, 1 and 0.2 (weights re-estimated from the residuals)."""
    assert_calibrated(synthetic_z("wls", np.array([0.05, 1.0, 0.2]), seed=12), NAMES)


# --- end to end through ident.estimation.fit ----------------------------------------------------------------


@pytest.fixture(scope="module")
def pick_and_place():
    """The 2-DOF model with viscous friction only (no Coulomb sign switch, so the processed
    log satisfies the model exactly), and a 0.2 Hz, 5-harmonic multisine within its limits."""
    robot = load_model(PICK_AND_PLACE, frozenset({"viscous"}), None)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.2, 5, np.random.default_rng(1))
    return reg, base, traj


def fit_z(model, duration: float, rate_hz: float, noise: Noise, settings: Processing, estimator: str, draws: int,
          seed: int, uncertainty: UncertaintySettings | None = None
          ) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[str, ...]]:
    """Per-parameter and whitened normalised errors of :func:`ident.estimation.fit.fit` over noise draws.

    Returns
    -------
    z, w, names
        ``(estimate − truth) / std`` and ``L⁻¹ (estimate − truth)`` (``L Lᵀ`` the reported
        covariance, by ``uncertainty``: default the library's default method), both
        ``(draws, parameters)``, and the base parameter names.
    """
    reg, base, traj = model
    t, q, dq, tau = simulate(reg, reg.nominal, traj.evaluate, duration, rate_hz, np.random.default_rng(0))
    truth = base.beta(reg.nominal)
    clean = fit(reg, base, [LogData("clean", t, q, None, tau)], settings, estimator)
    rng = np.random.default_rng(seed)
    z, w = np.empty((draws, base.count)), np.empty((draws, base.count))
    for d in range(draws):
        t_n, q_n, _, tau_n = measure(t, q, dq, tau, noise, rng)
        res = fit(reg, base, [LogData("noisy", t_n, q_n, None, tau_n)], settings, estimator, uncertainty=uncertainty)
        err = res.values - truth
        z[d] = err / res.std
        w[d] = np.linalg.solve(np.linalg.cholesky(res.covariance), err)
    # the model class matches: without noise the processing leaves a bias far below σ
    assert np.max(np.abs(clean.values - truth) / res.std) < 0.1
    return z, w, base.names


@pytest.mark.parametrize(("estimator", "noise"), [
    ("ols", Noise(torque_std=0.5)),        # the same noise level on both joints
    ("wls", Noise(torque_relative=0.02)),  # 2 % of each joint's RMS torque: 5.6 N vs 0.47 N·m
])
def test_fit_sigma_calibrated_unfiltered(pick_and_place, estimator: str, noise: Noise) -> None:
    """Exact positions, white torque noise, no filter (every 200 Hz sample used)."""
    z, w, names = fit_z(pick_and_place, 10.0, 200.0, noise, Processing(cutoff_hz=None, trim_rest=False), estimator,
                        1500, seed=21, uncertainty=UncertaintySettings("classical"))
    assert_calibrated(z, names)
    assert_calibrated(w.reshape(-1, 1), ("whitened, pooled",))


def test_fit_sigma_calibrated_filtered_default_decimation(pick_and_place) -> None:
    """10 Hz low-pass, parallel filtering, decimation from 250 Hz to 25 Hz (2.5 samples per
    cut-off period: ``rate // (2.5 · cutoff)``, the rule :func:`ident.logs.processing.prepare` applies
    when ``decimate`` is not given), white torque noise, OLS, 120 s: the default covariance (the
    moving-block bootstrap with Politis–White blocks; HAC passed this test too) is calibrated at
    ±1/2/3σ, per parameter and pooled whitened; the classical one, on the same draws, is not."""
    settings = Processing(cutoff_hz=10.0, order=4, decimate=10, trim_rest=False)
    z, w, names = fit_z(pick_and_place, 120.0, 250.0, Noise(torque_std=0.5), settings, "ols", 500, seed=23)
    problems = coverage_problems(w.reshape(-1, 1), ("whitened, pooled",)) + coverage_problems(z, names)
    assert not problems, "\n".join(problems)
    _, w, _ = fit_z(pick_and_place, 120.0, 250.0, Noise(torque_std=0.5), settings, "ols", 200, seed=24,
                    uncertainty=UncertaintySettings("classical"))
    assert coverage_problems(w.reshape(-1, 1), ("whitened, pooled",))  # 200 draws suffice to reject classical σ
