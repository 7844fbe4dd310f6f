"""The rate of the auxiliary closed loop (``ident.estimation.controller.integration_rate``).

* With the truth as the plant the loop's fastest mode (``M s² + Kd s + Kp``, the controller's
  gains set for the truth) is slow enough for the asked rate, which is kept.
* An estimate whose inertias are a tenth of the truth's speeds the PD loop up about tenfold
  (``Kd/M``): at the asked rate RK4 diverges (the simulation is not finite), at the rate chosen
  (``h·|s|`` at most ``STEP_TIMES_MODE``) it runs; the rate is raised by the ratio of the modes.
* ``max_factor`` reaches the check from :func:`simulated_log`: the light estimate with the rate
  bound to the asked one is a :class:`RateError` (how the closed-loop start is kept at the asked
  rate), without the bound it runs.
* A mass matrix that is not positive definite (the estimate's sign flipped) and a mode beyond
  ``MAX_RATE_FACTOR`` times the rate are refused with one-line errors naming the remedy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ident.estimation.controller import (MAX_RATE_FACTOR, ControllerSpec, DivergenceError, RateError, closed_loop_model,
                                         integration_rate, simulated_log)
from ident.estimation.inputs import setup_model
from ident.motion.simulate import Noise, SimulationError, default_controller, simulate
from ident.motion.stick_slip import STEP_TIMES_MODE, fastest_mode
from ident.motion.trajectory import Multisine

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
RATE, DURATION = 200.0, 4.0


@pytest.fixture(scope="module")
def loop():
    setup = setup_model(MODEL, None, None)
    reg, robot = setup.regressor, setup.robot
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.25, 3, np.random.default_rng(2))
    ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0], bandwidth_hz=20.0)
    gains = {n: (float(ctl.kp[j]), float(ctl.kd[j])) for j, n in enumerate(robot.actuated_names)}
    model = closed_loop_model(robot, reg, ControllerSpec("test", "pd_feedforward", gains, "full", "multisine", traj))
    return reg, model


def _mode(reg, model, params) -> float:
    return fastest_mode(reg, params, model.controller, model.reference(np.linspace(0.0, DURATION, 33))[0])


def test_the_truth_keeps_the_rate(loop) -> None:
    reg, model = loop
    assert _mode(reg, model, reg.nominal) / RATE <= STEP_TIMES_MODE
    assert integration_rate(model, reg, reg.nominal, DURATION, RATE) == RATE


def test_a_light_estimate_is_integrated_faster(loop) -> None:
    reg, model = loop
    light = 0.1 * reg.nominal
    ratio = _mode(reg, model, light) / _mode(reg, model, reg.nominal)
    assert 5 < ratio < 15  # Kd/M: about tenfold
    rate = integration_rate(model, reg, light, DURATION, RATE)
    assert rate > RATE and rate * STEP_TIMES_MODE >= _mode(reg, model, light) * (1 - 1e-12)
    with np.errstate(all="ignore"), pytest.raises(SimulationError, match="not finite"):
        simulate(reg, light, model.reference, DURATION, RATE, np.random.default_rng(0), Noise(), model.controller)
    t, q, dq, tau = simulate(reg, light, model.reference, DURATION, rate, np.random.default_rng(0), Noise(), model.controller)
    assert np.isfinite(q).all() and np.abs(q - model.reference(t)[0]).max() < 0.1


def test_the_rate_bound_reaches_the_check(loop) -> None:
    reg, model = loop
    light = 0.1 * reg.nominal
    with pytest.raises(RateError, match="more than 1 times"):
        simulated_log(model, reg, light, DURATION, RATE, max_factor=1.0)
    log = simulated_log(model, reg, light, DURATION, RATE)
    assert np.isfinite(log.q).all() and log.t[-1] == pytest.approx(DURATION)  # the first to the last sample


def test_unphysical_estimates_are_refused(loop) -> None:
    reg, model = loop
    with pytest.raises(DivergenceError, match="not positive definite .* physically consistent"):
        integration_rate(model, reg, -reg.nominal, DURATION, RATE)
    with pytest.raises(DivergenceError, match=f"more than {MAX_RATE_FACTOR} times"):
        integration_rate(model, reg, 1e-4 * reg.nominal, DURATION, RATE)
