"""What ``ident design`` returns: the designed trajectory, its margins on the fine grid, and what
each start achieved."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ident.motion.trajectory import Multisine

from excitation.solver import CONVERGED, STALLED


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
    """A designed trajectory with its achieved criterion and fine-grid margins.

    ``status`` says what the kept start's solve achieved, in words; ``starts`` keeps IPOPT's
    raw return status of every start (``ipopt_status``).
    """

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
    collision_pairs: dict[str, list[str]] = field(default_factory=dict)
    #: Closed chains: the lowest singularity measure allowed (the ``singularity`` margin is the
    #: lowest measure on the fine grid minus this); ``None`` for a tree.
    singularity_bound: float | None = None
    #: Where the multisine was designed: ``"joints"`` (its coordinates are the actuated joints) or
    #: ``"platform"`` (a platform's coordinates; the joints follow by inverse kinematics).
    space: str = "joints"


@dataclass(frozen=True)
class StartResult:
    """What one start returns from its worker."""

    index: int
    seed: int
    x: NDArray[np.float64]
    ipopt_status: str
    iterations: int
    margins: Margins
    cond: float
    messages: tuple[str, ...]
    activated: tuple[str, ...]
    seconds: float


def solve_status(ipopt_status: str, feasible: bool) -> str:
    """What a solve achieved, in words, from IPOPT's return status and the fine-grid check."""
    if not feasible:
        return f"infeasible on the fine grid (IPOPT: {ipopt_status})"
    if ipopt_status in CONVERGED:
        return CONVERGED[ipopt_status]
    if ipopt_status == STALLED:
        return "converged: the objective stopped improving"
    if ipopt_status == "Maximum_Iterations_Exceeded":
        return "stopped at the iteration limit; the result is feasible on the fine grid and is the best found"
    return f"stopped early (IPOPT: {ipopt_status}); the result is feasible on the fine grid and is the best found"
