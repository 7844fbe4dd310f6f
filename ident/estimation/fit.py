"""Identification of base parameters from processed joint logs, in this process: :func:`fit`.

:func:`fit` takes one or more logs (time, positions, optional velocities, joint torques), in
memory (:class:`LogData`) or read block by block from files, runs each log's first pass
(:func:`ident.estimation.first_pass.first_pass`: processing, QR factors; its rows kept in memory
while they fit :func:`ident.estimation.passes.row_budget` when the second stage needs them again),
merges the factors in the logs' order and hands them to the fit engine
(:func:`ident.estimation.engine.second_stage`) with the in-process passes
(:class:`ident.estimation.passes.Passes`). The Dask fit (:mod:`ident.estimation.dask_fit`) runs
the same engine with per-log passes on its workers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from threadpoolctl import threadpool_limits

from ident.dynamics.base import BaseParameters
from ident.dynamics.regressor import Regressor
from ident.estimation import estimators
from ident.estimation.engine import Problem, rows_again, second_stage
from ident.estimation.engine import start as _start
from ident.estimation.first_pass import LogSource, Progress, base_rows, first_pass, merge, replay_log
from ident.estimation.least_squares import Estimate
from ident.estimation.passes import Budget, Passes
from ident.estimation.result import FitResult
from ident.estimation.uncertainty import UncertaintySettings
from ident.logs.processing import BLOCK, Processing, Rows



def fit(
    regressor: Regressor,
    base: BaseParameters,
    logs: Sequence[LogSource],
    settings: Processing,
    estimator: str = "ols",
    model_info: dict[str, Any] | None = None,
    progress: Progress | None = None,
    block: int = BLOCK,
    physical: Any = None,
    uncertainty: UncertaintySettings | None = None,
) -> FitResult:
    """Identify the base parameters from logs.

    Parameters
    ----------
    regressor, base
        The model's regressor and its base parameters (the columns to estimate).
    logs
        Logs in the regressor's joint order, torques in SI: :class:`LogData` in memory, or
        sources read block by block (memory stays bounded whatever their length).
    settings
        Signal processing (recorded in the result).
    estimator
        A registered estimator (:mod:`ident.estimation.estimators`): ``"ols"``, ``"wls"``,
        ``"physical"`` (physically consistent standard parameters, :mod:`ident.estimation.physical`,
        with WLS weights and WLS as the reference fit), ``"irls"`` (outlier-robust,
        :mod:`ident.estimation.robust`), or one added to the registry.
    model_info
        What to record about the model (path, hash, drive terms).
    progress
        Called with the fraction done and a message as the logs are processed.
    block
        Resampled samples processed at once.
    physical
        Options of the estimator's finish step: for ``"physical"`` its prior weight, bounds and
        solver (:class:`ident.estimation.physical.PhysicalOptions`; default: no prior, no bounds).
    uncertainty
        How the covariance is computed (:mod:`ident.estimation.uncertainty`; default: the default method);
        for ``"physical"``, that of the reference WLS fit.

    Raises
    ------
    ValueError
        An unknown estimator (the message lists them).
    ident.errors.IdentifiabilityError
        The data do not excite every base parameter (the message names them).
    ident.logs.processing.SignalError
        A log is too short or does not move.
    ident.estimation.physical.PhysicalFitError
        ``"physical"``: bad bounds or prior, or the solver failed.
    """
    estimators.get(estimator)
    settings = settings.for_model(regressor.loops is not None)
    with threadpool_limits(1, user_api="blas"):  # its threads only spin on these small QR factors
        return _fit(regressor, base, logs, settings, estimator, model_info, progress, block, physical,
                    uncertainty or UncertaintySettings())


def estimate(acc: Any, settings: Processing, estimator: str) -> Estimate:
    """The start of ``estimator`` on merged factors (its registry entry's OLS or WLS, :func:`ident.estimation.engine.start`).

    Raises
    ------
    ValueError
        An unknown estimator.
    ident.errors.IdentifiabilityError
        The data do not excite every base parameter (names the joints ``--min-speed`` starved).
    """
    return _start(acc, settings, estimators.get(estimator).start)


def _fit(regressor: Regressor, base: BaseParameters, logs: Sequence[LogSource], settings: Processing,
         estimator: str, model_info: dict[str, Any] | None, progress: Progress | None, block: int,
         physical: Any, uncertainty: UncertaintySettings) -> FitResult:
    evaluate = base_rows(regressor, base)
    again = rows_again(estimator, uncertainty)
    budget = Budget()
    partials, stores = [], []
    for i, log in enumerate(logs):
        def report(i: int = i, log: LogSource = log) -> None:
            if progress is not None:
                progress((i + min(log.read_fraction(), 1.0)) / len(logs), f"fitting {log.path}")

        partial, store = first_pass(log, evaluate, base, settings, block, report, budget if again else None)
        partials.append(partial)
        stores.append(store)
    acc = merge(partials)

    def reprocess(i: int, push: Callable[[Rows], None]) -> None:
        replay_log(logs[i], evaluate, settings, partials[i], push, block)

    passes = Passes(None if budget.exceeded or not again else [s.rows for s in stores], reprocess, len(logs),
                    tuple(p.samples for p in partials), tuple(p.rate for p in partials),
                    tuple(p.info["path"] for p in partials))
    problem = Problem(regressor, base, settings, acc, partials, dict(model_info or {}))
    return second_stage(problem, passes, estimator, uncertainty, physical, progress, {"engine": "serial"})
