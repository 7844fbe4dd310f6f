"""Closed chains in the design problem: passive joints at the grid points, derivatives through the
loop constraints by the implicit-function theorem, and the singularity measure.

At grid point ``k`` the actuated samples ``z_k = (q_a, dq_a, ddq_a)`` are linear in the decision
vector. The regressor's batch inputs (:attr:`ident.dynamics.regressor.Regressor.batch_function`) are the
free positions ``q`` (the passive ones solved by Newton's method, every grid point continued from
its solution at the previous evaluation: the multisine is periodic and IPOPT's steps are small),
``G = ∂q/∂q_a``, the free velocities ``v = G dq_a`` and accelerations ``a`` (``a_A = ddq_a``,
``J a + γ(q, v) = 0``; :class:`ident.dynamics.closure.LoopSystem`). Per-point values of ``(q, G, v, a)``
and their partial derivatives are compiled from SX (:class:`excitation.problem.PointFunctions`);
``G``, ``v`` and ``a`` depend on ``q`` through solves with ``J_p``, differentiated here by the
implicit-function theorem in adjoint form. For a row ``ḡ = (ḡ_q, ḡ_G, ḡ_v, ḡ_a)`` of partial
derivatives of a per-point value::

    μ   = J_p⁻ᵀ ḡ_a[P]
    ḡ_v ← ḡ_v − ∇_v (μᵀ γ)
    Λ   = J_p⁻ᵀ (ḡ_G + ḡ_v dq_aᵀ)[P]
    ḡ_q ← ḡ_q − ∇_q ⟨Λ Gᵀ + μ aᵀ, J⟩ − ∇_q (μᵀ γ)

    d/dq_a = Gᵀ ḡ_q,   d/ddq_a = Gᵀ ḡ_v,   d/dddq_a = ḡ_a[A] − J_aᵀ μ

(positions move on the constraint manifold: ``dq = G dq_a``). Only the two gradients ``∇⟨M, J⟩``
and ``∇(μᵀγ)`` are compiled; the rest is batched linear algebra. A symbolic solve of ``J_p`` in
SX gives the same derivatives, but as an expression per entry of the solve: code many times
larger, which takes many times longer to compile, the more so the more passive joints.

Singularity measure: ``c(q) = σ_min / σ_max`` of ``Ĵ_p = D_r J_p D_c``, the passive-joint Jacobian
with its rows and columns scaled to unit norm at the reference configuration (so the measure
depends neither on units nor on the sizes of the passive coordinates): 1 for orthogonal
columns, 0 at a singularity, where the passive joints are not determined by the actuated ones
and the actuated torques grow without bound. The grid constrains the smooth lower bound
``c_p = (Σ σ^-2p)^(-1/2p) / (Σ σ^2p)^(1/2p) ≤ c`` (:data:`SINGULARITY_P`), whose differential
is ``⟨U diag(w/σ) Vᵀ, dĴ_p⟩`` with ``w`` the difference of the two p-norms' weights; the fine
grid checks ``c`` itself.
"""

from __future__ import annotations

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.dynamics.closure import LoopSystem
from ident.runtime.compiled import BatchFunction

from excitation.objective import log_sum_exp, softmax

#: Exponent of the singular-value p-norms of the singularity measure's smooth lower bound: it
#: under-estimates ``σ_min / σ_max`` by a factor of at most ``n_p^(1/p)`` (1.2 for the hexapod's 18).
SINGULARITY_P = 16
#: Samples per block of the fine-grid singularity check.
_CHUNK = 20_000


