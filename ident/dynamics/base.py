"""Base (identifiable) parameters by numerical reduction of a stacked regressor.

Method (Gautier, "Numerical calculation of the base inertial parameters of robots", 1991):
evaluate the regressor at random states, stack the samples into ``W`` (``N*dof x p``) and scale
every column to unit norm, so that units (kg vs kg·m²) do not bias rank decisions. Then

1. columns that vanish at every sampled state (each entry at round-off level next to the
   largest entry of its row, :data:`_NO_EFFECT`) do not act on the dynamics at all
   (:attr:`BaseParameters.unidentifiable`);
2. the rank ``r`` is the number of diagonal entries of the column-pivoted QR factor ``R`` of
   the scaled ``W`` above ``rtol * |R_11|``;
3. the ``r`` independent columns are chosen greedily in a readable preference order (links
   from the base outwards; in each link ``XX XY XZ YZ ZZ MX MY`` before ``YY MZ M``, the
   parameters Khalil's symbolic rules regroup; drive and friction terms last), so regrouping
   goes into lower links as in Khalil & Dombre (2002, ch. 12) (``ZZ1R = ZZ1 + Ia1 + ...``);
4. each dependent column is written in the independent ones by least squares,
   ``W_d = W_b K``, giving ``beta = p_b + K p_d``.

The states: a tree's are uniform within the joint limits (:func:`sample_states`); a closed
chain's are reachable configurations near its reference configuration, away from
singularities (:func:`sample_reachable`), with velocities and accelerations within the limits.

The tolerance ``rtol`` (default :data:`RTOL` = 1e-6) sits between round-off (pivots ≈1e-15
on the scaled columns of an exact model) and genuine pivots (≥ 0.4 on the UR5 and the Panda
sampled over their limits; a 1 mm offset gives ≈1e-3). Rounded angles in model files
(``rpy="1.5708"`` for pi/2) would tilt axes that should be parallel by 3.7e-6 rad and create
pivots of ≈5e-5 on the Panda, so loaders snap fixed angles within 1e-4 rad of a multiple of
pi/2 (:data:`ident.models.spatial.ANGLE_SNAP`) before the model reaches this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ident.defaults import RTOL, SINGULARITY
from ident.errors import IdentifiabilityError
from ident.runtime.limits import require_memory
from ident.models.spatial import INERTIAL_NAMES

if TYPE_CHECKING:
    from ident.dynamics.closure import LoopSystem

#: Rounds of random directions drawn to find enough reachable configurations of a closed chain.
_MAX_DRAWS = 20
#: Sampled configurations of a closed chain keep the conditioning of the passive-joint Jacobian
#: (:meth:`ident.dynamics.closure.LoopSystem.conditioning`) above this share of its value at the reference
#: configuration, the share ``ident design`` keeps by default (:data:`ident.defaults.SINGULARITY`).
REACH_CONDITIONING = SINGULARITY
#: A column has no effect when every entry is at most this times the largest entry of its row:
#: such entries are round-off of the row's evaluation (measured: at most 1.5e-16 on the bundled
#: models and the UR5, exact zeros on the closed chains; passive positions solved to 1e-12
#: would leave about that in a column that vanishes only where the loops close), while every
#: column that acts reaches at least 1.6e-2 of its row's largest entry at some state on these
#: models. The test asks whether a column vanishes at every sampled state, not whether it is
#: small next to other columns (whose units and sampled scales differ), so no scale of the
#: sampled states or of the limits can make a column that acts look like one that does not.
_NO_EFFECT = 1e-10
#: Meaningful rank tolerances: round-off pivots are ~1e-15, pivots of genuine parameters ≥ 1e-3.
RTOL_RANGE = (1e-12, 1e-2)
#: Coefficients of the regrouping below this (on unit-norm columns) are round-off: exact models
#: give ~1e-15, closed chains (Newton to 1e-12, numeric solves) up to ~1e-10; genuine
#: coefficients are geometric ratios, far above.
_COEF_ROUNDOFF = 1e-8

_LATE_IN_LINK = ("YY", "MZ", "M")

@dataclass(frozen=True)
class BaseParameters:
    """Result of the base-parameter reduction.

    Attributes
    ----------
    names
        Base parameter names; a name ending in ``R`` regroups other standard parameters.
    standard
        Names of all standard parameters (regressor columns).
    units
        Unit of each base parameter (that of its leading standard parameter).
    independent
        Column index of the standard parameter each base parameter leads with.
    kb
        ``(r, p)`` matrix with ``beta = kb @ p`` for a standard parameter vector ``p``.
    unidentifiable
        Standard parameters with no effect on the joint torques.
    rtol
        Tolerance used for the rank decisions.
    """

    names: tuple[str, ...]
    standard: tuple[str, ...]
    units: tuple[str, ...]
    independent: tuple[int, ...]
    kb: NDArray[np.float64]
    unidentifiable: tuple[str, ...]
    rtol: float

    @property
    def count(self) -> int:
        """Number of base parameters."""
        return len(self.names)

    def beta(self, params: NDArray[np.float64]) -> NDArray[np.float64]:
        """Base parameter values of a standard parameter vector."""
        return self.kb @ np.asarray(params, dtype=float)

    def nominal_beta(self, params: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`beta` of nominal values, with each sum that cancels to within the round-off of
        its terms written as an exact 0: ``|Σ_j K_ij p_j| ≤`` :data:`_COEF_ROUNDOFF` ``· Σ_j |K_ij p_j|``
        (the regrouping coefficients are exact to that, closed chains' to about 1e-10, and the
        standard values to a few ulps). The KR15's ``XX6R = XX6 - YY6`` of a body with equal
        nominal ``XX6`` and ``YY6`` gave -1.08e-19 instead of 0."""
        terms = self.kb * np.asarray(params, dtype=float)
        beta = terms.sum(axis=1)
        return np.where(np.abs(beta) <= _COEF_ROUNDOFF * np.abs(terms).sum(axis=1), 0.0, beta)

    def reduce(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Base regressor ``Y_b`` (last axis of ``y`` indexed by standard columns)."""
        return y[..., list(self.independent)]

    def expression(self, i: int, digits: int = 6) -> str:
        """Readable regrouping of base parameter ``i`` in standard ones, e.g. ``ZZ2 + 0.4225*M3``."""
        terms = []
        lead = self.independent[i]
        for j in [lead] + [j for j in np.flatnonzero(self.kb[i]) if j != lead]:
            coef = self.kb[i, j]
            mag = abs(coef)
            text = self.standard[j] if np.isclose(mag, 1.0, rtol=1e-12, atol=0) else f"{mag:.{digits}g}*{self.standard[j]}"
            sign = "-" if coef < 0 else "+"
            terms.append((sign, text))
        first_sign, first = terms[0]
        return ("-" if first_sign == "-" else "") + first + "".join(f" {s} {t}" for s, t in terms[1:])

    @property
    def equations(self) -> tuple[str, ...]:
        """``name = expression`` for every base parameter, e.g. ``ZZ2R = ZZ2 + 0.4225*M3``."""
        return tuple(f"{name} = {self.expression(i)}" for i, name in enumerate(self.names))


def preference_order(names: Sequence[str]) -> list[int]:
    """Column indices in the order base columns are preferred (see module docstring).

    Rigid-body columns (``XX3``, ``MZ2``, ...) come first, grouped by link in order of first
    appearance; every other column (drive, friction, spring) follows in its given order.
    """
    links: dict[str, list[int]] = {}
    others: list[int] = []
    for k, name in enumerate(names):
        prefix = name.rstrip("0123456789")
        if prefix in INERTIAL_NAMES and prefix != name:
            links.setdefault(name[len(prefix):], []).append(k)
        else:
            others.append(k)
    order: list[int] = []
    for cols in links.values():
        late = [k for k in cols if names[k].rstrip("0123456789") in _LATE_IN_LINK]
        order += [k for k in cols if k not in late] + late
    return order + others


def sample_states(
    position: Sequence[tuple[float, float]], velocity: Sequence[float], acceleration: Sequence[float],
    n: int, rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Uniform random joint states within per-joint bounds, ``(n, dof)`` each."""
    lo, hi = np.array(position, dtype=float).T
    v, a = np.asarray(velocity, dtype=float), np.asarray(acceleration, dtype=float)
    dof = len(lo)
    return (rng.uniform(lo, hi, (n, dof)), rng.uniform(-v, v, (n, dof)), rng.uniform(-a, a, (n, dof)))


class StackedRegressor(Protocol):
    """What base reduction needs of a regressor: named columns and batch evaluation."""

    @property
    def names(self) -> tuple[str, ...]: ...

    @property
    def units(self) -> tuple[str, ...]: ...

    def __call__(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64]) -> NDArray[np.float64]: ...


