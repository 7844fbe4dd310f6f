"""The design problem on the optimisation grid: objective, constraints and their exact derivatives.

The decision vector ``x`` holds, per joint, the multisine's ``q0``, ``a_l`` and ``b_l`` scaled to
order one. On the grid ``t_k`` the samples ``z_k = (q_k, dq_k, ddq_k)`` are linear in ``x``
(:class:`Basis`), so every derivative is a per-point derivative pulled back through that linear
map. The per-point work (base regressor, joint torques, collision-sphere centres, tool speed,
their Jacobians with respect to ``z_k``, and the objective's vector-Jacobian product through the
regressor) is generated from the model's own CasADi expressions and compiled to C
(:class:`ident.runtime.compiled.BatchFunction`); NumPy does the rest. Forward-mode AD through the whole
grid would instead propagate one direction per decision variable through every point.

Objective: :mod:`excitation.objective`, a function of the stacked base regressor ``W`` and the
torques on the grid.

Constraints: joint position, velocity and acceleration limits at every grid point (linear in
``x``: one sparse row each). The nonlinear limits are aggregated over the grid (and, for
collisions, over the spheres of a link) by a soft maximum
``smax(u) = max u + log(sum exp(beta (u - max u))) / beta`` of the normalised excess ``u`` (≤ 0
when the limit holds), which over-estimates the largest excess by at most ``log(n) / beta``;
each such row is ``-smax(u) ≥ 0`` (a few dozen dense rows instead of one per grid point).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.dynamics.base import BaseParameters
from ident.dynamics.kinematics import Spheres
from ident.dynamics.regressor import Regressor
from ident.runtime.compiled import BatchFunction

from excitation.collision import ACTIVE, CollisionPairs, Obstacle
from excitation.objective import objective_and_gradient, objective_value

if TYPE_CHECKING:
    from excitation.loops import LoopGrid

#: Sharpness of the soft maxima, per unit of each constraint's scale.
BETA = 200.0
#: Sharpness of the soft maxima of the joint limits, which are also linear rows at a few points
#: (chosen between 200 and 3000 by the condition numbers six starts of the KR15 cell reached).
JOINT_BETA = 1000.0
#: Scale of clearances in the soft maxima, m.
CLEARANCE_SCALE = 0.01
#: Grid points per harmonic (of one period) where the joint limits are also linear rows.
LINEAR_POINTS_PER_HARMONIC = 2


class PointFunctions:
    """Compiled per-point functions of the samples ``z = (q, dq, ddq)``: values, Jacobians and the
    objective's VJP.

    They are generated as functions of the regressor's batch inputs
    (:attr:`ident.dynamics.regressor.Regressor.batch_function`): ``z`` itself for a tree; for a closed
    chain the free coordinates, ``G`` and the free velocities and accelerations, from which
    ``loops`` (:class:`excitation.loops.LoopGrid`) solves the passive joints at the grid points
    and pulls the derivatives back to the actuated samples.

    Parameters
    ----------
    regressor, base
        The regressor and the base columns of ``W``.
    kinematics
        ``Function(q, dq) -> [centres (3, n_spheres), tool position, tool speed]`` of the free
        coordinates and their velocities.
    loops
        The closed chain's grid solver, ``None`` for a tree.
    """

    def __init__(self, regressor: Regressor, base: BaseParameters, kinematics: cs.Function,
                 loops: LoopGrid | None = None) -> None:
        dof, n_params = regressor.dof, len(regressor.columns)
        inputs = regressor.batch_function.sx_in()
        (row,) = regressor.batch_function.call(inputs)
        y = cs.reshape(row, n_params, dof).T  # the batch output is Y row by row
        x = cs.vertcat(*inputs)
        pos, vel = inputs[0], inputs[1 if loops is None else 2]
        yb = y[:, list(base.independent)]
        tau = cs.mtimes(y, cs.DM(regressor.nominal))
        centers, _, speed = kinematics.call([pos, vel])
        self.dof, self.r, self.n_spheres, self.loops = dof, yb.shape[1], centers.shape[1], loops
        self._values = BatchFunction(cs.Function("design_values", inputs,
                                                 [cs.densify(cs.vertcat(cs.vec(yb.T), tau, cs.vec(centers), speed))]))
        jac_tau = cs.jacobian(tau, x)
        jac_centers = cs.jacobian(cs.vec(centers), pos)
        jac_speed = cs.jacobian(speed, cs.vertcat(pos, vel))
        self._jacobians = BatchFunction(cs.Function("design_jacobians", inputs, [
            cs.densify(cs.vertcat(cs.vec(jac_tau.T), cs.vec(jac_centers.T), cs.vec(jac_speed.T)))]))
        gw, gt = cs.SX.sym("gw", yb.numel()), cs.SX.sym("gt", dof)
        self._vjp = BatchFunction(cs.Function("design_vjp", [*inputs, gw, gt], [
            cs.densify(cs.gradient(cs.dot(cs.vec(yb.T), gw) + cs.dot(tau, gt), x))]))
        self.sizes = [int(a.numel()) for a in inputs]

    def _inputs(self, z: tuple[NDArray[np.float64], ...]) -> tuple[NDArray[np.float64], ...] | None:
        """The batch inputs at the samples ``z``; ``None`` where the loops cannot be solved."""
        if self.loops is None:
            return z
        return self.loops.inputs() if self.loops.evaluate(z) else None

    def values(self, z: tuple[NDArray[np.float64], ...]) -> dict[str, NDArray[np.float64]] | None:
        """``W`` (K, dof, r), torques (K, dof), sphere centres (K, n_s, 3), tool speed (K,); for a
        closed chain also ``singularity`` (``log c_p``, K), ``passive`` (limited passive joints'
        positions, K x n) and ``cone`` (``1 - cos`` of the coned ball joints' angles, K x n). ``None`` when a loop cannot be solved at a grid point."""
        inputs = self._inputs(z)
        if inputs is None:
            return None
        out = self._values(*inputs)
        k, dof, r, n_s = len(out), self.dof, self.r, self.n_spheres
        sizes = np.cumsum([dof * r, dof, 3 * n_s])
        values = {"W": out[:, : sizes[0]].reshape(k, dof, r), "tau": out[:, sizes[0] : sizes[1]],
                  "centers": out[:, sizes[1] : sizes[2]].reshape(k, n_s, 3), "speed": out[:, -1]}
        if self.loops is not None:
            values["singularity"] = self.loops.singularity()[0]
            values["passive"] = self.loops.passive()[0]
            values["cone"] = self.loops.cones()[0]
        return values

    def jacobians(self, z: tuple[NDArray[np.float64], ...]) -> dict[str, NDArray[np.float64]]:
        """d tau/dz (K, dof, 3 dof), d centres/dq (K, n_s, 3, dof), d speed/d(q, dq) (K, 2 dof); for
        a closed chain also d singularity/dq (K, dof), d passive/dq and d cone/dq (K, n, dof). Call after
        :meth:`values` at the same ``z``."""
        inputs = self._inputs(z)
        assert inputs is not None, "jacobians of samples the loops cannot solve"
        out = self._jacobians(*inputs)
        k, dof, n_s = len(out), self.dof, self.n_spheres
        n_in, n_pos = sum(self.sizes), self.sizes[0]
        sizes = np.cumsum([dof * n_in, 3 * n_s * n_pos])
        tau = out[:, : sizes[0]].reshape(k, dof, n_in)
        centers = out[:, sizes[0] : sizes[1]].reshape(k, 3 * n_s, n_pos)
        speed = out[:, sizes[1] :]
        if self.loops is None:
            return {"tau": tau, "centers": centers.reshape(k, n_s, 3, dof), "speed": speed}
        n_f = n_pos
        grad_speed = np.zeros((k, 1, n_in))
        grad_speed[:, 0, :n_f] = speed[:, :n_f]
        grad_speed[:, 0, self.sizes[0] + self.sizes[1] : self.sizes[0] + self.sizes[1] + n_f] = speed[:, n_f:]
        return {"tau": self.loops.pull(tau),
                "centers": self.loops.positions(centers).reshape(k, n_s, 3, dof),
                "speed": self.loops.pull(grad_speed)[:, 0, : 2 * dof],
                "singularity": self.loops.singularity()[1], "passive": self.loops.passive()[1],
                "cone": self.loops.cones()[1]}

    def vjp(self, z: tuple[NDArray[np.float64], ...], g_w: NDArray[np.float64], g_tau: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per point, the gradient with respect to ``z_k`` of ``<g_w[k], W_k> + <g_tau[k], tau_k>``, (K, 3 dof)."""
        inputs = self._inputs(z)
        assert inputs is not None, "gradient at samples the loops cannot solve"
        grad = self._vjp(*inputs, g_w.reshape(len(g_w), -1), g_tau)
        return grad if self.loops is None else self.loops.pull(grad[:, None])[:, 0]


class Basis:
    """The linear map from the scaled decision vector to ``q, dq, ddq`` on a grid.

    Per joint ``j`` the coefficients are ``U_j = (q0_j, a_j1..a_jL, b_j1..b_jL) = X_j * scale_j``
    with ``X_j`` read from ``x`` (``x[:dof]`` the ``q0``, then ``a`` and ``b`` harmonic-major).
    """

    #: The samples are linear in ``x``: the joint limits are also linear rows
    #: (:class:`excitation.task_space.TaskBasis` is the other kind).
    linear = True

    def __init__(self, times: NDArray[np.float64], frequency: float, harmonics: int, mid: NDArray[np.float64],
                 half: NDArray[np.float64], velocity: NDArray[np.float64]) -> None:
        dof, L = len(mid), harmonics
        wl = 2 * np.pi * frequency * np.arange(1, L + 1)
        s, c = np.sin(np.outer(times, wl)), np.cos(np.outer(times, wl))
        one, zero = np.ones((len(times), 1)), np.zeros((len(times), 1))
        self.phi = (np.hstack([one, s / wl, -c / wl]), np.hstack([zero, c, s]), np.hstack([zero, -wl * s, wl * c]))
        self.scale = np.hstack([half[:, None], np.repeat(velocity[:, None], 2 * L, axis=1)])
        self.mid, self.wl = mid, wl
        j = np.arange(dof)[:, None]
        lag = np.arange(L)[None, :]
        self.index = np.hstack([j, dof + lag * dof + j, dof * (1 + L) + lag * dof + j])
        self.size = dof * (1 + 2 * L)

    def box(self, half: NDArray[np.float64], velocity: NDArray[np.float64],
            acceleration: NDArray[np.float64]) -> NDArray[np.float64]:
        """Bounds on ``|x|`` implied by the limits: a Fourier coefficient of a signal is at most its
        peak, so ``|q0 - mid| <= half``, ``|a_l|, |b_l| <= min(vel, acc / (w l), half w l)``."""
        wl = self.wl[None, :]
        peak = np.minimum(np.minimum(velocity[:, None], acceleration[:, None] / wl), half[:, None] * wl)
        bound = np.hstack([np.ones((len(half), 1)), np.tile(peak / velocity[:, None], 2)])
        out = np.empty(self.size)
        out[self.index] = bound
        return out

    def coefficients(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """``U`` (dof, 1 + 2L) from ``x``."""
        return np.asarray(x, dtype=float)[self.index] * self.scale

    def samples(self, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``q, dq, ddq`` on the grid, each (K, dof)."""
        u = self.coefficients(x)
        q, dq, ddq = (phi @ u.T for phi in self.phi)
        return q + self.mid, dq, ddq

    def pullback(self, g: NDArray[np.float64]) -> NDArray[np.float64]:
        """Gradient with respect to ``x`` from the gradient ``g`` (K, 3 dof) with respect to the samples."""
        dof = len(self.mid)
        gu = sum(g[:, k * dof : (k + 1) * dof].T @ phi for k, phi in enumerate(self.phi))
        out = np.empty(self.size)
        out[self.index] = gu * self.scale
        return out

    def pullback_rows(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        """Jacobian (rows, n) with respect to ``x`` from ``a`` (K, rows, 3 dof), the rows' derivatives
        with respect to the samples."""
        dof = len(self.mid)
        ju = sum(np.einsum("krj,km->rjm", a[..., k * dof : (k + 1) * dof], phi) for k, phi in enumerate(self.phi))
        out = np.empty((a.shape[1], self.size))
        out[:, self.index] = ju * self.scale
        return out


@dataclass
class Bounds:
    """The limits the optimisation enforces (tightened between re-solves), SI units; for a closed
    chain also the lowest singularity measure ``c`` (:mod:`excitation.loops`; 0: not constrained),
    the position ranges of the passive joints with limits and the ball joints' cones (the largest
    ``1 - cos`` of their angles)."""

    qlo: NDArray[np.float64]
    qhi: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    torque: NDArray[np.float64]
    tool_speed: float | None
    clearance: NDArray[np.float64]
    self_clearance: float
    singularity: float = 0.0
    passive_lo: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    passive_hi: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    cone: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def copy(self) -> Bounds:
        """An independent copy."""
        return Bounds(self.qlo.copy(), self.qhi.copy(), self.velocity.copy(), self.acceleration.copy(),
                      self.torque.copy(), self.tool_speed, self.clearance.copy(), self.self_clearance,
                      self.singularity, self.passive_lo.copy(), self.passive_hi.copy(), self.cone.copy())


@dataclass(frozen=True)
class _Group:
    """Rows of one kind: normalised excess ``u`` (K, E), first element of each row, ``du/dz``
    (K, E, 3 dof) computed on demand, and the unit of the rows (``-scale * smax(u)``)."""

    kind: str
    u: NDArray[np.float64]
    starts: NDArray[np.int64]
    du: Callable[[], NDArray[np.float64]]
    scale: float = 1.0
    beta: float = BETA


class GridProblem:
    """Objective and constraints of a design on the optimisation grid, with exact derivatives.

    Parameters
    ----------
    points, basis
        Per-point functions and the grid's map from the decision vector to the samples
        (:class:`Basis`, or :class:`excitation.task_space.TaskBasis`: no linear joint-limit rows).
    bounds
        The enforced limits (mutable: :attr:`bounds` may be replaced between solves).
    scales
        Each limit's original value (``Bounds`` of the model), the normalisation of the rows.
    spheres, pairs
        Collision spheres and the pairs to constrain (only :data:`~excitation.collision.ACTIVE`).
    criterion, sigma_weight, weights
        ``"cond"`` or ``"logdet"``; weight of the σ term and ``1/|beta_i|`` per base parameter.
    rest
        Start (and, by periodicity, end) at rest at this configuration: equality rows
        ``q(0) = rest, dq(0) = 0, ddq(0) = 0`` after the inequality rows.
    probe
        A decision vector where the problem can be evaluated (default zeros; for a closed chain a
        reachable motion), evaluated once for the structure of the rows.

    Where the loops of a closed chain cannot be solved at a grid point, every value is NaN, which
    IPOPT treats as an evaluation error: it shortens the step.
    """

    def __init__(self, points: PointFunctions, basis: Basis, bounds: Bounds, scales: Bounds, spheres: Spheres,
                 pairs: CollisionPairs, criterion: str, sigma_weight: float, weights: NDArray[np.float64],
                 rest: NDArray[np.float64] | None = None, probe: NDArray[np.float64] | None = None) -> None:
        self.points, self.basis, self.bounds, self.scales = points, basis, bounds, scales
        self.spheres, self.pairs = spheres, pairs
        self.criterion, self.sigma_weight, self.weights = criterion, sigma_weight, weights
        self._cache: dict[str, object] = {}
        link = np.asarray(spheres.link)
        self._obstacle_spheres = [np.flatnonzero(state == ACTIVE) for state in pairs.obstacle_state]
        active = pairs.self_pairs[pairs.self_state == ACTIVE]
        la, lb = link[active[:, 0]], link[active[:, 1]]
        order = np.lexsort((lb, la))
        self._self_pairs = active[order]
        self._self_links = np.column_stack([la[order], lb[order]])
        dof = points.dof
        self._equality_rows, self._equality_target = np.zeros((0, basis.size)), np.zeros(0)
        if rest is not None:  # grid point 0 is t = 0
            rows = np.zeros((3, dof, basis.size))
            for slot, phi in enumerate(basis.phi):
                for j in range(dof):
                    rows[slot, j, basis.index[j]] = phi[0] * basis.scale[j]
            self._equality_rows = rows.reshape(3 * dof, -1)
            self._equality_target = np.concatenate([np.asarray(rest, dtype=float) - basis.mid, np.zeros(2 * dof)])
        self.equalities = len(self._equality_target)
        self._step = max(1, len(basis.phi[0]) // (LINEAR_POINTS_PER_HARMONIC * ((basis.scale.shape[1] - 1) // 2)))
        self._linear_rows = self._joint_limit_rows() if basis.linear else np.zeros((0, basis.size))
        state = self._at(np.zeros(basis.size) if probe is None else probe)
        if state["failed"]:
            raise ValueError("the probe of the design problem's structure is not reachable")
        groups = self._groups(state)
        k = len(basis.phi[0][:: self._step]) if basis.linear else 0
        self.kinds = [kind for kind in ("position", "velocity", "acceleration") for _ in range(2 * k * dof)]
        self.kinds += [g.kind for g in groups for _ in g.starts]
        self.kinds += [f"start {name}" for name in ("position", "velocity", "acceleration") for _ in range(dof if rest is not None else 0)]
        #: Structural non-zeros of :meth:`jacobian`: the joint-limit and start rows of a joint
        #: depend on that joint's coefficients only.
        self.pattern = np.ones((len(self.kinds), basis.size), dtype=bool)
        own = np.zeros((dof, basis.size), dtype=bool)
        for j in range(dof):
            own[j, basis.index[j]] = True
        n_lin = len(self._linear_rows)
        self.pattern[:n_lin] = np.tile(own, (n_lin // dof, 1))
        if self.equalities:
            self.pattern[-self.equalities :] = np.tile(own, (3, 1))

    def _joint_limit_rows(self) -> NDArray[np.float64]:
        """Position, velocity and acceleration limits at every grid point, linear in ``x``:
        rows (slot, upper/lower, k, joint), each ``(upper - z) / scale`` or ``(z - lower) / scale``."""
        basis, dof = self.basis, self.points.dof
        blocks = []
        for slot, scale in enumerate(self._limit_scales()):
            phi = basis.phi[slot][:: self._step]
            rows = np.zeros((len(phi), dof, basis.size))
            for j in range(dof):
                rows[:, j, basis.index[j]] = phi * basis.scale[j] / scale[j]
            rows = rows.reshape(-1, basis.size)
            blocks += [-rows, rows]
        return np.vstack(blocks)

    def _limit_scales(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        s = self.scales
        return (s.qhi - s.qlo) / 2, s.velocity, s.acceleration

    def _linear_offset(self) -> NDArray[np.float64]:
        """The constant part of the joint-limit rows under the current bounds."""
        if not self.basis.linear:
            return np.zeros(0)
        b, k = self.bounds, len(self.basis.phi[0][:: self._step])
        mids = (self.basis.mid, 0.0, 0.0)
        limits = ((b.qlo, b.qhi), (-b.velocity, b.velocity), (-b.acceleration, b.acceleration))
        out = []
        for (lower, upper), mid, scale in zip(limits, mids, self._limit_scales()):
            out += [np.tile((upper - mid) / scale, k), np.tile((mid - lower) / scale, k)]
        return np.concatenate(out)

    def __getstate__(self) -> dict[str, object]:
        state = dict(self.__dict__)
        state["_cache"] = {}  # values at the last x, with closures: recomputed on demand
        return state

    # -- evaluation at x -----------------------------------------------------------------------
    def _at(self, x: NDArray[np.float64]) -> dict[str, object]:
        key = np.asarray(x, dtype=float).tobytes()
        if self._cache.get("key") != key:
            z = self.basis.samples(x)
            values = None if z is None else self.points.values(z)
            self._cache = {"key": key, "z": z, "failed": values is None, **(values or {})}
        return self._cache

    def _jac_at(self, state: dict[str, object]) -> dict[str, NDArray[np.float64]]:
        if "jac" not in state:
            state["jac"] = self.points.jacobians(state["z"])  # type: ignore[arg-type]
        return state["jac"]  # type: ignore[return-value]

    def objective(self, x: NDArray[np.float64]) -> float:
        """The objective at ``x``."""
        state = self._at(x)
        if state["failed"]:
            return float("nan")
        if "f" not in state:
            state["f"] = objective_value(state["W"], state["tau"], self.criterion, self.sigma_weight, self.weights)  # type: ignore[arg-type]
        return float(state["f"])  # type: ignore[arg-type]

    def gradient(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The objective's gradient with respect to ``x``."""
        state = self._at(x)
        if state["failed"]:
            return np.full(self.basis.size, np.nan)
        if "grad" not in state:
            state["f"], g_w, g_tau = objective_and_gradient(state["W"], state["tau"], self.criterion,  # type: ignore[arg-type]
                                                            self.sigma_weight, self.weights)
            state["grad"] = self.basis.pullback(self.points.vjp(state["z"], g_w, g_tau))  # type: ignore[arg-type]
        return state["grad"]  # type: ignore[return-value]

    def constraints(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Constraint rows at ``x`` (each ≥ 0 when its limit holds; equality rows last, = 0)."""
        state = self._at(x)
        if state["failed"]:
            return np.full(len(self.kinds), np.nan)
        if "g" not in state:
            rows = [-g.scale * _soft_max(g.u, g.starts, g.beta)[0] for g in self._groups_at(state)]
            state["g"] = np.concatenate([self._linear_rows @ x + self._linear_offset(), *rows,
                                         self._equality_rows @ x - self._equality_target])
        return state["g"]  # type: ignore[return-value]

    def jacobian(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Jacobian (rows, n) of :meth:`constraints`."""
        state = self._at(x)
        if state["failed"]:
            return np.full((len(self.kinds), self.basis.size), np.nan)
        if "J" not in state:
            blocks = []
            for g in self._groups_at(state):
                _, w = _soft_max(g.u, g.starts, g.beta)
                blocks.append(-g.scale * np.add.reduceat(w[..., None] * g.du(), g.starts, axis=1))
            nonlinear = (self.basis.pullback_rows(np.concatenate(blocks, axis=1)) if blocks
                         else np.zeros((0, self.basis.size)))
            state["J"] = np.vstack([self._linear_rows, nonlinear, self._equality_rows])
        return state["J"]  # type: ignore[return-value]

    def _groups_at(self, state: dict[str, object]) -> list[_Group]:
        if "groups" not in state:
            state["groups"] = self._groups(state)
        return state["groups"]  # type: ignore[return-value]

    # -- constraint rows -----------------------------------------------------------------------
    def _groups(self, state: dict[str, object]) -> list[_Group]:
        b, s, dof = self.bounds, self.scales, self.points.dof
        q, dq, ddq = state["z"]  # type: ignore[misc]
        k = len(q)
        half = (s.qhi - s.qlo) / 2
        eye = np.eye(3 * dof)
        one_row = np.arange(2 * dof)

        def joint_rows(kind: str, slot: int, upper: NDArray[np.float64], lower: NDArray[np.float64],
                       scale: NDArray[np.float64], values: NDArray[np.float64]) -> _Group:
            u = np.hstack([(values - upper) / scale, (lower - values) / scale])
            sign = np.concatenate([1 / scale, -1 / scale])
            du = eye[slot * dof : (slot + 1) * dof][np.tile(np.arange(dof), 2)] * sign[:, None]
            return _Group(kind, u, one_row, lambda: np.broadcast_to(du, (k, *du.shape)), beta=JOINT_BETA)

        groups = [joint_rows("position", 0, b.qhi, b.qlo, half, q),
                  joint_rows("velocity", 1, b.velocity, -b.velocity, s.velocity, dq),
                  joint_rows("acceleration", 2, b.acceleration, -b.acceleration, s.acceleration, ddq)]
        if "singularity" in state and b.singularity > 0:
            def du_singular() -> NDArray[np.float64]:
                return _pad(-self._jac_at(state)["singularity"][:, None, :], dof)
            groups.append(_Group("singularity", (np.log(b.singularity) - state["singularity"])[:, None],  # type: ignore[operator]
                                 np.zeros(1, dtype=np.int64), du_singular))
        if len(s.passive_lo):
            p_half = (s.passive_hi - s.passive_lo) / 2
            p_scale = np.concatenate([p_half, p_half])
            passive = state["passive"]
            p_u = np.hstack([passive - b.passive_hi, b.passive_lo - passive]) / p_scale  # type: ignore[operator]

            def du_passive() -> NDArray[np.float64]:
                d = self._jac_at(state)["passive"]
                return _pad(np.concatenate([d, -d], axis=1) / p_scale[None, :, None], dof)
            groups.append(_Group("passive position", p_u, np.arange(len(p_scale)), du_passive, beta=JOINT_BETA))
        if len(s.cone):
            c_u = (state["cone"] - b.cone) / s.cone  # type: ignore[operator]

            def du_cone() -> NDArray[np.float64]:
                return _pad(self._jac_at(state)["cone"] / s.cone[None, :, None], dof)
            groups.append(_Group("cone", c_u, np.arange(len(s.cone)), du_cone, beta=JOINT_BETA))
        limited = np.flatnonzero(np.isfinite(s.torque))
        if len(limited):
            tau = state["tau"][:, limited]  # type: ignore[index]
            scale = np.concatenate([s.torque[limited], s.torque[limited]])
            u = np.hstack([tau - b.torque[limited], -tau - b.torque[limited]]) / scale
            sign = np.concatenate([np.ones(len(limited)), -np.ones(len(limited))]) / scale

            def du_tau() -> NDArray[np.float64]:
                jt = self._jac_at(state)["tau"][:, np.concatenate([limited, limited])]
                return jt * sign[None, :, None]
            groups.append(_Group("torque", u, np.arange(2 * len(limited)), du_tau))
        if b.tool_speed is not None and s.tool_speed is not None:
            scale_v = s.tool_speed

            def du_speed() -> NDArray[np.float64]:
                js = self._jac_at(state)["speed"]
                return np.concatenate([js, np.zeros((k, dof))], axis=1)[:, None, :] / scale_v
            groups.append(_Group("tool speed", ((state["speed"] - b.tool_speed) / scale_v)[:, None],  # type: ignore[operator]
                                 np.zeros(1, dtype=np.int64), du_speed))
        centers = state["centers"]
        link = np.asarray(self.spheres.link)
        for o, idx in enumerate(self._obstacle_spheres):
            if not len(idx):
                continue
            points = centers[:, idx]  # type: ignore[index]
            obstacle = self.pairs.obstacles[o]
            u = (b.clearance[o] - (obstacle.distance(points) - self.spheres.radius[idx])) / CLEARANCE_SCALE
            starts = np.flatnonzero(np.r_[True, link[idx][1:] != link[idx][:-1]])

            def du_obstacle(points: NDArray[np.float64] = points, obstacle: Obstacle = obstacle,
                            idx: NDArray[np.int64] = idx) -> NDArray[np.float64]:
                grad = obstacle.distance_and_gradient(points)[1]
                jc = self._jac_at(state)["centers"][:, idx]
                return _pad(-np.einsum("kec,kecd->ked", grad, jc) / CLEARANCE_SCALE, dof)
            groups.append(_Group(f"clearance {self.pairs.obstacles[o].name}", u, starts, du_obstacle, CLEARANCE_SCALE))
        if len(self._self_pairs):
            a, c = self._self_pairs[:, 0], self._self_pairs[:, 1]
            diff = centers[:, a] - centers[:, c]  # type: ignore[index]
            gap = np.linalg.norm(diff, axis=-1)
            u = (b.self_clearance - (gap - self.spheres.radius[a] - self.spheres.radius[c])) / CLEARANCE_SCALE
            links = self._self_links
            starts = np.flatnonzero(np.r_[True, np.any(links[1:] != links[:-1], axis=1)])

            def du_self() -> NDArray[np.float64]:
                jc = self._jac_at(state)["centers"]
                normal = diff / np.maximum(gap, 1e-12)[..., None]
                return _pad(-np.einsum("kec,kecd->ked", normal, jc[:, a] - jc[:, c]) / CLEARANCE_SCALE, dof)
            groups.append(_Group("self-collision", u, starts, du_self, CLEARANCE_SCALE))
        return groups


def _pad(dq: NDArray[np.float64], dof: int) -> NDArray[np.float64]:
    """Derivatives with respect to ``q`` only, padded with zeros for ``dq`` and ``ddq``."""
    return np.concatenate([dq, np.zeros((*dq.shape[:2], 2 * dof))], axis=2)


def _soft_max(u: NDArray[np.float64], starts: NDArray[np.int64], beta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per row (elements ``starts[i]:starts[i+1]`` of axis 1, all grid points), the soft maximum
    of ``u`` and its weights (the derivative of the row's soft maximum with respect to ``u``)."""
    counts = np.diff(np.append(starts, u.shape[1]))
    row_of = np.repeat(np.arange(len(starts)), counts)
    top = np.maximum.reduceat(u.max(axis=0), starts)
    e = np.exp(beta * (u - top[row_of]))
    total = np.add.reduceat(e.sum(axis=0), starts)
    return top + np.log(total) / beta, e / total[row_of]
