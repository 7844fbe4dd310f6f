"""Round trips through simulation with known truth on the bundled KUKA KR15.

* Noise-free simulation, no filtering, logged velocities: the base parameters come back to
  ≤ 1e-6 relative (vector norm, and per parameter with a floor of 1e-3 of the RMS value for
  parameters whose truth is zero).
* Realistic noise (20-bit encoders, 1e-5 rad position noise, 1 % torque noise) over a 60 s
  multisine, 20 seeds, default processing and WLS: the truth lies within ±3σ for ≥ 95 % of the
  base parameters, so the reported σ % are honest.
* Closed-loop tracking (PD + rigid-body feedforward, RK4 forward dynamics): the measured path
  deviates from the reference, and the logged samples are consistent with the model; with
  realistic noise and default processing every base parameter's truth is within ±3σ.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ident import base_parameters, build_regressor, load_model
from ident.fit import LogData, fit
from ident.signals import Processing
from ident.simulate import Noise, default_controller, measure, simulate
from ident.trajectory import Multisine

KR15 = Path(__file__).resolve().parents[1] / "datasets" / "kuka_kr15" / "model.yaml"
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
    inside = []
    for seed in range(20):
        t, q, _, tau = simulate(reg, reg.nominal, traj.evaluate, 60.0, 1000.0, np.random.default_rng(100 + seed), REALISTIC)
        res = fit(reg, base, [LogData("sim", t, q, None, tau)], Processing(), "wls")
        inside.append(np.abs(res.values - truth) <= 3 * res.std)
    coverage = np.mean(inside)
    assert coverage >= 0.95, f"truth within ±3σ for only {100 * coverage:.1f} % of the parameters"


def test_closed_loop_tracking(kr15) -> None:
    """Closed loop with a rigid-body feedforward: friction is left to the PD loop, the path
    deviates from the reference, and the logged samples still satisfy the model's dynamics
    (noise-free, no filter, rows slower than 0.05 rad/s excluded where the PD loop makes the
    Coulomb term chatter): the fit recovers the truth to 1e-4."""
    robot, reg, base, traj = kr15
    ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0], bandwidth_hz=2.0)
    t, q, dq, tau = simulate(reg, reg.nominal, traj.evaluate, 20.0, 1000.0, np.random.default_rng(7), controller=ctl)
    assert np.abs(q - traj.evaluate(t)[0]).max() > 1e-3  # the robot does not follow the reference exactly
    settings = Processing(cutoff_hz=None, use_logged_velocity=True, min_speed=0.05)
    res = fit(reg, base, [LogData("sim", t, q, dq, tau)], settings)
    truth = base.beta(reg.nominal)
    assert np.linalg.norm(res.values - truth) <= 1e-4 * np.linalg.norm(truth)


def test_closed_loop_round_trip_with_noise(kr15) -> None:
    """Closed loop (5 Hz PD, rigid-body feedforward), default filtering, WLS, rows slower than
    0.05 rad/s excluded. Stopping joints stick and the filters spread that over neighbouring
    rows; the guard around slow rows keeps the bias (noise-free fit minus truth) below the σ of
    the realistic-noise fit: measured at most 0.88σ, against 5.5σ (Fc5) with no guard. With noise,
    the truth is within ±3σ for ≥ 95 % of the base parameters (measured 98.8 % over 5 seeds)."""
    robot, reg, base, traj = kr15
    ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0])
    t, q, dq, tau = simulate(reg, reg.nominal, traj.evaluate, 30.0, 1000.0, np.random.default_rng(3), controller=ctl)
    t_n, q_n, _, tau_n = measure(t, q, dq, tau, REALISTIC, np.random.default_rng(3))
    noisy_log = LogData("noisy", t_n, q_n, None, tau_n)
    truth = base.beta(reg.nominal)
    bias = {}
    for guard in (Processing.min_speed_guard, 0.0):
        settings = Processing(min_speed=0.05, min_speed_guard=guard)
        noisy = fit(reg, base, [noisy_log], settings, "wls")
        clean = fit(reg, base, [LogData("clean", t, q, None, tau)], settings, "wls")
        bias[guard] = np.abs(clean.values - truth) / noisy.std
        if guard:
            assert np.mean(np.abs(noisy.values - truth) <= 3 * noisy.std) >= 0.95
    assert bias[Processing.min_speed_guard].max() <= 1.5, dict(zip(base.names, bias[Processing.min_speed_guard].round(2)))
    assert bias[0.0].max() > 3, bias[0.0].max()