def base_parameters(
    regressor: StackedRegressor,
    bounds: tuple[Sequence[tuple[float, float]], Sequence[float], Sequence[float]],
    samples: int | None = None,
    rng: np.random.Generator | None = None,
    rtol: float = RTOL,
) -> BaseParameters:
    """Base parameters of any regressor with named columns (serial, coupled or parallel).

    Parameters
    ----------
    regressor
        Callable ``(q, dq, ddq) -> Y`` of shape ``(N, dof, p)`` with ``names`` and ``units``; a
        closed chain's (:class:`ident.dynamics.regressor.Regressor` with ``loops``) is evaluated with
        ``at(q_free, dq, ddq)`` at the configurations of :func:`sample_reachable`.
    bounds
        ``(position ranges, velocity bounds, acceleration bounds)`` per actuated joint to sample
        in (a closed chain's configurations lie on the way from its reference configuration
        towards random points of the ranges).
    samples
        Number of random states; default ``max(100, 4 * p)``.
    rng
        Seeded generator; default ``numpy.random.default_rng(0)`` so results are repeatable.
    rtol
        Relative rank tolerance on unit-norm columns.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    p = len(regressor.names)
    n = samples or max(100, 4 * p)
    dof = len(bounds[1])
    # the states, the regressor evaluated at them and the scaled copy and QR factor of its stacked rows
    require_memory("--samples", n, 8 * dof * (3 + 3 * p), "the random states and their stacked regressor")
    loops = getattr(regressor, "loops", None)
    if loops is None:
        q, dq, ddq = sample_states(*bounds, n=n, rng=rng)
        return reduce_stacked(regressor(q, dq, ddq).reshape(-1, p), regressor.names, regressor.units, rtol)
    q_free, dq, ddq = sample_reachable(loops, bounds, n, rng)
    return reduce_stacked(regressor.at(q_free, dq, ddq).reshape(-1, p), regressor.names, regressor.units, rtol)


def sample_reachable(
    loops: LoopSystem, bounds: tuple[Sequence[tuple[float, float]], Sequence[float], Sequence[float]], n: int,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Random reachable states of a closed chain: free coordinates ``(n, n_free)`` and actuated
    velocities and accelerations ``(n, n_a)``.

    Each configuration lies a uniform random share of the way from the reference configuration
    towards a uniform random target within the actuated joints' position ranges, along the part
    of that line the mechanism follows from the reference configuration with its loops closed
    and the passive joints at least :data:`REACH_CONDITIONING` times as well determined as there
    (:meth:`ident.dynamics.closure.LoopSystem.reachable`). Samples near a singularity, where the passive
    joints' velocities and accelerations grow without bound and a few states would outweigh all
    others in the stacked regressor, are thus never drawn, however wide the ranges are.

    Raises
    ------
    IdentifiabilityError
        Fewer than ``n`` lines took a step after :data:`_MAX_DRAWS` rounds (the mechanism is
        locked at its reference configuration).
    """
    found: list[tuple[NDArray[np.float64], ...]] = []
    count = 0
    for _ in range(_MAX_DRAWS):
        targets, dq, ddq = sample_states(*bounds, n=n, rng=rng)
        q_free, reached = loops.reachable(targets, REACH_CONDITIONING, rng.uniform(0.0, 1.0, n))
        found.append((q_free[reached], dq[reached], ddq[reached]))
        count += int(reached.sum())
        if count >= n:
            break
    if count < n:
        raise IdentifiabilityError(f"only {count} of {_MAX_DRAWS * n} random directions from the reference "
                                   "configuration can be followed with the loops closed; check the home positions "
                                   "(a configuration where the mechanism can move) and the actuated joints' limits")
    q_free, dq, ddq = (np.vstack(part)[:n] for part in zip(*found))
    return q_free, dq, ddq