class LoopGrid:
    """A closed chain's free coordinates on the optimisation grid and derivatives through its loops.

    Parameters
    ----------
    system
        The loop constraints (:attr:`ident.dynamics.regressor.Regressor.loops`).
    limited
        Indices among the free coordinates of the passive joints with position limits.
    points
        Number of grid points.
    """

    def __init__(self, system: LoopSystem, limited: tuple[int, ...], points: int) -> None:
        self.system, self.limited = system, limited
        self.act, self.pas = list(system.actuated), list(system.passive)
        n_f, n_p = system.n_free, len(self.pas)
        q, v = system.q, system.v
        m, mu = cs.SX.sym("M", n_p * n_f), cs.SX.sym("mu", n_p)
        self._jacobian = BatchFunction(cs.Function("loop_jacobian", [q], [cs.densify(cs.vec(system.jacobian))]))
        self._contract = BatchFunction(cs.Function("loop_contract", [q, m], [
            cs.densify(cs.gradient(cs.dot(m, cs.vec(system.jacobian)), q))]))
        s = cs.dot(mu, system.gamma)
        self._gamma_adjoint = BatchFunction(cs.Function("loop_gamma_adjoint", [q, v, mu], [
            cs.densify(cs.vertcat(cs.gradient(s, q), cs.gradient(s, v)))]))
        cones = system.cones
        self._cones = BatchFunction(cs.Function("loop_cone_grid", [q], [
            cs.densify(cs.vertcat(cones, cs.vec(cs.jacobian(cones, q).T)))]))
        j_p = self.jacobians(system.home[None])[0][:, self.pas]
        self.row_scale = 1.0 / np.linalg.norm(j_p, axis=1)
        self.col_scale = 1.0 / np.linalg.norm(j_p, axis=0)
        #: ``σ_min / σ_max`` of ``Ĵ_p`` at the reference configuration.
        self.reference = float(self.ratio(system.home[None])[0])
        self._q = np.tile(system.home, (points, 1))
        self._key: bytes | None = None
        self.ok = False

    # -- free coordinates -------------------------------------------------------------------
    def jacobians(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """``J`` of the kept loop equations ``(N, n_p, n_free)`` at free coordinates ``q``."""
        n = len(q)
        return self._jacobian(np.ascontiguousarray(q)).reshape(n, self.system.n_free, len(self.pas)).transpose(0, 2, 1)

    def reset(self, q: NDArray[np.float64]) -> None:
        """Start the next evaluations' continuation from solved free coordinates ``q`` ``(K, n_free)``
        at the grid points (e.g. the start trajectory's, continued from the reference configuration)."""
        self._q = np.array(q, dtype=float)
        self._key = None

    def evaluate(self, z: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]) -> bool:
        """Solve the grid samples ``z = (q_a, dq_a, ddq_a)``, each continued from the previous
        evaluation's solution at its grid point, and the motion maps there; ``False`` (nothing
        kept) when a loop does not close, or closes only near a singularity, at a grid point."""
        key = b"".join(np.ascontiguousarray(a).tobytes() for a in z)
        if key == self._key:
            return self.ok
        self._key = key
        q_a, dq_a, ddq_a = z
        q, reached = self.system.follow(q_a, self._q)
        self.ok = bool(reached.all())
        if self.ok:
            try:
                g, v, a = self.system.motion(q, dq_a, ddq_a)
            except np.linalg.LinAlgError:
                self.ok = False
                return False
            self._q, self.q, self.g, self.v, self.a, self.dq_a = q, q, g, v, a, dq_a
            self.j = self.jacobians(q)
        return self.ok

    def inputs(self) -> tuple[NDArray[np.float64], ...]:
        """The regressor's batch inputs at the last evaluation: ``q``, ``vec(G)``, ``v``, ``a``."""
        k = len(self.q)
        return self.q, self.g.transpose(0, 2, 1).reshape(k, -1), self.v, self.a

    # -- derivatives ------------------------------------------------------------------------
    def pull(self, grad: NDArray[np.float64]) -> NDArray[np.float64]:
        """Derivatives with respect to ``(q_a, dq_a, ddq_a)`` ``(K, R, 3 n_a)`` from rows of partial
        derivatives with respect to the batch inputs ``(K, R, n_in)`` (module docstring)."""
        k, r, _ = grad.shape
        n_f, n_a, pas = self.system.n_free, len(self.act), self.pas
        gq, gv, ga = grad[..., :n_f], grad[..., n_f * (1 + n_a) : n_f * (2 + n_a)], grad[..., n_f * (2 + n_a) :]
        g_g = grad[..., n_f : n_f * (1 + n_a)].reshape(k, r, n_a, n_f).swapaxes(2, 3)
        jp_t = self.j[:, :, pas].transpose(0, 2, 1)
        mu = np.linalg.solve(jp_t, ga[..., pas].transpose(0, 2, 1)).transpose(0, 2, 1)  # (K, R, n_p)
        adjoint = self._gamma_adjoint(np.repeat(self.q, r, axis=0), np.repeat(self.v, r, axis=0),
                                      mu.reshape(k * r, -1)).reshape(k, r, 2 * n_f)
        gv = gv - adjoint[..., n_f:]
        g_g = g_g + gv[..., :, None] * self.dq_a[:, None, None, :]
        rhs = g_g[:, :, pas, :].transpose(0, 2, 1, 3).reshape(k, len(pas), r * n_a)
        lam = np.linalg.solve(jp_t, rhs).reshape(k, len(pas), r, n_a).transpose(0, 2, 1, 3)  # (K, R, n_p, n_a)
        m = np.einsum("krpa,kfa->krpf", lam, self.g) + mu[..., None] * self.a[:, None, None, :]
        gq = gq - adjoint[..., :n_f] - self._contract_rows(m)
        return np.concatenate([np.einsum("krf,kfa->kra", gq, self.g), np.einsum("krf,kfa->kra", gv, self.g),
                               ga[..., self.act] - np.einsum("krp,kpa->kra", mu, self.j[:, :, self.act])], axis=-1)

    def positions(self, grad_q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Derivatives with respect to ``q_a`` ``(K, R, n_a)`` of values of the positions alone, from
        their partial derivatives with respect to the free coordinates ``(K, R, n_free)``."""
        return np.einsum("krf,kfa->kra", grad_q, self.g)

    def _contract_rows(self, m: NDArray[np.float64]) -> NDArray[np.float64]:
        """``∇_q ⟨M, J(q)⟩`` ``(K, R, n_free)`` for ``M`` ``(K, R, n_p, n_free)`` at the grid points."""
        k, r = m.shape[:2]
        flat = m.swapaxes(-1, -2).reshape(k * r, -1)  # vec column by column, as cs.vec
        return self._contract(np.repeat(self.q, r, axis=0), flat).reshape(k, r, -1)

    # -- singularity and passive limits -----------------------------------------------------
    def ratio(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """``c = σ_min / σ_max`` of the scaled passive-joint Jacobian at free coordinates ``q`` ``(N,)``."""
        out = np.empty(len(q))
        for first in range(0, len(q), _CHUNK):
            sl = slice(first, first + _CHUNK)
            sv = np.linalg.svd(self._scaled(self.jacobians(q[sl])), compute_uv=False)
            out[sl] = sv[:, -1] / sv[:, 0]
        return out

    def _scaled(self, j: NDArray[np.float64]) -> NDArray[np.float64]:
        return j[:, :, self.pas] * self.row_scale[None, :, None] * self.col_scale[None, None, :]

    def singularity(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``log c_p`` at the grid points ``(K,)`` and its derivative with respect to ``q_a`` ``(K, n_a)``
        (module docstring)."""
        u, s, vt = np.linalg.svd(self._scaled(self.j))
        log_s = np.log(s)
        up, down = SINGULARITY_P * 2 * log_s, -SINGULARITY_P * 2 * log_s
        value = -(log_sum_exp(up) + log_sum_exp(down)) / (2 * SINGULARITY_P)
        w = softmax(down) - softmax(up)
        d_scaled = np.einsum("kpi,ki,kiq->kpq", u, w / s, vt)
        m = np.zeros_like(self.j)
        m[:, :, self.pas] = d_scaled * self.row_scale[None, :, None] * self.col_scale[None, None, :]
        return value, self.positions(self._contract_rows(m[:, None]))[:, 0]

    def cones(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``1 - cos`` of the ball joints' cone angles at the grid points ``(K, n)`` and their
        derivatives with respect to ``q_a`` ``(K, n, n_a)``."""
        k, n = len(self.q), len(self.system.cone_loops)
        out = self._cones(self.q)
        return out[:, :n], self.positions(out[:, n:].reshape(k, n, self.system.n_free))

    def passive(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions of the limited passive joints at the grid points ``(K, n)`` and their derivatives
        with respect to ``q_a`` ``(K, n, n_a)`` (rows of ``G``)."""
        idx = list(self.limited)
        return self.q[:, idx], self.g[:, idx, :]

