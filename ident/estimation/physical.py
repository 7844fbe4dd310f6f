"""Physically consistent identification: a semidefinite program over the standard parameters.

The least-squares estimate ``beta_hat`` of the base parameters (WLS, Gautier 1997) can be
physically impossible: a negative mass, an inertia violating the triangle inequality, negative
friction. :func:`solve_physical` instead finds the full standard parameter vector ``p``
(regressor column order: every body's ``XX XY XZ YY YZ ZZ MX MY MZ M``, then the drive,
friction, spring and compensator columns) that minimises the same weighted torque residual of
the base model,

    ||W (tau - Y_b K p)||^2 = ||R (K p - beta_hat)||^2 + const,

(``R`` the stacked weighted triangular factor of the streamed fit, ``K`` the base map
``beta = K p`` of :class:`ident.dynamics.base.BaseParameters`) subject to

* every body's 4x4 pseudo-inertia ``J(p) = [[½tr(I)·1 − I, m c], [(m c)ᵀ, m]]`` positive
  semidefinite (Wensing, Kim, Slotine, IEEE RA-L 2017: the body is a non-negative mass
  distribution; this implies ``m ≥ 0`` and the triangle inequalities);
* rotor inertias ``Ia``, viscous ``Fv``, Coulomb ``Fc``/``Fcp``/``Fcn`` and Stribeck ``Fst``
  coefficients ≥ 0 (``Fst = Fs - Fc``: the static friction is at least the Coulomb level)
  (offsets ``Fo``, springs ``K`` and compensators ``Mcomp`` are free);
* the model file's optional bounds per body (:class:`ident.models.robot.InertialBounds`): mass within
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

Solved by cvxpy with Clarabel, or SCS if Clarabel fails; the acceptance of its solutions is
:mod:`ident.estimation.physical_acceptance` (its names are importable from here too). A solver's ``optimal`` point lies
within its feasibility tolerance of the constraints, not inside them, so the acceptance checks
what was constrained, in the scaled units, against the solver's own tolerance
(:data:`FEASIBILITY_TOLERANCE`, of the settings :data:`SOLVER_SETTINGS` passes): a solution is
*near-feasible* when no constraint lacks more of its margin than :data:`NEAR_FEASIBLE`
tolerances times the solution's scale (:func:`solution_scale`: the solvers' residuals are
relative to the size of their vectors). A near-feasible solution is polished: each scaled
pseudo-inertia is projected onto ``{S J S ⪰ PSD_MARGIN·1}`` (eigenvalues below the margin raised to it: the
nearest such matrix in the Frobenius norm, Higham 1988), mapped back to the body's ten
parameters (linear in ``J``), friction and rotor inertias raised to ``PSD_MARGIN·D_k``; then
every constraint is checked again, and the polish may raise the chi-square (with a prior, the
objective) by at most :data:`POLISH_CHI_SQUARE`. The status must be ``optimal`` (or
``optimal_inaccurate``, then recorded, and held to the same tolerance). Otherwise
:class:`PhysicalFitError`, naming the worst constraint (never a silent fallback to least
squares). The σ reported with the result are the reference (unconstrained) fit's.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.base import BaseParameters
from ident.estimation.estimators import Finished
from ident.estimation.least_squares import (
    Accumulator,
    Estimate,
    relative_std,
    residual_statistics,
    stacked_factor,
)
from ident.estimation.physical_acceptance import (
    ACTIVE_TOLERANCE,
    NEAR_FEASIBLE,
    POLISH_CHI_SQUARE,
    PSD_MARGIN,
    TIE_BREAK,
    Acceptance,
    Check,
    PhysicalFitError,
    ScaledProblem,
    SolutionRefused,
    accept_solution,
    solution_scale,
)
from ident.estimation.result import StandardParameter
from ident.models.robot import InertialBounds, Robot
from ident.dynamics.regressor import Column, column_kind
from ident.models.spatial import INERTIAL_NAMES, physical_margin, pseudo_inertia

#: Drive and friction columns constrained to be ≥ 0, by name prefix.
NON_NEGATIVE = ("Ia", "Fv", "Fc", "Fcp", "Fcn", "Fst")
#: Solvers, in the order tried.
SOLVERS = ("CLARABEL", "SCS")
#: Name of the distance to the nominal parameters (``physical.prior`` in fit.json).
PRIOR = "weighted_euclidean"
#: Settings passed to each solver. Clarabel's are its documented defaults (``tol_feas``,
#: ``tol_gap_abs``, ``tol_gap_rel`` = 1e-8), passed so that the acceptance's tolerance is the one
#: it ran with; SCS's are tighter than its defaults (1e-4).
SOLVER_SETTINGS: dict[str, dict[str, float]] = {
    "CLARABEL": {"tol_feas": 1e-8, "tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8},
    "SCS": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iters": 100_000},
}
#: Each solver's feasibility tolerance in :data:`SOLVER_SETTINGS`: the residual of the
#: constraints it allows at an ``optimal`` stop, relative to the size of the data and solution
#: (Clarabel ``tol_feas``; SCS ``eps_abs`` + ``eps_rel`` times the largest of ``|Ax|``, ``|s|``, ``|b|``).
FEASIBILITY_TOLERANCE = {"CLARABEL": 1e-8, "SCS": 1e-7}
#: Nominal pseudo-inertia eigenvalues below this (relative to the largest) make a prior inconsistent.
_NOMINAL_TOLERANCE = -1e-9
#: Length scale (m) of a body whose nominal gives none.
_LENGTH_SCALE = 0.1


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
        constraints, smallest pseudo-inertia eigenvalue per body, chi-square increase, and the
        acceptance: the solver's feasibility tolerance and shortfall, whether the solution was
        polished, the chi-square change that caused and the achieved margin).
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


def scaled_problem(acc: Accumulator, est: Estimate, columns: Sequence[Column], base: BaseParameters,
                   options: PhysicalOptions) -> ScaledProblem:
    """The scaled SDP of a fit (module docstring), cvxpy constraints and numeric checks.

    Raises
    ------
    PhysicalFitError
        Bad bounds, or a prior with physically inconsistent nominal bodies.
    """
    import cvxpy as cp  # heavy: only on this path

    body_list = bodies(columns)
    names = [c.name for c in columns]
    units = [c.unit for c in columns]
    nominal = np.array([c.nominal for c in columns])
    _check_bounds(options.bounds, body_list, nominal)
    if options.prior_weight > 0:
        check_prior(columns, body_list)
    scales = [est.weights[j] for j in acc.joints]
    r, _ = stacked_factor(acc, scales)
    sigma = weighted_sigma(acc, est)
    a0 = r @ base.kb
    d = _column_scales(a0, units, sigma)
    centre = nominal.copy()
    centre[list(base.independent)] += est.values - base.kb @ nominal  # K centre = beta_hat
    _check_representable(centre, nominal, names, base, est)
    delta = cp.Variable(len(names))
    constraints, checks, pseudo = _constraints(cp, centre + cp.multiply(d, delta), body_list, names, nominal, d,
                                               options.bounds)
    non_negative = tuple(k for k, name in enumerate(names) if column_kind(name) in NON_NEGATIVE)
    return ScaledProblem(centre, d, a0 * d / sigma, (centre - nominal) / d, sum(f.rows for f in acc.factors),
                         tuple(checks), tuple(pseudo), non_negative, delta, constraints)


def _check_representable(centre: NDArray[np.float64], nominal: NDArray[np.float64], names: Sequence[str],
                         base: BaseParameters, est: Estimate) -> None:
    """Raise :class:`PhysicalFitError` if the nominal values are so large (or not finite) that, in
    double precision, the problem's centre no longer reproduces the identified base parameters
    within their σ: the nominal swamps the data (e.g. a mass of 1e300 kg in the model file), and
    the solver would receive numbers it cannot represent (Clarabel panicked)."""
    miss = np.abs(base.kb @ centre - est.values)
    # a miss within the σ, or within the solvers' relative tolerance (about 1e-8) of the value, is harmless
    allowed = np.maximum(np.where(np.isfinite(est.std), est.std, np.inf), 1e-8 * np.abs(est.values))
    if not (np.isfinite(centre).all() and np.isfinite(nominal).all()) or np.any(miss > allowed):
        k = int(np.argmax(np.where(np.isfinite(nominal), np.abs(nominal), np.inf)))
        raise PhysicalFitError(f"the model file's nominal {names[k]} = {nominal[k]:.6g} is too large for the "
                               "physically consistent fit: next to it, double precision cannot carry the identified "
                               "values (the base parameters are missed by more than their σ); fix the model file's "
                               "inertial values, or use --estimator wls")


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
        Bad bounds or prior, or neither solver found an optimal solution that is feasible, or
        near-feasible and polished (:func:`accept_solution`).
    """
    import cvxpy as cp  # heavy: only on this path

    options = options or PhysicalOptions()
    problem = scaled_problem(acc, est, columns, base, options)
    delta, constraints = problem.variable, problem.constraints
    chi_square = cp.sum_squares(problem.a @ delta)
    distance = cp.sum_squares(delta + problem.offset)
    if options.prior_weight > 0:
        weight = options.prior_weight / problem.rows

        def cost(x: NDArray[np.float64]) -> float:
            return problem.chi_square(x) + weight * problem.distance(x)

        solver, status, accepted = _solve(cp, cp.Problem(cp.Minimize(chi_square + weight * distance), constraints),
                                          options.solver, lambda x, tol: accept_solution(problem, x, tol, cost))
        objective = cost(accepted.x)
    else:  # the best fit first; then, among (nearly) equally good fits, the closest to the nominal
        _, _, first = _solve(cp, cp.Problem(cp.Minimize(chi_square), constraints), options.solver,
                             lambda x, tol: accept_solution(problem, x, tol, problem.chi_square))
        bound = problem.chi_square(first.x) + TIE_BREAK  # that of a (polished) feasible point
        within = cp.norm(problem.a @ delta, 2) <= np.sqrt(bound)  # a second-order cone, well scaled
        fit_bound = Check(f"chi-square increase ≤ {bound:.6g}", lambda p: bound - problem.chi_square(
            (p - problem.centre) / problem.d), lambda _: bound, 0.0)
        solver, status, accepted = _solve(
            cp, cp.Problem(cp.Minimize(distance), [*constraints, within]), options.solver,
            lambda x, tol: accept_solution(problem, x, tol, problem.chi_square, (fit_bound,)))
        objective = problem.chi_square(accepted.x)
    standard = problem.standard(accepted.x)

    beta = base.kb @ standard
    residual_rms, rel, rel_raw = residual_statistics(acc, beta)
    estimate = Estimate(est.names, beta, est.std, relative_std(est.std, beta), est.covariance, est.cond, est.samples,
                        residual_rms, rel, rel_raw, "physical", est.weights)
    eigen = {name: float(np.linalg.eigvalsh(pseudo_inertia(standard[idx]))[0]) for name, _, idx in problem.pseudo}
    record = {
        "solver": solver, "status": status, "prior": PRIOR if options.prior_weight > 0 else "none",
        "prior_weight": float(options.prior_weight), "reference_estimator": est.estimator,
        "residual_increase_percent": rel - est.relative_error_percent,
        "active_constraints": [c.label for c in problem.checks if c.active(standard)],
        "min_pseudo_inertia_eigenvalue": eigen,
        "chi_square_increase": problem.chi_square(accepted.x),
        "feasibility_tolerance": FEASIBILITY_TOLERANCE[solver],
        "margin_shortfall": accepted.shortfall,
        "solution_scale": accepted.scale,
        "polished": accepted.polished,
        "polish_chi_square_change": accepted.chi_square_change,
        "achieved_margin": accepted.achieved_margin,
    }
    return PhysicalSolution(estimate, standard, record, objective)


