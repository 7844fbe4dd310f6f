"""Closed kinematic chains: loop-closure constraints and the passive joints they determine.

A mechanism with loops (a parallel robot, a parallelogram arm) is described as a spanning tree of
its bodies (the model's joints) plus loop closures, or cut joints (:class:`ident.models.robot.Loop`):
pairs of frames on two bodies that must coincide. The tree's free coordinates ``q`` (joints that
are not linearly coupled) split into the actuated ones ``q_a`` and the passive ones ``q_p``; the
loops give ``m`` equations ``Φ(q) = 0``. With ``J = ∂Φ/∂q = [J_a, J_p]`` (``n_p`` independent
rows kept, chosen at the reference configuration):

* positions: ``q_p(q_a)`` by Newton's method on ``Φ(q_a, q_p) = 0``, continued along a log;
* velocities: ``q̇ = G q̇_a`` with ``G = [1; -J_p⁻¹ J_a]``, the admissible motions;
* accelerations: ``q̈ = G q̈_a + [0; -J_p⁻¹ γ]``, ``γ = (d/dt J) q̇``;
* dynamics: by the principle of virtual power (Jourdain; the book chapter on uniform model-based
  control of serial and parallel industrial robots, §3.1, eq. 25-26; "Enhancing tracking performances of parallel kinematic
  machines", eq. 1), the actuated-joint regressor is ``Y_a = Gᵀ Y_tree(q, q̇, q̈)``, with the tree's named columns, so the
  numerical base-parameter reduction finds the regroupings the loops add.

Everything is derived once as CasADi SX expressions from the model's own link poses
(:func:`ident.dynamics.newton_euler.link_pose`); the numeric paths compile those expressions to C
(:mod:`ident.runtime.compiled`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.errors import ModelError
from ident.runtime.compiled import BatchFunction
from ident.models.robot import Loop, LoopFrame, Robot
from ident.runtime.batch_newton import MotionBatch, NewtonBatch
from ident.dynamics.newton_euler import link_pose

#: A loop is closed when every constraint residual is below this (m or rad).
CLOSURE_TOL = 1e-12
#: A solve that ends above this residual has failed (the loop cannot close there).
FAIL_TOL = 1e-7
#: Newton iterations per solve.
MAX_ITER = 30
#: Below this Hadamard ratio |det J_p| / prod ||columns||, the passive joints are ill-determined.
SINGULAR = 1e-8
#: Largest step of the actuated coordinates between two solves of a continuation (rad or m).
CONTINUATION_STEP = 0.05
#: Most samples between the solves of a log that are continued one from the other (they are also placed wherever
#: the motion has moved by CONTINUATION_STEP); the samples between them start from an interpolation and are solved at once.
ANCHOR_EVERY = 1000


class LoopError(ValueError):
    """The loops cannot close, or close only near a singularity, for the given actuated positions."""


def tree_frames(robot: Robot, q_all: cs.SX) -> list[tuple[cs.SX, cs.SX]]:
    """Rotation and origin of every link frame in the base frame, from all joint positions."""
    frames: list[tuple[cs.SX, cs.SX]] = []
    for k, joint in enumerate(robot.joints):
        rot, pos = link_pose(joint, q_all[k])
        if joint.parent >= 0:
            r0, p0 = frames[joint.parent]
            rot, pos = cs.mtimes(r0, rot), p0 + cs.mtimes(r0, pos)
        frames.append((rot, pos))
    return frames


def _frame(frames: list[tuple[cs.SX, cs.SX]], frame: LoopFrame) -> tuple[cs.SX, cs.SX]:
    if frame.joint < 0:
        return cs.SX(frame.rotation), cs.SX(frame.translation)
    rot, pos = frames[frame.joint]
    return cs.mtimes(rot, cs.SX(frame.rotation)), pos + cs.mtimes(rot, cs.SX(frame.translation))


def cone_measure(loop: Loop, frames: list[tuple[cs.SX, cs.SX]]) -> cs.SX:
    """``1 - cos`` of the angle between the two directions of a loop's :class:`ident.models.robot.Cone`."""
    assert loop.cone is not None
    ra, _ = _frame(frames, loop.a)
    rb, _ = _frame(frames, loop.b)
    return 1 - cs.dot(cs.mtimes(ra, cs.SX(loop.cone.axis_a)), cs.mtimes(rb, cs.SX(loop.cone.axis_b)))


