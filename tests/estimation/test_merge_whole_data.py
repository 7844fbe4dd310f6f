"""A fit of several logs against an independent whole-data computation.

The serial fit and the Dask fleet both merge the logs' QR factors with :func:`ident.estimation.first_pass.merge`,
so comparing the two cannot see a fault in that shared piece (a log's partial dropped, or
counted twice). Here each log's first pass (:func:`ident.estimation.first_pass.partial_fit`: its per-joint
triangular factors ``R_lj`` and ``z_lj = Q_ljᵀ τ_lj``, which reproduce its rows' least-squares
problem exactly) is stacked over logs and joints and solved by ``numpy.linalg.lstsq``, without
:func:`ident.estimation.first_pass.merge` or :class:`ident.estimation.least_squares.Accumulator`: the fit of the three logs (OLS,
classical σ) must give the same estimate, sample count and covariance
``s² (Σ R_ljᵀ R_lj)⁻¹``, ``s² = (Σ ||z_lj − R_lj β||² + residual outside the factors) / (n − p)``
(``n`` joint rows), to round-off (1e-9 relative: the condition number of the stacked rows is
below 1e3 and the factors are merged in another order).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from ident import base_parameters, build_regressor, load_model
from ident.estimation.first_pass import LogData, base_rows, partial_fit
from ident.estimation.fit import fit
from ident.logs.processing import Processing
from ident.motion.simulate import simulate
from ident.motion.trajectory import Multisine
from ident.estimation.uncertainty import UncertaintySettings

PICK_AND_PLACE = Path(__file__).resolve().parents[2] / "datasets" / "pick_and_place_2dof" / "model.yaml"


@pytest.fixture(scope="module")
def three_logs():
    robot = load_model(PICK_AND_PLACE, frozenset({"viscous", "coulomb"}), None)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    logs = []
    for k, duration in enumerate((12.0, 20.0, 8.0)):  # different lengths, so a dropped log shows in the count
        rng = np.random.default_rng(40 + k)
        traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.25, 5, rng)
        t, q, _, tau = simulate(reg, reg.nominal, traj.evaluate, duration, 250.0, rng)
        logs.append(LogData(f"log{k}", t, q, None, tau + rng.normal(0.0, 0.2, tau.shape)))
    return reg, base, logs


def test_fit_of_several_logs_equals_the_stacked_lstsq(three_logs) -> None:
    reg, base, logs = three_logs
    settings = Processing()
    res = fit(reg, base, logs, settings, "ols", uncertainty=UncertaintySettings("classical"))
    rows = base_rows(reg, base)
    partials = [partial_fit(log, rows, base, settings) for log in logs]
    factors = [f for partial in partials for f in partial.acc.factors]
    r = np.vstack([f.r for f in factors])
    z = np.concatenate([f.z for f in factors])
    beta = np.linalg.lstsq(r, z, rcond=None)[0]
    n_rows, p = sum(f.rows for f in factors), len(beta)
    s_sq = (float(np.sum((z - r @ beta) ** 2)) + sum(f.outside for f in factors)) / (n_rows - p)
    r_inv = scipy.linalg.solve_triangular(np.linalg.qr(r, mode="r"), np.eye(p))
    cov = s_sq * r_inv @ r_inv.T
    assert np.linalg.cond(r) < 1e3
    np.testing.assert_allclose(res.values, beta, rtol=1e-9, atol=1e-9 * np.abs(beta).max())
    np.testing.assert_allclose(res.covariance, cov, rtol=1e-9, atol=1e-9 * np.abs(cov).max())
    samples = [partial.samples for partial in partials]
    assert res.samples == sum(samples), f"{res.samples} samples fitted, the logs have {samples}"
