"""IRLS's robust scale against its closed forms on Gaussian residuals.

On a log whose residuals are white Gaussian noise of known standard deviation ``σ_j`` per joint
(the bundled 2-DOF pick-and-place model with viscous friction, so the model class matches;
exact positions; no filter, every 200 Hz sample used; 12 000 rows per joint):

* the robust scale ``1.4826 · MAD_j`` the fit records per joint (``weights``) estimates ``σ_j``:
  the MAD of ``n`` Gaussian samples has asymptotic standard deviation ``1.166 σ / √n``
  (Hampel et al., *Robust Statistics*, 1986, §2.3), and the residuals' variance is
  ``σ² (1 − p/n)`` on average; accepted within 5 of those standard deviations;
* Huber's weight is below 1 where ``|e / s| > c``, which for Gaussian residuals has
  probability ``2 (1 − Φ(c)) = 17.87 %`` (``c = 1.345``); the recorded share of down-weighted
  rows must lie within 5 standard deviations of it, that of a binomial count plus (added, a
  bound for their correlation) the delta-method spread from the estimated scale,
  ``2 c φ(c) · 1.166 / √n``.

A scale without the 1.4826 factor (0.674 σ) down-weights 36 % of the rows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from ident import base_parameters, build_regressor, load_model
from ident.estimation.first_pass import LogData
from ident.estimation.fit import fit
from ident.estimation.robust import HUBER_C
from ident.logs.processing import Processing
from ident.motion.simulate import simulate
from ident.motion.trajectory import Multisine
from ident.estimation.uncertainty import UncertaintySettings

PICK_AND_PLACE = Path(__file__).resolve().parents[2] / "datasets" / "pick_and_place_2dof" / "model.yaml"
SIGMA = np.array([0.5, 0.1])  # per joint, N·m (and N): different, so each joint's scale is its own
MAD_SD = 1.166  # asymptotic sd of 1.4826 · MAD of n Gaussian samples, times √n / σ


@pytest.fixture(scope="module")
def robust_fit():
    robot = load_model(PICK_AND_PLACE, frozenset({"viscous"}), None)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.2, 5, np.random.default_rng(1))
    t, q, _, tau = simulate(reg, reg.nominal, traj.evaluate, 60.0, 200.0, np.random.default_rng(0))
    noisy = tau + np.random.default_rng(5).normal(size=tau.shape) * SIGMA
    res = fit(reg, base, [LogData("gaussian", t, q, None, noisy)], Processing(cutoff_hz=None, trim_rest=False, min_speed=0.0),
              "irls", uncertainty=UncertaintySettings("classical"))
    return res, base.count


def test_robust_scale_estimates_the_noise_level(robust_fit) -> None:
    res, p = robust_fit
    n = res.samples
    for joint, sigma in zip(res.joints, SIGMA):
        expected = sigma * np.sqrt(1 - p / n)
        scale = res.weights[joint]
        assert abs(scale - expected) <= 5 * MAD_SD * sigma / np.sqrt(n), (joint, scale, expected)


def test_share_of_downweighted_rows_is_that_of_gaussian_residuals(robust_fit) -> None:
    res, _ = robust_fit
    rows = res.samples * len(res.joints)
    p = 2 * scipy.stats.norm.sf(HUBER_C)
    sd = np.sqrt(p * (1 - p) / rows) + 2 * HUBER_C * scipy.stats.norm.pdf(HUBER_C) * MAD_SD / np.sqrt(res.samples)
    share = res.robust["downweighted_percent"] / 100
    assert abs(share - p) <= 5 * sd, f"{100 * share:.2f} % of the rows down-weighted, expected {100 * p:.2f} ± {100 * sd:.2f} %"
