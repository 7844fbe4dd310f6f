"""The design objective as a function of the stacked base regressor on the grid, and its gradients.

See :mod:`excitation.design` for what it measures: with the singular values ``s_i`` of the
stacked base regressor ``W``, ``(1/p) log sum s^2p + (1/p) log sum s^-2p`` (or ``-(2/r) sum log s +
log mean s^2`` for log-det), plus ``sigma_weight`` times the log of the predicted mean relative σ,
computed from the singular value decomposition of ``W`` with each joint's rows divided by its RMS
torque (no normal equations are formed). The smooth maxima used here (:func:`log_sum_exp`,
:func:`softmax`) also give the singularity measure of closed chains (:mod:`excitation.loops`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular

#: Exponent of the eigenvalue p-norms of the condition-number surrogate.
P_NORM = 8


def objective_and_gradient(w: NDArray[np.float64], tau: NDArray[np.float64], criterion: str, sigma_weight: float,
                           weights: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """The design objective of the stacked base regressor and its gradients.

    Parameters
    ----------
    w
        Base regressor on the grid, (K, dof, r).
    tau
        Joint torques under the nominal parameters, (K, dof).
    criterion, sigma_weight, weights
        As for :class:`GridProblem`.

    Returns
    -------
    value, d value / d w, d value / d tau
    """
    k, dof, r = w.shape
    flat = w.reshape(k * dof, r)
    u, s, vt = _svd(flat)
    if criterion == "logdet":
        total = float(np.sum(s**2))
        value = float(-2 / r * np.sum(np.log(s)) + np.log(total / r))
        grad = (u * (-2 / r / s)) @ vt + 2 * flat / total
        return value, grad.reshape(w.shape), np.zeros_like(tau)
    log_s = np.log(s)
    up, down = 2 * P_NORM * log_s, -2 * P_NORM * log_s
    value = float((log_sum_exp(up) + log_sum_exp(down)) / P_NORM)
    d_s = 2 / s * (softmax(up) - softmax(down))
    grad = ((u * d_s) @ vt).reshape(w.shape)
    g_tau = np.zeros_like(tau)
    if sigma_weight > 0:
        rho = np.sqrt(np.mean(tau**2, axis=0) + 1e-12)
        scaled = (w / rho[None, :, None]).reshape(k * dof, r)
        u2, s2, vt2 = _svd(scaled)
        sigma = np.sqrt(np.sum((vt2.T / s2) ** 2, axis=1))
        phi = float(weights @ sigma)
        value += sigma_weight * float(np.log(phi))
        d = weights / (2 * sigma * phi)
        b = (vt2 * d) @ vt2.T
        g_scaled = (-2 * (u2 / s2) @ (b / s2**2) @ vt2).reshape(w.shape)
        grad += sigma_weight * g_scaled / rho[None, :, None]
        g_rho = -np.einsum("kjc,kjc->j", g_scaled, scaled.reshape(w.shape)) / rho
        g_tau = sigma_weight * g_rho * tau / (k * rho)
    return value, grad, g_tau


def objective_value(w: NDArray[np.float64], tau: NDArray[np.float64], criterion: str, sigma_weight: float,
                    weights: NDArray[np.float64]) -> float:
    """The value of :func:`objective_and_gradient` alone (singular values and a QR factor only)."""
    k, dof, r = w.shape
    s = np.linalg.svd(np.linalg.qr(w.reshape(k * dof, r), mode="r"), compute_uv=False)
    if criterion == "logdet":
        return float(-2 / r * np.sum(np.log(s)) + np.log(np.sum(s**2) / r))
    log_s = np.log(s)
    value = (log_sum_exp(2 * P_NORM * log_s) + log_sum_exp(-2 * P_NORM * log_s)) / P_NORM
    if sigma_weight > 0:
        rho = np.sqrt(np.mean(tau**2, axis=0) + 1e-12)
        factor = np.linalg.qr((w / rho[None, :, None]).reshape(k * dof, r), mode="r")
        inverse = solve_triangular(factor, np.eye(r))
        value += sigma_weight * float(np.log(weights @ np.sqrt(np.sum(inverse**2, axis=1))))
    return float(value)


def _svd(a: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Thin SVD of a tall matrix through its QR factors (faster than a direct SVD here)."""
    q, r = np.linalg.qr(a)
    u, s, vt = np.linalg.svd(r)
    return q @ u, s, vt


def log_sum_exp(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``log sum exp(v)`` along the last axis, without overflow."""
    top = v.max(axis=-1, keepdims=True)
    return top[..., 0] + np.log(np.sum(np.exp(v - top), axis=-1))


def softmax(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``exp(v) / sum exp(v)`` along the last axis (the gradient of :func:`log_sum_exp`)."""
    e = np.exp(v - v.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def relative_weights(beta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``1 / |beta_i|`` for base parameters whose nominal value is not zero (≥ 1e-3 of the RMS), else 0."""
    beta = np.abs(np.asarray(beta, dtype=float))
    nonzero = beta > 1e-3 * np.sqrt(np.mean(beta**2))
    if not nonzero.any():
        return np.ones_like(beta)
    return np.where(nonzero, 1.0 / np.where(nonzero, beta, 1.0), 0.0)
