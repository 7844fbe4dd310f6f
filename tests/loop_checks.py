"""Checks shared by the closed-chain tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.closure import LoopSystem


def singularity_ratio(loops: LoopSystem) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """The singularity measure (smallest over largest singular value of the passive-joint loop
    Jacobian ``J_p``, rows and columns scaled by their norms at the reference configuration) at
    positions ``(N, n_free)``, with ``J_p`` from central differences of the loop residuals
    (independent of the closure's derivative code)."""
    rows, pas = list(loops.rows), list(loops.passive)

    def j_p(q: NDArray[np.float64]) -> NDArray[np.float64]:
        cols = []
        for i in pas:
            e = np.zeros(loops.n_free)
            e[i] = 1e-6
            cols.append((loops.residuals(q + e)[:, rows] - loops.residuals(q - e)[:, rows]) / 2e-6)
        return np.stack(cols, axis=-1)

    home = j_p(loops.home[None])[0]
    scale_r, scale_c = 1 / np.linalg.norm(home, axis=1), 1 / np.linalg.norm(home, axis=0)

    def ratio(q: NDArray[np.float64]) -> NDArray[np.float64]:
        sv = np.linalg.svd(j_p(q) * scale_r[:, None] * scale_c[None, :], compute_uv=False)
        return sv[:, -1] / sv[:, 0]

    return ratio
