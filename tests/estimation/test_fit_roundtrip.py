"""Round trips through simulation with known truth on the bundled KUKA KR15.

* Noise-free simulation, no filtering, logged velocities: the base parameters come back to
  ≤ 1e-6 relative (vector norm, and per parameter with a floor of 1e-3 of the RMS value for
  parameters whose truth is zero).
* Realistic noise (20-bit encoders, 1e-5 rad position noise, 1 % torque noise) over a 60 s
  multisine, 20 seeds, default processing and WLS: the truth lies within ±3σ for ≥ 95 % of the
  base parameters, and the whitened errors lie within ±1σ and ±2σ no more often than the
  binomial interval of the normal rates allows (:func:`coverage_bands.too_wide`; σ × 1.5 on
  the same draws must fail it), so the reported σ % are neither too small nor too large.
* Closed-loop tracking (PD + feedforward, RK4 forward dynamics, Karnopp stick–slip friction):
  with the rigid-body feedforward the measured path deviates from the reference, and the
  logged samples are consistent with the model where no joint sticks; along a designed
  excitation with the default full-model feedforward, realistic noise and default fit options
  (every row kept), the truth is within ±3σ for ≥ 97 % of the base parameters, and σ is not
  too large by the same whitened-error check (8 seeds: σ × 2 must fail it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ident import base_parameters, build_regressor, load_model
from ident.estimation.first_pass import LogData
from ident.estimation.fit import fit
from ident.logs.processing import Processing
from ident.motion.simulate import Noise, default_controller, measure, simulate
from ident.motion.trajectory import Multisine
from excitation.files import read_design
from coverage_bands import too_wide, whitened

KR15 = Path(__file__).resolve().parents[2] / "datasets" / "kuka_kr15" / "model.yaml"
#: ``ident design datasets/kuka_kr15/model.yaml --obstacles datasets/kuka_kr15/obstacles.yaml --starts 1``
DESIGN = Path(__file__).resolve().parents[1] / "data" / "kr15_cell_design.json"
REALISTIC = Noise(encoder_counts=2**20, position_std=1e-5, torque_relative=0.01)


@pytest.fixture(scope="module")
def kr15():
    robot = load_model(KR15)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, np.random.default_rng(1))
    return robot, reg, base, traj


def test_noise_free_recovery(kr15) -> None:
    robot, reg, base, traj = kr15
    t, q, dq, tau = simulate(reg, reg.nominal, traj.evaluate, 60.0, 1000.0, np.random.default_rng(0))
    res = fit(reg, base, [LogData("sim", t, q, dq, tau)], Processing(cutoff_hz=None, use_logged_velocity=True))
    truth = base.beta(reg.nominal)
    assert np.linalg.norm(res.values - truth) <= 1e-6 * np.linalg.norm(truth)
    floor = 1e-3 * np.sqrt(np.mean(truth**2))
    assert np.all(np.abs(res.values - truth) <= 1e-6 * np.maximum(np.abs(truth), floor))
    assert res.relative_error_percent < 1e-4


def test_sigma_is_honest_over_seeds(kr15) -> None:
    robot, reg, base, traj = kr15
    truth = base.beta(reg.nominal)
    inside, white = [], []
    for seed in range(20):
        t, q, _, tau = simulate(reg, reg.nominal, traj.evaluate, 60.0, 1000.0, np.random.default_rng(100 + seed), REALISTIC)
        res = fit(reg, base, [LogData("sim", t, q, None, tau)], Processing(), "wls")
        inside.append(np.abs(res.values - truth) <= 3 * res.std)
        white.append(whitened(res.values, truth, res.covariance))
    coverage = np.mean(inside)
    assert coverage >= 0.95, f"truth within ±3σ for only {100 * coverage:.1f} % of the parameters"
    assert not too_wide(np.ravel(white)), too_wide(np.ravel(white))
    assert too_wide(np.ravel(white) / 1.5), "the check would not notice σ 1.5 times too large"


def test_closed_loop_tracking(kr15) -> None:
    """Closed loop with the rigid-body feedforward: friction is left to the PD loop, the path
    deviates from the reference, and the logged samples still satisfy the model's dynamics
    (noise-free, no filter, rows slower than 0.05 rad/s excluded: there a reversing joint
    sticks and its friction is not ``Fc·sign(dq)``): the fit recovers the truth to 1e-4."""
    robot, reg, base, traj = kr15
    ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0], bandwidth_hz=2.0,
                             friction_feedforward=False)
    t, q, dq, tau = simulate(reg, reg.nominal, traj.evaluate, 20.0, 1000.0, np.random.default_rng(7), controller=ctl)
    assert np.abs(q - traj.evaluate(t)[0]).max() > 1e-3  # the robot does not follow the reference exactly
    settings = Processing(cutoff_hz=None, use_logged_velocity=True, min_speed=0.05)
    res = fit(reg, base, [LogData("sim", t, q, dq, tau)], settings)
    truth = base.beta(reg.nominal)
    assert np.linalg.norm(res.values - truth) <= 1e-4 * np.linalg.norm(truth)


def test_closed_loop_design_round_trip_with_default_options(kr15) -> None:
    """Design -> closed loop (5 Hz PD with the default full-model feedforward, friction
    included; stick–slip friction) -> fit with DEFAULT options (OLS, default σ, 10 Hz, every
    row kept), 8 noise seeds: the truth is within ±3σ for ≥ 97 % of the base parameters
    (measured 100 % bootstrap, 99.5 % HAC, 95.0 % classical; ``bench/defaults.py``, 12 seeds:
    100 %). The reversals still pass through rest for a sample, where ``Fc·sign(dq)`` does not
    hold: the noise-free bias stays below 3σ (measured 2.0σ, ``Fv1``). With the former
    rigid-body feedforward, friction is left to the PD error, the joints stick for tens of ms
    at every reversal and the every-row fit is biased by more than 3σ (measured 5.9σ, ``Fc6``;
    87.5 % within ±3σ), the simulation artefact the friction feedforward removes."""
    robot, reg, base, _ = kr15
    traj, _ = read_design(DESIGN)
    truth = base.beta(reg.nominal)
    clean = {}
    for full in (True, False):
        ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0], friction_feedforward=full)
        t, q, dq, tau = simulate(reg, reg.nominal, traj.evaluate, 30.0, 1000.0, np.random.default_rng(1), controller=ctl)
        clean[full] = fit(reg, base, [LogData("clean", t, q, None, tau)], Processing()).values
        if full:
            inside, white = [], []
            for seed in range(8):
                t_n, q_n, _, tau_n = measure(t, q, dq, tau, REALISTIC, np.random.default_rng(100 + seed))
                noisy = fit(reg, base, [LogData("noisy", t_n, q_n, None, tau_n)], Processing())
                inside.append(np.abs(noisy.values - truth) <= 3 * noisy.std)
                white.append(whitened(noisy.values, truth, noisy.covariance))
            coverage = np.mean(inside)
            assert coverage >= 0.97, f"truth within ±3σ for only {100 * coverage:.1f} % of the parameters"
            w = np.ravel(white)
            assert not too_wide(w), too_wide(w)
            assert too_wide(w / 2), "the check would not notice σ 2 times too large"  # 8 seeds: less sensitive
    bias = {full: np.abs(values - truth) / noisy.std for full, values in clean.items()}
    assert bias[True].max() < 3, dict(zip(base.names, bias[True].round(2)))
    assert bias[False].max() > 3, bias[False].max()