"""Least-squares estimation of base parameters in one pass and constant memory.

Observations arrive chunk by chunk as ``(Y_b, tau)`` with ``Y_b`` of shape ``(N, dof, r)`` and
``tau`` of shape ``(N, dof)``. For every joint ``j`` a :class:`JointFactor` keeps the triangular
factor of that joint's stacked rows, ``Q_j R_j = Y_j``, the projected torques ``z_j = Q_j^T tau_j``
and the squared residual left outside the column space, updated by a QR of ``[R_j; Y_chunk]``.
Memory is ``O(dof * r^2)`` whatever the log length.

* OLS stacks the per-joint factors; WLS (Gautier, "Least squares procedure for the identification
  of the dynamic parameters of robots", 1997) first scales joint ``j``'s factor by
  ``1 / sigma_j``, with ``sigma_j^2`` the OLS residual variance of joint ``j``, then re-estimates
  ``sigma_j`` from the weighted fit's residuals until the weights settle: OLS residuals of a
  quiet joint carry the error that a noisy joint puts into the OLS estimate, so a single step
  over-estimates its ``sigma_j`` (by 70 % in the test of a 20x noise spread).
* Covariance ``sigma^2 (W^T W)^{-1}`` is formed from ``R^{-1}`` (a triangular solve), never
  from the normal equations; relative standard deviation ``100 * std / |value|``.
* A rank-deficient or badly exciting data set raises :class:`~ident.errors.IdentifiabilityError`
  naming the base parameters the data cannot identify.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ident.errors import IdentifiabilityError

#: Observation matrices with a larger 2-norm condition number are treated as rank deficient.
MAX_CONDITION = 1e10
#: At most this many re-weightings in WLS.
WLS_ITERATIONS = 10


@dataclass
class JointFactor:
    """Running QR factor of one joint's observations (see module docstring)."""

    r: NDArray[np.float64]
    z: NDArray[np.float64]
    outside: float = 0.0
    rows: int = 0
    tau_sq: float = 0.0
    raw_cross: NDArray[np.float64] | None = None
    raw_sq: float = 0.0

    @classmethod
    def empty(cls, n_params: int) -> JointFactor:
        """Factor of zero observations."""
        return cls(np.zeros((0, n_params)), np.zeros(0))

    def add(self, y: NDArray[np.float64], tau: NDArray[np.float64], tau_raw: NDArray[np.float64] | None = None) -> None:
        """Fold rows ``y`` (``(m, r)``) with torques ``tau`` (``(m,)``) into the factor.

        ``tau_raw`` (unfiltered torques of the same rows) only feeds
        :meth:`raw_residual_sq`, the residual against the unfiltered measurement.
        """
        if tau_raw is not None:
            cross = y.T @ tau_raw
            self.raw_cross = cross if self.raw_cross is None else self.raw_cross + cross
            self.raw_sq += float(tau_raw @ tau_raw)
        self._fold(y, tau)
        self.rows += len(tau)
        self.tau_sq += float(tau @ tau)

    def _fold(self, y: NDArray[np.float64], tau: NDArray[np.float64]) -> None:
        """Update ``R``, ``z`` and the residual outside the column space with rows ``y``, ``tau``."""
        stacked = np.vstack([self.r, y])
        rhs = np.concatenate([self.z, tau])
        q, r = np.linalg.qr(stacked, mode="reduced")
        z = q.T @ rhs
        self.outside += max(float(rhs @ rhs - z @ z), 0.0)
        self.r, self.z = r, z

    def merge(self, other: JointFactor) -> None:
        """Fold another factor's observations into this one (as if its rows had been added here)."""
        if other.rows == 0:
            return
        if other.raw_cross is not None:
            self.raw_cross = other.raw_cross.copy() if self.raw_cross is None else self.raw_cross + other.raw_cross
            self.raw_sq += other.raw_sq
        self._fold(other.r, other.z)
        self.outside += other.outside
        self.rows += other.rows
        self.tau_sq += other.tau_sq

    def raw_residual_sq(self, beta: NDArray[np.float64]) -> float:
        """``||tau_raw_j - Y_j beta||^2`` (``Y^T Y = R^T R``); nan without raw torques."""
        if self.raw_cross is None:
            return float("nan")
        rb = self.r @ beta
        return max(self.raw_sq - 2 * float(beta @ self.raw_cross) + float(rb @ rb), 0.0)

    def residual_sq(self, beta: NDArray[np.float64]) -> float:
        """``||tau_j - Y_j beta||^2`` from the factor alone."""
        d = self.z - self.r @ beta
        return float(d @ d) + self.outside


