"""Excitation design: a multisine that minimises the condition number of the base regressor.

Decision variables: the multisine's ``q0``, ``a`` and ``b`` (:class:`ident.motion.trajectory.Multisine`),
scaled to order one (``--space platform``: those of a platform's coordinates, every joint by
inverse kinematics, :mod:`excitation.task_space`). The objective comes from the model's own
regressor (the one derivation of the dynamics), evaluated on a time grid over one period and
stacked into ``W`` (``K*dof x r``, the base columns ``ident fit`` will estimate). IPOPT minimises a smooth surrogate of
``log cond(W)``: with the singular values ``s_i`` of ``W``,

    f = (1/p) log sum s^2p + (1/p) log sum s^-2p   >=   2 log(s_max / s_min) = 2 log cond(W),

which tends to ``2 log cond(W)`` as ``p`` grows and, unlike log-det or Frobenius surrogates, acts on
the extreme singular values only (``--criterion logdet`` minimises ``-log det`` instead).

A well-conditioned ``W`` does not by itself give small *relative* standard deviations: cond
weighs a parameter of 1 kg·m² like one of 0.01 N·m and ignores how much of each joint's torque
a parameter explains, while the σ % column of the parameter table divides each σ by the
parameter's value. So the objective adds ``sigma_weight`` times the log of the predicted mean
relative standard deviation

    sum_i sqrt((F^-1)_ii) / |beta_i|,   F = sum_k W_k^T diag(1 / rms_j^2) W_k,

over the base parameters whose nominal value ``beta_i`` is not zero, ``F`` being the information
matrix of weighted least squares when each joint's torque error is proportional to its RMS
torque ``rms_j`` along the trajectory (what Gautier's weights estimate when model errors scale
with the load); it is computed from factors of the weighted ``W``, never from ``F`` itself. Since
``cond`` is minimal where its gradient vanishes, a moderate weight buys a large σ reduction for
little cond (``bench/design.py`` measures both). The true condition number is what is reported.

Constraints on the grid (:mod:`excitation.problem`): joint position, velocity and acceleration
limits, joint torques under the nominal parameters, the tool-point speed, the clearance of every
link (its collision spheres) to every obstacle box and to the floor, and between links
(self-collision), each aggregated over the grid by a conservative soft maximum. Collision pairs
that are in contact at every configuration within the limits are disabled and pairs that never
come close are skipped before solving (:mod:`excitation.collision`). After solving, everything is
checked exactly on a fine grid (default 1 kHz); a violated limit is tightened by the violation
and the problem solved again from the solution. Starts run in parallel processes
(:mod:`ident.runtime.processes`).

IPOPT's Hessian is its limited-memory approximation; with it the KKT tolerance is seldom met on
this non-convex problem, so a solve also ends when its best feasible objective (a log) has
improved by less than ``ftol`` over ``patience`` iterations, and the best feasible iterate is kept.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import casadi as cs
import numpy as np
import scipy.linalg
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from ident.dynamics.base import BaseParameters
from ident.dynamics.closure import LoopError
from ident.runtime import processes
from ident.runtime.compiled import BatchFunction
from ident.runtime.limits import cores, local_workers, require_memory
from ident.models.robot import Robot
from ident.dynamics.regressor import Regressor
from ident.motion.limit_check import ClosureLimits
from ident.motion.trajectory import Multisine

from ident.dynamics.kinematics import Spheres, collision_spheres, kinematics_function

from excitation.collision import (ACTIVE, SAMPLES, SKIP_DISTANCE, SKIPPED, CollisionPairs, screen_pairs,
                                  self_clearance)
from excitation.environment import Environment
from excitation.loops import LoopGrid
from excitation.objective import relative_weights
from excitation.problem import Basis, Bounds, GridProblem, PointFunctions
from excitation.results import Design, Margins, StartResult, solve_status
from excitation.settings import DesignError, DesignSettings
from excitation.solver import IpoptSolver
from excitation.starts import random_start
from excitation.task_space import Samples, TaskBasis
from excitation.tightening import tighten

#: Beyond this condition number a design is refused: the weakest base parameter's σ would be
#: 1e5 times the strongest's, so the limits leave too little motion for the chosen harmonics.
MAX_DESIGN_COND = 1e5


class Designer:
    """Builds and solves the design problem for one robot, environment and settings.

    Parameters
    ----------
    robot, regressor, base
        The model, its regressor and the base parameters to excite.
    env
        Obstacles and floor.
    settings
        Trajectory and solver settings.
    progress
        Called with one-line messages while solving (the CLI prints them).
    """

    def __init__(self, robot: Robot, regressor: Regressor, base: BaseParameters, env: Environment,
                 settings: DesignSettings, progress: Callable[[str], None] | None = None) -> None:
        self.robot, self.regressor, self.base, self.env, self.s = robot, regressor, base, env, settings
        self.progress = progress or (lambda _msg: None)
        self.dof = robot.dof
        # Per grid point: the base-regressor rows and their Jacobian with respect to (q, dq, ddq),
        # and the basis rows and joint-limit rows of the decision vector (1 + 2L per joint).
        width = 1 + 2 * settings.harmonics
        require_memory("--grid", settings.grid, 8 * (self.dof * base.count * (1 + 3 * self.dof) + 3 * width * (1 + self.dof)),
                       f"the design problem of {base.count} base parameters and {settings.harmonics} harmonics")
        self.loops = regressor.loops
        self.spheres: Spheres = collision_spheres(robot)
        self.kin = kinematics_function(robot, self.spheres)
        pos, vel, acc = robot.sampling_bounds()
        self.lo, self.hi = np.array(pos, dtype=float).T
        self.vel, self.acc = np.array(vel, dtype=float), np.array(acc, dtype=float)
        self.torque = np.array([j.limits.torque or np.inf for j in robot.actuated_joints])
        self.relative_weights = relative_weights(base.beta(regressor.nominal))
        centers, _, speed = self.kin.call(self.kin.sx_in())
        self._kin_batch = BatchFunction(cs.Function("kinflat", self.kin.sx_in(), [cs.densify(cs.vertcat(cs.vec(centers), speed))]))
        s = settings
        #: Closed chains: passive-joint limits, cones and the lowest singularity measure allowed
        #: (``settings.singularity`` times its value at the reference configuration), as ``ident simulate`` checks them.
        self.closure = ClosureLimits.of(self.loops, s.singularity)
        c = self.closure
        self.passive_names, self.passive_lo, self.passive_hi = c.passive_names, c.lo, c.hi
        self.cone_names, self.cone_max = c.cone_names, c.cone_max  # the ball joints' largest angles (rad)
        self.grid_loops = LoopGrid(self.loops, c.passive, s.grid) if self.loops is not None else None
        self.singularity_bound = c.bound
        self.pairs: CollisionPairs = screen_pairs(robot, self.spheres, env, self._centers, np.random.default_rng(settings.seed))
        self._check_static()
        mid, half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2
        self.basis: Basis | TaskBasis = Basis(np.arange(s.grid) / (s.grid * s.frequency), s.frequency, s.harmonics, mid,
                                              half, self.vel)
        #: ``--space platform``: the multisine on the platform's coordinates (:mod:`excitation.task_space`).
        self.platform = s.space == "platform"
        if self.platform:
            self.basis = TaskBasis(robot, self.loops, s, (half, self.vel, self.acc), self.grid_loops)
        self.names = tuple(robot.platform) if self.platform else robot.actuated_names
        n_obs = len(self.pairs.obstacles)
        self.scales = Bounds(self.lo, self.hi, self.vel, self.acc, self.torque, s.tool_speed,
                             np.full(n_obs, env.margin), env.self_margin, self.singularity_bound,
                             self.passive_lo, self.passive_hi, 1 - np.cos(self.cone_max))
        # A grid of K points per period under-samples the peaks of the L-th harmonic by at most
        # 1 - cos(pi L / K); start with limits tightened by that much so the fine grid agrees.
        shrink = float(np.cos(np.pi * s.harmonics / s.grid))
        p_mid, p_half = (self.passive_lo + self.passive_hi) / 2, (self.passive_hi - self.passive_lo) / 2
        self.initial_bounds = Bounds(mid - shrink * half, mid + shrink * half, shrink * self.vel, shrink * self.acc,
                                     self.torque.copy(), s.tool_speed, np.full(n_obs, env.margin), env.self_margin,
                                     self.singularity_bound, p_mid - shrink * p_half, p_mid + shrink * p_half,
                                     1 - np.cos(shrink * self.cone_max))
        self.points = PointFunctions(regressor, base, self.kin, self.grid_loops)
        self.problem = self._problem(self.pairs)

    def _problem(self, pairs: CollisionPairs) -> GridProblem:
        probe = None
        if self.loops is not None:  # a motion the loops can follow: at rest at the reference configuration
            home = self.basis.mid if self.platform else self.loops.home[list(self.loops.actuated)]
            zero = np.zeros((self.dof, self.s.harmonics))
            probe = self.pack(Multisine(self.names, self.s.frequency, home, zero, zero))
        return GridProblem(self.points, self.basis, self.initial_bounds.copy(), self.scales, self.spheres, pairs,
                           self.s.criterion, self.s.sigma_weight, self.relative_weights, self.s.rest, probe)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["progress"] = None  # callables of the caller stay in the caller's process
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.progress = lambda _msg: None

    # -- trajectories and decision vectors -----------------------------------------------------
    def unpack(self, x: NDArray[np.float64]) -> Multisine:
        """The multisine of a scaled decision vector."""
        u = self.basis.coefficients(x)
        L = self.s.harmonics
        return Multisine(self.names, self.s.frequency, self.basis.mid + u[:, 0], u[:, 1 : 1 + L], u[:, 1 + L :])

    def pack(self, traj: Multisine) -> NDArray[np.float64]:
        """The scaled decision vector of a multisine (inverse of :meth:`unpack`)."""
        u = np.hstack([(traj.q0 - self.basis.mid)[:, None], traj.a, traj.b])
        x = np.empty(self.basis.size)
        x[self.basis.index] = u / self.basis.scale
        return x

    # -- checks --------------------------------------------------------------------------------
    def _check_static(self) -> None:
        """Requests that no trajectory can satisfy, named before any solving."""
        if self.loops is not None:
            home = self.loops.home[list(self.passive_index)]
            bad = np.flatnonzero((home < self.passive_lo) | (home > self.passive_hi))
            if len(bad):
                j = bad[0]
                raise DesignError(f"{self.robot.source or self.robot.name}: passive joint {self.passive_names[j]} = "
                                  f"{home[j]:.4g} at the reference configuration is outside its position limits "
                                  f"[{self.passive_lo[j]:g}, {self.passive_hi[j]:g}]; fix its home or its limits")
            angles = self.loops.cone_angles(self.loops.home)[0]
            bad = np.flatnonzero(angles > self.cone_max)
            if len(bad):
                j = bad[0]
                raise DesignError(f"{self.robot.source or self.robot.name}: the ball joint of loop {self.cone_names[j]} is at "
                                  f"{angles[j]:.4g} rad at the reference configuration, outside its cone of "
                                  f"{self.cone_max[j]:g} rad; fix its home or its cone")
        if self.s.rest is not None:
            rest = np.asarray(self.s.rest, dtype=float)
            if rest.shape != (self.dof,):
                raise DesignError(f"--rest-at: {rest.size} values for {self.dof} joints {list(self.robot.actuated_names)}")
            bad = np.flatnonzero((rest < self.lo) | (rest > self.hi))
            if len(bad):
                j = bad[0]
                raise DesignError(f"start configuration {self.robot.actuated_names[j]} = {rest[j]:g} is outside its "
                                  f"position limits [{self.lo[j]:g}, {self.hi[j]:g}]")
            margins = self.margins_at(rest[None], np.zeros((1, self.dof)), np.zeros((1, self.dof)))
            name, value = margins.worst()
            if value < 0:
                raise DesignError(f"the start configuration already violates '{name}' by {-value:.4g}; "
                                  "choose another start pose or relax the limit")

    @property
    def passive_index(self) -> tuple[int, ...]:
        """Indices among the free coordinates of the passive joints with position limits."""
        return self.grid_loops.limited if self.grid_loops is not None else ()

    def _centers(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Collision-sphere centres (M, n_spheres, 3) at positions ``q`` (N, dof) of unrelated
        configurations (for a closed chain, of those reachable from the reference configuration)."""
        if self.loops is not None:
            q_free, ok = self.loops.feasible(q)
            q = q_free[ok]
        out = self._kin_batch(q, np.zeros_like(q))
        return out[:, : 3 * len(self.spheres.link)].reshape(len(q), -1, 3)

    def free_motion(self, q: NDArray[np.float64], dq: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Free coordinates and their velocities along a motion of the actuated joints (the same
        for a tree; for a closed chain the passive joints solved from the reference configuration).

        Raises
        ------
        ident.dynamics.closure.LoopError
            A loop does not close, or closes only near a singularity, along the motion.
        """
        if self.loops is None:
            return q, dq
        q_free = self.loops.positions(q)
        return q_free, self.loops.motion(q_free, dq, np.zeros_like(dq))[1]

    def _clearances(self, centers: NDArray[np.float64]) -> tuple[list[NDArray[np.float64]], NDArray[np.float64]]:
        """Clearance beyond the margin of every sphere to every obstacle, (N, n_spheres) each, and
        of every candidate self pair, (N, n_pairs)."""
        obstacles = [o.distance(centers) - self.spheres.radius - self.env.margin for o in self.pairs.obstacles]
        return obstacles, self_clearance(centers, self.spheres, self.pairs.self_pairs) - self.env.self_margin

    def margins_at(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64]) -> Margins:
        """Worst margin of every constraint over the given samples (exact, no soft maxima); the
        collision pairs disabled before solving are left out."""
        return self._margins(q, dq, ddq, self.pairs)[0]

    def _margins(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64],
                 pairs: CollisionPairs) -> tuple[Margins, Margins, tuple[list[NDArray[np.float64]], NDArray[np.float64]]]:
        """Margins over every pair not disabled, margins over the active pairs only, clearances.

        For a closed chain also the singularity margin (lowest ``c`` minus its bound) and the
        passive joints' position margin; where the loops cannot be solved along the samples
        (from the reference configuration, as ``ident simulate`` does) only the joint margins are
        computed, and the singularity margin is minus its bound (``c`` = 0 there)."""
        vals: dict[str, float] = {
            "position": float(np.min(np.minimum(q - self.lo, self.hi - q))),
            "velocity": float(np.min(self.vel - np.abs(dq))),
            "acceleration": float(np.min(self.acc - np.abs(ddq))),
        }
        try:
            q_free, v_free = self.free_motion(q, dq)
        except LoopError:
            vals["singularity"] = -self.singularity_bound
            none = Margins(vals)
            n_s = len(self.spheres.link)
            return none, none, ([np.zeros((0, n_s)) for _ in pairs.obstacles], np.zeros((0, len(pairs.self_pairs))))
        vals.update({kind: float(margin.min()) for kind, (_, margin) in self.closure.margins(q_free).items()})
        limited = np.isfinite(self.torque)
        if limited.any():
            tau = self.regressor.torques(q, dq, ddq, self.regressor.nominal)
            vals["torque"] = float(np.min(self.torque[limited] - np.abs(tau[:, limited])))
        out = self._kin_batch(q_free, v_free)
        if self.s.tool_speed is not None:
            vals["tool speed"] = float(self.s.tool_speed - out[:, -1].max())
        clearances = self._clearances(out[:, : 3 * len(self.spheres.link)].reshape(len(q), -1, 3))
        return (Margins({**vals, **pairs.margins(clearances, (ACTIVE, SKIPPED))}),
                Margins({**vals, **pairs.margins(clearances, (ACTIVE,))}), clearances)

    def fine_times(self) -> NDArray[np.float64]:
        """Times of the fine verification grid (``fine_rate`` over ``duration``)."""
        return np.arange(int(round(self.s.duration * self.s.fine_rate))) / self.s.fine_rate

    def samples(self, traj: Multisine, t: NDArray[np.float64]) -> Samples:
        """Actuated ``q, dq, ddq`` of a designed multisine at times ``t`` (``--space platform``: by
        inverse kinematics, which raises :class:`~ident.dynamics.closure.LoopError` outside the workspace)."""
        return self.basis.evaluate(traj, t) if isinstance(self.basis, TaskBasis) else traj.evaluate(t)

    def _fine_samples(self, traj: Multisine) -> Samples:
        """``q, dq, ddq`` of ``traj`` on the fine grid."""
        return self.samples(traj, self.fine_times())

    def fine_check(self, traj: Multisine) -> tuple[Margins, float]:
        """Margins and condition number of ``traj`` on the fine grid."""
        q, dq, ddq = self._fine_samples(traj)
        return self.margins_at(q, dq, ddq), self.condition(q, dq, ddq)

    def _stacked_r(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64],
                   joint_scale: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Triangular factor of the base regressor stacked over the samples (chunked QR), each
        joint's rows divided by ``joint_scale``."""
        cols = list(self.base.independent)
        scale = np.ones(self.dof) if joint_scale is None else joint_scale
        r = np.zeros((0, len(cols)))
        for _, y in self.regressor.chunks(q, dq, ddq, chunk=4000):
            r = np.linalg.qr(np.vstack([r, (y[..., cols] / scale[None, :, None]).reshape(-1, len(cols))]), mode="r")
        return r

    def condition(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64]) -> float:
        """2-norm condition number of the stacked base regressor over the samples (infinite where
        the loops of a closed chain cannot be solved along them)."""
        try:
            sv = np.linalg.svd(self._stacked_r(q, dq, ddq), compute_uv=False)
        except LoopError:
            return float("inf")
        return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")

    # -- solving -------------------------------------------------------------------------------
    def _solver(self, problem: GridProblem) -> IpoptSolver:
        """IPOPT on ``problem``. Re-solves after tightening start cold from the previous solution:
        warm-started with its multipliers they were measured to run away from it (UR5)."""
        options: dict[str, Any] = {"max_iter": self.s.max_iter, "tol": 1e-6, "acceptable_tol": 1e-4,
                                   "acceptable_iter": 10}
        return IpoptSolver(problem, options, self.s.ftol, self.s.patience)

    def random_start(self, seed: int) -> Multisine:
        """The seeded random multisine a start begins from (:func:`excitation.starts.random_start`)."""
        return random_start(self, seed)


    def _warm_loops(self, problem: GridProblem, x: NDArray[np.float64]) -> None:
        """Closed chains: the passive joints at the grid points of ``x``'s motion, continued from the
        reference configuration along it (8 samples per grid interval), where the solve's
        continuation starts (if the loops cannot follow it, from the last evaluation's solutions)."""
        if isinstance(self.basis, TaskBasis):
            return self.basis.warm(self.unpack(x))
        if problem.points.loops is None:
            return
        sub = 8
        t = np.arange(self.s.grid * sub) / (self.s.grid * sub * self.s.frequency)
        try:
            q_free = self.loops.positions(self.unpack(x).evaluate(t)[0])  # type: ignore[union-attr]
        except LoopError:
            return
        problem.points.loops.reset(q_free[::sub])

    def _collision_clearance(self, q: NDArray[np.float64], dq: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per sample, the smallest clearance beyond its margin over the pairs not disabled."""
        obstacles, own = self._clearances(self._kin_batch(q, dq)[:, : 3 * len(self.spheres.link)].reshape(len(q), -1, 3))
        return self.pairs.worst(obstacles, own)

    def _run_start(self, index: int) -> StartResult:
        """One start: solve, check on the fine grid, tighten violated limits (or constrain a
        skipped collision pair found violated) and re-solve."""
        t0 = time.perf_counter()
        seed = self.s.seed + index
        label = f"start {index + 1}"
        x, pairs, problem = self.pack(self.random_start(seed)), self.pairs, self.problem
        problem.bounds = self.initial_bounds.copy()
        status, iterations, messages, activated = "not run", 0, [], []
        margins, cond = Margins({}), float("inf")
        for round_ in range(self.s.retightenings + 1):
            b = problem.bounds
            box = self.basis.box((b.qhi - b.qlo) / 2, b.velocity, b.acceleration)
            self._warm_loops(problem, x)
            x, status, n_it = self._solver(problem).solve(x, box)
            iterations += n_it
            try:
                q, dq, ddq = self._fine_samples(self.unpack(x))
            except LoopError as exc:  # --space platform: the fine grid leaves the workspace between grid points
                margins, cond = Margins({"inverse kinematics": -1.0}), float("inf")
                messages.append(f"{label}: {exc}")
                break
            margins, active_margins, clearances = self._margins(q, dq, ddq, pairs)
            cond = self.condition(q, dq, ddq)
            if margins.feasible or round_ == self.s.retightenings:
                break
            obstacle_hit = np.zeros(pairs.obstacle_state.shape, dtype=bool)
            for o, clearance in enumerate(clearances[0]):
                obstacle_hit[o] = (clearance < 0).any(axis=0)
            self_hit = (clearances[1] < 0).any(axis=0)
            skipped_hit = (obstacle_hit & (pairs.obstacle_state == SKIPPED)).any() or (self_hit & (pairs.self_state == SKIPPED)).any()
            if skipped_hit:
                before = set(pairs.summary(self.robot, self.spheres)["skipped"])
                pairs = pairs.activate(obstacle_hit, self_hit)
                newly = sorted(before - set(pairs.summary(self.robot, self.spheres)["skipped"]))
                activated += newly
                bounds = problem.bounds
                problem = self._problem(pairs)
                problem.bounds = bounds
                messages.append(f"{label}: fine grid violates pairs skipped before solving ({', '.join(newly) or 'partly'}); "
                                f"constraining them and re-solving ({round_ + 1}/{self.s.retightenings})")
            tighten(problem.bounds, self.scales, active_margins, [o.name for o in pairs.obstacles])
            name, value = margins.worst()
            if not skipped_hit:
                messages.append(f"{label}: fine grid violates {name} by {-value:.3g}; tightened and re-solving "
                                f"({round_ + 1}/{self.s.retightenings})")
        return StartResult(index, seed, x, status, iterations, margins, cond, tuple(messages), tuple(activated),
                            time.perf_counter() - t0)

    def _workers(self) -> int:
        if not self.s.workers:  # automatic: one per start, at most one per core
            return max(1, min(cores(), self.s.starts))
        return local_workers("--workers", self.s.workers, self.s.starts, "starts")

    def _results(self) -> list[StartResult]:
        """Every start's result, in start order (parallel processes when more than one worker)."""
        workers = self._workers()
        results: list[StartResult] = []

        def report(res: StartResult) -> None:
            for message in res.messages:
                self.progress(message)
            self.progress(f"start {res.index + 1}/{self.s.starts} (seed {res.seed}): cond {res.cond:.4g}, "
                          f"{solve_status(res.ipopt_status, res.margins.feasible)}, {res.iterations} iterations, "
                          f"{res.seconds:.1f} s")
            results.append(res)

        if workers == 1:
            with threadpool_limits(1):
                for k in range(self.s.starts):
                    report(self._run_start(k))
        else:
            # one pickle for every start (closed chains hold SX expressions: ident.runtime.processes);
            # each start unpickles its own copy, so none sees another's state
            pickled = processes.dumps(self)
            with processes.spawn_pool(workers) as pool:
                for res in pool.map(_run_start, [pickled] * self.s.starts, range(self.s.starts)):
                    report(res)
        return results

    def design(self) -> Design:
        """Run every start, verify on the fine grid, tighten where needed, keep the best feasible.

        Raises
        ------
        DesignError
            No start ends feasible on the fine grid; names the constraint and its violation.
        """
        t0 = time.perf_counter()
        results = self._results()
        feasible = [r for r in results if r.margins.feasible]
        if not feasible:
            worst = max((r.margins.worst() for r in results if r.margins.values), key=lambda item: item[1],
                        default=("unknown", float("nan")))
            raise DesignError(f"no feasible trajectory in {self.s.starts} starts: '{worst[0]}' violated by {-worst[1]:.4g} "
                              "on the fine grid; relax that limit, lower --harmonics or move the obstacles")
        best = min(feasible, key=lambda r: r.cond)
        if not best.cond <= MAX_DESIGN_COND:
            tight = ", ".join(f"{name} {100 * v:.0f} %" for name, v in self._relative_margins(best.margins))
            raise DesignError(
                f"the limits leave too little motion to excite every base parameter: best cond {best.cond:.3g} "
                f"(> {MAX_DESIGN_COND:.0e}); margins left as a share of each limit: {tight}; relax the tightest "
                "limits, or lower --base-frequency / --harmonics where acceleration limits bind")
        traj = self.unpack(best.x)
        value = best.cond if self.s.criterion == "cond" else self._logdet(traj)
        starts = tuple({"seed": r.seed, "ipopt_status": r.ipopt_status,
                        "status": solve_status(r.ipopt_status, r.margins.feasible), "iterations": r.iterations,
                        "cond": r.cond, "feasible": r.margins.feasible,
                        "worst_margin": r.margins.worst()[1] if r.margins.values else None, "time_s": r.seconds}
                       for r in results)
        status = solve_status(best.ipopt_status, True)
        if len(results) > 1:
            status += f" (best of {len(results)} starts, {len(feasible)} feasible)"
        activated = sorted({name for r in results for name in r.activated})
        return Design(traj, self.s.duration, best.cond, self.s.criterion, value, best.margins,
                      tuple(r.seed for r in results), status, time.perf_counter() - t0, starts,
                      self._notes(activated) + self.robot.notes, self.predicted_rsd(traj),
                      self.pairs.summary(self.robot, self.spheres),
                      self.singularity_bound if self.loops is not None else None, self.s.space)

    def _notes(self, activated: list[str]) -> tuple[str, ...]:
        notes = []
        if self.spheres.defaulted:
            notes.append(f"links without collision shapes ({', '.join(self.spheres.defaulted)}) use capsules between joint "
                         f"origins of radius {self.spheres.radius.min():.3g}+ m")
        if self.env.self_collision is None and self.spheres.defaulted:
            notes.append("self-collision is not checked because links use default capsules; set self_collision: true "
                         "in the obstacle file to check it")
        summary = self.pairs.summary(self.robot, self.spheres)
        if summary["disabled"]:
            notes.append(f"collision pairs in contact at all {SAMPLES} configurations sampled within the joint limits are "
                         f"not checked (no motion separates them): {', '.join(summary['disabled'])}; "
                         f"{len(summary['skipped'])} pairs never within {SKIP_DISTANCE:g} m of their margin were only "
                         "verified on the fine grid")
        if activated:
            notes.append(f"collision pairs skipped before solving but violated on the fine grid were constrained: "
                         f"{', '.join(activated)}")
        if self.grid_loops is not None:
            limited = (f"; passive joints kept within their position limits: {', '.join(self.passive_names)}"
                       if self.passive_names else "")
            limited += (f"; ball joints kept within their cones: {', '.join(self.cone_names)}" if self.cone_names else "")
            space = (f"the platform's coordinates ({', '.join(self.names)}), every joint by inverse kinematics"
                     if self.platform else "the actuated joints, the passive ones solved")
            notes.append(f"closed chain: designed on {space} at every grid point; "
                         f"singularity measure (sigma_min/sigma_max of the passive-joint Jacobian scaled at the reference "
                         f"configuration) kept >= {self.singularity_bound:.3g} ({self.s.singularity:g} of its reference "
                         f"value {self.grid_loops.reference:.3g}){limited}")
        return tuple(notes)

    def predicted_rsd(self, traj: Multisine) -> float:
        """Mean σ % (module doc) predicted for white torque noise of 1 % of each joint's RMS torque
        at every fine-grid sample of one period, weighted least squares; for comparing designs."""
        q, dq, ddq = self._fine_samples(traj)
        rms = np.sqrt(np.mean(self.regressor.torques(q, dq, ddq, self.regressor.nominal) ** 2, axis=0)) + 1e-12
        r = self._stacked_r(q, dq, ddq, 0.01 * rms)
        rinv = scipy.linalg.solve_triangular(r, np.eye(len(r)))  # covariance R^-1 R^-T
        sigma = np.sqrt(np.sum(rinv**2, axis=1))
        return float(100 * np.sum(sigma * self.relative_weights) / np.count_nonzero(self.relative_weights))

    def _relative_margins(self, margins: Margins) -> list[tuple[str, float]]:
        """Joint and tool-speed margins as a share of the tightest limit of their kind, smallest first."""
        finite = self.torque[np.isfinite(self.torque)]
        scale = {"position": float(np.min(self.hi - self.lo) / 2), "velocity": float(self.vel.min()),
                 "acceleration": float(self.acc.min()), "torque": float(finite.min()) if len(finite) else np.inf,
                 "tool speed": self.s.tool_speed or np.inf, "singularity": self.singularity_bound or np.inf,
                 "passive position": float(np.min(self.passive_hi - self.passive_lo, initial=np.inf) / 2),
                 "cone": float(np.min(self.cone_max, initial=np.inf))}
        shares = [(name, margins.values[name] / scale[name]) for name in scale if name in margins.values]
        return sorted(shares, key=lambda item: item[1])

    def _logdet(self, traj: Multisine) -> float:
        return float(2 * np.sum(np.log(np.abs(np.diag(self._stacked_r(*self._fine_samples(traj)))))))


def _run_start(pickled: bytes, index: int) -> StartResult:
    """One start in a worker process, on its own copy of the pickled :class:`Designer`."""
    return processes.loads(pickled)._run_start(index)