def settings(robot: Robot, prior_weight: float = 0.0) -> PhysicalOptions:
    """The settings step of ``--estimator physical`` (:mod:`ident.estimation.estimators`): the
    prior weight and the model file's bounds."""
    return PhysicalOptions.from_robot(robot, prior_weight)


def finish(problem: Any, est: Estimate, options: PhysicalOptions | None) -> Finished:
    """The finish step of ``--estimator physical`` (:mod:`ident.estimation.estimators`):
    :func:`solve_physical` from the WLS ``est`` of ``problem``'s merged factors
    (:class:`ident.estimation.engine.Problem`); σ stay the reference fit's.

    Raises
    ------
    PhysicalFitError
        Bad bounds or prior, or the solver failed.
    """
    solution = solve_physical(problem.acc, est, problem.regressor.columns, problem.base, options)
    standard = tuple(StandardParameter(c.name, float(v), c.nominal, c.unit)
                     for c, v in zip(problem.regressor.columns, solution.standard))
    return Finished(solution.estimate, standard, solution.record)


def _check_bounds(bounds: dict[str, InertialBounds], body_list: Sequence[Body], nominal: NDArray[np.float64]) -> None:
    known = {b.name: b for b in body_list}
    for name, bound in bounds.items():
        if name not in known:
            raise PhysicalFitError(f"bounds of {name!r}: no body with inertial parameters is carried by that joint")
        if bound.mass_percent is not None and not nominal[known[name].columns[9]] > 0:
            raise PhysicalFitError(f"bounds of {name!r}: mass_percent needs a nominal mass > 0 (the model's is "
                                   f"{nominal[known[name].columns[9]]:g} kg); give the link's nominal mass")


