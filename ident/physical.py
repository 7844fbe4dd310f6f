"""Physically consistent identification: a semidefinite program over the standard parameters.

The least-squares estimate ``beta_hat`` of the base parameters (WLS, Gautier 1997) can be
physically impossible: a negative mass, an inertia violating the triangle inequality, negative
friction. :func:`solve_physical` instead finds the full standard parameter vector ``p``
(regressor column order: every body's ``XX XY XZ YY YZ ZZ MX MY MZ M``, then the drive,
friction, spring and compensator columns) that minimises the same weighted torque residual of
the base model,

    ||W (tau - Y_b K p)||^2 = ||R (K p - beta_hat)||^2 + const,

(``R`` the stacked weighted triangular factor of the streamed fit, ``K`` the base map
``beta = K p`` of :class:`ident.base.BaseParameters`) subject to

* every body's 4x4 pseudo-inertia ``J(p) = [[½tr(I)·1 − I, m c], [(m c)ᵀ, m]]`` positive
  semidefinite (Wensing, Kim, Slotine, IEEE RA-L 2017: the body is a non-negative mass
  distribution; this implies ``m ≥ 0`` and the triangle inequalities);
* rotor inertias ``Ia``, viscous ``Fv`` and Coulomb ``Fc``/``Fcp``/``Fcn`` coefficients ≥ 0
  (offsets ``Fo``, springs ``K`` and compensators ``Mcomp`` are free);
* the model file's optional bounds per body (:class:`ident.model.InertialBounds`): mass within
  ± x % of the nominal, centre of mass in a box (``m c_min ≤ m c ≤ m c_max``, linear);

plus an optional pull towards the nominal (CAD) parameters ``p0``, a weighted squared distance

    W · Σ_k (rho_k (p_k − p0_k) / sigma)^2,

``rho_k`` the RMS over the fitted rows of the (weighted) torque a unit change of ``p_k`` alone
causes, ``sigma`` the reference fit's weighted residual standard deviation: the prior counts
like ``W`` extra observations of each parameter's own effect. A parameter without any effect on
the torques gets the ``rho`` of the median parameter of its unit. The nominal bodies must
themselves be physically consistent when ``W > 0``.

Without a prior (``W = 0``) the data leave the non-identifiable directions of ``p`` free, and an
interior-point solver returns some point of that flat optimal face (on the Panda log: a 4000 kg
link). So ``W = 0`` solves twice: the best chi-square ``c*`` first, then the point closest to the
nominal (same distance) among the consistent ones with chi-square ≤ ``c* + 1`` (fits the data
cannot tell apart: the one-σ confidence region). The base parameters, hence the torques, are
those of the best fit within that tolerance.

Scaling (Clarabel needs it on real data): the variable is ``delta`` with
``p = p_c + D delta``, ``p_c`` a standard vector with ``K p_c = beta_hat`` (the nominal, corrected
along the base columns), ``D_k = sigma / ||R K e_k||`` (unit data columns), so the objective is
the chi-square increase over the reference fit, of order the number of active constraints; each
body's pseudo-inertia is scaled by a congruence ``S J S`` (``S = diag(1/l, 1/l, 1/l, 1)/√m_s``,
mass and length scales of the nominal body), which keeps it semidefinite; it is kept
⪰ :data:`PSD_MARGIN` times the identity (friction ≥ that times ``D_k``) so that solutions are
consistent beyond the solvers' tolerance.

Solved by cvxpy with Clarabel, or SCS if Clarabel fails. A solution is accepted only if its
status is ``optimal`` (or ``optimal_inaccurate``, then recorded) and every constraint holds on
it, checked with numpy; otherwise :class:`PhysicalFitError` (never a silent fallback to least
squares). The σ reported with the result are the reference (unconstrained) fit's.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import BaseParameters
from .estimate import Accumulator, Estimate, relative_std, residual_statistics, stacked_factor
from .model import InertialBounds, Robot
from .regressor import Column
from .spatial import INERTIAL_NAMES, physical_margin, pseudo_inertia

#: Drive and friction columns constrained to be ≥ 0, by name prefix.
NON_NEGATIVE = ("Ia", "Fv", "Fc", "Fcp", "Fcn")
#: Solvers, in the order tried.
SOLVERS = ("CLARABEL", "SCS")
#: Name of the distance to the nominal parameters (``physical.prior`` in fit.json).
PRIOR = "weighted_euclidean"
#: A constraint is reported active when its slack, in the problem's scaled units (friction: in
#: ``D_k``, the change that moves the chi-square by one; bounds: in the body's mass and length
#: scales; a pseudo-inertia: relative to its largest scaled eigenvalue), is below this.
ACTIVE_TOLERANCE = 1e-4
#: Each scaled pseudo-inertia ``S J S`` (entries of order one) is kept ⪰ this times the identity
#: (and friction ≥ this times ``D_k``), so that the solution is semidefinite beyond the solvers'
#: tolerance (Clarabel about 1e-8, SCS about 1e-6 here), not only up to it.
PSD_MARGIN = 1e-5
#: Without a prior, the second solve keeps the chi-square within this of the best (statistically
#: indistinguishable fits: the one-σ confidence region) and takes the one closest to the nominal.
#: (Tighter values leave the interior-point solver too thin a feasible set: Clarabel then stops
#: at ``infeasible_inaccurate`` on the Panda log.)
TIE_BREAK = 1.0
#: Slack (scaled units) a model-file bound may lack in a solution that is accepted.
_BOUND_TOLERANCE = 1e-6
#: Nominal pseudo-inertia eigenvalues below this (relative to the largest) make a prior inconsistent.
_NOMINAL_TOLERANCE = -1e-9
#: Length scale (m) of a body whose nominal gives none.
_LENGTH_SCALE = 0.1


class PhysicalFitError(ValueError):
    """The physically consistent fit cannot be computed (bad prior or bounds, solver failure)."""


@dataclass(frozen=True)
class PhysicalOptions:
    """Settings of the physically consistent fit.

    Attributes
    ----------
    prior_weight
        ``W`` ≥ 0 of the pull towards the nominal parameters (module docstring).
    bounds
        Per body (the joint carrying the link), bounds from the model file.
    solver
        ``"CLARABEL"`` or ``"SCS"`` only; ``None``: Clarabel, then SCS if Clarabel fails.
    """

    prior_weight: float = 0.0
    bounds: dict[str, InertialBounds] = field(default_factory=dict)
    solver: str | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.prior_weight, (int, float)) and np.isfinite(self.prior_weight) and self.prior_weight >= 0):
            raise PhysicalFitError(f"--prior-weight {self.prior_weight!r}: must be a finite number ≥ 0")
        if self.solver is not None and self.solver not in SOLVERS:
            raise PhysicalFitError(f"solver {self.solver!r}: choose one of {', '.join(SOLVERS)}")

    @classmethod
    def from_robot(cls, robot: Robot, prior_weight: float = 0.0, solver: str | None = None) -> PhysicalOptions:
        """Options with the bounds the model file gives."""
        return cls(prior_weight, {j.name: j.bounds for j in robot.joints if j.bounds is not None}, solver)


@dataclass(frozen=True)
class Body:
    """The ten standard columns (regressor indices) of one body and the joint carrying it."""

    name: str
    columns: tuple[int, ...]


@dataclass(frozen=True)
class PhysicalSolution:
    """Result of :func:`solve_physical`.

    Attributes
    ----------
    estimate
        The base parameters ``K p`` implied by the consistent standard ones, with the reference
        (unconstrained) fit's covariance and σ, and residuals recomputed for them.
    standard
        The consistent standard parameters, regressor column order.
    record
        The ``physical`` record of fit.json (solver, status, prior, residual increase, active
        constraints, smallest pseudo-inertia eigenvalue per body).
    objective
        Chi-square increase over the reference fit plus the prior term, at the solution.
    """

    estimate: Estimate
    standard: NDArray[np.float64]
    record: dict[str, Any]
    objective: float


def bodies(columns: Sequence[Column]) -> tuple[Body, ...]:
    """Bodies of a regressor: runs of the ten standard columns ``XXk ... Mk`` of one joint."""
    out = []
    names = [c.name for c in columns]
    for k, column in enumerate(columns):
        suffix = column.name[2:]
        if column.name.startswith("XX") and suffix.isdigit():
            idx = tuple(range(k, k + 10))
            expected = [f"{n}{suffix}" for n in INERTIAL_NAMES]
            if names[k:k + 10] != expected:
                raise ValueError(f"regressor columns {names[k:k + 10]} are not the ten standard parameters {expected}")
            out.append(Body(column.joint, idx))
    return tuple(out)


def _kind(name: str) -> str:
    return name.rstrip("0123456789")


def weighted_sigma(acc: Accumulator, est: Estimate) -> float:
    """Weighted residual standard deviation of the reference fit (1 for converged WLS weights)."""
    scales = [est.weights[j] for j in acc.joints]
    rows = sum(f.rows for f in acc.factors)
    weighted_sq = sum(f.residual_sq(est.values) / s**2 for f, s in zip(acc.factors, scales))
    return float(np.sqrt(weighted_sq / max(rows - len(est.names), 1)))


def _column_scales(a0: NDArray[np.float64], units: Sequence[str], sigma: float) -> NDArray[np.float64]:
    """``D_k = sigma / ||R K e_k||``; columns without effect take the median of their unit."""
    norms = np.linalg.norm(a0, axis=0)
    acting = norms > 1e-12 * norms.max()
    scale = np.ones(len(units))
    scale[acting] = sigma / norms[acting]
    for k in np.flatnonzero(~acting):
        same = [scale[j] for j in np.flatnonzero(acting) if units[j] == units[k]]
        scale[k] = float(np.median(same)) if same else 1.0
    return scale


def _body_scales(nominal: NDArray[np.float64], body_list: Sequence[Body]) -> list[tuple[float, float]]:
    """Mass (kg) and length (m) scale of each body from its nominal parameters."""
    masses = [nominal[b.columns[9]] for b in body_list]
    typical = float(np.mean([m for m in masses if m > 0])) if any(m > 0 for m in masses) else 1.0
    out = []
    for b, m in zip(body_list, masses):
        p = nominal[list(b.columns)]
        trace_sigma = 0.5 * (p[0] + p[3] + p[5])  # ∫|r|² dm
        length = float(np.sqrt(trace_sigma / m)) if m > 0 and trace_sigma > 0 else _LENGTH_SCALE
        out.append((float(m) if m > 0 else typical, max(length, 1e-3)))
    return out


def _pseudo_map(mass: float, length: float) -> NDArray[np.float64]:
    """``16 x 10`` matrix: a body's ten parameters to ``S J S`` (row-major 4x4)."""
    s = np.diag([1 / length, 1 / length, 1 / length, 1.0]) / np.sqrt(mass)
    return np.column_stack([(s @ pseudo_inertia(e) @ s).ravel() for e in np.eye(10)])


