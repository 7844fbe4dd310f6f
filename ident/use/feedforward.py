"""Feedforward (computed-torque) joint torques of a trajectory from a fit: ``ident torque``.

The identified inverse dynamic model evaluated along a desired motion, ``tau = Y_b(q, dq, ddq)
beta`` with the fit's base parameters, friction included: the computed force/torque
feedforward of Abdellatif, Heimann and Grotjahn's chapter on model-based control of
serial and parallel robots (§5.1.1, "Computed Force/Torque Feedforward Control") and the inverse
dynamic model of the computed torque control of "Enhancing tracking performances of parallel
kinematic machines" (§III). It works for every model the
regressor does: serial, coupled, and closed chains, whose motion is given on the actuated
joints (the regressor solves the loops, continued along the motion).

With ``split``, the torque is also given in two parts: friction (the base parameters made of
viscous, Coulomb and offset terms only) and the rest (rigid bodies, rotor inertia, springs,
gravity compensators). The split exists only if no base parameter regroups a friction term
with another (an offset and a mass on a vertical prismatic axis do).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.base import BaseParameters
from ident.dynamics.regressor import CHUNK, FRICTION_SHORT, Regressor

#: Friction terms (column name prefixes) of the regressor (:data:`ident.dynamics.regressor.FRICTION_SHORT`).
FRICTION = tuple(FRICTION_SHORT.values())


@dataclass(frozen=True)
class Feedforward:
    """Joint torques along a motion: ``total`` ``(N, dof)`` and, if split, its ``friction`` part."""

    joints: tuple[str, ...]
    t: NDArray[np.float64]
    total: NDArray[np.float64]
    friction: NDArray[np.float64] | None = None

    def columns(self) -> dict[str, NDArray[np.float64]]:
        """CSV columns: ``t``, ``tau_<joint>``, and if split ``tau_rigid_<joint>`` (everything but
        friction) and ``tau_friction_<joint>``."""
        out = {"t": self.t} | {f"tau_{name}": self.total[:, j] for j, name in enumerate(self.joints)}
        if self.friction is not None:
            rigid = self.total - self.friction
            out |= {f"tau_rigid_{name}": rigid[:, j] for j, name in enumerate(self.joints)}
            out |= {f"tau_friction_{name}": self.friction[:, j] for j, name in enumerate(self.joints)}
        return out


def friction_parameters(base: BaseParameters) -> NDArray[np.bool_]:
    """Which base parameters are friction terms only.

    Raises
    ------
    ValueError
        A base parameter regroups friction with other terms, so no split exists.
    """
    friction = np.array([name.rstrip("0123456789") in FRICTION for name in base.standard])
    used = base.kb != 0
    mixed = [base.names[i] for i in range(base.count) if used[i, friction].any() and used[i, ~friction].any()]
    if mixed:
        raise ValueError(f"base parameter(s) {', '.join(mixed)} regroup friction with other terms, so the torque has no "
                         "friction/rigid split; leave out --split")
    return used[:, friction].any(axis=1)


def feedforward(regressor: Regressor, base: BaseParameters, beta: NDArray[np.float64], t: NDArray[np.float64],
                q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64], split: bool = False,
                chunk: int = CHUNK) -> Feedforward:
    """Joint torques ``Y_b(q, dq, ddq) beta`` of a motion of the actuated joints, chunk by chunk.

    Parameters
    ----------
    regressor, base, beta
        The fit's model, its base parameters and their identified values.
    t, q, dq, ddq
        Times ``(N,)`` and the motion ``(N, dof)`` in SI units.
    split
        Also give the friction part (see :func:`friction_parameters`).

    Raises
    ------
    ValueError
        Shapes that disagree, or ``split`` without a split.
    ident.dynamics.closure.LoopError
        A closed chain's loops do not close along the motion (the message names the sample).
    """
    beta = np.asarray(beta, dtype=float)
    if beta.shape != (base.count,):
        raise ValueError(f"{beta.shape[0] if beta.ndim == 1 else beta.shape} parameter values for {base.count} base parameters")
    mask = friction_parameters(base) if split else None
    total = np.empty((len(q), regressor.dof))
    friction = np.empty_like(total) if split else None
    for sl, y in regressor.chunks(q, dq, ddq, chunk):
        yb = base.reduce(y)
        total[sl] = yb @ beta
        if friction is not None:
            friction[sl] = yb @ np.where(mask, beta, 0.0)
    return Feedforward(regressor.joint_names, np.asarray(t, dtype=float), total, friction)