def _constraints(cp: Any, p: Any, body_list: Sequence[Body], names: Sequence[str], nominal: NDArray[np.float64],
                 d: NDArray[np.float64], bounds: dict[str, InertialBounds]
                 ) -> tuple[list[Any], list[Check], list[tuple[str, NDArray[np.float64], list[int]]]]:
    """cvxpy constraints, the same as numeric :class:`Check` s, and per body its ``S J S`` map."""
    constraints: list[Any] = []
    checks: list[Check] = []
    pseudo = []
    for b, (mass, length) in zip(body_list, _body_scales(nominal, body_list)):
        idx = list(b.columns)
        lmap = _pseudo_map(mass, length)
        pseudo.append((b.name, lmap, idx))
        j = cp.reshape(lmap @ p[idx], (4, 4), order="C")
        constraints.append((j + j.T) / 2 >> PSD_MARGIN * np.eye(4))

        def eig(x: NDArray[np.float64], lmap: NDArray[np.float64] = lmap, idx: list[int] = idx) -> NDArray[np.float64]:
            return np.linalg.eigvalsh((lmap @ x[idx]).reshape(4, 4))

        def largest(x: NDArray[np.float64], eig: Callable[..., NDArray[np.float64]] = eig) -> float:
            return float(eig(x)[-1])

        checks.append(Check(f"pseudo-inertia of {b.name} ⪰ 0", lambda x, eig=eig: float(eig(x)[0]), largest,
                            PSD_MARGIN, relative=True))
        bound = bounds.get(b.name)
        if bound is None:
            continue
        m = p[idx[9]]
        if bound.mass_percent is not None:
            m0 = nominal[idx[9]]
            lo, hi = m0 * (1 - bound.mass_percent / 100), m0 * (1 + bound.mass_percent / 100)
            constraints += [(m - lo) / mass >= 0, (hi - m) / mass >= 0]
            checks += [Check(f"mass of {b.name} ≥ {lo:.6g} kg", lambda x, k=idx[9], lo=lo, s=mass: (x[k] - lo) / s,
                             largest, 0.0),
                       Check(f"mass of {b.name} ≤ {hi:.6g} kg", lambda x, k=idx[9], hi=hi, s=mass: (hi - x[k]) / s,
                             largest, 0.0)]
        if bound.com_min is not None and bound.com_max is not None:
            for axis, (k, lo, hi) in enumerate(zip(idx[6:9], bound.com_min, bound.com_max)):
                s = mass * length
                constraints += [(p[k] - lo * m) / s >= 0, (hi * m - p[k]) / s >= 0]
                label = f"COM of {b.name} {'xyz'[axis]}"
                checks += [Check(f"{label} ≥ {lo:g} m", lambda x, k=k, lo=lo, km=idx[9], s=s: (x[k] - lo * x[km]) / s,
                                 largest, 0.0),
                           Check(f"{label} ≤ {hi:g} m", lambda x, k=k, hi=hi, km=idx[9], s=s: (hi * x[km] - x[k]) / s,
                                 largest, 0.0)]
    for k, name in enumerate(names):
        if column_kind(name) in NON_NEGATIVE:
            constraints.append(p[k] / d[k] >= PSD_MARGIN)
            checks.append(Check(f"{name} ≥ 0", lambda x, k=k: x[k] / d[k], lambda x, k=k: x[k] / d[k], PSD_MARGIN))
    return constraints, checks, pseudo


