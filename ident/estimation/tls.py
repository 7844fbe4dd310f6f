"""Total least squares, ``ident fit --estimator tls``: errors in the regressor as well as in the torques.

Least squares puts every error in ``τ``; when the regressor is built from noisy measured
positions it has errors too, and least squares is biased towards zero. Total least squares
(Golub & Van Loan, "An analysis of the total least squares problem", SIAM J. Numer. Anal. 17,
1980; Van Huffel & Vandewalle, "The Total Least Squares Problem: Computational Aspects and
Analysis", SIAM, 1991) finds the smallest correction of ``[Y τ]`` that makes the equations
consistent: with ``C = [Y τ] D = U S Vᵀ``, ``x = −v[:p] / v[p]`` from the last right singular
vector ``v``.

Scaling (TLS is consistent when every column's error has the same variance, which the data do
not say): joint ``j``'s rows are divided by its WLS residual scale ``s_j`` (``start="wls"``: the
torque errors of every joint then have unit variance) and every column of the weighted
``[Y τ]`` is divided by its norm (``D``); ``β = D_y x / d_τ``. The SVD is of the ``(p+1)``-square
triangular factor of the weighted ``[Y τ]``, built from the fit's merged per-joint QR factors
``[[R_j, z_j], [0, ρ_j]]`` (``ρ_j²`` the residual outside ``R_j``'s column space): no pass over the rows.

σ: the first-order asymptotic covariance of the TLS solution for independent errors of equal
variance (Van Huffel & Vandewalle 1991, section 8.4, after Gleser, "Estimation in a multivariate
errors in variables regression model: large sample results", Ann. Statist. 9, 1981):
``cov(x) ≈ σ̂² (1 + ‖x‖²) (CₐᵀCₐ − s²_{p+1} I)^{-1}``, ``Cₐ`` the scaled regressor columns,
``σ̂² = s²_{p+1} / (m − p)`` from the smallest singular value over ``m`` rows; it is reported by
``--uncertainty classical``. The moving-block bootstrap (the default) re-solves this scaled TLS
on every draw (:func:`refit_draws`). HAC does not apply: it sums least-squares scores ``y_t e_t``,
and TLS's estimating equation has another score (``a_t e_t + e_t² x / (1 + ‖x‖²)`` in the scaled
coordinates), so ``--uncertainty hac`` is refused.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ident.errors import IdentifiabilityError
from ident.estimation.estimators import Refined
from ident.estimation.least_squares import Accumulator, Estimate, JointFactor, relative_std, residual_statistics
from ident.estimation.passes import LogPasses
from ident.estimation.uncertainty import Equation, JointWeights


def augmented(factor: JointFactor) -> NDArray[np.float64]:
    """Triangular factor of one joint's ``[Y τ]`` from its least-squares factor."""
    p = factor.r.shape[1]
    top = np.column_stack([factor.r, factor.z])
    return np.vstack([top, np.concatenate([np.zeros(p), [np.sqrt(max(factor.outside, 0.0))]])])


def solve(c: NDArray[np.float64], rows: int) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """TLS of ``C = [A b]`` given by any matrix with ``C``'s Gram matrix (e.g. its triangular factor).

    Parameters
    ----------
    c
        ``(k, p + 1)``: the data ``[A b]`` or a factor ``T`` with ``TᵀT = CᵀC``.
    rows
        Rows ``m`` of the data (for ``σ̂²``).

    Returns
    -------
    x, r_inv, sigma_sq, cond
        The solution of ``A x ≈ b``; ``r_inv`` with ``cov(x) = sigma_sq (1 + ‖x‖²) r_inv r_invᵀ``
        (module docstring); ``σ̂²``; the condition number of ``A``'s corrected Gram matrix square root.

    Raises
    ------
    ident.errors.IdentifiabilityError
        No unique TLS solution (``A``'s smallest singular value not above ``C``'s).
    """
    p = c.shape[1] - 1
    _, s, vt = np.linalg.svd(c, full_matrices=False)
    v = vt[-1]
    _, sa, wt = np.linalg.svd(c[:, :p], full_matrices=False)
    gap = sa**2 - s[p] ** 2 if len(s) > p else sa**2
    if v[p] == 0 or not gap.min() > 0:
        raise IdentifiabilityError("total least squares has no unique solution here (the regressor's smallest "
                                   "singular value does not exceed that of [Y τ]); use --estimator wls")
    smallest = s[p] if len(s) > p else 0.0
    x = -v[:p] / v[p]
    r_inv = wt.T / np.sqrt(gap)
    return x, r_inv, smallest**2 / max(rows - p, 1), float(np.sqrt(gap.max() / gap.min()))


