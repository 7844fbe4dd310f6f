"""The physical fit re-checks every constraint after polishing.

:func:`ident.estimation.physical.accept_solution` accepts a solver's near-feasible point (no constraint
short of its margin by more than ``NEAR_FEASIBLE × tolerance × scale``, the allowance), polishes
it onto the margins, and checks every constraint again: the polish moves only what it repairs
(pseudo-inertias, friction), and can push a bound that was near its allowance beyond it. A
problem small enough to follow by hand: parameters ``p = (a, b)``, the variable ``delta = p``;
a friction-like constraint ``a ≥ PSD_MARGIN`` that the polish raises onto the margin, and a
bound ``a + b ≤ 1`` that it does not repair. The solver's point lacks 0.5 allowance of the
margin and 0.8 of the bound (near-feasible); the polish raises ``a`` by 0.5 allowance, so the
bound then lacks 1.3 allowances and the solution must be refused ("after polishing"). With the
bound short by only 0.3 allowance it becomes 0.8 after the polish and is accepted (the premise:
the refusal comes from the re-check, not from the first check). A point whose bound lacks 2
allowances is refused before any polish ("too far from feasible to polish").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from ident.estimation import physical

TOLERANCE = physical.FEASIBILITY_TOLERANCE["CLARABEL"]
ALLOWANCE = physical.NEAR_FEASIBLE * TOLERANCE  # the solution's scale is 1 here (every size ≤ 1)


@dataclass(frozen=True)
class TwoParameters:
    """The duck-typed scaled problem :func:`ident.estimation.physical.accept_solution` reads."""

    centre: np.ndarray = field(default_factory=lambda: np.zeros(2))
    d: np.ndarray = field(default_factory=lambda: np.ones(2))

    @property
    def checks(self) -> tuple[physical.Check, ...]:
        return (physical.Check("a ≥ 0", lambda p: p[0], lambda p: p[0], physical.PSD_MARGIN),
                physical.Check("a + b ≤ 1", lambda p: 1.0 - p[0] - p[1], lambda p: 1.0, 0.0))

    def standard(self, x: np.ndarray) -> np.ndarray:
        return self.centre + self.d * x

    def polish(self, p: np.ndarray) -> np.ndarray:
        return np.array([max(p[0], physical.PSD_MARGIN), p[1]])


def solver_point(bound_short: float) -> np.ndarray:
    a = physical.PSD_MARGIN - 0.5 * ALLOWANCE
    return np.array([a, 1.0 - a + bound_short * ALLOWANCE])


def test_a_bound_pushed_beyond_the_allowance_by_the_polish_is_refused() -> None:
    problem = TwoParameters()
    with pytest.raises(physical.SolutionRefused, match=r"after polishing, a \+ b ≤ 1 misses its margin"):
        physical.accept_solution(problem, solver_point(0.8), TOLERANCE, lambda x: 0.0)


def test_a_bound_left_within_the_allowance_is_accepted() -> None:
    accepted = physical.accept_solution(TwoParameters(), solver_point(0.3), TOLERANCE, lambda x: 0.0)
    assert accepted.polished and accepted.x[0] == physical.PSD_MARGIN
    assert accepted.shortfall == pytest.approx(0.5 * ALLOWANCE, rel=1e-6)


def test_a_point_beyond_the_allowance_is_refused_before_polishing() -> None:
    x = np.array([1.0 - 2.0 * ALLOWANCE, 2.0 * ALLOWANCE + 2.0 * ALLOWANCE])  # a holds; the bound lacks 2 allowances
    with pytest.raises(physical.SolutionRefused, match=r"a \+ b ≤ 1 misses its margin.*too far from feasible to polish"):
        physical.accept_solution(TwoParameters(), x, TOLERANCE, lambda x: 0.0)