def check_prior(columns: Sequence[Column], body_list: Sequence[Body]) -> None:
    """Raise :class:`PhysicalFitError` if a body's nominal (CAD) parameters are not physically consistent.

    Nominal drive and friction values are not checked: a negative one is a target the constraint
    ``≥ 0`` keeps the estimate from reaching.
    """
    nominal = np.array([c.nominal for c in columns])
    margins = {b.name: physical_margin(nominal[list(b.columns)]) for b in body_list}
    bad = [f"{name} (smallest pseudo-inertia eigenvalue {m:.3g} × the largest)"
           for name, m in margins.items() if m < _NOMINAL_TOLERANCE]
    if bad:
        raise PhysicalFitError(f"--prior-weight: the nominal (CAD) inertial parameters are not physically consistent: {', '.join(bad)}; "
                               "fix them in the model file or use --prior-weight 0")


def solve_physical(acc: Accumulator, est: Estimate, columns: Sequence[Column], base: BaseParameters,
                   options: PhysicalOptions | None = None) -> PhysicalSolution:
    """Physically consistent standard parameters closest (weighted) to a least-squares fit.

    Parameters
    ----------
    acc
        The fit's accumulated observations (per-joint QR factors).
    est
        The reference (unconstrained) estimate of ``acc``: its weights weigh the residual.
    columns
        The regressor's columns (names, units, nominal values, joints).
    base
        The base parameters ``beta = K p`` of those columns.
    options
        Prior weight, bounds, solver.

    Raises
    ------
    PhysicalFitError
        Bad bounds or prior, or neither solver found an optimal solution.
    """
    import cvxpy as cp  # heavy: only on this path

    options = options or PhysicalOptions()
    body_list = bodies(columns)
    names = [c.name for c in columns]
    units = [c.unit for c in columns]
    nominal = np.array([c.nominal for c in columns])
    _check_bounds(options.bounds, body_list, nominal)
    if options.prior_weight > 0:
        check_prior(columns, body_list)
    scales = [est.weights[j] for j in acc.joints]
    r, _ = stacked_factor(acc, scales)
    rows = sum(f.rows for f in acc.factors)
    sigma = weighted_sigma(acc, est)
    a0 = r @ base.kb
    d = _column_scales(a0, units, sigma)
    centre = nominal.copy()
    centre[list(base.independent)] += est.values - base.kb @ nominal  # K centre = beta_hat
    a = a0 * d / sigma

    delta = cp.Variable(len(names))
    p = centre + cp.multiply(d, delta)
    constraints, checks = _constraints(cp, p, body_list, names, nominal, d, options.bounds)
    chi_square = cp.sum_squares(a @ delta)
    distance = cp.sum_squares(delta + (centre - nominal) / d)

    def feasible(x: NDArray[np.float64]) -> bool:
        return all(slack(centre + d * x) >= floor for _, slack, floor in checks)

    if options.prior_weight > 0:
        objective = chi_square + options.prior_weight / rows * distance
        solver, status = _solve(cp, cp.Problem(cp.Minimize(objective), constraints), delta, options.solver, feasible)
    else:  # the best fit first; then, among (nearly) equally good fits, the closest to the nominal
        _solve(cp, cp.Problem(cp.Minimize(chi_square), constraints), delta, options.solver, feasible)
        best = float(chi_square.value)
        within = cp.norm(a @ delta, 2) <= np.sqrt(best + TIE_BREAK)  # a second-order cone, well scaled
        solver, status = _solve(cp, cp.Problem(cp.Minimize(distance), [*constraints, within]), delta, options.solver,
                                feasible)
        objective = chi_square
    standard = centre + d * np.asarray(delta.value, dtype=float)

    beta = base.kb @ standard
    residual_rms, rel, rel_raw = residual_statistics(acc, beta)
    estimate = Estimate(est.names, beta, est.std, relative_std(est.std, beta), est.covariance, est.cond, est.samples,
                        residual_rms, rel, rel_raw, "physical", est.weights)
    eigen = {b.name: float(np.linalg.eigvalsh(pseudo_inertia(standard[list(b.columns)]))[0]) for b in body_list}
    record = {
        "solver": solver, "status": status, "prior": PRIOR if options.prior_weight > 0 else "none",
        "prior_weight": float(options.prior_weight), "reference_estimator": est.estimator,
        "residual_increase_percent": rel - est.relative_error_percent,
        "active_constraints": [label for label, slack, _ in checks if slack(standard) <= ACTIVE_TOLERANCE],
        "min_pseudo_inertia_eigenvalue": eigen,
        "chi_square_increase": float(chi_square.value),
    }
    return PhysicalSolution(estimate, standard, record, float(objective.value))


