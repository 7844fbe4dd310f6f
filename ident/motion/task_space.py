"""A platform robot moved in task space: inverse kinematics with exact derivatives.

A model written as a platform and legs (:attr:`ident.models.robot.Robot.platform`) has the
platform's pose coordinates ``p`` among its free coordinates (passive joints of the tree). Given
``p(t)`` and its derivatives, with ``K`` the pose coordinates and ``U`` the others (actuated and
passive leg joints), the loop equations ``Φ(q) = 0`` (the ``n_U`` of them that determine ``U``
from ``p``, ``J = ∂Φ/∂q``, when the platform has as many coordinates as the mechanism has
degrees of freedom) give

* positions: Newton on ``Φ(p, q_U) = 0``, continued along the motion to keep the assembly mode
  (:class:`PlatformKinematics`: the same model's loops with ``p`` driven);
* velocities: ``J v = 0`` with ``v_K = ṗ``: ``v = G ṗ``, ``G = [1; -J_U⁻¹ J_K]``;
* accelerations: ``J a + γ(q, v) = 0`` with ``a_K = p̈``: ``a_U = -J_U⁻¹ (J_K p̈ + γ)``;

so the actuated motion ``z_a = (q_a, q̇_a, q̈_a)`` is exact, not differentiated numerically. Its
derivatives with respect to ``z_p = (p, ṗ, p̈)`` (:meth:`PlatformKinematics.tangent`, for the
design's chain rule) follow by differentiating the same equations: ``∂q/∂p = G``,
``∂v/∂p = -J_U⁻¹ ∂(J v)/∂q G`` (rows ``U``; ``v`` held), ``∂v/∂ṗ = G``,
``∂a/∂p = -J_U⁻¹ [(∂(J a)/∂q + ∂γ/∂q) G + ∂γ/∂v ∂v/∂p]``, ``∂a/∂ṗ = -J_U⁻¹ ∂γ/∂v G``,
``∂a/∂p̈ = G``. The partial derivatives are compiled from the loop system's own SX expressions;
the solves with ``J_U`` are batched linear algebra.
"""

from __future__ import annotations

import dataclasses

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.dynamics.closure import LoopError, LoopSystem, loop_system
from ident.models.robot import Robot
from ident.motion.simulate import Reference, platform_indices
from ident.motion.trajectory import Multisine
from ident.runtime.compiled import BatchFunction


