"""Outlier-robust estimation, ``--estimator irls``: iteratively reweighted least squares with Huber weights.

A torque spike (a bad sample, a collision, a communication glitch) pulls a least-squares fit by
its full size squared. Huber's M-estimator (Huber, "Robust estimation of a location parameter",
Ann. Math. Statist. 35, 1964) minimises ``Σ ρ(e_tj / s_j)`` with ``ρ(u) = u²/2`` for
``|u| ≤ c`` and ``c|u| - c²/2`` beyond: a row whose standardised residual exceeds ``c`` counts
linearly, not quadratically. It is solved by IRLS (Holland & Welsch, "Robust regression using
iteratively reweighted least-squares", Commun. Statist. A6, 1977): starting from OLS, repeat

1. residuals ``e_tj`` of every used joint row at the current estimate;
2. per joint, the robust scale ``s_j = 1.4826 · MAD_j`` (median absolute deviation from the
   median; 1.4826 makes it the standard deviation for Gaussian residuals), so joints of
   different noise levels and units are standardised separately (as WLS weighs them);
3. Huber weights ``w = min(1, c / |e / s_j|)`` with ``c =`` :data:`HUBER_C` ``= 1.345`` (95 %
   efficiency with respect to least squares on Gaussian noise);
4. the least-squares fit of the rows multiplied by ``sqrt(w) / s_j``,

until no parameter moves by more than :data:`TOLERANCE` of its σ (at most
:data:`MAX_ITERATIONS`; more raises, never a silent stop). Huber's objective is convex, so the
result does not depend on the start. Measured on the 48 s log of ``tests/estimation/test_uncertainty.py``
(largest error in σ of the OLS fit of the same log without spikes): 10 spikes of 10 ms at 10
times the torque range, OLS 75.7, IRLS 0.35; 20 one-sample spikes at 20 times, 111.8 and 1.06;
30 spikes of 20 ms at 10 times, 939 and 1.71. A redescending second stage (Tukey's bisquare,
c = 4.685, from the Huber estimate) was tried and gave 0.58, 0.33 and 2.91: no consistent
gain for a non-convex objective, so it is not used. The reported covariance treats the
final weights as fixed (the classical covariance of that weighted fit, or the HAC / bootstrap
one of :mod:`ident.estimation.uncertainty` with those weights).

Memory and time. Each iteration visits the rows twice (residuals, then the weighted fit)
through :class:`ident.estimation.passes.Passes`: from memory when the first pass could keep them (within
:func:`ident.estimation.passes.row_budget`: a quarter of the memory available, at most 2 GiB), otherwise by processing the logs again, twice per
iteration (10 to 11 iterations in the tests). The residuals and weights of
every used joint row are kept: ``samples × joints`` doubles twice (1.2 MiB for 10 000 samples of 7
joints).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ident.estimation.estimators import Refined
from ident.estimation.least_squares import Accumulator, Estimate, residual_statistics, solve
from ident.estimation.passes import LogPasses, Replay
from ident.logs.processing import Rows

#: Huber's tuning constant (95 % efficiency on Gaussian residuals).
HUBER_C = 1.345
#: MAD to standard deviation for Gaussian residuals.
MAD_SCALE = 1.4826
#: At most this many reweightings.
MAX_ITERATIONS = 100
#: Converged when no parameter moves by more than this share of its standard deviation.
TOLERANCE = 1e-6


class ConvergenceError(ValueError):
    """IRLS did not settle within :data:`MAX_ITERATIONS` (the data, not the code: a value error)."""


@dataclass(frozen=True)
class RowArrays:
    """Row weights from arrays, per log ``(samples, joints)``, in the order of the passes."""

    arrays: tuple[NDArray[np.float64], ...]

    def __call__(self, log: int, offset: int, rows: Rows) -> NDArray[np.float64]:
        """Weights of ``rows``."""
        return self.arrays[log][offset : offset + len(rows.index)]

    def of_log(self, log: int) -> RowArrays:
        """Log ``log``'s arrays alone (small enough to send to the worker holding that log)."""
        return RowArrays((self.arrays[log],))


@dataclass(frozen=True)
class Robust:
    """An IRLS estimate, its final row weights (``sqrt(w) / s_j``) and what to record (``fit.json``'s ``robust``)."""

    estimate: Estimate
    weights: RowArrays
    details: dict[str, Any]


def log_residuals(replay: Replay, beta: NDArray[np.float64], dof: int) -> NDArray[np.float64]:
    """One log's ``(samples, joints)`` residuals at ``beta``, NaN where a joint row is not used."""
    parts: list[NDArray[np.float64]] = []
    replay(lambda rows: parts.append(np.where(rows.keep, rows.tau - rows.yb @ beta, np.nan)))
    return np.concatenate(parts) if parts else np.zeros((0, dof))


def log_weighted(replay: Replay, weights: NDArray[np.float64], names: tuple[str, ...], joints: tuple[str, ...]) -> Accumulator:
    """The QR factors of one log's rows multiplied by ``weights`` ``(samples, joints)``."""
    acc = Accumulator(names, joints)
    offset = 0

    def push(rows: Rows) -> None:
        nonlocal offset
        m = weights[offset : offset + len(rows.index)]
        offset += len(rows.index)
        acc.add(rows.yb * m[..., None], rows.tau * m, rows.keep)

    replay(push)
    return acc