@dataclass
class Accumulator:
    """Collects observations of a base regressor for :func:`solve`.

    Parameters
    ----------
    names
        Base parameter names (columns of ``Y_b``).
    joints
        Joint names (rows of every sample).
    """

    names: tuple[str, ...]
    joints: tuple[str, ...]
    factors: list[JointFactor] = field(init=False)

    def __post_init__(self) -> None:
        self.factors = [JointFactor.empty(len(self.names)) for _ in self.joints]

    count: int = field(init=False, default=0)

    @property
    def samples(self) -> int:
        """Number of samples added."""
        return self.count

    def add(self, yb: NDArray[np.float64], tau: NDArray[np.float64], keep: NDArray[np.bool_] | None = None,
            tau_raw: NDArray[np.float64] | None = None) -> None:
        """Add a chunk: ``yb`` ``(N, dof, r)``, ``tau`` ``(N, dof)``; ``keep`` masks joint rows;
        ``tau_raw`` are the unfiltered torques, for the unfiltered relative error."""
        n, dof, r = yb.shape
        if dof != len(self.joints) or r != len(self.names) or tau.shape != (n, dof):
            raise ValueError(
                f"chunk shapes Y_b {yb.shape}, tau {tau.shape} do not match "
                f"({len(self.joints)} joints, {len(self.names)} parameters)"
            )
        if keep is not None and keep.shape != (n, dof):
            raise ValueError(f"keep has shape {keep.shape}; expected {(n, dof)}")
        for j, factor in enumerate(self.factors):
            rows = slice(None) if keep is None else keep[:, j]
            factor.add(yb[rows, j, :], tau[rows, j], None if tau_raw is None else tau_raw[rows, j])
        self.count += n

    def merge(self, other: Accumulator) -> None:
        """Fold the observations of another accumulator of the same parameters and joints."""
        if other.names != self.names or other.joints != self.joints:
            raise ValueError("cannot merge observations of different parameters or joints")
        for mine, theirs in zip(self.factors, other.factors):
            mine.merge(theirs)
        self.count += other.count


@dataclass(frozen=True)
class Estimate:
    """Least-squares estimate of base parameters.

    Attributes
    ----------
    names, values, std, rsd_percent
        Per base parameter: name, estimate, standard deviation, relative standard deviation %.
    covariance
        Covariance matrix of the estimate.
    cond
        2-norm condition number of the (weighted) observation matrix.
    samples
        Number of samples (each contributes one row per joint).
    residual_rms
        Per joint name, RMS of ``tau - Y_b beta``.
    relative_error_percent
        ``100 * ||tau - Y_b beta|| / ||tau||`` over all joints stacked.
    relative_error_unfiltered_percent
        The same against the unfiltered torques (nan if they were not given).
    estimator
        ``"ols"`` or ``"wls"``.
    weights
        Per joint name, the standard deviation used as weight (WLS) or 1 (OLS).
    r_inv
        ``R^{-1}`` of the (weighted) stacked observations, ``(W^T W)^{-1} = R^{-1} R^{-T}``:
        the "bread" of the sandwich covariances of :mod:`ident.estimation.uncertainty`.
    """

    names: tuple[str, ...]
    values: NDArray[np.float64]
    std: NDArray[np.float64]
    rsd_percent: NDArray[np.float64]
    covariance: NDArray[np.float64]
    cond: float
    samples: int
    residual_rms: dict[str, float]
    relative_error_percent: float
    relative_error_unfiltered_percent: float
    estimator: str
    weights: dict[str, float]
    r_inv: NDArray[np.float64] | None = None


