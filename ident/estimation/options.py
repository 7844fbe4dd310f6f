"""One fit from files: the settings of ``ident fit`` (all but the files) and the serial pipeline.

``ident fit`` and each robot of ``ident fleet`` (:mod:`ident.fleet.runs`) run the same steps: build
the model, open the logs with the effort gains and time window, fit with the estimator and
uncertainty method. :class:`FitOptions` holds those settings (picklable, and recorded in
canonical JSON so that a fleet can tell whether a fit was made with the same ones);
:func:`open_logs` and :func:`fit_logs` run the serial fit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ident import defaults
from ident.estimation.fit import FitResult, LogSource, Progress, fit
from ident.runtime.limits import check_draws
from ident.logs.clock import check_clock
from ident.estimation.inputs import LogFile, ModelSetup, effort_gains, load_logs
from ident.estimation.physical import PhysicalOptions
from ident.logs.processing import Processing
from ident.estimation.uncertainty import UncertaintySettings


@dataclass(frozen=True)
class FitOptions:
    """How logs are read and fitted (``ident fit``'s options other than files and formats).

    Parameters
    ----------
    estimator
        ``"ols"``, ``"wls"``, ``"physical"`` or ``"irls"`` (:func:`ident.estimation.fit.fit`).
    prior_weight
        ``"physical"``: weight of the pull towards the nominal parameters.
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

    Raises
    ------
    ValueError
        An unknown estimator or clock rule, or a prior weight without ``"physical"``.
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

    def __post_init__(self) -> None:
        check_clock(self.clock)
        if self.estimator not in defaults.ESTIMATORS:
            raise ValueError(f"--estimator {self.estimator!r}: choose one of {', '.join(defaults.ESTIMATORS)}")
        if self.prior_weight != 0 and self.estimator != "physical":
            raise ValueError(f"--prior-weight {self.prior_weight:g}: only --estimator physical has a prior")
        if self.uncertainty.method == "bootstrap":
            check_draws(self.uncertainty.draws)

    def to_dict(self) -> dict[str, Any]:
        """Plain, canonical dictionary (sorted friction terms; for JSON and for comparing settings)."""
        doc = dataclasses.asdict(self)
        doc["friction"] = None if self.friction is None else sorted(self.friction)
        doc["fraction"] = list(self.fraction)
        return doc


def open_logs(setup: ModelSetup, paths: Sequence[str | Path], options: FitOptions) -> list[LogFile]:
    """The logs opened as ``options`` say (:func:`ident.estimation.inputs.load_logs`)."""
    return load_logs(paths, setup.robot, options.topic, gains(setup, options), options.fraction, options.clock)


def gains(setup: ModelSetup, options: FitOptions) -> NDArray[np.float64]:
    """Per actuated joint, logged effort to joint torque."""
    return effort_gains(options.effort_gain, setup.robot)


def physical_options(setup: ModelSetup, options: FitOptions) -> PhysicalOptions | None:
    """The bounds and prior of ``--estimator physical`` (``None`` for the other estimators)."""
    return PhysicalOptions.from_robot(setup.robot, options.prior_weight) if options.estimator == "physical" else None


def fit_logs(setup: ModelSetup, logs: Sequence[LogSource], options: FitOptions, progress: Progress | None = None) -> FitResult:
    """The serial fit of ``logs`` (e.g. :func:`open_logs`) with ``setup``'s model, as ``ident fit`` runs it.

    Raises
    ------
    ValueError, OSError
        Bad logs or settings (one-line messages, see :func:`ident.estimation.fit.fit`).
    ident.errors.IdentifiabilityError
        The logs do not excite every base parameter.
    """
    return with_clock(fit(setup.regressor, setup.base, logs, options.processing, options.estimator, setup.info,
                          progress=progress, physical=physical_options(setup, options), uncertainty=options.uncertainty),
                      options)


def with_clock(result: FitResult, options: FitOptions) -> FitResult:
    """``result`` recording the clock rule its logs were read with among its processing settings
    (``ident validate`` reads a log with the same rule, :func:`ident.estimation.inputs.recorded_clock`)."""
    return dataclasses.replace(result, processing={**result.processing, "clock": options.clock})