def reduce_stacked(w: NDArray[np.float64], names: Sequence[str], units: Sequence[str],
                   rtol: float = RTOL) -> BaseParameters:
    """Base parameters from a stacked observation matrix ``w`` (rows: samples × joints).

    Parameters
    ----------
    w
        ``(m, p)`` stacked regressor with ``m >> p`` rows at generic states.
    names, units
        Per standard column.
    rtol
        Relative rank tolerance on unit-norm columns.
    """
    if not RTOL_RANGE[0] <= rtol <= RTOL_RANGE[1]:
        raise ValueError(f"rank tolerance {rtol:g} (--rtol): choose one in [{RTOL_RANGE[0]:g}, {RTOL_RANGE[1]:g}] "
                         f"(default {RTOL:g}); below, round-off counts as rank; above, real parameters are dropped")
    m, p = w.shape
    if m < p:
        raise IdentifiabilityError(f"{m} stacked rows for {p} parameters; use more samples")
    norms = np.linalg.norm(w, axis=0)
    if not np.all(np.isfinite(norms)):
        raise IdentifiabilityError("the regressor has non-finite values at the sampled states")
    if not norms.any():
        raise IdentifiabilityError("the regressor is identically zero: no parameter acts on the torques")
    row_scale = np.abs(w).max(axis=1, keepdims=True)
    acting = np.any(np.abs(w) > _NO_EFFECT * row_scale, axis=0)
    wn = w[:, acting] / norms[acting]
    _, r_piv, _ = scipy.linalg.qr(wn, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r_piv))
    rank = int(np.sum(diag > rtol * diag[0]))

    acting_idx = np.flatnonzero(acting)
    ordered = [k for k in preference_order(names) if acting[k]]
    position_of = {k: i for i, k in enumerate(acting_idx)}
    _, r_ord = np.linalg.qr(wn[:, [position_of[k] for k in ordered]], mode="reduced")
    greedy = [k for k, d in zip(ordered, np.abs(np.diag(r_ord))) if d > rtol]
    if len(greedy) != rank:  # greedy order disagrees with the pivoted rank: keep the pivoted choice
        _, _, piv = scipy.linalg.qr(wn, mode="economic", pivoting=True)
        greedy = sorted((acting_idx[piv[:rank]]).tolist(), key=ordered.index)
    independent = greedy
    dependent = [k for k in acting_idx if k not in set(independent)]

    kb = np.zeros((rank, p))
    kb[np.arange(rank), independent] = 1.0
    if dependent:
        wb = w[:, independent] / norms[independent]
        wd = w[:, dependent] / norms[dependent]
        k_scaled, *_ = np.linalg.lstsq(wb, wd, rcond=None)
        k_scaled[np.abs(k_scaled) < _COEF_ROUNDOFF] = 0.0
        kb[:, dependent] = k_scaled * norms[dependent][None, :] / norms[independent][:, None]
    base_names = []
    for i, k in enumerate(independent):
        regroups = np.count_nonzero(kb[i]) > 1
        base_names.append(names[k] + ("R" if regroups else ""))
    return BaseParameters(
        tuple(base_names), tuple(names), tuple(units[k] for k in independent), tuple(independent), kb,
        tuple(names[k] for k in range(p) if not acting[k]), rtol,
    )
