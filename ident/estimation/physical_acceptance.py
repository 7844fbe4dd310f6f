"""Acceptance of the physically consistent fit's solutions (:mod:`ident.estimation.physical`).

An SDP solver's ``optimal`` point lies within its feasibility tolerance of the constraints, not
inside them. :func:`accept_solution` checks what was constrained, in the scaled units of
:class:`ScaledProblem`, against the solver's own tolerance: a solution is *near-feasible* when
no constraint (:class:`Check`) lacks more of its margin than :data:`NEAR_FEASIBLE` tolerances
times the solution's scale (:func:`solution_scale`); a near-feasible solution is polished (each
scaled pseudo-inertia projected onto ``{S J S ⪰ PSD_MARGIN·1}``, the nearest such matrix in the
Frobenius norm, Higham 1988; friction and rotor inertias raised to their margin), every
constraint is checked again, and the polish may raise the chi-square by at most
:data:`POLISH_CHI_SQUARE`; otherwise :class:`SolutionRefused` names the worst constraint.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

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
#: Near-feasible: no constraint lacks more of its margin than this many feasibility tolerances
#: times the solution's scale (:func:`solution_scale`). The solvers bound the largest entry of
#: the residual; a 4x4 matrix's eigenvalues move by at most 4 times its largest entry's change,
#: and Clarabel's residual is relative to a sum of three norms (:func:`accept_solution`): 4 × 3.
NEAR_FEASIBLE = 12.0
#: The polish may raise the chi-square (with a prior, the objective: the same units) by at most
#: this: a tenth of :data:`TIE_BREAK`, the width of the fits the data cannot tell apart.
POLISH_CHI_SQUARE = 0.1 * TIE_BREAK


class PhysicalFitError(ValueError):
    """The physically consistent fit cannot be computed (bad prior or bounds, solver failure)."""


@dataclass(frozen=True)
class Check:
    """One constraint of the SDP, evaluated on numeric standard parameters ``p`` in its scaled units.

    Attributes
    ----------
    label
        What it says (``active_constraints`` of fit.json names it so).
    slack
        Its scaled slack at ``p`` (a pseudo-inertia: the smallest eigenvalue of ``S J S``).
    size
        The constraint's magnitude at ``p``, part of the solution's scale (a pseudo-inertia and
        its body's bounds: the largest eigenvalue of ``S J S``; friction: its value).
    floor
        The margin the SDP imposes: :data:`PSD_MARGIN` (pseudo-inertias, friction), 0 (bounds).
    relative
        Active when the slack is below :data:`ACTIVE_TOLERANCE` times ``size`` (pseudo-inertias),
        else below :data:`ACTIVE_TOLERANCE`.
    """

    label: str
    slack: Callable[[NDArray[np.float64]], float]
    size: Callable[[NDArray[np.float64]], float]
    floor: float
    relative: bool = False

    def shortfall(self, p: NDArray[np.float64]) -> float:
        """How much of the margin ``p`` lacks, scaled units (0: it holds)."""
        return max(self.floor - self.slack(p), 0.0)

    def active(self, p: NDArray[np.float64]) -> bool:
        """Whether the constraint is active at ``p`` (see ``relative``)."""
        return self.slack(p) <= ACTIVE_TOLERANCE * (abs(self.size(p)) if self.relative else 1.0)


@dataclass(frozen=True)
class ScaledProblem:
    """The SDP in the scaled variable ``delta`` (``p = centre + d·delta``), symbolic and numeric.

    Attributes
    ----------
    centre, d
        ``p = centre + d·delta``.
    a
        Chi-square increase ``||a delta||²``.
    offset
        Distance to the nominal ``||delta + offset||²``.
    rows
        Rows of the fit (the prior's weight is per row).
    checks
        Every constraint, evaluated numerically (:class:`Check`).
    pseudo
        Per body: its name, the ``16 x 10`` map of its ten parameters to ``S J S`` and their indices.
    non_negative
        Indices of the friction and rotor columns kept ≥ ``PSD_MARGIN·d``.
    variable, constraints
        The cvxpy variable ``delta`` and constraints.
    """

    centre: NDArray[np.float64]
    d: NDArray[np.float64]
    a: NDArray[np.float64]
    offset: NDArray[np.float64]
    rows: int
    checks: tuple[Check, ...]
    pseudo: tuple[tuple[str, NDArray[np.float64], list[int]], ...]
    non_negative: tuple[int, ...]
    variable: Any
    constraints: list[Any]

    def standard(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Standard parameters of ``delta = x``."""
        return self.centre + self.d * x

    def chi_square(self, x: NDArray[np.float64]) -> float:
        """Chi-square increase over the reference fit at ``delta = x``."""
        return float(np.sum((self.a @ x) ** 2))

    def distance(self, x: NDArray[np.float64]) -> float:
        """Weighted squared distance to the nominal at ``delta = x`` (the prior, per unit weight)."""
        return float(np.sum((x + self.offset) ** 2))

    def polish(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """``p`` with each scaled pseudo-inertia projected onto ``{S J S ⪰ PSD_MARGIN·1}`` (its
        eigenvalues below the margin raised to it) and friction raised to ``PSD_MARGIN·d``."""
        q = p.copy()
        for _, lmap, idx in self.pseudo:
            j = (lmap @ p[idx]).reshape(4, 4)
            lam, vec = np.linalg.eigh((j + j.T) / 2)
            if lam[0] < PSD_MARGIN:
                clipped = (vec * np.maximum(lam, PSD_MARGIN)) @ vec.T
                # exact: the ten parameters map one to one onto the symmetric 4x4 matrices
                q[idx] = np.linalg.lstsq(lmap, clipped.ravel(), rcond=None)[0]
        for k in self.non_negative:
            q[k] = max(q[k], PSD_MARGIN * self.d[k])
        return q


@dataclass(frozen=True)
class Acceptance:
    """A solver's solution as accepted by :func:`accept_solution`.

    Attributes
    ----------
    x
        The accepted ``delta`` (polished if ``polished``).
    polished
        Whether the polish changed the solution (a pseudo-inertia or friction term below its
        margin; a bound, which it does not repair, can lack a little without it).
    shortfall
        The most any constraint lacks of its margin at the solver's solution, scaled units.
    scale
        The solver's solution's scale (:func:`solution_scale`).
    achieved_margin
        Smallest scaled slack, after polishing, of the constraints with a margin (pseudo-inertias'
        smallest scaled eigenvalues, friction in ``d``); ``None`` without such constraints.
    chi_square_change
        Chi-square (with a prior, objective) change caused by the polish.
    """

    x: NDArray[np.float64]
    polished: bool
    shortfall: float
    scale: float
    achieved_margin: float | None
    chi_square_change: float


class SolutionRefused(PhysicalFitError):
    """A solver's ``optimal`` solution is too far from feasible, or its polish costs too much."""


def accept_solution(problem: ScaledProblem, x: NDArray[np.float64], tolerance: float,
                    cost: Callable[[NDArray[np.float64]], float], extra: Sequence[Check] = ()) -> Acceptance:
    """Check a solver's solution against what was constrained; polish it if near-feasible.

    A solver stops at ``optimal`` when its constraint residual is within ``tolerance`` relative
    to the size of its own vectors (Clarabel: ``max(1, |b| + |x| + |s|)``; SCS: 1 and the largest
    of ``|Ax|``, ``|s|``, ``|b|``; largest entries), which hold ``delta`` and every constraint's
    value: a constraint may then lack up to about ``tolerance`` times :func:`solution_scale` of
    its margin. Near-feasible: none lacks more than :data:`NEAR_FEASIBLE` times that.

    Parameters
    ----------
    problem
        The scaled problem solved.
    x
        The solver's ``delta``.
    tolerance
        The solver's feasibility tolerance (:data:`ident.estimation.physical.FEASIBILITY_TOLERANCE`).
    cost
        Chi-square-unit objective whose increase by the polish is bounded by :data:`POLISH_CHI_SQUARE`.
    extra
        Constraints checked on the solver's solution only (the chi-square bound of the second
        solve without a prior: the polish's chi-square change is bounded instead).

    Raises
    ------
    SolutionRefused
        A constraint lacks more than that of its margin, before or after the polish, or the polish
        raises ``cost`` by more than :data:`POLISH_CHI_SQUARE`.
    """
    p = problem.standard(x)
    scale = solution_scale(problem, x)
    limit = NEAR_FEASIBLE * tolerance * scale
    worst = _worst((*problem.checks, *extra), p)
    q = problem.polish(p)
    polished = bool(np.any(q != p))
    y = (q - problem.centre) / problem.d if polished else x
    change = cost(y) - cost(x)
    if worst[1] > limit:
        raise SolutionRefused(f"{_describe(worst, p)}, more than {NEAR_FEASIBLE:g} × its feasibility tolerance "
                              f"{tolerance:g} × the solution's scale {scale:.3g} "
                              f"(projecting it onto the constraints would change the chi-square by {change:+.3g}): "
                              "too far from feasible to polish")
    after = _worst(problem.checks, q)
    margins = [c.slack(q) for c in problem.checks if c.floor > 0]
    achieved = min(margins) if margins else None
    if after[1] > NEAR_FEASIBLE * tolerance * solution_scale(problem, y) or not (achieved is None or achieved > 0):
        raise SolutionRefused(f"after polishing, {_describe(after, q)}: not accepted")
    if change > POLISH_CHI_SQUARE:
        raise SolutionRefused(f"{_describe(worst, p)}; projecting it onto the constraints raises the chi-square by "
                              f"{change:.3g}, more than {POLISH_CHI_SQUARE:g}: not accepted")
    return Acceptance(y, polished, worst[1], scale, achieved, change)


def solution_scale(problem: ScaledProblem, x: NDArray[np.float64]) -> float:
    """Size of a solution as a solver measures it: ``max(1, |delta|, every constraint's |size|)``."""
    p = problem.standard(x)
    return float(max(1.0, np.max(np.abs(x), initial=0.0), *(abs(c.size(p)) for c in problem.checks)))


def _worst(checks: Sequence[Check], p: NDArray[np.float64]) -> tuple[Check | None, float]:
    """The constraint that lacks most of its margin at ``p``, and by how much."""
    return max(((c, c.shortfall(p)) for c in checks), key=lambda cs: cs[1], default=(None, 0.0))


def _describe(worst: tuple[Check | None, float], p: NDArray[np.float64]) -> str:
    check, shortfall = worst
    if check is None:
        return "there is no constraint"
    return (f"{check.label} misses its margin: scaled slack {check.slack(p):.3g} where the SDP imposed ≥ "
            f"{check.floor:g}, short by {shortfall:.2g}")
