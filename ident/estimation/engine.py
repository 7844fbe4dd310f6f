"""The fit engine: the second stage of every fit, the same in this process and on Dask.

A fit is two stages. The first pass (:mod:`ident.estimation.first_pass`) runs per log, anywhere:
it processes the log into base-regressor rows and folds them into per-joint QR factors, which
are merged in the logs' order. The second stage, :func:`second_stage`, starts from the merged
factors and is written once:

1. **start**: the estimator's first solve, OLS or WLS (:func:`start`, :func:`ident.estimation.least_squares.solve`);
2. **refine**: the estimator's optional refine step (e.g. IRLS, :func:`ident.estimation.robust.refine`),
   giving a new estimate and its row weights;
3. **covariance**: the σ method named by ``--uncertainty``, dispatched through one table
   (:func:`ident.estimation.uncertainty.covariance`, :data:`ident.estimation.covariances.METHODS`),
   with the final row weights held fixed;
4. **finish**: the estimator's optional finish step (e.g. the physically consistent SDP,
   :func:`ident.estimation.physical.finish`), whose σ are those of the estimate it started from;
5. **result**: the frozen :class:`ident.estimation.result.FitResult`.

The estimator's steps come from its registry entry (:mod:`ident.estimation.estimators`). Steps
that need the rows again (a refine with ``rows_again``, HAC, the bootstrap) visit them through a
per-log pass interface, :class:`ident.estimation.passes.LogPasses`: implemented in this process
by :class:`ident.estimation.passes.Passes` (kept rows, else the logs processed again) and on Dask
by :mod:`ident.estimation.dask_fit` (per-log tasks on the worker that holds the log's rows).
Only small per-log results (residuals, QR factors, lag products, autocovariances, bootstrap
segments) cross that interface.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ident.dynamics.base import BaseParameters
from ident.dynamics.regressor import Regressor
from ident.errors import IdentifiabilityError
from ident.estimation import covariances, estimators
from ident.estimation.first_pass import LogPartial, Progress
from ident.estimation.least_squares import Accumulator, Estimate, relative_std, solve, unweighted_condition
from ident.estimation.passes import LogPasses
from ident.estimation.result import FitResult, Parameter
from ident.estimation.uncertainty import Equation, Fitted, JointWeights, Uncertainty, UncertaintySettings, covariance
from ident.logs.processing import Processing

#: A joint that keeps fewer rows than this share of the samples is named when the fit fails.
STARVED = 0.2


@dataclass(frozen=True)
class Problem:
    """What the second stage is given: the model, the processing settings and the first pass.

    Attributes
    ----------
    regressor, base
        The model's regressor and its base parameters.
    settings
        Signal processing (recorded in the result).
    acc
        The logs' per-joint QR factors, merged in the logs' order.
    partials
        Per log, its first pass (what ``fit.json`` records about it).
    model_info
        What to record about the model (path, hash, drive terms).
    """

    regressor: Regressor
    base: BaseParameters
    settings: Processing
    acc: Accumulator
    partials: Sequence[LogPartial]
    model_info: dict[str, Any]


def rows_again(estimator: str, uncertainty: UncertaintySettings) -> bool:
    """Whether the second stage visits the used rows again (the first pass then keeps them while they fit).

    Raises
    ------
    ValueError
        An unknown estimator or σ method.
    """
    return estimators.get(estimator).rows_again or covariances.get(uncertainty.method).rows_again


def start(acc: Accumulator, settings: Processing, kind: str) -> Estimate:
    """The OLS or WLS estimate of merged factors (an estimator's start).

    Raises
    ------
    ident.errors.IdentifiabilityError
        The data do not excite every base parameter (names the joints ``--min-speed`` starved).
    """
    try:
        return solve(acc, kind)
    except IdentifiabilityError as exc:
        starved = [f"{name} ({100 * f.rows / max(acc.samples, 1):.0f} % of its rows kept)"
                   for name, f in zip(acc.joints, acc.factors) if f.rows < STARVED * acc.samples]
        if settings.min_speed > 0 and starved:
            raise IdentifiabilityError(f"{exc}; --min-speed {settings.min_speed:g} excluded most rows of slow joints: "
                                       f"{', '.join(starved)}; lower it (0 keeps every row) or move them faster") from None
        raise


def second_stage(problem: Problem, passes: LogPasses, estimator: str, uncertainty: UncertaintySettings,
                 estimator_settings: Any = None, progress: Progress | None = None,
                 compute: dict[str, Any] | None = None) -> FitResult:
    """Estimate, refine, covariance, finish and result of a fit whose first pass is done (module docstring).

    Parameters
    ----------
    problem
        The model, settings and merged first pass.
    passes
        The per-log passes over the used rows (serial or Dask).
    estimator
        A registered estimator (:mod:`ident.estimation.estimators`).
    uncertainty
        How the covariance is computed.
    estimator_settings
        Options of the estimator's finish step (e.g. :class:`ident.estimation.physical.PhysicalOptions`).
    progress
        Called with ``(1.0, message)`` at each step.
    compute
        Recorded as ``fit.json``'s ``compute`` (default: the serial engine).

    Raises
    ------
    ValueError
        An unknown estimator or σ method, HAC lags or a bootstrap block too long for the logs.
    ident.errors.IdentifiabilityError
        The data do not excite every base parameter.
    """
    entry = estimators.get(estimator)
    acc = problem.acc
    if progress is not None:
        progress(1.0, "estimating")
    est = start(acc, problem.settings, entry.start)
    weights: Any = JointWeights(np.array([est.weights[j] for j in acc.joints]))
    robust: dict[str, Any] = {}
    rows, equation = passes, Equation()
    refine = entry.step("refine")
    if refine is not None:
        _announce(entry, progress)
        refined = (refine(acc, est, passes, problem, estimator_settings) if entry.closed_loop
                   else refine(acc, est, passes))
        est, weights, robust = refined.estimate, refined.weights, refined.details
        rows = passes if refined.passes is None else refined.passes
        equation = equation if refined.equation is None else refined.equation
    unc = covariance(uncertainty, Fitted(est, weights, sum(f.rows for f in acc.factors), equation), rows)
    if rows_again(estimator, uncertainty):
        unc = Uncertainty(unc.covariance, {**unc.details, "rows_in_memory": passes.in_memory})
    return _result(problem, entry, est, unc, estimator_settings, progress, robust, compute or {"engine": "serial"})


def _announce(entry: estimators.Estimator, progress: Progress | None) -> None:
    """Name the estimator's own step (its ``stage``) on the progress display, if it has one."""
    if progress is not None and entry.stage:
        progress(1.0, entry.stage)


def _result(problem: Problem, entry: estimators.Estimator, est: Estimate, unc: Uncertainty, estimator_settings: Any,
            progress: Progress | None, robust: dict[str, Any], compute: dict[str, Any]) -> FitResult:
    """The :class:`FitResult` of an estimate and its covariance, after the estimator's finish step."""
    standard: tuple[Any, ...] = ()
    record = None
    finish = entry.step("finish")
    if finish is not None:
        _announce(entry, progress)
        done = finish(problem, est, estimator_settings)
        est, standard, record = done.estimate, done.standard, done.physical
    base, regressor = problem.base, problem.regressor
    std = np.sqrt(np.diag(unc.covariance))
    rsd = relative_std(std, est.values)
    nominal = base.nominal_beta(regressor.nominal)
    params = tuple(
        Parameter(name, float(est.values[i]), float(std[i]), float(rsd[i]), float(nominal[i]), base.units[i], base.expression(i))
        for i, name in enumerate(base.names)
    )
    return FitResult(
        params, unc.covariance, est.cond, est.samples, entry.name, regressor.joint_names, est.residual_rms,
        est.relative_error_percent, est.relative_error_unfiltered_percent, est.weights, problem.settings.to_dict(),
        dict(problem.model_info or {}), tuple(p.info for p in problem.partials),
        True, f"identified {len(params)} base parameters from {est.samples} samples", {}, standard, record,
        uncertainty=unc.details, robust=robust, compute=dict(compute), cond_unweighted=unweighted_condition(problem.acc),
    )