def _check_bounds(bounds: dict[str, InertialBounds], body_list: Sequence[Body], nominal: NDArray[np.float64]) -> None:
    known = {b.name: b for b in body_list}
    for name, bound in bounds.items():
        if name not in known:
            raise PhysicalFitError(f"bounds of {name!r}: no body with inertial parameters is carried by that joint")
        if bound.mass_percent is not None and not nominal[known[name].columns[9]] > 0:
            raise PhysicalFitError(f"bounds of {name!r}: mass_percent needs a nominal mass > 0 (the model's is "
                                   f"{nominal[known[name].columns[9]]:g} kg); give the link's nominal mass")


def _constraints(cp: Any, p: Any, body_list: Sequence[Body], names: Sequence[str], nominal: NDArray[np.float64],
                 d: NDArray[np.float64], bounds: dict[str, InertialBounds]) -> tuple[list[Any], list[tuple[str, Any, float]]]:
    """cvxpy constraints, and per constraint a label, its scaled slack at a numeric ``p`` and the
    least slack a solution may have (0 where a margin is imposed: semidefinite, friction ≥ 0)."""
    constraints: list[Any] = []
    checks: list[tuple[str, Any]] = []
    for b, (mass, length) in zip(body_list, _body_scales(nominal, body_list)):
        idx = list(b.columns)
        lmap = _pseudo_map(mass, length)
        j = cp.reshape(lmap @ p[idx], (4, 4), order="C")
        constraints.append((j + j.T) / 2 >> PSD_MARGIN * np.eye(4))
        checks.append((f"pseudo-inertia of {b.name} ⪰ 0", lambda x, lmap=lmap, idx=idx: _relative_min_eig(lmap @ x[idx]), 0.0))
        bound = bounds.get(b.name)
        if bound is None:
            continue
        m = p[idx[9]]
        if bound.mass_percent is not None:
            m0 = nominal[idx[9]]
            lo, hi = m0 * (1 - bound.mass_percent / 100), m0 * (1 + bound.mass_percent / 100)
            constraints += [(m - lo) / mass >= 0, (hi - m) / mass >= 0]
            checks += [(f"mass of {b.name} ≥ {lo:.6g} kg", lambda x, k=idx[9], lo=lo, s=mass: (x[k] - lo) / s, -_BOUND_TOLERANCE),
                       (f"mass of {b.name} ≤ {hi:.6g} kg", lambda x, k=idx[9], hi=hi, s=mass: (hi - x[k]) / s, -_BOUND_TOLERANCE)]
        if bound.com_min is not None and bound.com_max is not None:
            for axis, (k, lo, hi) in enumerate(zip(idx[6:9], bound.com_min, bound.com_max)):
                s = mass * length
                constraints += [(p[k] - lo * m) / s >= 0, (hi * m - p[k]) / s >= 0]
                label = f"COM of {b.name} {'xyz'[axis]}"
                checks += [(f"{label} ≥ {lo:g} m", lambda x, k=k, lo=lo, km=idx[9], s=s: (x[k] - lo * x[km]) / s,
                            -_BOUND_TOLERANCE),
                           (f"{label} ≤ {hi:g} m", lambda x, k=k, hi=hi, km=idx[9], s=s: (hi * x[km] - x[k]) / s,
                            -_BOUND_TOLERANCE)]
    for k, name in enumerate(names):
        if _kind(name) in NON_NEGATIVE:
            constraints.append(p[k] / d[k] >= PSD_MARGIN)
            checks.append((f"{name} ≥ 0", lambda x, k=k: x[k] / d[k], 0.0))
    return constraints, checks


