"""Shared parameters of identical sub-chains (``share:``, :mod:`ident.models.sharing`) as a sum matrix.

A robot's standard parameter vector ``p`` (one set per link) and the shared one ``p_s`` (one set
per group of corresponding links) are related by a 0/1 matrix ``S`` with one 1 per row:
``p = S p_s``, so ``tau = Y p = (Y S) p_s``: the shared regressor sums the columns of the
parameters a group shares. Base parameters, estimation, physical consistency (one body, so one
pseudo-inertia, per shared body), design and simulation then work on ``Y S`` unchanged. A
shared column keeps the name, unit and nominal value of the first chain's column (``ZZ6`` of
``leg1`` stands for ``ZZ6``, ``ZZ9``, ... of every leg) and lists the other chains' joints in
:attr:`~ident.dynamics.regressor.Column.also`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ident.errors import ModelError
from ident.models.robot import Robot
from ident.models.spatial import INERTIAL_NAMES

if TYPE_CHECKING:
    from ident.dynamics.regressor import Column

#: The column kinds (names without the joint index) of each term of ``share:`` but friction,
#: which is every other kind (so friction laws added to the regressor share with it).
_KINDS = {"inertia": frozenset(INERTIAL_NAMES), "drive": frozenset({"Ia"}), "spring": frozenset({"K"}),
          "compensator": frozenset({"Mcomp"})}


def term_of(name: str) -> str:
    """The ``share:`` term a standard column belongs to (``ZZ3`` → ``inertia``, ``Fv2`` → ``friction``)."""
    kind = name.rstrip("0123456789")
    return next((term for term, kinds in _KINDS.items() if kind in kinds), "friction")


def share_matrix(robot: Robot, columns: Sequence[Column]) -> tuple[NDArray[np.float64], tuple[Column, ...]]:
    """``S`` ``(p, p_s)`` with ``p = S p_s`` and the shared columns (module notes).

    Raises
    ------
    ModelError
        Corresponding joints of a group do not have the same columns of a shared term.
    """
    kind = [c.name.rstrip("0123456789") for c in columns]
    where = {(c.joint, k): i for i, (c, k) in enumerate(zip(columns, kind))}
    target = list(range(len(columns)))  # the column each one is summed into
    for group in robot.share:
        for chain in group.chains[1:]:
            for a, b in zip(group.chains[0], chain):
                mine = {k for i, k in enumerate(kind) if columns[i].joint == b and term_of(columns[i].name) in group.terms}
                theirs = {k for i, k in enumerate(kind) if columns[i].joint == a and term_of(columns[i].name) in group.terms}
                if mine != theirs:
                    raise ModelError(f"{robot.source or robot.name}: share {group.name!r}: joint {b!r} has the columns "
                                     f"{sorted(mine)}, {a!r} has {sorted(theirs)}; model the same terms at both")
                for k in mine:
                    target[where[(b, k)]] = where[(a, k)]
    kept = [i for i, t in enumerate(target) if t == i]
    position = {i: n for n, i in enumerate(kept)}
    s = np.zeros((len(columns), len(kept)))
    s[np.arange(len(columns)), [position[t] for t in target]] = 1.0
    also: dict[int, list[str]] = {i: [] for i in kept}
    for i, t in enumerate(target):
        if t != i:
            also[t].append(columns[i].joint)
    return s, tuple(dataclasses.replace(columns[i], also=tuple(also[i])) for i in kept)
