"""The Stribeck speed chosen from the logs: ``ident fit`` on a model with ``stribeck: {speed: auto}``.

The Stribeck term ``Fst·exp(-|dq/vs|^δ)·sign(dq)`` (:func:`ident.dynamics.regressor.stribeck_shape`)
is linear in ``Fst`` but not in the speed ``vs``. For a joint whose model gives no speed,
:func:`choose_speeds` finds it by a one-dimensional bounded search (``scipy.optimize.minimize_scalar``,
Brent's method on ``log vs`` within :data:`ident.defaults.STRIBECK_SPEED_RANGE`) on the fit's
residual: every trial speed is a fit of the same logs through the same engine
(:func:`ident.estimation.fit.fit`, the estimator's start, OLS or WLS, with classical σ), and the
objective is ``Σ_j log(rms_j)`` over the joints' residual RMS, the negative log-likelihood of
Gaussian residuals with a variance per joint (what WLS weights by), so joints of different
torque scales count alike. Several joints are searched one after the other, repeated until no
speed moves by more than the tolerance (coordinate descent, at most :data:`SWEEPS` rounds); each
joint's term acts mostly on its own row, so one or two rounds settle.

The fit at the chosen speeds is then the fit (its σ are conditional on ``vs``: the search's own
uncertainty is not propagated). A speed below the rows kept by ``--min-speed`` cannot be seen in
the data: the search then returns a speed at the lower end of the identifiable range, which the
report shows; give ``speed`` in the model file when it is known.
"""

from __future__ import annotations

import math
import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field


from ident import defaults
from ident.dynamics.base import RTOL
from ident.estimation import estimators
from ident.estimation.first_pass import LogSource
from ident.estimation.fit import fit
from ident.estimation.inputs import ModelSetup, setup_robot
from ident.estimation.result import FitResult
from ident.errors import IdentWarning
from ident.estimation.uncertainty import UncertaintySettings
from ident.logs.processing import Processing
from ident.models.robot import Robot

#: Rounds of the coordinate search over the searched joints at most.
SWEEPS = 3


class StribeckDefaultSpeedWarning(IdentWarning):
    """A command without logs (``ident design``, ``ident simulate``) evaluates an ``auto``
    Stribeck speed at :data:`ident.defaults.STRIBECK_SPEED`."""


def default_speed_note(robot: Robot, command: str) -> str | None:
    """The warning text for ``command`` on a model with ``auto`` Stribeck speeds, ``None`` without."""
    if not robot.stribeck_joints:
        return None
    return (f"{command}: Stribeck speed 'auto' at {', '.join(robot.stribeck_joints)} is chosen by 'ident fit' from a log; "
            f"here the Stribeck column is evaluated at vs = {defaults.STRIBECK_SPEED:g} (rad/s or m/s); give "
            "friction.stribeck.speed in the model file to use yours")


@dataclass(frozen=True)
class SpeedSearch:
    """The speeds :func:`choose_speeds` chose and how.

    Attributes
    ----------
    speeds
        Per searched joint, the chosen Stribeck speed (rad/s or m/s).
    objective
        ``Σ_j log(rms_j)`` of the fit at the chosen speeds (the last search's best).
    fits
        How many fits the search ran.
    bounds
        The searched range of each speed.
    at_bound
        Joints whose chosen speed lies within the tolerance of a bound (the residual would fall
        further outside the range: read the speed as "at most"/"at least" that value).
    """

    speeds: dict[str, float]
    objective: float
    fits: int
    bounds: tuple[float, float]
    at_bound: tuple[str, ...] = field(default=())

    def record(self) -> dict[str, object]:
        """The search for ``fit.json`` (``model.stribeck_search``)."""
        return {"speeds": dict(self.speeds), "objective": self.objective, "fits": self.fits,
                "bounds": list(self.bounds), "at_bound": list(self.at_bound),
                "method": "bounded Brent on log vs, coordinate-wise", "criterion": "sum of log residual RMS per joint"}


