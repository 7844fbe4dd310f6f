"""Excitation design: a multisine that minimises the condition number of the base regressor.

Decision variables: the multisine's ``q0``, ``a`` and ``b`` (:class:`ident.trajectory.Multisine`),
scaled to order one. The objective is built in CasADi from the model's own regressor (the one
derivation of the dynamics), evaluated on a time grid over one period and stacked into
``W`` (``K*dof x r``, the base columns ``ident fit`` will estimate). IPOPT minimises a smooth
surrogate of ``log cond(W)``: with ``M = W^T W / s`` (``s = tr(M)/r``),

    f = (1/p) log tr(M^p) + (1/p) log tr(M^-p)   >=   log(lambda_max / lambda_min) = 2 log cond(W),

which tends to ``2 log cond(W)`` as ``p`` grows and, unlike log-det or Frobenius surrogates, acts on
the extreme eigenvalues only (``--criterion logdet`` minimises ``-log det M`` instead).

A well-conditioned ``W`` does not by itself give small *relative* standard deviations: cond
weighs a parameter of 1 kg·m² like one of 0.01 N·m and ignores how much of each joint's torque
a parameter explains, while the σ % column of the parameter table divides each σ by the
parameter's value. So the objective adds ``sigma_weight`` times the log of the predicted mean
relative standard deviation

    sum_i sqrt((F^-1)_ii) / |beta_i|,   F = sum_k W_k^T diag(1 / rms_j^2) W_k,

over the base parameters whose nominal value ``beta_i`` is not zero, ``F`` being the information
matrix of weighted least squares when each joint's torque error is proportional to its RMS
torque ``rms_j`` along the trajectory (what Gautier's weights estimate when model errors scale
with the load). Since ``cond`` is minimal where its gradient vanishes, a moderate weight buys a
large σ reduction for little cond (measured in :class:`DesignSettings`). The true condition
number is what is reported.

Constraints on the grid: joint position, velocity and acceleration limits (linear in the
variables); joint torques under the nominal parameters, the tool-point speed and the clearance of
every collision sphere to every obstacle box and to the floor, each aggregated over the grid by a
conservative soft maximum (a log-sum-exp that over-estimates the largest violation by at most
``log(K) / beta``). After solving, everything is checked exactly on a fine grid (default 1 kHz);
a violated limit is tightened by the violation and the problem solved again from the solution.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident import defaults
from ident.base import BaseParameters
from ident.evaluate import BatchFunction
from ident.model import Robot
from ident.regressor import Regressor
from ident.trajectory import Multisine

from .environment import Environment
from .kinematics import Spheres, collision_spheres, kinematics_function

#: Exponent of the eigenvalue p-norms of the surrogate.
P_NORM = 8
#: Beyond this condition number a design is refused: the weakest base parameter's σ would be
#: 1e5 times the strongest's, so the limits leave too little motion for the chosen harmonics.
MAX_DESIGN_COND = 1e5
#: Threads of the mapped regressor and kinematics over the grid (and their derivatives).
_THREADS = max(1, min(4, os.cpu_count() or 1))
#: Sharpness of the soft maxima, per unit of each constraint's scale.
_BETA = 200.0


class DesignError(ValueError):
    """A design request cannot be met; the message names the constraint and the violation."""


@dataclass(frozen=True)
class DesignSettings:
    """What to design (SI units; see ``ident design --help``)."""

    duration: float = 10.0
    harmonics: int = 5
    base_frequency: float | None = None
    criterion: str = "cond"
    starts: int = 3
    seed: int = 0
    grid: int = 100
    fine_rate: float = 1000.0
    tool_speed: float | None = None
    rest: NDArray[np.float64] | None = None
    max_iter: int = 150
    retightenings: int = 3
    #: Weight of the predicted mean relative σ next to the condition number (module doc): 0
    #: minimises cond alone; larger values trade some cond for lower σ %. KR15 cell, seed 0, mean
    #: σ % of bench/design.py's closed-loop round trip: 0 → cond 26.7, σ 0.84 %; 0.25 → 27.2,
    #: 0.53 %; 0.5 → 28.7-29.0, 0.38 % (random-best multisine: 72.0, 0.87 %).
    sigma_weight: float = defaults.SIGMA_WEIGHT

    @property
    def frequency(self) -> float:
        """Base frequency f (Hz): by default one period over the whole duration."""
        return self.base_frequency or 1.0 / self.duration


@dataclass(frozen=True)
class Margins:
    """Worst margin of every constraint on the fine grid (negative: violated), SI units."""

    values: dict[str, float]

    @property
    def feasible(self) -> bool:
        """All margins non-negative (within 1e-9)."""
        return all(v >= -1e-9 for v in self.values.values())

    def worst(self) -> tuple[str, float]:
        """Name and value of the smallest margin."""
        name = min(self.values, key=self.values.__getitem__)
        return name, self.values[name]


@dataclass(frozen=True)
class Design:
    """A designed trajectory with its achieved criterion and fine-grid margins."""

    trajectory: Multisine
    duration: float
    cond: float
    criterion: str
    criterion_value: float
    margins: Margins
    seeds: tuple[int, ...]
    status: str
    solve_time: float
    starts: tuple[dict[str, Any], ...] = field(default_factory=tuple)
    notes: tuple[str, ...] = ()
    predicted_rsd: float = float("nan")


@dataclass
class _Problem:
    """The CasADi NLP, built once; limits change through parameters."""

    solver: cs.Function
    polisher: cs.Function
    lbg: NDArray[np.float64]
    ubg: NDArray[np.float64]
    unpack: Callable[[NDArray[np.float64]], Multisine]
    pack: Callable[[Multisine], NDArray[np.float64]]
    params: dict[str, NDArray[np.float64]]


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
        self.spheres: Spheres = collision_spheres(robot)
        self.kin = kinematics_function(robot, self.spheres)
        pos, vel, acc = robot.sampling_bounds()
        self.lo, self.hi = np.array(pos, dtype=float).T
        self.vel, self.acc = np.array(vel, dtype=float), np.array(acc, dtype=float)
        self.torque = np.array([j.limits.torque or np.inf for j in robot.actuated_joints])
        self.relative_weights = relative_weights(base.beta(regressor.nominal))
        centers, _, speed = self.kin.call(self.kin.sx_in())
        self._kin_batch = BatchFunction(cs.Function("kinflat", self.kin.sx_in(), [cs.vertcat(cs.vec(centers), speed)]))
        self._check_static()
        self.problem = self._build()

    # -- problem ------------------------------------------------------------------------------
    def _grid(self, n: int) -> NDArray[np.float64]:
        return np.arange(n) / (n * self.s.frequency)

    def _build(self) -> _Problem:
        s, dof, L = self.s, self.dof, self.s.harmonics
        w = 2 * np.pi * s.frequency
        wl = w * np.arange(1, L + 1)
        t = self._grid(s.grid)
        sin, cos = np.sin(np.outer(t, wl)), np.cos(np.outer(t, wl))
        mid, half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2
        x = cs.MX.sym("x", dof * (1 + 2 * L))
        q0 = mid + half * x[:dof]
        amp = cs.DM(np.repeat(self.vel[:, None], L, axis=1))
        a = cs.reshape(x[dof : dof + dof * L], dof, L) * amp
        b = cs.reshape(x[dof + dof * L :], dof, L) * amp
        inv_wl = cs.DM(np.tile(1 / wl, (dof, 1)))
        q = cs.repmat(q0, 1, s.grid) + cs.mtimes(a * inv_wl, cs.DM(sin.T)) - cs.mtimes(b * inv_wl, cs.DM(cos.T))
        dq = cs.mtimes(a, cs.DM(cos.T)) + cs.mtimes(b, cs.DM(sin.T))
        wl_m = cs.DM(np.tile(wl, (dof, 1)))
        ddq = -cs.mtimes(a * wl_m, cs.DM(sin.T)) + cs.mtimes(b * wl_m, cs.DM(cos.T))

        # objective: stacked base regressor over the grid
        qs, dqs, ddqs = (cs.SX.sym(n, dof) for n in ("q", "dq", "ddq"))
        (y,) = self.regressor.function.call([qs, dqs, ddqs])
        yb = y[:, list(self.base.independent)]
        tau = cs.mtimes(y, cs.DM(self.regressor.nominal))
        # separate functions: derivatives of a call are taken for all its outputs
        wt = cs.Function("yb", [qs, dqs, ddqs], [yb.T]).map(s.grid, "thread", _THREADS)(q, dq, ddq)  # r x (dof*K) = W^T
        taus = cs.Function("tau", [qs, dqs, ddqs], [tau]).map(s.grid, "thread", _THREADS)(q, dq, ddq)
        m_raw = cs.mtimes(wt, wt.T)
        r = len(self.base.names)
        scale = cs.trace(m_raw) / r
        m = m_raw / scale
        if s.criterion == "logdet":
            objective = -_logdet_function(r)(m) / r
        else:
            minv = cs.solve(m, cs.DM.eye(r))
            surrogate = (cs.log(cs.trace(_matrix_power(m, P_NORM))) + cs.log(cs.trace(_matrix_power(minv, P_NORM)))) / P_NORM
            # information for a torque noise proportional to each joint's RMS torque (module doc)
            rms = cs.sqrt(cs.sum2(taus**2) / s.grid + 1e-12)
            weighted = wt / cs.repmat(cs.repmat(rms, s.grid, 1).T, r, 1)
            fisher = cs.mtimes(weighted, weighted.T)
            relative_sigma = cs.log(cs.dot(cs.sqrt(cs.diag(cs.solve(fisher, cs.DM.eye(r)))), cs.DM(self.relative_weights)))
            objective = surrogate + s.sigma_weight * relative_sigma

        g, lbg, ubg, names = [], [], [], []

        def add(expr: cs.MX, lo: float | NDArray[np.float64], hi: float | NDArray[np.float64], label: str) -> None:
            g.append(cs.vec(expr))
            n = expr.numel()
            lbg.append(np.broadcast_to(lo, n).astype(float))
            ubg.append(np.broadcast_to(hi, n).astype(float))
            names.append(label)

        lim = {k: cs.MX.sym(k, dof) for k in ("qlo", "qhi", "vel", "acc")}
        add(q - cs.repmat(lim["qlo"], 1, s.grid), 0.0, np.inf, "position lower")
        add(cs.repmat(lim["qhi"], 1, s.grid) - q, 0.0, np.inf, "position upper")
        for sign in (1, -1):
            add(cs.repmat(lim["vel"], 1, s.grid) - sign * dq, 0.0, np.inf, "velocity")
            add(cs.repmat(lim["acc"], 1, s.grid) - sign * ddq, 0.0, np.inf, "acceleration")
        extra_p: dict[str, cs.MX] = {}
        limited = np.flatnonzero(np.isfinite(self.torque))
        if len(limited):
            extra_p["torque"] = cs.MX.sym("torque", len(limited))
            tl = taus[limited.tolist(), :] / cs.repmat(extra_p["torque"], 1, s.grid)
            add(1.0 - _softmax_rows(cs.horzcat(tl, -tl), _BETA), 0.0, np.inf, "torque")
        centers, _, speed = self.kin.map(s.grid, "thread", _THREADS)(q, dq)
        if s.tool_speed is not None:
            extra_p["tool_speed"] = cs.MX.sym("tool_speed")
            add(1.0 - _softmax_rows(speed / extra_p["tool_speed"], _BETA), 0.0, np.inf, "tool speed")
        n_s = len(self.spheres.link)
        radius = cs.DM(np.tile(self.spheres.radius, s.grid)).T
        extra_p["clearance"] = cs.MX.sym("clearance")
        for box in self.env.boxes:
            sd = _box_distance(centers, box.center, box.size, box.rotation) - radius
            clear = cs.reshape(sd, n_s, s.grid)
            add(-_softmax_rows(-(clear - extra_p["clearance"]) / 0.01, _BETA) * 0.01, 0.0, np.inf, f"clearance {box.name}")
        if self.env.floor is not None:
            z = centers[2, :] - radius - self.env.floor
            clear = cs.reshape(z, n_s, s.grid)
            add(-_softmax_rows(-(clear - extra_p["clearance"]) / 0.01, _BETA) * 0.01, 0.0, np.inf, "clearance floor")
        if s.rest is not None:
            add(q0 - cs.mtimes(b * inv_wl, cs.DM.ones(L, 1)) - cs.DM(s.rest), 0.0, 0.0, "start position")
            add(cs.mtimes(a, cs.DM.ones(L, 1)), 0.0, 0.0, "start velocity")
            add(cs.mtimes(b * wl_m, cs.DM.ones(L, 1)), 0.0, 0.0, "start acceleration")

        p_syms = [lim["qlo"], lim["qhi"], lim["vel"], lim["acc"], *extra_p.values()]
        opts = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": s.max_iter,
            "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4, "ipopt.acceptable_iter": 10,
        }
        nlp = {"x": x, "f": objective, "g": cs.vertcat(*g), "p": cs.vertcat(*p_syms)}
        solver = cs.nlpsol("design", "ipopt", nlp, opts)
        # re-solves after tightening start next to the solution and only need to shift it slightly
        # (IPOPT warm-started with the previous multipliers, so it stays next to the solution)
        polisher = cs.nlpsol("polish", "ipopt", nlp, {
            **opts, "ipopt.max_iter": max(10, s.max_iter // 7), "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_init": 1e-5, "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9})
        self._constraint_names = names
        # A grid of K points per period under-samples the peaks of the L-th harmonic by at most
        # 1 - cos(pi L / K); start with limits tightened by that much so the fine grid agrees.
        shrink = float(np.cos(np.pi * L / s.grid))
        params = {"qlo": mid - shrink * half, "qhi": mid + shrink * half, "vel": shrink * self.vel, "acc": shrink * self.acc}
        if "torque" in extra_p:
            params["torque"] = self.torque[limited].copy()
        if "tool_speed" in extra_p:
            params["tool_speed"] = np.array([s.tool_speed])
        params["clearance"] = np.array([self.env.margin])

        def unpack(xv: NDArray[np.float64]) -> Multisine:
            xv = np.asarray(xv, dtype=float).ravel()
            av = xv[dof : dof + dof * L].reshape(L, dof).T * self.vel[:, None]
            bv = xv[dof + dof * L :].reshape(L, dof).T * self.vel[:, None]
            return Multisine(self.robot.actuated_names, s.frequency, mid + half * xv[:dof], av, bv)

        def pack(traj: Multisine) -> NDArray[np.float64]:
            return np.concatenate([(traj.q0 - mid) / half, (traj.a / self.vel[:, None]).T.ravel(),
                                   (traj.b / self.vel[:, None]).T.ravel()])

        return _Problem(solver, polisher, np.concatenate(lbg), np.concatenate(ubg), unpack, pack, params)

    # -- checks --------------------------------------------------------------------------------
    def _check_static(self) -> None:
        """Requests that no trajectory can satisfy, named before any solving."""
        if self.s.rest is not None:
            rest = np.asarray(self.s.rest, dtype=float)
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

    def margins_at(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64]) -> Margins:
        """Worst margin of every constraint over the given samples (exact, no soft maxima)."""
        vals: dict[str, float] = {
            "position": float(np.min(np.minimum(q - self.lo, self.hi - q))),
            "velocity": float(np.min(self.vel - np.abs(dq))),
            "acceleration": float(np.min(self.acc - np.abs(ddq))),
        }
        limited = np.isfinite(self.torque)
        if limited.any():
            tau = self.regressor.torques(q, dq, ddq, self.regressor.nominal)
            vals["torque"] = float(np.min(self.torque[limited] - np.abs(tau[:, limited])))
        out = self._kin_batch(q, dq)
        n_s = len(self.spheres.link)
        centers = out[:, : 3 * n_s].reshape(len(q), n_s, 3)
        if self.s.tool_speed is not None:
            vals["tool speed"] = float(self.s.tool_speed - out[:, -1].max())
        for box in self.env.boxes:
            d = _box_distance_np(centers, box) - self.spheres.radius
            vals[f"clearance {box.name}"] = float(d.min() - self.env.margin)
        if self.env.floor is not None:
            z = centers[..., 2] - self.spheres.radius - self.env.floor
            vals["clearance floor"] = float(z.min() - self.env.margin)
        return Margins(vals)

    def fine_times(self) -> NDArray[np.float64]:
        """Times of the fine verification grid (``fine_rate`` over ``duration``)."""
        return np.arange(int(round(self.s.duration * self.s.fine_rate))) / self.s.fine_rate

    def _fine_samples(self, traj: Multisine) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``q, dq, ddq`` of ``traj`` on the fine grid."""
        return traj.evaluate(self.fine_times())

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
        """2-norm condition number of the stacked base regressor over the samples."""
        sv = np.linalg.svd(self._stacked_r(q, dq, ddq), compute_uv=False)
        return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")

    # -- solving -------------------------------------------------------------------------------
    def solve_from(self, start: Multisine, warm: dict[str, cs.DM] | None = None,
                   ) -> tuple[Multisine, str, int, dict[str, cs.DM]]:
        """One IPOPT solve from ``start``; returns the solution, IPOPT's status, iterations and
        multipliers.

        ``warm``: the multipliers of a solve that ended at ``start``; then a shorter, warm-started
        solve (a seventh of ``max_iter``) that stays next to it.
        """
        prob = self.problem
        p = np.concatenate([np.atleast_1d(v) for v in prob.params.values()])
        solver = prob.solver if warm is None else prob.polisher
        res = solver(x0=prob.pack(start), p=p, lbg=prob.lbg, ubg=prob.ubg, **(warm or {}))
        stats = solver.stats()
        return (prob.unpack(np.array(res["x"])), str(stats.get("return_status")), int(stats.get("iter_count", 0)),
                {"lam_g0": res["lam_g"], "lam_x0": res["lam_x"]})

    def _solve_verified(self, start: Multisine, label: str) -> tuple[Multisine, str, int, Margins, float]:
        """Solve, check on the fine grid, tighten violated limits and re-solve (limits restored after)."""
        saved = {key: v.copy() for key, v in self.problem.params.items()}
        traj, status, iters, margins, cond = start, "not run", 0, Margins({}), float("inf")
        warm = None
        for round_ in range(self.s.retightenings + 1):
            traj, status, n_it, warm = self.solve_from(traj, warm)
            iters += n_it
            margins, cond = self.fine_check(traj)
            if margins.feasible:
                break
            self._tighten(margins)
            self.progress(f"{label}: fine grid violates {margins.worst()[0]} by {-margins.worst()[1]:.3g}; "
                          f"tightened and re-solving ({round_ + 1}/{self.s.retightenings})")
        self.problem.params = saved
        return traj, status, iters, margins, cond

    def design(self) -> Design:
        """Run every start, verify on the fine grid, tighten where needed, keep the best feasible.

        Raises
        ------
        DesignError
            No start ends feasible on the fine grid; names the constraint and its violation.
        """
        t0 = time.perf_counter()
        best: tuple[float, Multisine, Margins, str] | None = None
        runs = []
        worst_seen: tuple[str, float] | None = None
        for k in range(self.s.starts):
            seed = self.s.seed + k
            rng = np.random.default_rng(seed)
            start = Multisine.random_within(self.robot.actuated_names, list(zip(self.lo, self.hi)), self.vel * 0.5,
                                            self.acc * 0.5, self.s.frequency, self.s.harmonics, rng)
            traj, status, iters, margins, cond = self._solve_verified(start, f"start {k + 1}")
            feasible = margins.feasible
            runs.append({"seed": seed, "status": status, "iterations": iters, "cond": cond, "feasible": feasible,
                         "worst_margin": margins.worst()[1] if margins.values else None})
            self.progress(f"start {k + 1}/{self.s.starts} (seed {seed}): cond {cond:.4g}, "
                          f"{'feasible' if feasible else 'infeasible'}, {status}, {iters} iterations, "
                          f"{time.perf_counter() - t0:.0f} s")
            if feasible and (best is None or cond < best[0]):
                best = (cond, traj, margins, status)
            if not feasible and (worst_seen is None or margins.worst()[1] > worst_seen[1]):
                worst_seen = margins.worst()
        if best is None:
            name, value = worst_seen or ("unknown", float("nan"))
            raise DesignError(f"no feasible trajectory in {self.s.starts} starts: '{name}' violated by {-value:.4g} "
                              "on the fine grid; relax that limit, lower --harmonics or move the obstacles")
        cond, traj, margins, status = best
        if not cond <= MAX_DESIGN_COND:
            tight = ", ".join(f"{name} {100 * v:.0f} %" for name, v in self._relative_margins(margins))
            raise DesignError(
                f"the limits leave too little motion to excite every base parameter: best cond {cond:.3g} "
                f"(> {MAX_DESIGN_COND:.0e}); margins left as a share of each limit: {tight}; relax the tightest "
                "limits, or lower --base-frequency / --harmonics where acceleration limits bind")
        value = cond if self.s.criterion == "cond" else self._logdet(traj)
        notes = ()
        if self.spheres.defaulted:
            notes = (f"links without collision shapes ({', '.join(self.spheres.defaulted)}) use capsules between joint "
                     f"origins of radius {self.spheres.radius.min():.3g}+ m",)
        return Design(traj, self.s.duration, cond, self.s.criterion, value, margins,
                      tuple(r["seed"] for r in runs), status, time.perf_counter() - t0, tuple(runs),
                      notes + self.robot.notes, self.predicted_rsd(traj))

    def predicted_rsd(self, traj: Multisine) -> float:
        """Mean σ % (module doc) predicted for white torque noise of 1 % of each joint's RMS torque
        at every fine-grid sample of one period, weighted least squares; for comparing designs."""
        q, dq, ddq = self._fine_samples(traj)
        rms = np.sqrt(np.mean(self.regressor.torques(q, dq, ddq, self.regressor.nominal) ** 2, axis=0)) + 1e-12
        rinv = np.linalg.inv(self._stacked_r(q, dq, ddq, 0.01 * rms))
        sigma = np.sqrt(np.sum(rinv**2, axis=1))
        return float(100 * np.sum(sigma * self.relative_weights) / np.count_nonzero(self.relative_weights))

    def _relative_margins(self, margins: Margins) -> list[tuple[str, float]]:
        """Joint and tool-speed margins as a share of the tightest limit of their kind, smallest first."""
        finite = self.torque[np.isfinite(self.torque)]
        scale = {"position": float(np.min(self.hi - self.lo) / 2), "velocity": float(self.vel.min()),
                 "acceleration": float(self.acc.min()), "torque": float(finite.min()) if len(finite) else np.inf,
                 "tool speed": self.s.tool_speed or np.inf}
        shares = [(name, margins.values[name] / scale[name]) for name in scale if name in margins.values]
        return sorted(shares, key=lambda item: item[1])

    def _tighten(self, margins: Margins) -> None:
        """Shrink the limits whose fine-grid margin is negative by 1.1 times the violation."""
        p = self.problem.params
        for name, value in margins.values.items():
            if value >= 0:
                continue
            v = 1.1 * -value
            if name == "position":
                p["qlo"] += v
                p["qhi"] -= v
            elif name in ("velocity", "acceleration"):
                key = "vel" if name == "velocity" else "acc"
                p[key] = np.maximum(p[key] - v, 1e-3 * p[key])
            elif name == "torque":
                p["torque"] = np.maximum(p["torque"] - v, 1e-3 * p["torque"])
            elif name == "tool speed":
                p["tool_speed"] = np.maximum(p["tool_speed"] - v, 1e-3)
            else:
                p["clearance"] = p["clearance"] + v

    def _logdet(self, traj: Multisine) -> float:
        return float(2 * np.sum(np.log(np.abs(np.diag(self._stacked_r(*self._fine_samples(traj)))))))


