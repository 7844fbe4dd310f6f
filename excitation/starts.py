"""Where a design's starts begin: seeded random multisines a solver can start from.

A start deep in collision, or one the loops of a closed chain cannot follow, leaves IPOPT far
from any feasible point; so each start is a random multisine within the limits, shrunk until it
keeps its clearances (and, for a closed chain, its singularity, passive-joint and cone margins)
on a 100 Hz grid.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from ident.motion.simulate import SimulationError, reachable_multisine
from ident.motion.trajectory import Multisine

from excitation.settings import DesignError
from excitation.task_space import Samples, TaskBasis

if TYPE_CHECKING:
    from excitation.design import Designer

#: Configurations a start's centre is chosen from, and the shares of the velocity and
#: acceleration limits its random multisine tries in turn (:func:`random_start`).
START_CANDIDATES = 200
START_SHARES = (0.5, 0.3, 0.2, 0.12, 0.08, 0.05)
#: Margins a closed chain's start keeps (besides the clearances): :func:`start_ok`.
START_MARGINS = ("singularity", "passive position", "cone", "self-collision")


def random_start(designer: Designer, seed: int) -> Multisine:
    """The seeded random multisine a start begins from: centred on the sampled configuration
    farthest from any collision, using half the velocity and acceleration limits, or less
    until it is collision-free on a 100 Hz grid. For a closed chain, see :func:`reachable_start`;
    for ``--space platform``, :meth:`excitation.task_space.TaskBasis.random_start`."""
    d = designer
    rng = np.random.default_rng(seed)
    if isinstance(d.basis, TaskBasis):
        return d.basis.random_start(rng, START_SHARES, (d.vel, d.acc), lambda z: start_ok(d, z))
    if d.loops is not None:
        return reachable_start(d, rng)
    q = d.lo + (d.hi - d.lo) * rng.random((START_CANDIDATES, d.dof))
    centre = q[np.argmax(d._collision_clearance(q, np.zeros_like(q)))]
    t = _check_times(d)
    traj = None
    for traj in _shrinking(d, centre, rng):
        q, dq, _ = traj.evaluate(t)
        if d._collision_clearance(q, dq).min() >= 0:
            break
    assert traj is not None
    return traj


def _check_times(designer: Designer) -> np.ndarray:
    """The 100 Hz grid a start's margins are checked on (every k-th time of the fine grid)."""
    return designer.fine_times()[:: max(1, int(round(designer.s.fine_rate / 100.0)))]


def _shrinking(designer: Designer, centre: np.ndarray, rng: np.random.Generator) -> Iterator[Multisine]:
    """Random multisines about ``centre`` within the actuated joints' limits, using the shares
    :data:`START_SHARES` of the velocity and acceleration limits in turn (drawn as they are asked for)."""
    d = designer
    reach = np.minimum(centre - d.lo, d.hi - centre)
    box = list(zip(centre - reach, centre + reach))
    for share in START_SHARES:
        yield Multisine.random_within(d.robot.actuated_names, box, d.vel * share, d.acc * share,
                                      d.s.frequency, d.s.harmonics, rng)


def reachable_start(designer: Designer, rng: np.random.Generator) -> Multisine:
    """A closed chain's start: a random multisine about the reference configuration, shrunk
    until the loops can follow it (:func:`ident.motion.simulate.reachable_multisine`), with half the
    velocity and acceleration limits or less until, on a 100 Hz grid, it also keeps its
    singularity, passive-joint and collision margins (:func:`start_ok`).

    Raises
    ------
    DesignError
        No random multisine about the reference configuration is reachable.
    """
    d = designer
    assert d.loops is not None
    t = _check_times(d)
    kept = None
    for traj in _shrinking(d, d.loops.home[list(d.loops.actuated)], rng):
        try:
            kept = reachable_multisine(traj, d.loops)
        except SimulationError:
            continue
        if start_ok(d, kept.evaluate(t)):
            break
    if kept is None:
        raise DesignError("no random multisine about the reference configuration is reachable for the loops; check "
                          "the loops' home positions and the actuated joints' limits")
    return kept


def start_ok(designer: Designer, z: Samples) -> bool:
    """Whether a closed chain's start keeps its margins (besides the joint limits) at samples ``z``."""
    margins = designer.margins_at(*z).values
    return all(v >= 0 for name, v in margins.items() if name in START_MARGINS or name.startswith("clearance "))