#: ``per_log(works)``: ``works[i]`` called with log ``i``'s replay, for every log, results in order
#: (:meth:`ident.estimation.passes.LogPasses.per_log`: in this process or on Dask workers).
PerLog = Callable[[Sequence[Callable[[Replay], Any]]], list[Any]]


@dataclass(frozen=True)
class Reweighting:
    """The visits of the rows an IRLS iteration needs, over every log of a fit, in order.

    Attributes
    ----------
    per_log
        Runs per-log work on the logs' rows.
    count
        Number of logs.
    names, joints
        Base parameters and joints (of the factors).
    in_memory
        Whether the visits so far read kept rows (else the logs were processed again).
    """

    per_log: PerLog
    count: int
    names: tuple[str, ...]
    joints: tuple[str, ...]
    in_memory: Callable[[], bool]

    def residuals(self, beta: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """Per log, :func:`log_residuals` at ``beta``."""
        return self.per_log([functools.partial(log_residuals, beta=beta, dof=len(self.joints))] * self.count)

    def weighted(self, weights: RowArrays) -> Accumulator:
        """The :func:`log_weighted` factors of every log, merged in the logs' order."""
        acc = Accumulator(self.names, self.joints)
        for part in self.per_log([functools.partial(log_weighted, weights=w, names=self.names, joints=self.joints)
                                  for w in weights.arrays]):
            acc.merge(part)
        return acc


def huber_weights(u: NDArray[np.float64], c: float = HUBER_C) -> NDArray[np.float64]:
    """``min(1, c / |u|)``; NaN (unused rows) gives 0."""
    a = np.abs(np.nan_to_num(u, nan=np.inf))
    with np.errstate(divide="ignore"):
        w = np.where(a <= c, 1.0, c / a)
    return np.where(np.isnan(u), 0.0, w)


def _scales(residuals: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """``1.4826 · MAD`` per joint over every log's used rows (1 for a joint without rows)."""
    e = np.vstack(residuals)
    scales = np.ones(e.shape[1])
    for j in range(e.shape[1]):
        col = e[:, j][~np.isnan(e[:, j])]
        if len(col):
            scales[j] = max(MAD_SCALE * float(np.median(np.abs(col - np.median(col)))), np.finfo(float).tiny)
    return scales


def irls(acc: Accumulator, rows: Reweighting, start: Estimate) -> Robust:
    """Huber IRLS estimate of the rows in ``acc`` (module docstring), from the OLS estimate ``start``;
    ``rows`` visits the same rows.

    Raises
    ------
    ident.errors.IdentifiabilityError
        The (weighted) data do not excite every base parameter.
    ConvergenceError
        The weights did not settle within :data:`MAX_ITERATIONS`.
    """
    beta = start.values
    for iteration in range(1, MAX_ITERATIONS + 1):
        residuals = rows.residuals(beta)
        scales = _scales(residuals)
        huber = [huber_weights(e / scales) for e in residuals]
        weights = RowArrays(tuple(np.sqrt(w) / scales for w in huber))
        est = solve(rows.weighted(weights), "ols")
        step = np.abs(est.values - beta)
        beta = est.values
        if np.all(step <= TOLERANCE * est.std):
            break
    else:
        raise ConvergenceError(f"IRLS did not settle within {MAX_ITERATIONS} reweightings; use --estimator wls or ols")
    used = np.concatenate([~np.isnan(e).ravel() for e in residuals])
    all_w = np.concatenate([w.ravel() for w in huber])
    rms, relative, relative_raw = residual_statistics(acc, beta)  # of the unweighted rows
    estimate = dataclasses.replace(
        est, residual_rms=rms, relative_error_percent=relative, relative_error_unfiltered_percent=relative_raw, estimator="irls",
        weights={name: float(s) for name, s in zip(acc.joints, scales)},
    )
    details = {"weight": "huber", "tuning_constant": HUBER_C, "scale": "1.4826 MAD per joint", "iterations": iteration,
               "downweighted_percent": float(100.0 * np.mean(all_w[used] < 1.0)) if used.any() else 0.0,
               "rows_in_memory": rows.in_memory()}
    return Robust(estimate, weights, details)


def refine(acc: Accumulator, start: Estimate, passes: LogPasses) -> Refined:
    """The refine step of ``--estimator irls`` (:mod:`ident.estimation.estimators`): :func:`irls`
    from the OLS ``start``, visiting the rows through ``passes``.

    Raises
    ------
    ident.errors.IdentifiabilityError
        The (weighted) data do not excite every base parameter.
    ConvergenceError
        The weights did not settle within :data:`MAX_ITERATIONS`.
    """
    fitted = irls(acc, Reweighting(passes.per_log, passes.count, acc.names, acc.joints, lambda: passes.in_memory), start)
    return Refined(fitted.estimate, fitted.weights, fitted.details)