def scaled(stacked: NDArray[np.float64], rows: int
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """The TLS of a factor ``T`` of the row-weighted ``[Y τ]`` with its columns scaled to unit norm
    (module docstring): ``β``, the square root ``L`` of its covariance over ``σ̂²``, ``σ̂²`` and the
    condition number.

    Raises
    ------
    ident.errors.IdentifiabilityError
        No unique TLS solution.
    """
    norms = np.linalg.norm(stacked, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    x, r_inv, sigma_sq, cond = solve(stacked / norms, rows)
    root = np.sqrt(1 + x @ x) * r_inv * (norms[-1] / norms[:-1])[:, None]
    return norms[-1] * x / norms[:-1], root, sigma_sq, cond


def tls(factors: Sequence[JointFactor], scales: Sequence[float]
        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """Per-joint scaled TLS of the merged factors (module docstring): ``β``, its covariance, a square
    root ``L`` of it over ``σ̂²`` (``cov = σ̂² L Lᵀ``) and the condition number."""
    stacked = np.linalg.qr(np.vstack([augmented(f) / s for f, s in zip(factors, scales)]), mode="r")
    beta, root, sigma_sq, cond = scaled(stacked, sum(f.rows for f in factors))
    return beta, sigma_sq * (root @ root.T), root, cond


def refit_draws(gram: NDArray[np.float64], whitened: NDArray[np.float64], residual_sq: NDArray[np.float64], limit: float,
                *, beta: NDArray[np.float64], r_inv: NDArray[np.float64], rows: int
                ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The bootstrap's refit of draws by total least squares (``Equation.refit``,
    :func:`ident.estimation.bootstrap.bootstrap_covariance`): each draw's scaled TLS, re-solved.

    With ``A`` = ``r_inv`` (the whitening of the bootstrap's segments) and ``e`` the weighted
    residuals at the fit's ``β``, a row ``[y τ] = [y A, e] N``, ``N = [[A^{-1}, A^{-1} β], [0, 1]]``,
    so a draw's sums ``G = Σ Ãᵀ Ã``, ``s = Σ Ãᵀ e`` and ``r = Σ e²`` give its ``[Y τ]`` Gram
    matrix ``Nᵀ [[G, s], [sᵀ, r]] N``, whose factor ``F N`` (``FᵀF`` the middle matrix: conditioned
    as the draw relative to the whole fit) is :func:`scaled`'s input. A draw counts when ``G``'s
    eigenvalues lie within ``limit`` of each other and its TLS solution is unique; its step is
    ``A^{-1} (β_d − β)``."""
    p = len(beta)
    n = np.linalg.solve(r_inv, np.column_stack([np.eye(p), beta]))  # A^{-1} [1 β]
    n = np.vstack([n, np.concatenate([np.zeros(p), [1.0]])])
    eig = np.linalg.eigvalsh(gram)
    good = (eig[:, 0] > 0) & (eig[:, -1] <= limit * eig[:, 0])
    steps = []
    for d in np.flatnonzero(good):
        middle = np.block([[gram[d], whitened[d][:, None]], [whitened[d][None, :], residual_sq[d:d + 1][None, :]]])
        try:
            factor = np.linalg.cholesky(middle).T @ n
            steps.append(np.linalg.solve(r_inv, scaled(factor, rows)[0] - beta))
        except (np.linalg.LinAlgError, IdentifiabilityError):
            good[d] = False
    return good, np.array(steps).reshape(-1, p)


def refine(acc: Accumulator, start: Estimate, passes: LogPasses) -> Refined:
    """The refine step of ``--estimator tls`` (from the WLS start's scales)."""
    scales = np.array([start.weights[j] for j in acc.joints])
    beta, cov, root, cond = tls(acc.factors, scales)
    std = np.sqrt(np.diag(cov))
    res, rel, rel_raw = residual_statistics(acc, beta)
    est = Estimate(acc.names, beta, std, relative_std(std, beta), cov, cond, start.samples, res, rel, rel_raw,
                   start.estimator, dict(start.weights), root)
    refit = functools.partial(refit_draws, beta=beta, r_inv=root, rows=sum(f.rows for f in acc.factors))
    return Refined(est, JointWeights(scales), {"method": "tls", "note": "total least squares: rows scaled per joint by the WLS scales, columns of [Y τ] "
                       "to unit norm; σ from the first-order TLS covariance (Van Huffel & Vandewalle 1991) or the "
                       "bootstrap's TLS refits"}, equation=Equation(refit=refit))
