"""One fit from files: the settings of ``ident fit`` (all but the files) and the serial pipeline.

``ident fit`` and each robot of ``ident fleet`` (:mod:`ident.fleet.runs`) run the same steps: build
the model, open the logs with the effort gains and time window, fit with the estimator and
uncertainty method. :class:`FitOptions` holds those settings (picklable, and recorded in
canonical JSON so that a fleet can tell whether a fit was made with the same ones);
:func:`open_logs` and :func:`fit_logs` run the serial fit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ident import defaults
from ident.estimation import covariances, estimators, stribeck
from ident.estimation.first_pass import LogSource, Progress
from ident.estimation.fit import fit
from ident.estimation.result import FitResult
from ident.estimation.inputs import LogFile, ModelSetup, effort_gains, load_logs, parse_fraction
from ident.estimation.uncertainty import UncertaintySettings
from ident.logs.clock import check_clock
from ident.logs.processing import Processing
from ident.runtime.limits import check_draws

if TYPE_CHECKING:
    from ident.estimation.controller import ControllerSpec


@dataclass(frozen=True)
class FitOptions:
    """How logs are read and fitted (``ident fit``'s options other than files and formats).

    Parameters
    ----------
    estimator
        A registered estimator (:mod:`ident.estimation.estimators`: ``"ols"``, ``"wls"``,
        ``"physical"``, ``"irls"``, ...).
    prior_weight
        An estimator with a prior (``"physical"``): weight of the pull towards the nominal parameters.
    uncertainty
        How σ are computed.
    topic
        JointState topic of MCAP logs.
    friction, rotor_inertia
        The model's drive terms (``None``: the model file's choice).
    effort_gain
        Logged effort to joint torque (:func:`ident.estimation.inputs.effort_gains`; ``None``: 1).
    fraction
        Part of each log used, fractions of its duration.
    processing
        Signal processing.
    clock
        How each log is dated: ``"auto"``, ``"logged"`` or ``"ticks"`` (:class:`ident.logs.clock.ClockRule`).
    controller
        The logs' controller (``--controller``; :func:`ident.api.closed_loop.load_controller`),
        which the closed-loop estimators (``"iv"``, ``"didim"``) need and no other takes.

    Raises
    ------
    ValueError
        An unknown estimator or clock rule, a prior weight for an estimator without a prior, a
        σ method or a controller the estimator does not take, or a missing controller.
    ident.runtime.limits.LimitError
        More bootstrap draws than :data:`ident.runtime.limits.MAX_DRAWS`.
    """

    estimator: str = "ols"
    prior_weight: float = 0.0
    uncertainty: UncertaintySettings = field(default_factory=UncertaintySettings)
    topic: str = "/joint_states"
    friction: frozenset[str] | None = None
    rotor_inertia: bool | None = None
    effort_gain: str | None = None
    fraction: tuple[float, float] = (0.0, 1.0)
    processing: Processing = field(default_factory=Processing)
    clock: str = defaults.CLOCK
    controller: ControllerSpec | None = None

    def __post_init__(self) -> None:
        check_clock(self.clock)
        entry = estimators.get(self.estimator)
        if self.prior_weight != 0 and not entry.prior:
            with_prior = " or ".join(e.name for e in estimators.ESTIMATORS.values() if e.prior)
            raise ValueError(f"--prior-weight {self.prior_weight:g}: only --estimator {with_prior} has a prior")
        if entry.uncertainties and self.uncertainty.method not in entry.uncertainties:
            raise ValueError(f"--estimator {entry.name}: σ by --uncertainty {' or '.join(entry.uncertainties)} only, not "
                             f"{self.uncertainty.method} (its scores are not those of this estimator; "
                             "docs/concepts/closed-loop.md); choose one of them")
        closed = " or ".join(e.name for e in estimators.ESTIMATORS.values() if e.closed_loop)
        if entry.closed_loop and self.controller is None:
            raise ValueError(f"--estimator {entry.name}: needs --controller FILE, the controller and reference the robot "
                             "ran (docs/files/controller.md; 'ident simulate --closed-loop' writes one beside its log)")
        if self.controller is not None and not entry.closed_loop:
            raise ValueError(f"--controller: only --estimator {closed} simulates the closed loop; leave it out")
        if self.uncertainty.method == "bootstrap":
            check_draws(self.uncertainty.draws)

    def to_dict(self) -> dict[str, Any]:
        """Plain, canonical dictionary (sorted friction terms; for JSON and for comparing settings)."""
        doc = dataclasses.asdict(self)
        doc["friction"] = None if self.friction is None else sorted(self.friction)
        doc["fraction"] = list(self.fraction)
        if self.controller is None:  # absent, as before closed-loop fits: a fleet's recorded options still match
            del doc["controller"]
        else:
            doc["controller"] = self.controller.to_dict()
        return doc


def fit_options(estimator: str = "ols", prior_weight: float = 0.0, uncertainty: str = defaults.UNCERTAINTY,
                lags: int | None = None, draws: int = defaults.BOOTSTRAP_DRAWS, block_length: float | None = None,
                seed: int = 0, topic: str = "/joint_states", friction: Iterable[str] | None = None,
                rotor_inertia: bool | None = None, effort_gain: str | None = None,
                fraction: str | tuple[float, float] = (0.0, 1.0), cutoff: float = defaults.CUTOFF_HZ,
                order: int = defaults.FILTER_ORDER, rate: float | None = None, decimate: int | None = None,
                min_speed: float = defaults.MIN_SPEED, min_speed_guard: float | None = None,
                trim_rest: bool = True, logged_velocity: bool = False, parallel_filter: bool = True,
                clock: str = defaults.CLOCK, controller: ControllerSpec | None = None) -> FitOptions:
    """:class:`FitOptions` from the options of ``ident fit`` by their command-line names (``--block-length``
    is ``block_length``; ``fraction`` a ``"START:STOP"`` text or a pair; ``friction`` the terms,
    :data:`ident.defaults.FRICTION_TERMS`, ``None`` for the model file's choice), checked.

    Raises
    ------
    ValueError
        A bad value, or an option of a σ method other than ``uncertainty`` (e.g. ``lags`` without
        ``"hac"``); the message names the option as the command line does.
    """
    method = covariances.get(uncertainty)
    given = (("--lags", lags is not None, "hac"), ("--draws", draws != defaults.BOOTSTRAP_DRAWS, "bootstrap"),
             ("--block-length", block_length is not None, "bootstrap"))
    for option, value, owner in given:
        if value and method.name != owner:
            raise ValueError(f"{option} applies to --uncertainty {owner}, not {method.name}")
    settings = Processing(cutoff, order, rate, decimate, trim_rest, Processing.rest_speed, min_speed, logged_velocity,
                          parallel_filter, min_speed_guard)
    window = parse_fraction(fraction) if isinstance(fraction, str) else (float(fraction[0]), float(fraction[1]))
    return FitOptions(estimator, prior_weight, UncertaintySettings(uncertainty, lags, draws, block_length, seed), topic,
                      None if friction is None else frozenset(friction), rotor_inertia, effort_gain, window, settings, clock,
                      controller)


def open_logs(setup: ModelSetup, paths: Sequence[str | Path], options: FitOptions) -> list[LogFile]:
    """The logs opened as ``options`` say (:func:`ident.estimation.inputs.load_logs`)."""
    return load_logs(paths, setup.robot, options.topic, gains(setup, options), options.fraction, options.clock)


def gains(setup: ModelSetup, options: FitOptions) -> NDArray[np.float64]:
    """Per actuated joint, logged effort to joint torque."""
    return effort_gains(options.effort_gain, setup.robot)


def estimator_settings(setup: ModelSetup, options: FitOptions) -> Any:
    """The options of the estimator's finish step from the model (:mod:`ident.estimation.estimators`;
    e.g. the bounds and prior of ``--estimator physical``, the closed loop of ``iv`` and ``didim``;
    ``None`` for an estimator without)."""
    entry = estimators.get(options.estimator)
    step = entry.step("settings")
    if step is None:
        return None
    return step(setup, options.controller) if entry.closed_loop else step(setup.robot, options.prior_weight)


def fit_logs(setup: ModelSetup, logs: Sequence[LogSource], options: FitOptions, progress: Progress | None = None) -> FitResult:
    """The serial fit of ``logs`` (e.g. :func:`open_logs`) with ``setup``'s model, as ``ident fit`` runs it;
    Stribeck speeds the model leaves ``auto`` are chosen first (:mod:`ident.estimation.stribeck`), and
    the result's :attr:`~ident.estimation.result.FitResult.setup` is the model fitted.

    Raises
    ------
    ValueError, OSError
        Bad logs or settings (one-line messages, see :func:`ident.estimation.fit.fit`).
    ident.errors.IdentifiabilityError
        The logs do not excite every base parameter.
    """
    if setup.robot.stribeck_joints:  # 'stribeck: {speed: auto}': the speeds chosen by a search on the residual
        if progress is not None:
            progress(0.0, "choosing the Stribeck speeds")
        setup = stribeck.searched_setup(setup, logs, options.processing, options.estimator)
    result = fit(setup.regressor, setup.base, logs, options.processing, options.estimator, setup.info,
                 progress=progress, physical=estimator_settings(setup, options), uncertainty=options.uncertainty)
    return dataclasses.replace(with_clock(result, options), setup=setup)


def with_clock(result: FitResult, options: FitOptions) -> FitResult:
    """``result`` recording the clock rule its logs were read with among its processing settings
    (``ident validate`` reads a log with the same rule, :func:`ident.estimation.inputs.recorded_clock`)."""
    return dataclasses.replace(result, processing={**result.processing, "clock": options.clock})
