"""Checks shared by the design tests."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from excitation.problem import GridProblem


def central_differences(problem: GridProblem, x: NDArray[np.float64], eps: float = 1e-6,
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The objective's gradient and the constraints' Jacobian at ``x`` by central differences of
    the problem's values (independent of its derivative code)."""
    grad, jac = np.zeros(len(x)), np.zeros((len(problem.constraints(x)), len(x)))
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = eps
        grad[i] = (problem.objective(x + e) - problem.objective(x - e)) / (2 * eps)
        jac[:, i] = (problem.constraints(x + e) - problem.constraints(x - e)) / (2 * eps)
    return grad, jac