class PlatformKinematics:
    """Inverse kinematics of a platform robot and its exact derivatives (module docstring).

    The inverse kinematics is the forward kinematics of the same tree and loops with the roles
    exchanged: the platform's coordinates driven, every other free coordinate (the actuated
    joints included) passive (:func:`ident.dynamics.closure.loop_system` of that model, whose
    Newton continuation and motion maps are compiled). Its kept loop equations are those that
    determine the legs' joints from the platform's pose.

    Parameters
    ----------
    robot, loops
        A model written as a platform and legs, and its loop system.

    Raises
    ------
    ValueError
        The platform has not as many coordinates as the mechanism has degrees of freedom.
    ident.errors.ModelError
        The platform's pose does not determine the legs at the reference configuration.
    """

    def __init__(self, robot: Robot, loops: LoopSystem) -> None:
        self.loops = loops
        self.known = platform_indices(robot)
        if len(self.known) != len(loops.actuated):
            raise ValueError(f"{robot.source or robot.name}: the platform has {len(self.known)} coordinates "
                             f"({', '.join(robot.platform)}) for {len(loops.actuated)} actuated joints; task-space "
                             "motion needs as many")
        pose = set(robot.platform)
        swapped = dataclasses.replace(robot, platform=(), joints=tuple(
            dataclasses.replace(j, passive=j.name not in pose) if j.coupling is None else j for j in robot.joints))
        #: The loops with the platform's coordinates driven: forward kinematics = inverse kinematics.
        self.ik = loop_system(swapped)
        if tuple(self.ik.actuated) != self.known:
            raise ValueError(f"{robot.source or robot.name}: the platform's coordinates {list(robot.platform)} are not "
                             "in the order of the model's joints")
        self.unknown = list(self.ik.passive)
        self.act = [self.unknown.index(i) for i in loops.actuated]  # actuated among the unknowns
        ik = self.ik
        q, v, jac = ik.q, ik.v, ik.jacobian
        a = cs.SX.sym("a", ik.n_free)
        dense = cs.densify
        self._jac = BatchFunction(cs.Function("task_jacobian", [q], [dense(cs.vec(jac))]))
        second = cs.vertcat(cs.vec(cs.jacobian(cs.mtimes(jac, v), q)),
                            cs.vec(cs.jacobian(cs.mtimes(jac, a), q) + cs.jacobian(ik.gamma, q)),
                            cs.vec(cs.jacobian(ik.gamma, v)))
        self._second = BatchFunction(cs.Function("task_second", [q, v, a], [dense(second)]))

    @property
    def n_free(self) -> int:
        """Number of free coordinates."""
        return self.loops.n_free

    def _matrices(self, flat: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(N, n_p, n_free)`` matrices from rows of ``cs.vec`` (column by column) outputs."""
        return flat.reshape(len(flat), self.n_free, -1).transpose(0, 2, 1)

    def positions(self, p: NDArray[np.float64], start: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Free coordinates ``(N, n_free)`` along platform coordinates ``p`` ``(N, n)``, continued
        from ``start`` (default the reference configuration).

        Raises
        ------
        ident.dynamics.closure.LoopError
            The platform leaves the workspace, or a leg is singular (the message names the sample).
        """
        return self.ik.positions(p, self.loops.home if start is None else start)

    def follow(self, p: NDArray[np.float64], start: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Free coordinates at ``p`` ``(N, n)``, each continued from its own ``start`` ``(N, n_free)``,
        and which were reached (:meth:`ident.dynamics.closure.LoopSystem.follow`)."""
        return self.ik.follow(p, start)

    def motion(self, q: NDArray[np.float64], dp: NDArray[np.float64], ddp: NDArray[np.float64],
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Free velocities and accelerations ``(N, n_free)`` of solved configurations ``q`` whose
        platform moves with ``dp``, ``ddp``."""
        return self.ik.motion(q, dp, ddp)[1:]

    def tangent(self, q: NDArray[np.float64], v: NDArray[np.float64], a: NDArray[np.float64]) -> NDArray[np.float64]:
        """``∂(q_a, q̇_a, q̈_a)/∂(p, ṗ, p̈)`` ``(N, 3 n_a, 3 n)`` at solved motions ``(q, v, a)``."""
        n, n_k = len(q), len(self.known)
        jac = self._matrices(self._jac(np.ascontiguousarray(q)))
        j_u, j_k = jac[:, :, self.unknown], jac[:, :, list(self.known)]
        size = self.n_free * len(self.unknown)
        out = self._second(*(np.ascontiguousarray(x) for x in (q, v, a)))
        jv_q, ja_q, g_v = (self._matrices(out[:, i * size : (i + 1) * size]) for i in range(3))
        g = np.zeros((n, self.n_free, n_k))
        g[:, list(self.known), :] = np.eye(n_k)
        g[:, self.unknown, :] = -np.linalg.solve(j_u, j_k)
        dv_dp = -np.linalg.solve(j_u, jv_q @ g)  # rows U (rows K are zero)
        dv_dp_full = np.zeros_like(g)
        dv_dp_full[:, self.unknown] = dv_dp
        da_dp = -np.linalg.solve(j_u, ja_q @ g + g_v @ dv_dp_full)
        da_ddp = -np.linalg.solve(j_u, g_v @ g)
        g_a = g[:, [self.unknown[i] for i in self.act]]
        zero = np.zeros_like(g_a)
        return np.concatenate([np.concatenate([g_a, zero, zero], axis=2),
                               np.concatenate([dv_dp[:, self.act], g_a, zero], axis=2),
                               np.concatenate([da_dp[:, self.act], da_ddp[:, self.act], g_a], axis=2)], axis=1)

    def actuated(self, traj: Multisine, t: NDArray[np.float64], start: NDArray[np.float64] | None = None,
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Actuated ``q, dq, ddq`` ``(N, n_a)`` of a platform multisine at times ``t`` (positions
        continued from ``start``, default the reference configuration).

        Raises
        ------
        ident.dynamics.closure.LoopError
            The platform leaves the workspace.
        """
        p, dp, ddp = traj.evaluate(t)
        q = self.positions(p, start)
        v, a = self.motion(q, dp, ddp)
        act = list(self.loops.actuated)
        return q[:, act], v[:, act], a[:, act]

    def reference(self, traj: Multisine, duration: float, rate_hz: float) -> Reference:
        """``t -> (q, dq, ddq)`` of the actuated joints along a platform multisine: positions solved
        at ``rate_hz`` over ``duration`` (continued from the reference configuration) start one
        Newton solve at each requested time, whose velocities and accelerations are exact.

        Raises
        ------
        ident.dynamics.closure.LoopError
            The platform leaves the workspace (the message names the sample).
        """
        grid = np.arange(int(np.ceil(duration * rate_hz)) + 2) / rate_hz
        solved = self.positions(traj.evaluate(grid)[0])
        act = list(self.loops.actuated)

        def reference(times: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
            times = np.asarray(times, dtype=float)
            p, dp, ddp = traj.evaluate(times)
            near = solved[np.clip(np.rint(times * rate_hz).astype(np.intp), 0, len(solved) - 1)]
            q, ok = self.follow(p, near)
            if not ok.all():
                k = int(np.flatnonzero(~ok)[0])
                raise LoopError(f"t = {times[k]:.6g} s: the platform pose {np.round(p[k], 6).tolist()} cannot be "
                                "reached from the nearest solved sample; the motion leaves the workspace")
            v, a = self.motion(q, dp, ddp)
            return q[:, act], v[:, act], a[:, act]

        return reference
