"""IPOPT (through CasADi) on a :class:`~excitation.problem.GridProblem`.

The objective and the constraints are CasADi callbacks into the NumPy problem, each with its
exact Jacobian; IPOPT's Hessian is its limited-memory quasi-Newton approximation.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from excitation.problem import GridProblem

#: IPOPT's return statuses that mean a local optimum was found.
CONVERGED = {"Solve_Succeeded": "converged", "Solved_To_Acceptable_Level": "converged to acceptable tolerance"}
#: Raw status of a solve stopped by :class:`_Monitor` because the objective stopped improving.
STALLED = "User_Requested_Stop"
#: Constraint rows down to minus this (row units: normalised, or m for clearances) count as
#: satisfied for the best iterate (the fine-grid check that follows is exact).
FEASIBILITY_TOL = 1e-3
#: Iterates this close to feasibility count for the progress of a solve (IPOPT's interior
#: iterates approach the constraints from both sides).
PROGRESS_TOL = 1e-2


class _Jacobian(cs.Callback):
    """``(x, out) -> d out / d x`` of a :class:`_Oracle`, with the structural non-zeros ``pattern``."""

    def __init__(self, name: str, n: int, m: int, fun: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                 pattern: NDArray[np.bool_]) -> None:
        cs.Callback.__init__(self)
        self.n, self.m, self.fun = n, m, fun
        rows, cols = np.nonzero(pattern.T)  # column-major order of the non-zeros
        self.sparsity = cs.Sparsity.triplet(m, n, cols.tolist(), rows.tolist())
        self.flat = pattern.flatten(order="F")
        self.construct(name, {})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> cs.Sparsity:
        return cs.Sparsity.dense(self.n, 1) if i == 0 else cs.Sparsity(self.m, 1)

    def get_sparsity_out(self, i: int) -> cs.Sparsity:
        return self.sparsity

    def eval(self, arg: list[cs.DM]) -> list[cs.DM]:
        jac = np.atleast_2d(self.fun(np.asarray(arg[0]).ravel()))
        return [cs.DM(self.sparsity, jac.flatten(order="F")[self.flat])]


class _Oracle(cs.Callback):
    """``x -> out`` evaluated in NumPy, with an exact Jacobian."""

    def __init__(self, name: str, n: int, m: int, fun: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                 jac: Callable[[NDArray[np.float64]], NDArray[np.float64]], pattern: NDArray[np.bool_]) -> None:
        cs.Callback.__init__(self)
        self.n, self.m, self.fun, self.jac, self.pattern = n, m, fun, jac, pattern
        self._keep: list[_Jacobian] = []  # CasADi holds no reference to the Python objects
        self.construct(name, {})

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> cs.Sparsity:
        return cs.Sparsity.dense(self.n, 1)

    def get_sparsity_out(self, i: int) -> cs.Sparsity:
        return cs.Sparsity.dense(self.m, 1)

    def eval(self, arg: list[cs.DM]) -> list[NDArray[np.float64]]:
        return [np.atleast_1d(self.fun(np.asarray(arg[0]).ravel()))]

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name: str, inames: Any, onames: Any, opts: Any) -> cs.Function:
        jac = _Jacobian(name, self.n, self.m, self.jac, self.pattern)
        self._keep.append(jac)
        return jac


class _Monitor(cs.Callback):
    """IPOPT's iteration callback: keeps the best nearly feasible iterate after the start and,
    once there is one, stops the solve when the objective has improved by less than ``ftol``
    over the last ``patience`` iterates within :data:`PROGRESS_TOL` of feasibility (iterates
    farther outside do not count: IPOPT is still restoring feasibility there)."""

    def __init__(self, n: int, m: int, equalities: int, ftol: float, patience: int) -> None:
        cs.Callback.__init__(self)
        self.n, self.m, self.equalities, self.ftol, self.patience = n, m, equalities, ftol, patience
        self.reset()
        self.construct("design_monitor", {})

    def reset(self) -> None:
        """Forget the previous solve."""
        self.best_f, self.best_x, self.iteration = np.inf, None, -1
        self.lowest, self.since, self.stalled = np.inf, 0, False

    def get_n_in(self) -> int:
        return cs.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return cs.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> cs.Sparsity:
        size = {"x": self.n, "f": 1, "g": self.m, "lam_x": self.n, "lam_g": self.m, "lam_p": 0}[cs.nlpsol_out(i)]
        return cs.Sparsity.dense(size, 1)

    def eval(self, arg: list[cs.DM]) -> list[int]:
        self.iteration += 1
        f, g = float(arg[1]), np.asarray(arg[2]).ravel()
        k = self.m - self.equalities
        violation = max(float(np.max(-g[:k], initial=0.0)), float(np.max(np.abs(g[k:]), initial=0.0)))
        if violation <= PROGRESS_TOL:
            if f < self.lowest - self.ftol:
                self.lowest, self.since = f, 0
            else:
                self.since += 1
        if self.iteration > 0 and violation <= FEASIBILITY_TOL and f < self.best_f:
            self.best_f, self.best_x = f, np.asarray(arg[0]).ravel().copy()
        self.stalled = self.best_x is not None and self.since >= self.patience
        return [1 if self.stalled else 0]


class IpoptSolver:
    """IPOPT on a grid problem; rows ``problem.constraints(x) >= 0``.

    Parameters
    ----------
    problem
        The problem (its bounds may change between solves; its rows may not).
    options
        IPOPT options (without the ``ipopt.`` prefix).
    ftol, patience
        Stop when the best feasible objective has improved by less than ``ftol`` over the last
        ``patience`` iterations (IPOPT's status is then :data:`STALLED`).
    """

    def __init__(self, problem: GridProblem, options: dict[str, Any], ftol: float, patience: int) -> None:
        self.problem = problem
        n, m = problem.basis.size, len(problem.kinds)
        self._monitor = _Monitor(n, m, problem.equalities, ftol, patience)
        self._f = _Oracle("design_f", n, 1, problem.objective, lambda x: problem.gradient(x)[None, :],
                          np.ones((1, n), dtype=bool))
        self._g = _Oracle("design_g", n, m, problem.constraints, problem.jacobian, problem.pattern)
        x = cs.MX.sym("x", n)
        # show_eval_warnings: NaN values (loops that cannot be solved, an evaluation error that
        # makes IPOPT shorten its step) are not printed
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "show_eval_warnings": False,
                "ipopt.hessian_approximation": "limited-memory", "iteration_callback": self._monitor,
                **{f"ipopt.{k}": v for k, v in options.items()}}
        self._solver = cs.nlpsol("design", "ipopt", {"x": x, "f": self._f(x), "g": self._g(x)}, opts)
        self.m = m

    def solve(self, x0: NDArray[np.float64], box: NDArray[np.float64]) -> tuple[NDArray[np.float64], str, int]:
        """Solve from ``x0`` with ``|x| <= box``.

        Returns the best nearly feasible iterate after the start (the last one if there is
        none), IPOPT's status and the iterations.
        """
        self._monitor.reset()
        ubg = np.full(self.m, np.inf)
        ubg[self.m - self.problem.equalities :] = 0.0
        x0 = np.clip(x0, -box, box)
        res = self._solver(x0=x0, lbx=-box, ubx=box, lbg=np.zeros(self.m), ubg=ubg)
        stats = self._solver.stats()
        x = self._monitor.best_x if self._monitor.best_x is not None else np.asarray(res["x"]).ravel()
        return x, str(stats.get("return_status")), int(stats.get("iter_count", 0))
