"""``ident size``'s thermal check uses the RMS torque, against a closed form.

A motor-side torque that is ``A`` during a share ``d`` of the motion and 0 otherwise has RMS
``A √d`` and mean magnitude ``A d``; with ``d = 0.1`` they differ by a factor 3.2, so a motor
whose nominal torque lies between them must fail the "RMS torque" check, and the check's value
must be ``A √d`` (the statistic :meth:`ident.use.sizing.AxisSizing.stats` reports is tested in
``tests/use/test_sizing.py``; this tests the check itself).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ident.models.model_file import load_model
from ident.use.sizing import Motor, size_axes

PP = Path(__file__).resolve().parents[2] / "datasets" / "pick_and_place_4dof" / "model.yaml"
PEAK, DUTY, SAMPLES = 2.0, 0.1, 1000  # N·m motor side, share of the samples at the peak


def rms_check(nominal_torque: float):
    robot = load_model(PP)
    ratios = np.array([j.drive.gear_ratio for j in robot.joints if j.actuated])
    torque = np.zeros((SAMPLES, robot.dof))
    torque[: int(DUTY * SAMPLES)] = PEAK  # motor side
    motor = Motor(nominal_torque=nominal_torque, peak_torque=10 * PEAK, nominal_speed=100.0, max_speed=200.0,
                  rated_power=1e6)
    axes = size_axes(robot, np.zeros((SAMPLES, robot.dof)), torque * ratios, {n: motor for n in robot.actuated_names})
    return [next(c for c in a.checks if c.name == "RMS torque") for a in axes]


@pytest.mark.parametrize("between", [0.3, 0.6])  # nominal torque between A·d = 0.2 and A·√d = 0.632 N·m
def test_rms_torque_check_fails_a_motor_between_mean_and_rms(between: float) -> None:
    for check in rms_check(between):
        assert check.value == pytest.approx(PEAK * np.sqrt(DUTY), rel=1e-12)
        assert not check.passed, (check.value, check.limit, check.margin)


def test_rms_torque_check_passes_a_motor_above_the_rms() -> None:
    for check in rms_check(0.7):
        assert check.value == pytest.approx(PEAK * np.sqrt(DUTY), rel=1e-12) and check.passed