def _softmax_rows(x: cs.MX, beta: float) -> cs.MX:
    """Per row, ``(1/beta) log sum exp(beta x)``: smooth, ≥ the row maximum by ≤ log(n)/beta.

    Each row is shifted by its own maximum so that no exponential underflows.
    """
    shift = cs.vertcat(*[cs.mmax(x[i, :]) for i in range(x.shape[0])])
    return shift + cs.log(cs.sum2(cs.exp(beta * (x - cs.repmat(shift, 1, x.shape[1]))))) / beta


def _logdet_function(n: int) -> cs.Function:
    """``log det M`` of a symmetric positive definite ``n x n`` matrix through a Cholesky factor."""
    m = cs.SX.sym("m", n, n)
    low = [[cs.SX(0)] * n for _ in range(n)]
    logdet = cs.SX(0)
    for j in range(n):
        diag = m[j, j] - sum((low[j][k] ** 2 for k in range(j)), cs.SX(0))
        low[j][j] = cs.sqrt(diag)
        logdet += cs.log(diag)
        for i in range(j + 1, n):
            low[i][j] = (m[i, j] - sum((low[i][k] * low[j][k] for k in range(j)), cs.SX(0))) / low[j][j]
    return cs.Function("logdet", [m], [logdet])


def _box_distance(points: cs.MX, center: NDArray[np.float64], size: NDArray[np.float64],
                  rotation: NDArray[np.float64]) -> cs.MX:
    """Signed distance (row vector) of points ``(3, n)`` to a box: negative inside."""
    local = cs.mtimes(cs.DM(rotation.T), points - cs.repmat(cs.DM(center), 1, points.shape[1]))
    d = cs.fabs(local) - cs.repmat(cs.DM(size / 2), 1, points.shape[1])
    outside = cs.sqrt(cs.sum1(cs.fmax(d, 0) ** 2) + 1e-12)
    inside = cs.fmin(cs.fmax(cs.fmax(d[0, :], d[1, :]), d[2, :]), 0)
    return outside + inside


def _box_distance_np(points: NDArray[np.float64], box: Any) -> NDArray[np.float64]:
    """Exact signed distance of points ``(..., 3)`` to a box."""
    local = (points - box.center) @ box.rotation
    d = np.abs(local) - box.size / 2
    outside = np.linalg.norm(np.maximum(d, 0), axis=-1)
    inside = np.minimum(d.max(axis=-1), 0)
    return outside + inside


def _matrix_power(m: cs.MX, p: int) -> cs.MX:
    """``m**p`` for ``p`` a power of two, by repeated squaring."""
    for _ in range(int(np.log2(p))):
        m = cs.mtimes(m, m)
    return m


def relative_weights(beta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``1 / |beta_i|`` for base parameters whose nominal value is not zero (≥ 1e-3 of the RMS), else 0."""
    beta = np.abs(np.asarray(beta, dtype=float))
    nonzero = beta > 1e-3 * np.sqrt(np.mean(beta**2))
    if not nonzero.any():
        return np.ones_like(beta)
    return np.where(nonzero, 1.0 / np.where(nonzero, beta, 1.0), 0.0)