def loop_residual(loop: Loop, frames: list[tuple[cs.SX, cs.SX]]) -> cs.SX:
    """The constraint equations of one loop (zero when it is closed), in frame ``a``'s axes."""
    ra, pa = _frame(frames, loop.a)
    rb, pb = _frame(frames, loop.b)
    gap = cs.mtimes(ra.T, pb - pa)
    if loop.kind == "planar":
        return gap[:2]
    if loop.kind == "point":
        return gap
    rel = cs.mtimes(ra.T, rb)  # frame b's axes in frame a
    if loop.kind == "revolute":
        return cs.vertcat(gap, rel[0, 2], rel[1, 2])  # b's z axis along a's z axis
    return cs.vertcat(gap, (rel[2, 1] - rel[1, 2]) / 2, (rel[0, 2] - rel[2, 0]) / 2, (rel[1, 0] - rel[0, 1]) / 2)


@dataclass(frozen=True)
class LoopSystem:
    """Loop constraints of a robot in its free coordinates, and the motion maps they induce.

    The pieces are SX expressions of the free coordinates ``q`` (and a free-coordinate velocity
    ``v``), compiled for numeric batches; the solves with ``J_p`` are done numerically
    (:meth:`motion`) or, for optimisers, as CasADi linear-solve nodes (:meth:`motion_mx`).

    Attributes
    ----------
    robot
        The model.
    actuated, passive
        Indices of the actuated and passive joints among the free coordinates.
    rows
        The ``n_p`` independent constraint equations kept (indices into all equations).
    equation_loop
        For every equation, the name of its loop.
    home
        Free coordinates of the reference configuration, loops closed.
    q, v
        SX symbols: free-coordinate positions and velocities.
    phi
        Every loop equation at ``q`` (``m``).
    jacobian
        ``J`` of the kept equations (``n_p x n_free``).
    gamma
        ``(d/dt J) v`` at ``(q, v)``: the velocity-product term of the accelerations.
    cones
        ``1 - cos`` of the angle of every ball joint with a cone (:class:`ident.models.robot.Cone`), in
        the order of ``cone_loops``.
    cone_loops
        The loops with a cone.
    """

    robot: Robot
    actuated: tuple[int, ...]
    passive: tuple[int, ...]
    rows: tuple[int, ...]
    equation_loop: tuple[str, ...]
    home: NDArray[np.float64]
    q: cs.SX
    v: cs.SX
    phi: cs.SX
    jacobian: cs.SX
    gamma: cs.SX
    cones: cs.SX
    cone_loops: tuple[Loop, ...]
    _newton: BatchFunction = field(repr=False, compare=False)
    _jacobian: BatchFunction = field(repr=False, compare=False)
    _gamma: BatchFunction = field(repr=False, compare=False)
    _compiled_newton: NewtonBatch = field(repr=False, compare=False)
    _compiled_motion: MotionBatch = field(repr=False, compare=False)
    _cones: BatchFunction = field(repr=False, compare=False)
    solver_functions = property(lambda s: (s._compiled_newton.function, s._compiled_motion.jacobian, s._compiled_motion.gamma),
                                doc="The compiled solvers' CasADi functions (Newton's F(q_p, q_a), vec J(q), γ(q, v)), for other C drivers.")

    @property
    def n_free(self) -> int:
        """Number of free coordinates."""
        return len(self.actuated) + len(self.passive)

    def cone_angles(self, q_free: NDArray[np.float64]) -> NDArray[np.float64]:
        """Angles (rad) of the ball joints with a cone ``(N, n_cones)`` at free coordinates ``q_free``."""
        q_free = np.ascontiguousarray(np.atleast_2d(q_free), dtype=float)
        return np.arccos(np.clip(1.0 - self._cones(q_free), -1.0, 1.0))

    def motion(self, q_free: NDArray[np.float64], dq_a: NDArray[np.float64], ddq_a: NDArray[np.float64],
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``G`` ``(N, n_free, n_a)``, free velocities and accelerations ``(N, n_free)`` of solved
        configurations ``q_free`` moving with actuated velocities and accelerations ``dq_a, ddq_a``."""
        compiled = self._compiled_motion(q_free, dq_a, ddq_a)
        if compiled is not None:
            return compiled
        (n, n_a, n_p), act, pas = (len(q_free), len(self.actuated), len(self.passive)), list(self.actuated), list(self.passive)
        g = np.zeros((n, self.n_free, n_a))
        g[:, act, :] = np.eye(n_a)
        dq, ddq = np.empty((n, self.n_free)), np.empty((n, self.n_free))
        dq[:, act], ddq[:, act] = dq_a, ddq_a
        if not n_p:
            return g, dq, ddq
        jac = self._jacobian(np.ascontiguousarray(q_free)).reshape(n, self.n_free, n_p).transpose(0, 2, 1)
        j_a, j_p = jac[:, :, act], jac[:, :, pas]
        g[:, pas, :] = -np.linalg.solve(j_p, j_a)
        dq[:, pas] = np.einsum("npa,na->np", g[:, pas, :], dq_a)
        gamma = self._gamma(np.ascontiguousarray(q_free), dq)
        rhs = np.einsum("npa,na->np", j_a, ddq_a) + gamma
        ddq[:, pas] = -np.linalg.solve(j_p, rhs[..., None])[..., 0]
        return g, dq, ddq

    def motion_mx(self, q_free: cs.MX, dq_a: cs.MX, ddq_a: cs.MX) -> tuple[cs.MX, cs.MX, cs.MX]:
        """:meth:`motion` as CasADi MX expressions (exact derivatives for optimisers)."""
        act, pas, n_a = list(self.actuated), list(self.passive), len(self.actuated)
        jac = cs.Function("J", [self.q], [self.jacobian])(q_free)
        g = cs.MX(self.n_free, n_a)
        g[act, :] = cs.MX.eye(n_a)
        dq, ddq = cs.MX(self.n_free, 1), cs.MX(self.n_free, 1)
        dq[act], ddq[act] = dq_a, ddq_a
        if pas:
            j_a, j_p = jac[:, act], jac[:, pas]
            g[pas, :] = -cs.solve(j_p, j_a)
            dq[pas] = cs.mtimes(g[pas, :], dq_a)
            gamma = cs.Function("gamma", [self.q, self.v], [self.gamma])(q_free, dq)
            ddq[pas] = -cs.solve(j_p, cs.mtimes(j_a, ddq_a) + gamma)
        return g, dq, ddq

    # -- numeric ------------------------------------------------------------------------------
    def newton(self, q_free: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Residuals ``(N, n_p)`` of the kept equations and ``J_p`` ``(N, n_p, n_p)`` at ``q_free``."""
        n_p = len(self.passive)
        out = self._newton(np.ascontiguousarray(q_free))
        # cs.vec flattens column by column: row k of the output holds J_p of sample k transposed
        return out[:, :n_p], out[:, n_p:].reshape(len(q_free), n_p, n_p).transpose(0, 2, 1)

    def residuals(self, q_free: NDArray[np.float64]) -> NDArray[np.float64]:
        """Every loop equation's residual at ``q_free`` ``(N, m)`` (also the dependent ones)."""
        f = cs.Function("phi", [self.q], [self.phi])
        return np.asarray(f.map(len(q_free))(np.asarray(q_free).T)).T.reshape(len(q_free), -1)

    def _split(self, known: tuple[int, ...] | None) -> tuple[list[int], list[int], str]:
        """Known and unknown free coordinates, and how messages name the known ones."""
        if known is None:
            return list(self.actuated), list(self.passive), "actuated positions"
        unknown = [i for i in range(self.n_free) if i not in set(known)]
        if len(unknown) != len(self.passive):
            raise ValueError(f"{len(known)} known coordinates; the mechanism needs {len(self.actuated)}")
        return list(known), unknown, "given positions"

    def _residual_and_jacobian(self, q: NDArray[np.float64], unknown: list[int]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        phi, jp = self.newton(q)
        if unknown == list(self.passive):
            return phi, jp
        n = len(q)
        jac = self._jacobian(np.ascontiguousarray(q)).reshape(n, self.n_free, len(self.passive)).transpose(0, 2, 1)
        return phi, jac[:, :, unknown]

    def solve(self, q_k: NDArray[np.float64], q_u: NDArray[np.float64], known: tuple[int, ...] | None = None,
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Newton's method for many samples at once.

        Parameters
        ----------
        q_k
            ``(N, n_a)`` known coordinates: the actuated positions (``known`` None, forward
            kinematics) or the free coordinates of indices ``known`` (e.g. a platform's pose:
            inverse kinematics).
        q_u
            ``(N, n_p)`` initial guesses of the others.
        known
            Indices of the known free coordinates (default: the actuated ones).

        Returns
        -------
        q_free, residual, conditioning
            Free coordinates ``(N, n_free)``, the largest residual per sample, and the Hadamard
            ratio of the unknowns' Jacobian per sample (``|det| / prod ||columns||``: 1
            well-conditioned, 0 singular).
        """
        k_idx, u_idx, _ = self._split(known)
        q = np.empty((len(q_k), self.n_free))
        q[:, k_idx] = q_k
        compiled = self._compiled_newton.solve(q_u, q_k, max_iter=MAX_ITER, tol=CLOSURE_TOL) if known is None else None
        if compiled is not None:
            q[:, u_idx] = compiled[0]
            return q, compiled[1], compiled[2]
        q[:, u_idx] = q_u
        active = np.arange(len(q))
        residual = np.full(len(q), np.inf)
        hadamard = np.ones(len(q))
        for iteration in range(MAX_ITER + 1):
            phi, jac = self._residual_and_jacobian(q[active], u_idx)
            res = np.max(np.abs(phi), axis=1) if phi.shape[1] else np.zeros(len(active))
            residual[active] = res
            moving = res > CLOSURE_TOL
            done = ~moving if iteration < MAX_ITER else np.ones(len(active), bool)
            hadamard[active[done]] = _hadamard(jac[done])
            if not moving.any() or iteration == MAX_ITER:
                break
            active, phi, jac = active[moving], phi[moving], jac[moving]
            try:
                step = np.linalg.solve(jac, phi[..., None])[..., 0]
            except np.linalg.LinAlgError:
                step = np.stack([np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(jac, phi)])
            limit = np.maximum(np.max(np.abs(step), axis=1, keepdims=True) / 0.5, 1.0)  # at most 0.5 rad/m a step
            q[np.ix_(active, u_idx)] -= step / limit
        return q, residual, hadamard

    def continued(self, q_k: NDArray[np.float64], start: NDArray[np.float64],
                  samples: NDArray[np.intp] | None = None, known: tuple[int, ...] | None = None) -> NDArray[np.float64]:
        """Solve sample after sample along the known coordinates ``q_k`` (see :meth:`solve`),
        from the free coordinates ``start`` (a solved configuration), in steps of at most
        :data:`CONTINUATION_STEP`, so that the solution follows the assembly mode of ``start``;
        ``samples`` numbers the rows in messages.

        Raises
        ------
        LoopError
            A sample cannot be solved (the message names it and the loop).
        """
        k_idx, u_idx, _ = self._split(known)
        out = np.empty((len(q_k), self.n_free))
        current = np.asarray(start, dtype=float).copy()
        for k, target in enumerate(q_k):
            origin = current[k_idx].copy()
            gap = target - origin
            steps = max(1, int(np.ceil(np.max(np.abs(gap)) / CONTINUATION_STEP)))
            for s in range(1, steps + 1):
                q, residual, hadamard = self.solve((origin + gap * s / steps)[None], current[u_idx][None], known)
                self.check(q, residual, hadamard, np.array([k if samples is None else samples[k]]), known)
                current = q[0]
            out[k] = current
        return out

    def positions(self, q_k: NDArray[np.float64], start: NDArray[np.float64] | None = None,
                  known: tuple[int, ...] | None = None) -> NDArray[np.float64]:
        """Free coordinates along a motion of the known coordinates ``(N, n_a)``: the actuated
        positions of a log, or (``known``) e.g. a platform's pose for inverse kinematics.

        Anchor samples (:func:`_anchors`: one per :data:`CONTINUATION_STEP` of motion) are
        continued from one to the next (the first from ``start``, default the reference
        configuration), which keeps the assembly mode; the samples between anchors start from a
        linear interpolation and are solved together.

        Raises
        ------
        LoopError
            The loops cannot close at a sample, or only near a singularity (the message names
            the first such sample, the loop and the residual).
        """
        q_k = np.atleast_2d(np.asarray(q_k, dtype=float))
        n = len(q_k)
        _, u_idx, _ = self._split(known)
        if n == 0:
            return np.zeros((0, self.n_free))
        if n == 1 and start is not None and known is None and self._near(q_k[0], start):
            # one sample next to a solved configuration (a simulation step): one solve from it
            q, residual, hadamard = self.solve(q_k, np.asarray(start, dtype=float)[None, u_idx])
            self.check(q, residual, hadamard, np.zeros(1, np.intp))
            return q
        anchors = _anchors(q_k)
        solved = self._chain(q_k, anchors, self.home if start is None else np.asarray(start, dtype=float), known)
        guess = (np.column_stack([np.interp(np.arange(n), anchors, solved[:, j]) for j in u_idx]) if u_idx
                 else np.zeros((n, 0)))
        q, residual, hadamard = self.solve(q_k, guess, known)
        self.check(q, residual, hadamard, np.arange(n), known)
        return q

    def _near(self, q_a: NDArray[np.float64], start: NDArray[np.float64]) -> bool:
        """Whether actuated positions ``q_a`` are within one :data:`CONTINUATION_STEP` of the
        solved configuration ``start``."""
        return bool(np.max(np.abs(q_a - np.asarray(start)[list(self.actuated)]), initial=0.0) <= CONTINUATION_STEP)

    def _chain(self, q_k: NDArray[np.float64], anchors: NDArray[np.intp], start: NDArray[np.float64],
               known: tuple[int, ...] | None) -> NDArray[np.float64]:
        """Free coordinates at the anchor samples, each continued from the one before (the first
        from ``start`` along a straight line in steps of :data:`CONTINUATION_STEP`): one call of
        the compiled chain when there is one, :meth:`continued` otherwise."""
        k_idx, u_idx, _ = self._split(known)
        if known is not None or not self._compiled_newton.compiled or not len(anchors):
            return self.continued(q_k[anchors], start, anchors, known)
        # from the start to every anchor in turn, in steps of at most CONTINUATION_STEP
        targets = np.vstack([start[k_idx][None], q_k[anchors]])
        jump = np.max(np.abs(np.diff(targets, axis=0)), axis=1)
        if not (np.isfinite(jump).all() and jump.sum() / CONTINUATION_STEP * self.n_free * 8 <= 2**30):  # ≤ 1 GiB of path
            raise LoopError(f"the actuated positions move by {jump.sum():.3g} between anchor samples: a diverged motion")
        steps = np.maximum(1, np.ceil(jump / CONTINUATION_STEP)).astype(int)
        path = np.vstack([targets[i] + (targets[i + 1] - targets[i]) * (np.arange(1, m + 1)[:, None] / m)
                          for i, m in enumerate(steps)])
        ends = np.cumsum(steps) - 1  # the rows of the path that are the anchors
        x, residual, hadamard = self._compiled_newton.solve(start[u_idx][None], path, chain=True, max_iter=MAX_ITER,
                                                            tol=CLOSURE_TOL)
        q = np.empty((len(path), self.n_free))
        q[:, k_idx], q[:, u_idx] = path, x
        self.check(q, residual, hadamard, np.repeat(anchors, steps), known)
        return q[ends]

    def check(self, q: NDArray[np.float64], residual: NDArray[np.float64], hadamard: NDArray[np.float64],
              samples: NDArray[np.intp], known: tuple[int, ...] | None = None) -> None:
        """Raise the LoopError of the first failed :meth:`solve` result (``samples`` numbers the rows)."""
        k_idx, _, what = self._split(known)
        bad = np.flatnonzero(residual > FAIL_TOL)
        if len(bad):
            k = int(bad[0])
            phi = self.residuals(q[k : k + 1])[0]
            loop = self.equation_loop[int(np.argmax(np.abs(phi)))]
            raise LoopError(f"sample {int(samples[k])}: loop '{loop}' does not close for the {what} "
                            f"{np.round(q[k, k_idx], 6).tolist()} (residual {residual[k]:.3g} after "
                            f"{MAX_ITER} Newton steps, {len(bad)} such samples); the motion leaves the workspace, "
                            "or the model's geometry does not match the robot")
        weak = np.flatnonzero(hadamard < SINGULAR)
        if len(weak):
            k = int(weak[0])
            raise LoopError(f"sample {int(samples[k])}: the mechanism is at or near a singularity (conditioning "
                            f"{hadamard[k]:.2g} < {SINGULAR:g}) for the {what} "
                            f"{np.round(q[k, k_idx], 6).tolist()}; the other joints are not "
                            f"determined there ({len(weak)} such samples)")

    def conditioning(self, q_free: NDArray[np.float64]) -> NDArray[np.float64]:
        """``σ_min / σ_max`` of the passive-joint Jacobian ``J_p`` ``(N,)`` at free coordinates
        ``q_free``, its rows and columns scaled to unit norm at the reference configuration (so
        that neither units nor the sizes of the passive coordinates matter): 1 for orthogonal
        columns, 0 at a singularity."""
        q_free = np.ascontiguousarray(np.atleast_2d(q_free), dtype=float)
        n, n_p, pas = len(q_free), len(self.passive), list(self.passive)
        if not n_p:
            return np.ones(n)
        ref = self._jacobian(self.home[None]).reshape(self.n_free, n_p).T[:, pas]
        rows, cols = 1.0 / np.linalg.norm(ref, axis=1), 1.0 / np.linalg.norm(ref, axis=0)
        jac = self._jacobian(q_free).reshape(n, self.n_free, n_p).transpose(0, 2, 1)[:, :, pas]
        sv = np.linalg.svd(jac * rows[None, :, None] * cols[None, None, :], compute_uv=False)
        return sv[:, -1] / sv[:, 0]

    def reachable(self, q_a: NDArray[np.float64], share: float, fraction: NDArray[np.float64],
                  ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Configurations near the reference one, on the way to actuated targets ``q_a`` ``(N, n_a)``.

        Each sample walks the straight line in actuated coordinates from the reference
        configuration towards its target, continued by Newton in steps of at most
        :data:`CONTINUATION_STEP` (all samples at once), as long as the loops close and the
        :meth:`conditioning` stays at least ``share`` times the reference configuration's; its
        result is the configuration ``fraction`` ``(N,)``, in (0, 1], of the way along the part
        of the line so walked (the first step for the smallest fractions).

        Returns
        -------
        q_free, reached
            Free coordinates ``(N, n_free)`` and which samples took at least one step (the
            others are the reference configuration).
        """
        act, pas = list(self.actuated), list(self.passive)
        n = len(q_a)
        origin = self.home[act]
        gap = np.asarray(q_a, dtype=float) - origin
        steps = max(1, int(np.ceil(np.max(np.abs(gap), initial=0.0) / CONTINUATION_STEP)))
        bound = share * float(self.conditioning(self.home[None])[0])
        path = np.tile(self.home, (steps + 1, n, 1))
        taken = np.zeros(n, np.intp)
        for s in range(1, steps + 1):
            idx = np.flatnonzero(taken == s - 1)
            if not len(idx):
                break
            q, residual, hadamard = self.solve(origin + gap[idx] * s / steps, path[s - 1][np.ix_(idx, pas)])
            good = (residual <= FAIL_TOL) & (hadamard >= SINGULAR)
            if good.any():
                good[good] = self.conditioning(q[good]) >= bound
            path[s, idx[good]] = q[good]
            taken[idx[good]] = s
        pick = np.clip(np.ceil(np.asarray(fraction, dtype=float) * taken), 1, None).astype(np.intp)
        return path[np.minimum(pick, taken), np.arange(n)], taken > 0

    def feasible(self, q_a: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Free coordinates of unrelated candidate configurations ``(N, n_a)``, each continued from
        the reference configuration along a straight line in actuated coordinates (all at once),
        and which of them could be reached without a failed solve or a singularity."""
        return self.follow(q_a, np.tile(self.home, (len(q_a), 1)))

    def follow(self, q_a: NDArray[np.float64], start: NDArray[np.float64],
               ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Free coordinates at actuated positions ``q_a`` ``(N, n_a)``, each continued from its own
        solved configuration ``start`` ``(N, n_free)`` along a straight line in actuated
        coordinates, in steps of at most :data:`CONTINUATION_STEP` (all samples at once), and
        which of them were reached without a failed solve or a singularity (the others keep the
        last configuration reached)."""
        act, pas = list(self.actuated), list(self.passive)
        origin = np.asarray(start, dtype=float)[:, act]
        gap = np.asarray(q_a, dtype=float) - origin
        steps = max(1, int(np.ceil(np.max(np.abs(gap), initial=0.0) / CONTINUATION_STEP)))
        out = np.array(start, dtype=float)
        ok = np.ones(len(gap), bool)
        for s in range(1, steps + 1):
            idx = np.flatnonzero(ok)
            q, residual, hadamard = self.solve(origin[idx] + gap[idx] * s / steps, out[np.ix_(idx, pas)])
            good = (residual <= FAIL_TOL) & (hadamard >= SINGULAR)
            ok[idx[~good]] = False
            out[idx[good]] = q[good]
        return out, ok


def _anchors(q: NDArray[np.float64]) -> NDArray[np.intp]:
    """Samples of a motion that are solved one after the other: the first, the last, and one
    each time the known coordinates have moved by :data:`CONTINUATION_STEP` since the previous
    anchor (at most :data:`ANCHOR_EVERY` samples apart)."""
    n = len(q)
    if n == 0:
        return np.zeros(0, np.intp)
    jumps = np.max(np.abs(np.diff(q, axis=0)), axis=1, initial=0.0)
    travel = np.concatenate([[0.0], np.cumsum(jumps)])
    steps = np.flatnonzero(np.diff(np.floor(travel / CONTINUATION_STEP)) > 0) + 1
    big = np.flatnonzero(jumps > CONTINUATION_STEP)  # a jump: both its ends are anchors (no interpolation across)
    return np.unique(np.r_[0, steps, big, big + 1, np.arange(0, n, ANCHOR_EVERY), n - 1])


def _hadamard(jp: NDArray[np.float64]) -> NDArray[np.float64]:
    if jp.shape[-1] == 0:
        return np.ones(len(jp))
    norms = np.prod(np.linalg.norm(jp, axis=1), axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(norms > 0, np.abs(np.linalg.det(jp)) / norms, 0.0)


def loop_system(robot: Robot, compile: bool = True) -> LoopSystem:
    """Derive the loop constraints of ``robot`` and check them at the reference configuration.

    Raises
    ------
    ModelError
        A loop cannot close at the reference configuration; the loops leave the mechanism with
        a different number of degrees of freedom than it has actuated joints; a passive joint
        is in no loop, or not determined by the actuated joints there.
    """
    where = robot.source or robot.name
    free = [j for j in robot.joints if j.free]
    act = tuple(i for i, j in enumerate(free) if j.actuated)
    pas = tuple(i for i, j in enumerate(free) if not j.actuated)
    n_f = len(free)
    q = cs.SX.sym("q", n_f)
    g, c = robot.coupling_matrix
    frames = tree_frames(robot, cs.mtimes(cs.SX(g), q) + cs.SX(c))
    residuals = [loop_residual(loop, frames) for loop in robot.loops]
    phi = cs.vertcat(*residuals)
    owner = tuple(loop.name for loop, r in zip(robot.loops, residuals) for _ in range(r.numel()))
    jac = cs.jacobian(phi, q)
    home = np.array([j.home for j in free], dtype=float)
    phi_f = cs.Function("phi", [q], [phi, jac])
    _check_structure(np.asarray(phi_f(home)[1]), act, pas, [free[i].name for i in pas], where, owner)
    home = _close_at_home(phi_f, home, act, pas, owner, where)
    rows = _independent_rows(np.asarray(phi_f(home)[1]), pas, [free[i].name for i in pas], where)
    js = jac[list(rows), :]
    v = cs.SX.sym("v", n_f)
    gamma = cs.jtimes(cs.mtimes(js, v), q, v)
    dense = cs.densify  # batch functions write every entry of their output
    step = dense(cs.vertcat(phi[list(rows)], cs.vec(js[:, list(pas)])))
    newton = cs.Function("loop_newton", [q], [step])
    q_p, q_a = cs.SX.sym("qp", len(pas)), cs.SX.sym("qa", len(act))
    q_split = cs.SX.zeros(n_f, 1)
    q_split[list(act)], q_split[list(pas)] = q_a, q_p
    split = cs.Function("loop_newton_split", [q_p, q_a], [cs.substitute(step, q, q_split)])
    jacobian = cs.Function("loop_jacobian", [q], [dense(cs.vec(js))])
    gamma_f = cs.Function("loop_gamma", [q, v], [dense(gamma)])
    coned = tuple(loop for loop in robot.loops if loop.cone is not None)
    cones = cs.vertcat(*[cone_measure(loop, frames) for loop in coned]) if coned else cs.SX(0, 1)
    return LoopSystem(robot, act, pas, rows, owner, home, q, v, phi, js, gamma, cones, coned,
                      BatchFunction(newton, compile=compile), BatchFunction(jacobian, compile=compile),
                      BatchFunction(gamma_f, compile=compile), NewtonBatch(split, compile=compile),
                      MotionBatch(jacobian, gamma_f, act, pas, compile=compile),
                      BatchFunction(cs.Function("loop_cones", [q], [dense(cones)]), compile=compile and bool(coned)))


def _close_at_home(phi_f: cs.Function, home: NDArray[np.float64], act: tuple[int, ...], pas: tuple[int, ...],
                   owner: tuple[str, ...], where: str) -> NDArray[np.float64]:
    """The reference configuration with its passive coordinates adjusted (Gauss–Newton) until
    every loop closes."""
    q = home.copy()
    pas_l = list(pas)
    for _ in range(4 * MAX_ITER):
        phi, jac = (np.asarray(x) for x in phi_f(q))
        phi = phi.ravel()
        if np.max(np.abs(phi), initial=0.0) < CLOSURE_TOL or not pas_l:
            break
        step = np.linalg.lstsq(jac[:, pas_l], phi, rcond=None)[0]
        q[pas_l] -= step / max(np.max(np.abs(step)) / 0.5, 1.0)
    phi = np.asarray(phi_f(q)[0]).ravel()
    if phi.size and np.max(np.abs(phi)) > FAIL_TOL:
        worst = int(np.argmax(np.abs(phi)))
        raise ModelError(f"{where}: loop '{owner[worst]}' cannot close at the reference configuration (residual "
                         f"{abs(phi[worst]):.3g} m or rad from the joints' home positions); check the loop's frames "
                         "and give the passive joints 'home' positions near a closed configuration")
    return q


def _check_structure(jac: NDArray[np.float64], act: tuple[int, ...], pas: tuple[int, ...], pas_names: list[str],
                     where: str, owner: tuple[str, ...]) -> None:
    """Passive joints that no loop constrains, and loops that leave the wrong number of degrees
    of freedom (from the constraint Jacobian near the reference configuration)."""
    tol = 1e-9 * max(np.abs(jac).max(initial=0.0), 1.0)
    j_p = jac[:, list(pas)]
    unconstrained = [name for name, col in zip(pas_names, j_p.T) if np.abs(col).max(initial=0.0) <= tol]
    if unconstrained:
        raise ModelError(f"{where}: passive joint(s) {unconstrained} are in no loop: no loop closure determines "
                         "them; add the loop that does, or make them actuated")
    rank = int(np.sum(np.linalg.svd(jac, compute_uv=False) > tol)) if jac.size else 0
    if jac.shape[1] - rank != len(act):
        raise ModelError(f"{where}: the loops leave the mechanism with {jac.shape[1] - rank} degrees of freedom "
                         f"at the reference configuration, but it has {len(act)} actuated joints; check the loops "
                         f"({sorted(set(owner))}) and which joints are passive")


def _independent_rows(jac: NDArray[np.float64], pas: tuple[int, ...], pas_names: list[str], where: str,
                      ) -> tuple[int, ...]:
    """The ``n_p`` equations that determine the passive joints at the (closed) reference
    configuration; the others are implied by them (e.g. the out-of-plane equations of a planar
    loop closed by a 3-D point)."""
    import scipy.linalg

    n_p = len(pas)
    tol = 1e-9 * max(np.abs(jac).max(initial=0.0), 1.0)
    _, r, piv = scipy.linalg.qr(jac[:, list(pas)].T, pivoting=True, mode="economic")
    rank = int(np.sum(np.abs(np.diag(r)) > tol)) if r.size else 0
    if rank < n_p:
        raise ModelError(f"{where}: the actuated joints do not determine the passive joints {pas_names} at the "
                         "reference configuration (a singular pose, or passive joints that can move freely); "
                         "choose other home positions or other actuated joints")
    return tuple(sorted(int(i) for i in piv[:n_p]))