def _stack(factors: Sequence[JointFactor], scales: Sequence[float]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r = np.vstack([f.r / s for f, s in zip(factors, scales)])
    z = np.concatenate([f.z / s for f, s in zip(factors, scales)])
    return r, z


def stacked_factor(acc: Accumulator, scales: Sequence[float]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Triangular factor ``R`` and projected torques ``z`` of all joints' rows, joint ``j``'s rows
    divided by ``scales[j]``: ``||W (tau - Y_b beta)||^2 = ||z - R beta||^2 + const``."""
    r_all, z_all = _stack(acc.factors, scales)
    q, r = np.linalg.qr(r_all, mode="reduced")
    return r, q.T @ z_all


def unweighted_condition(acc: Accumulator) -> float:
    """2-norm condition number of the accumulated rows without weights (every joint's rows as
    logged): the matrix ``ident design`` reports for its trajectory. WLS and IRLS divide each
    joint's rows by its residual scale, which changes the number without changing what the
    trajectory excites."""
    sv = scipy.linalg.svdvals(stacked_factor(acc, [1.0] * len(acc.factors))[0])
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


def _solve_stacked(acc: Accumulator, scales: Sequence[float]) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Solve the scaled stacked problem; return beta, R^{-1} and the condition number."""
    r, z = stacked_factor(acc, scales)
    sv = scipy.linalg.svdvals(r)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    if not np.isfinite(cond) or cond > MAX_CONDITION:
        _, _, piv = scipy.linalg.qr(r, mode="economic", pivoting=True)  # r has the Gram matrix of the rows
        diag = np.abs(np.diag(scipy.linalg.qr(r[:, piv], mode="r")[0]))
        weak = [acc.names[piv[k]] for k in range(len(piv)) if diag[k] <= diag[0] / MAX_CONDITION]
        raise IdentifiabilityError(
            f"the data do not excite every base parameter (condition number {cond:.3g}); "
            f"not identifiable from this data: {', '.join(weak) or 'several combined'}; "
            "use a more exciting trajectory or fix these parameters"
        )
    beta = scipy.linalg.solve_triangular(r, z)
    r_inv = scipy.linalg.solve_triangular(r, np.eye(len(beta)))
    return beta, r_inv, cond


def solve(acc: Accumulator, estimator: str = "ols") -> Estimate:
    """Estimate base parameters from accumulated observations.

    Parameters
    ----------
    acc
        Observations.
    estimator
        ``"ols"`` (ordinary) or ``"wls"`` (per-joint weights from OLS residual variances).

    Raises
    ------
    IdentifiabilityError
        Too few samples, or data that do not excite every base parameter.
    """
    if estimator not in ("ols", "wls"):
        raise ValueError(f"estimator {estimator!r}: choose 'ols' or 'wls'")
    dof, p = len(acc.joints), len(acc.names)
    n_rows = sum(f.rows for f in acc.factors)
    if n_rows <= p:
        raise IdentifiabilityError(f"{acc.samples} samples × {dof} joints = {n_rows} rows for {p} parameters; record more data")
    ones = [1.0] * dof
    beta, r_inv, cond = _solve_stacked(acc, ones)
    scales = ones
    if estimator == "wls":
        for _ in range(WLS_ITERATIONS):
            new = [max(np.sqrt(f.residual_sq(beta) / max(f.rows - p / dof, 1.0)), np.finfo(float).tiny) for f in acc.factors]
            converged = np.allclose(new, scales, rtol=1e-3, atol=0)
            scales = new
            beta, r_inv, cond = _solve_stacked(acc, scales)
            if converged:
                break
    weighted_sq = sum(f.residual_sq(beta) / s**2 for f, s in zip(acc.factors, scales))
    sigma_sq = weighted_sq / (n_rows - p)
    cov = sigma_sq * (r_inv @ r_inv.T)
    std = np.sqrt(np.diag(cov))
    res, rel, rel_raw = residual_statistics(acc, beta)
    return Estimate(
        acc.names, beta, std, relative_std(std, beta), cov, cond, acc.samples, res, rel, rel_raw,
        estimator, {name: float(s) for name, s in zip(acc.joints, scales)}, r_inv,
    )


def relative_std(std: NDArray[np.float64], beta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Relative standard deviation % ``100 std / |beta|`` (infinite where ``beta`` is 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(beta != 0, 100.0 * std / np.abs(beta), np.inf)


def residual_statistics(acc: Accumulator, beta: NDArray[np.float64]) -> tuple[dict[str, float], float, float]:
    """Residual RMS per joint and relative errors % against the filtered and the unfiltered
    torques (nan without them) of the parameters ``beta`` on the accumulated rows."""
    res = {name: float(np.sqrt(f.residual_sq(beta) / max(f.rows, 1))) for name, f in zip(acc.joints, acc.factors)}
    total_sq = sum(f.residual_sq(beta) for f in acc.factors)
    tau_sq = sum(f.tau_sq for f in acc.factors)
    raw_sq = sum(f.raw_sq for f in acc.factors)
    raw_res = sum(f.raw_residual_sq(beta) for f in acc.factors)
    return (res, float(100.0 * np.sqrt(total_sq / tau_sq)) if tau_sq > 0 else float("nan"),
            float(100.0 * np.sqrt(raw_res / raw_sq)) if raw_sq > 0 else float("nan"))