def _relative_min_eig(flat: NDArray[np.float64]) -> float:
    eig = np.linalg.eigvalsh(flat.reshape(4, 4))
    return float(eig[0] / max(abs(eig[-1]), np.finfo(float).tiny))


def _solve(cp: Any, problem: Any, variable: Any, only: str | None,
           feasible: Callable[[NDArray[np.float64]], bool]) -> tuple[str, str]:
    """Solve with Clarabel, else SCS (or ``only`` that one); the solver and status used.

    A solution (``optimal``, or ``optimal_inaccurate``: the status then says so) is accepted
    only if ``feasible`` (every constraint checked with numpy on the solution).
    """
    failures = []
    for solver in (only,) if only else SOLVERS:
        try:
            with warnings.catch_warnings():  # cvxpy warns of inaccurate solutions: the status says it
                warnings.simplefilter("ignore", UserWarning)
                if solver == "SCS":
                    problem.solve(solver=solver, eps_abs=1e-7, eps_rel=1e-7, max_iters=100_000)
                else:
                    problem.solve(solver=solver)
        except cp.error.SolverError as exc:
            failures.append(f"{solver}: {str(exc).splitlines()[0] if str(exc) else 'solver error'}")
            continue
        if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and variable.value is not None:
            if feasible(np.asarray(variable.value, dtype=float)):
                return solver, problem.status
            failures.append(f"{solver}: {problem.status} but a constraint is violated at its solution")
            continue
        failures.append(f"{solver}: {problem.status}")
    infeasible = any(s in f for f in failures for s in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE))
    raise PhysicalFitError(
        f"the physically consistent fit failed ({'; '.join(failures)}); "
        + ("the model file's bounds leave no physically consistent parameters: widen them"
           if infeasible else "check the bounds, or try --estimator wls to see the unconstrained fit")
    )