def _solve(cp: Any, problem: Any, only: str | None,
           accept: Callable[[NDArray[np.float64], float], Acceptance]) -> tuple[str, str, Acceptance]:
    """Solve with Clarabel, else SCS (or ``only`` that one); the solver, status and accepted solution.

    A solution (``optimal``, or ``optimal_inaccurate``: the status then says so) is taken only if
    ``accept`` (given it and the solver's feasibility tolerance) does not refuse it.
    """
    failures = []
    variable = problem.variables()[0]
    for solver in (only,) if only else SOLVERS:
        try:
            with warnings.catch_warnings():  # cvxpy warns of inaccurate solutions: the status says it
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=solver, **SOLVER_SETTINGS[solver])
        except cp.error.SolverError as exc:
            failures.append(f"{solver}: {str(exc).splitlines()[0] if str(exc) else 'solver error'}")
            continue
        except BaseException as exc:  # Clarabel's Rust panics reach Python as pyo3's PanicException, a BaseException
            if type(exc).__name__ != "PanicException":
                raise
            failures.append(f"{solver}: the solver failed ({str(exc).splitlines()[0] if str(exc) else 'panic'})")
            continue
        if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and variable.value is not None:
            try:
                return solver, problem.status, accept(np.asarray(variable.value, dtype=float),
                                                      FEASIBILITY_TOLERANCE[solver])
            except SolutionRefused as exc:
                failures.append(f"{solver}: {problem.status} but {exc}")
                continue
        failures.append(f"{solver}: {problem.status}")
    infeasible = any(s in f for f in failures for s in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE))
    raise PhysicalFitError(
        f"the physically consistent fit failed ({'; '.join(failures)}); "
        + ("the model file's bounds leave no physically consistent parameters: widen them"
           if infeasible else "check the bounds, or try --estimator wls to see the unconstrained fit")
    )


__all__ = ["ACTIVE_TOLERANCE", "NEAR_FEASIBLE", "POLISH_CHI_SQUARE", "PSD_MARGIN", "TIE_BREAK", "Acceptance", "Check",
           "PhysicalFitError", "PhysicalOptions", "ScaledProblem", "SolutionRefused", "accept_solution", "finish",
           "settings", "solution_scale", "solve_physical"]
