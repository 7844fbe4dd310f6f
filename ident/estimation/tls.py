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
``--uncertainty classical``. The moving-block bootstrap (the default) takes every draw's scaled
TLS to first order about the whole fit's (:func:`refit_draws`: re-solved draws are dominated by
near-degenerate ones). HAC does not apply: it sums least-squares scores ``y_t e_t``,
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
        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float, NDArray[np.float64]]:
    """Per-joint scaled TLS of the merged factors (module docstring): ``β``, its covariance, a square
    root ``L`` of it over ``σ̂²`` (``cov = σ̂² L Lᵀ``), the condition number and the Gram matrix of the
    row-weighted ``[Y τ]``."""
    stacked = np.linalg.qr(np.vstack([augmented(f) / s for f, s in zip(factors, scales)]), mode="r")
    beta, root, sigma_sq, cond = scaled(stacked, sum(f.rows for f in factors))
    return beta, sigma_sq * (root @ root.T), root, cond, stacked.T @ stacked


def refit_draws(gram: NDArray[np.float64], whitened: NDArray[np.float64], residual_sq: NDArray[np.float64], limit: float,
                *, beta: NDArray[np.float64], r_inv: NDArray[np.float64], fit_gram: NDArray[np.float64]
                ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The bootstrap's step of draws by total least squares (``Equation.refit``,
    :func:`ident.estimation.bootstrap.bootstrap_covariance`): each draw's scaled TLS to first order
    about the whole fit's, :func:`first_order`.

    With ``A`` = ``r_inv`` (the whitening of the bootstrap's segments) and ``e`` the weighted
    residuals at the fit's ``β``, a row ``[y τ] = [y A, e] N``, ``N = [[A^{-1}, A^{-1} β], [0, 1]]``,
    so a draw's sums ``G = Σ Ãᵀ Ã``, ``s = Σ Ãᵀ e`` and ``r = Σ e²`` give its ``[Y τ]`` Gram
    matrix ``Nᵀ [[G, s], [sᵀ, r]] N``; its difference from ``fit_gram`` (the whole fit's) is the
    perturbation. Every draw counts (nothing is solved); its step is ``A^{-1} (β_d − β)``. Why not
    the draw's TLS re-solved: a draw whose two smallest singular values of ``[Y τ]`` come close
    has a TLS solution arbitrarily far away, and such draws dominate the spread of re-solved
    draws. On the five-bar's sensed-noise logs of ``bench/closed_loop.py`` (3 mrad, 10 s, 5 seeds)
    re-solved draws gave σ 69 times the spread of the estimates over the seeds."""
    p = len(beta)
    n = np.linalg.solve(r_inv, np.column_stack([np.eye(p), beta]))  # A^{-1} [1 β]
    n = np.vstack([n, np.concatenate([np.zeros(p), [1.0]])])
    middle = np.concatenate([np.concatenate([gram, whitened[:, :, None]], axis=2),
                             np.concatenate([whitened[:, None, :], residual_sq[:, None, None]], axis=2)], axis=1)
    steps = first_order(fit_gram, n.T @ middle @ n - fit_gram)
    return np.ones(len(gram), dtype=bool), np.linalg.solve(r_inv, steps.T).T


def first_order(fit_gram: NDArray[np.float64], change: NDArray[np.float64]) -> NDArray[np.float64]:
    """The change of :func:`scaled`'s ``β`` to first order in changes ``change`` ``(draws, p+1, p+1)``
    of the Gram matrix ``H`` of the row-weighted ``[Y τ]`` (``fit_gram``).

    With ``n = √diag(H)`` the column norms, ``K = D H D`` (``D = diag(1/n)``), ``v`` its unit
    eigenvector of the smallest eigenvalue ``λ`` and ``x = −v[:p]/v[p]``, ``β = x n[p] / n[:p]``.
    A change ``E`` moves ``n`` by ``diag(E)/(2n)``, ``K`` by ``δD H D + D E D + D H δD`` and ``v``
    by ``−(K − λ)⁺ δK v`` (the eigenvector's first-order perturbation; Golub & Van Loan, "Matrix
    Computations", 4th ed., §8.1.2)."""
    p = len(fit_gram) - 1
    norms = np.sqrt(np.diag(fit_gram))
    inv = 1 / norms
    k = fit_gram * np.outer(inv, inv)
    lam, vec = np.linalg.eigh(k)
    v = vec[:, 0]
    pinv = (vec[:, 1:] / (lam[1:] - lam[0])) @ vec[:, 1:].T
    d_norms = np.diagonal(change, axis1=1, axis2=2) / (2 * norms)
    d_inv = -d_norms * inv**2
    d_k = (d_inv[:, :, None] * (fit_gram * inv)[None] + change * np.outer(inv, inv)
           + (inv[:, None] * fit_gram)[None] * d_inv[:, None, :])
    d_v = -(d_k @ v) @ pinv.T
    x = -v[:p] / v[p]
    d_x = -(d_v[:, :p] * v[p] - v[:p] * d_v[:, p:]) / v[p] ** 2
    return d_x * (norms[p] / norms[:p]) + x * (d_norms[:, p:] / norms[:p] - norms[p] * d_norms[:, :p] / norms[:p] ** 2)


def refine(acc: Accumulator, start: Estimate, passes: LogPasses) -> Refined:
    """The refine step of ``--estimator tls`` (from the WLS start's scales)."""
    scales = np.array([start.weights[j] for j in acc.joints])
    beta, cov, root, cond, fit_gram = tls(acc.factors, scales)
    std = np.sqrt(np.diag(cov))
    res, rel, rel_raw = residual_statistics(acc, beta)
    est = Estimate(acc.names, beta, std, relative_std(std, beta), cov, cond, start.samples, res, rel, rel_raw,
                   start.estimator, dict(start.weights), root)
    refit = functools.partial(refit_draws, beta=beta, r_inv=root, fit_gram=fit_gram)
    return Refined(est, JointWeights(scales), {"method": "tls", "note": "total least squares: rows scaled per joint by the WLS scales, columns of [Y τ] "
                       "to unit norm; σ from the first-order TLS covariance (Van Huffel & Vandewalle 1991) or the "
                       "bootstrap's first-order TLS steps"}, equation=Equation(refit=refit))