def residual_objective(result: FitResult) -> float:
    """``Σ_j log(rms_j)`` of a fit's residual RMS per joint (module docstring)."""
    return float(sum(math.log(max(v, 1e-300)) for v in result.residual_rms.values()))


def choose_speeds(robot: Robot, fit_at: Callable[[Robot], FitResult],
                  bounds: tuple[float, float] = defaults.STRIBECK_SPEED_RANGE,
                  tolerance: float = defaults.STRIBECK_LOG_TOLERANCE) -> SpeedSearch:
    """Choose the Stribeck speed of every joint of ``robot`` whose speed is ``auto``.

    Parameters
    ----------
    robot
        The model (:attr:`ident.models.robot.Robot.stribeck_joints`: the joints searched).
    fit_at
        The fit of the logs with a model: ``fit_at(robot_with_speeds)`` returns its result.
    bounds
        Range of every speed (rad/s or m/s), searched on its logarithm.
    tolerance
        Tolerance on ``log vs`` (0.01: about 1 % on ``vs``).

    Returns
    -------
    SpeedSearch

    Raises
    ------
    ValueError
        ``robot`` has no joint to search, or bad bounds or tolerance.
    """
    from scipy.optimize import minimize_scalar  # here: importing scipy.optimize slows every fit's start-up

    joints = robot.stribeck_joints
    lo, hi = bounds
    if not joints:
        raise ValueError("no joint with 'stribeck: {speed: auto}' to search; the model gives every Stribeck speed")
    if not 0 < lo < hi or not tolerance > 0:
        raise ValueError(f"Stribeck speed search: need 0 < lower < upper and tolerance > 0, got {bounds}, {tolerance:g}")
    start = math.sqrt(lo * hi)
    speeds = {name: start for name in joints}
    fits, best = 0, math.inf

    def objective(name: str, log_speed: float) -> float:
        nonlocal fits
        fits += 1
        return residual_objective(fit_at(robot.with_stribeck_speeds({**speeds, name: math.exp(log_speed)})))

    for _ in range(SWEEPS):
        moved = 0.0
        for name in joints:
            found = minimize_scalar(lambda x, name=name: objective(name, x), bounds=(math.log(lo), math.log(hi)),
                                    method="bounded", options={"xatol": tolerance})
            moved = max(moved, abs(float(found.x) - math.log(speeds[name])))
            speeds[name], best = math.exp(float(found.x)), float(found.fun)
        if len(joints) == 1 or moved <= tolerance:
            break
    edge = [n for n, v in speeds.items() if min(abs(math.log(v / lo)), abs(math.log(v / hi))) <= 2 * tolerance]
    return SpeedSearch(speeds, best, fits, (lo, hi), tuple(edge))


def searched_setup(setup: ModelSetup, logs: Sequence[LogSource], processing: Processing, estimator: str) -> ModelSetup:
    """``setup`` with the Stribeck speeds :func:`choose_speeds` chose from ``logs`` (each trial a
    fit with ``estimator``'s start and classical σ); its ``info`` records them
    (``stribeck_search``, :meth:`SpeedSearch.record`) so that the fit's file rebuilds this model.

    Raises
    ------
    ValueError, ident.errors.IdentifiabilityError
        As :func:`ident.estimation.fit.fit` on the logs.
    """
    base = setup.info.get("base", {})

    def built(robot: Robot) -> ModelSetup:
        return setup_robot(robot, base.get("samples"), base.get("seed", 0), base.get("rtol", RTOL), setup.info)

    def fit_at(robot: Robot) -> FitResult:
        trial = built(robot)
        return fit(trial.regressor, trial.base, logs, processing, estimators.get(estimator).start, trial.info,
                   uncertainty=UncertaintySettings("classical"))

    search = choose_speeds(setup.robot, fit_at)
    chosen = built(setup.robot.with_stribeck_speeds(search.speeds))
    return dataclasses.replace(chosen, info={**chosen.info, "stribeck_search": search.record()})
