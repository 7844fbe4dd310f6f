"""Linear-in-parameters joint-torque model ``tau = Y(q, dq, ddq) @ p`` with named columns.

:func:`build_regressor` turns a :class:`~ident.models.robot.Robot` into a :class:`Regressor`: the
symbolic CasADi function (for optimisers that differentiate through the dynamics), the column
names, units and nominal values, and a compiled batch evaluator for numeric work.

Columns, in order: per link ``j`` (1-based) the ten standard parameters
``XXj XYj XZj YYj YZj ZZj MXj MYj MZj Mj``; then per joint, as modelled, ``Iaj`` (rotor
inertia, ``Ia*ddq``), ``Fvj`` (viscous, ``Fv*dq``), ``Fcj`` (Coulomb, ``Fc*sign(dq)``),
``Fcpj``/``Fcnj`` (asymmetric Coulomb, ``Fcp*[dq>0] - Fcn*[dq<0]``), ``Foj`` (offset),
``Fstj`` (Stribeck excess ``Fs - Fc`` of the static friction over the Coulomb level,
``Fst*exp(-|dq/vs|^δ)*sign(dq)``, :func:`stribeck_shape`) and
``Kj`` (spring, ``K*(q - q_rest)``), ``Mcompj`` (gravity compensator of a prismatic axis, seed
001 eq. 4: a constant force ``Mcomp * (g . axis)``, in kg). Rows are the actuated joints: passive
joints are projected with the principle of virtual power, ``Y = G^T Y_all(q_all, G dq, ...)``;
``G`` is constant for linearly coupled joints (``q_all = G q + c``) and follows from the loop
constraints of a closed chain (:mod:`ident.dynamics.closure`), whose friction, springs and bodies in
passive joints thus act on the actuated joints too. Identical legs declared in ``share:`` have
one column per shared parameter, the sum of theirs (:mod:`ident.dynamics.sharing`).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import casadi as cs
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ident.dynamics.closure import LoopSystem, loop_system, tree_frames
from ident.defaults import FRICTION_TERMS
from ident.runtime.compiled import BatchFunction
from ident.models.robot import Joint, Robot, standard_names
from ident.dynamics.newton_euler import rigid_body_regressor
from ident.dynamics.sharing import share_matrix
from ident.models.spatial import INERTIAL_UNITS

#: Default number of samples evaluated at once by chunked operations.
CHUNK = 20_000


#: Column-name prefix of each friction term (:data:`ident.defaults.FRICTION_TERMS`).
FRICTION_SHORT = {"viscous": "Fv", "coulomb": "Fc", "coulomb_positive": "Fcp", "coulomb_negative": "Fcn", "offset": "Fo",
                  "stribeck": "Fst"}


def stribeck_shape(dq: Any, speed: float, exponent: float) -> Any:
    """The Stribeck column ``exp(-|dq/vs|^δ)·sign(dq)`` (Armstrong-Hélouvry, Dupont, Canudas de
    Wit, "A survey of models, analysis tools and compensation methods for the control of machines
    with friction", Automatica 30, 1994; Olsson et al., "Friction models and friction
    compensation", Eur. J. Control 4, 1998): with parameter ``Fst = Fs - Fc`` the friction
    ``(Fc + (Fs - Fc)·exp(-|dq/vs|^δ))·sign(dq)`` falls from the static level ``Fs`` at rest to
    the Coulomb level ``Fc`` at speeds beyond ``vs``.

    Parameters
    ----------
    dq
        Joint velocity: CasADi ``SX``/``MX`` or numbers (numpy arrays are evaluated through
        the same CasADi expression).
    speed, exponent
        The Stribeck speed ``vs`` > 0 (rad/s or m/s) and exponent ``δ`` > 0.
    """
    if isinstance(dq, (cs.SX, cs.MX)):
        return cs.exp(-cs.fabs(dq / speed) ** exponent) * cs.sign(dq)
    v = cs.SX.sym("v")
    shape = cs.Function("stribeck", [v], [stribeck_shape(v, speed, exponent)])
    values = np.asarray(dq, dtype=float)
    return np.asarray(shape(values.reshape(1, -1))).reshape(values.shape)


def column_kind(name: str) -> str:
    """The kind of a standard parameter: its name without the joint index (``"ZZ3"`` → ``"ZZ"``, ``"Fst2"`` → ``"Fst"``)."""
    return name.rstrip("0123456789")


@dataclass(frozen=True)
class Column:
    """One regressor column: parameter name, unit, nominal value, joint it belongs to, the
    joints of identical sub-chains that share the parameter with it (``share:``,
    :mod:`ident.models.sharing`; empty if none); a Stribeck column also its speed and exponent
    ``(vs, δ)``."""

    name: str
    unit: str
    nominal: float
    joint: str
    also: tuple[str, ...] = ()
    stribeck: tuple[float, float] | None = None


def _drive_columns(index: int, joint: Joint) -> list[tuple[Column, str]]:
    """Per-joint drive/friction/spring columns with the term kind that defines each."""
    rev = joint.type == "revolute"
    torque = "N·m" if rev else "N"
    per_speed = "N·m·s/rad" if rev else "N·s/m"
    cols: list[tuple[Column, str]] = []
    if joint.drive.model_rotor_inertia:
        cols.append((Column(f"Ia{index}", "kg·m²" if rev else "kg", joint.drive.rotor_inertia, joint.name), "Ia"))
    for term in FRICTION_TERMS:
        if term in joint.friction.terms:
            unit = per_speed if term == "viscous" else torque
            shape = (joint.friction.speed, joint.friction.stribeck_exponent) if term == "stribeck" else None
            cols.append((Column(f"{FRICTION_SHORT[term]}{index}", unit, joint.friction.terms[term], joint.name, stribeck=shape),
                         FRICTION_SHORT[term]))
    if joint.spring is not None:
        unit = "N·m/rad" if rev else "N/m"
        cols.append((Column(f"K{index}", unit, joint.spring.stiffness, joint.name), "K"))
    if joint.compensator is not None:
        cols.append((Column(f"Mcomp{index}", "kg", joint.compensator, joint.name), "Mcomp"))
    return cols


def _drive_value(kind: str, joint: Joint, q: cs.SX, dq: cs.SX, ddq: cs.SX) -> cs.SX:
    """Symbolic torque per unit parameter of one drive/friction/spring column."""
    if kind == "Ia":
        return ddq
    if kind == "Fv":
        return dq
    if kind == "Fc":
        return cs.sign(dq)
    if kind == "Fcp":
        return dq > 0
    if kind == "Fcn":
        return -(dq < 0)
    if kind == "Fo":
        return cs.SX(1.0)
    if kind == "Fst":
        return stribeck_shape(dq, joint.friction.speed, joint.friction.stribeck_exponent)
    assert joint.spring is not None
    return q - joint.spring.rest


@dataclass(frozen=True)
class Regressor:
    """Joint-torque regressor of a robot with named columns.

    Attributes
    ----------
    columns
        One :class:`Column` per parameter, in column order.
    joint_names
        Rows: the actuated joints.
    function
        CasADi ``Function('Y', [q, dq, ddq], [Y])`` with ``Y`` of shape ``(dof, n_params)``;
        call it on ``SX``/``MX`` symbols to embed the dynamics in an optimisation problem.
    """

    columns: tuple[Column, ...]
    joint_names: tuple[str, ...]
    function: cs.Function
    _batch: BatchFunction = field(repr=False)
    loops: LoopSystem | None = field(default=None, repr=False)

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names, in column order."""
        return tuple(c.name for c in self.columns)

    @property
    def units(self) -> tuple[str, ...]:
        """Parameter units, in column order."""
        return tuple(c.unit for c in self.columns)

    @property
    def nominal(self) -> NDArray[np.float64]:
        """Nominal (CAD) parameter values, in column order."""
        return np.array([c.nominal for c in self.columns])

    @property
    def dof(self) -> int:
        """Number of rows (actuated joints)."""
        return len(self.joint_names)

    def __call__(
        self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike, out: NDArray[np.float64] | None = None,
        start: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:
        """Evaluate ``Y`` for a batch.

        Parameters
        ----------
        q, dq, ddq
            Arrays of shape ``(N, dof)`` (or ``(dof,)`` for one sample), SI units; for a
            mechanism with loops the rows are a motion (passive positions are continued from
            row to row, see :meth:`coordinates`).
        out
            Optional C-contiguous ``(N, dof, n_params)`` buffer to fill and return.
        start
            Closed chains: the solved coordinates of a configuration near ``q[0]`` to continue
            from (default: the reference configuration).

        Returns
        -------
        numpy.ndarray
            ``(N, dof, n_params)`` (or ``(dof, n_params)`` for one sample).
        """
        q, dq, ddq, single = self._check(q, dq, ddq)
        y = self.at(self.coordinates(q, start), dq, ddq, out)
        return y[0] if single else y

    def coordinates(self, q: ArrayLike, start: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The positions :meth:`at` takes: ``q`` itself for a tree; every free coordinate for a
        mechanism with loops, the passive ones solved along ``q`` ``(N, dof)`` from ``start``
        (solved coordinates near ``q[0]``; default the reference configuration).

        Raises
        ------
        ident.dynamics.closure.LoopError
            A loop does not close, or closes only near a singularity, at a sample.
        """
        q = np.ascontiguousarray(np.atleast_2d(np.asarray(q, dtype=float)))
        return q if self.loops is None else self.loops.positions(q, start)

    def at(self, coordinates: NDArray[np.float64], dq: ArrayLike, ddq: ArrayLike,
           out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """``Y`` ``(N, dof, n_params)`` at solved :meth:`coordinates` with actuated velocities and
        accelerations ``(N, dof)``."""
        coordinates = np.ascontiguousarray(coordinates, dtype=float)
        dq, ddq = (np.ascontiguousarray(np.atleast_2d(np.asarray(a, dtype=float))) for a in (dq, ddq))
        shape = (len(coordinates), self.dof, len(self.columns))
        flat = None
        if out is not None:
            if out.shape != shape or not out.flags.c_contiguous or out.dtype != np.float64:
                raise ValueError(f"out must be a C-contiguous float64 array of shape {shape}")
            flat = out.reshape(len(coordinates), -1)  # a view: out is C-contiguous
        return self._batch(*self.batch_inputs(coordinates, dq, ddq), out=flat).reshape(shape)

    @property
    def batch_function(self) -> cs.Function:
        """The SX function the batches evaluate: one sample's ``Y`` row-major as a column, of the
        inputs :meth:`batch_inputs` gives (for other batch functions of the same inputs, e.g.
        only some entries)."""
        return self._batch.function

    def batch_inputs(self, coordinates: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64],
                     ) -> tuple[NDArray[np.float64], ...]:
        """Inputs of :attr:`batch_function` at solved :meth:`coordinates`: ``(q, dq, ddq)`` for a
        tree; free positions, ``G`` (column by column), free velocities and accelerations for a
        mechanism with loops."""
        if self.loops is None:
            return coordinates, dq, ddq
        g, dq_free, ddq_free = self.loops.motion(coordinates, dq, ddq)
        return coordinates, g.transpose(0, 2, 1).reshape(len(coordinates), -1), dq_free, ddq_free

    def independent(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """``Y`` at unrelated states (random samples, not a log) and which of them are reachable.

        For a mechanism with loops each configuration is solved on its own from the reference
        configuration and the unreachable ones are left out; for a tree every state is kept.
        """
        q, dq, ddq, _ = self._check(q, dq, ddq)
        if self.loops is None:
            return self(q, dq, ddq), np.ones(len(q), bool)
        q_free, ok = self.loops.feasible(q)
        return self.at(q_free[ok], dq[ok], ddq[ok]), ok

    def chunks(
        self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike, chunk: int = CHUNK
    ) -> Iterator[tuple[slice, NDArray[np.float64]]]:
        """Yield ``(sample_slice, Y_chunk)`` so large batches never hold all of ``Y`` at once
        (closed chains are continued from chunk to chunk)."""
        q, dq, ddq, _ = self._check(q, dq, ddq)
        start = None
        for first in range(0, len(q), chunk):
            sl = slice(first, min(first + chunk, len(q)))
            coordinates = self.coordinates(q[sl], start)
            yield sl, self.at(coordinates, dq[sl], ddq[sl])
            start = coordinates[-1] if self.loops is not None else None

    def torques(
        self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike, params: ArrayLike, chunk: int = CHUNK,
        start: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:
        """Joint torques ``Y @ params`` for a batch, evaluated chunk by chunk, ``(N, dof)``
        (``start``: see :meth:`__call__`; closed chains are continued across chunks)."""
        p = np.asarray(params, dtype=float)
        if p.shape != (len(self.columns),):
            raise ValueError(f"params has shape {p.shape}; expected ({len(self.columns)},) in the order of .names")
        q, dq, ddq, _ = self._check(q, dq, ddq)
        out = np.empty((len(q), self.dof))
        buffer = np.empty((min(chunk, len(q)), self.dof, len(self.columns)))
        for first in range(0, len(q), chunk):
            sl = slice(first, min(first + chunk, len(q)))
            coordinates = self.coordinates(q[sl], start)
            out[sl] = self.at(coordinates, dq[sl], ddq[sl], out=buffer[: sl.stop - sl.start]) @ p
            start = coordinates[-1] if self.loops is not None else None
        return out

    def _check(
        self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], bool]:
        arrays = [np.asarray(a, dtype=float) for a in (q, dq, ddq)]
        single = arrays[0].ndim == 1
        arrays = [np.ascontiguousarray(np.atleast_2d(a)) for a in arrays]
        for label, a in zip(("q", "dq", "ddq"), arrays):
            if a.ndim != 2 or a.shape[1] != self.dof:
                raise ValueError(f"{label} has shape {a.shape}; expected (N, {self.dof}) for joints {list(self.joint_names)}")
        if not arrays[0].shape == arrays[1].shape == arrays[2].shape:
            raise ValueError(f"q, dq, ddq shapes differ: {[a.shape for a in arrays]}")
        return arrays[0], arrays[1], arrays[2], single


def tree_regressor(robot: Robot, q_all: cs.SX, dq_all: cs.SX, ddq_all: cs.SX) -> tuple[cs.SX, tuple[Column, ...]]:
    """Regressor of every joint of the tree (rows: all joints) and its columns, as SX expressions
    of all joint positions, velocities and accelerations."""
    columns: list[Column] = []
    bodies = []  # links that carry a body: their ten standard parameters are columns
    for k, joint in enumerate(robot.joints, start=1):
        if joint.massless:
            continue
        bodies += range(10 * (k - 1), 10 * k)
        columns += [
            Column(name, unit, float(v), joint.name)
            for name, unit, v in zip(standard_names(k), INERTIAL_UNITS, joint.inertia)
        ]
    blocks = [rigid_body_regressor(robot, q_all, dq_all, ddq_all)[:, bodies]]
    frames = None
    for k, joint in enumerate(robot.joints, start=1):
        for column, kind in _drive_columns(k, joint):
            col = cs.SX.zeros(len(robot.joints), 1)
            if kind == "Mcomp":  # a constant force along the axis: Mcomp · (g · axis in the base frame)
                frames = frames or tree_frames(robot, q_all)
                col[k - 1] = cs.dot(cs.SX(robot.gravity), cs.mtimes(frames[k - 1][0], cs.SX(joint.axis)))
            else:
                col[k - 1] = _drive_value(kind, joint, q_all[k - 1], dq_all[k - 1], ddq_all[k - 1])
            blocks.append(col)
            columns.append(column)
    if not robot.share:
        return cs.horzcat(*blocks), tuple(columns)
    s, shared = share_matrix(robot, columns)  # identical legs: p = S p_s, so Y p = (Y S) p_s
    rows, cols = np.nonzero(s)
    return cs.mtimes(cs.horzcat(*blocks), cs.DM(cs.Sparsity.triplet(*s.shape, rows.tolist(), cols.tolist()), 1.0)), shared


def symbolic_regressor(robot: Robot, compile: bool = True) -> tuple[cs.Function, tuple[Column, ...], LoopSystem | None]:
    """Build the CasADi regressor function of a robot and its columns.

    Returns
    -------
    function
        ``Function('Y', [q, dq, ddq], [Y])``, ``Y`` of shape ``(dof, n_params)``. For a mechanism
        with loops, ``Function('Y', [q, G, dq, ddq], [Y])`` of the solved free coordinates,
        ``G`` (flattened column by column) and the free-coordinate velocities and accelerations
        (:meth:`ident.dynamics.closure.LoopSystem.motion`): ``Y = (G_c G)ᵀ Y_tree``.
    columns
        The parameter of each column.
    loops
        The loop constraints (their solvers compiled to C if ``compile``), or ``None`` for a tree.
    """
    gc, c = robot.coupling_matrix
    if robot.loops:
        system = loop_system(robot, compile)
        n_f, n_a = system.n_free, len(system.actuated)
        g_vec, dq, ddq = cs.SX.sym("G", n_f * n_a), cs.SX.sym("dq", n_f), cs.SX.sym("ddq", n_f)
        gs = cs.SX(gc)
        y_all, columns = tree_regressor(robot, cs.mtimes(gs, system.q) + cs.SX(c), cs.mtimes(gs, dq), cs.mtimes(gs, ddq))
        y = cs.mtimes(cs.mtimes(gs, cs.reshape(g_vec, n_f, n_a)).T, y_all)
        return cs.Function("Y", [system.q, g_vec, dq, ddq], [y], ["q", "G", "dq", "ddq"], ["Y"]), columns, system
    n_act = robot.dof
    q, dq, ddq = cs.SX.sym("q", n_act), cs.SX.sym("dq", n_act), cs.SX.sym("ddq", n_act)
    gs = cs.SX(gc)
    y_all, columns = tree_regressor(robot, cs.mtimes(gs, q) + cs.SX(c), cs.mtimes(gs, dq), cs.mtimes(gs, ddq))
    y = cs.mtimes(gs.T, y_all)
    return cs.Function("Y", [q, dq, ddq], [y], ["q", "dq", "ddq"], ["Y"]), tuple(columns), None


def _actuated_function(system: LoopSystem, function: cs.Function) -> cs.Function:
    """``Function('Y', [q_a, dq_a, ddq_a], [Y])`` of a mechanism with loops: the passive positions
    come from a CasADi root finder started at the reference configuration and the motion maps
    from linear-solve nodes, so the function has exact derivatives for optimisers."""
    act, pas = list(system.actuated), list(system.passive)
    qa_s, qp_s = cs.SX.sym("qa", len(act)), cs.SX.sym("qp", len(pas))
    q_free = cs.SX.zeros(system.n_free, 1)
    q_free[act], q_free[pas] = qa_s, qp_s
    residual = cs.substitute(system.phi[list(system.rows)], system.q, q_free)
    solver = cs.rootfinder("passive", "newton", cs.Function("loops", [qp_s, qa_s], [residual]),
                           {"abstol": 1e-12, "max_iter": 50})
    qa, dqa, ddqa = cs.MX.sym("q", len(act)), cs.MX.sym("dq", len(act)), cs.MX.sym("ddq", len(act))
    q_mx = cs.MX(system.n_free, 1)
    q_mx[act], q_mx[pas] = qa, solver(cs.DM(system.home[pas]), qa)
    g, dq, ddq = system.motion_mx(q_mx, dqa, ddqa)
    return cs.Function("Y", [qa, dqa, ddqa], [function(q_mx, cs.vec(g), dq, ddq)], ["q", "dq", "ddq"], ["Y"])


def build_regressor(robot: Robot, compile: bool = True) -> Regressor:
    """Derive the regressor of ``robot`` and prepare fast batch evaluation.

    Parameters
    ----------
    robot
        The model; its joints' drive and friction settings decide the extra columns.
    compile
        Compile the regressor to C for speed (cached on disk); ``False`` evaluates through
        CasADi's virtual machine, which needs no compiler.
    """
    function, columns, loops = symbolic_regressor(robot, compile)
    inputs = function.sx_in()
    (y,) = function.call(inputs)
    # Y^T flattened column-major is Y row-major: one sample's (dof, n_params) block per output row.
    flat = cs.Function("Yrow", inputs, [cs.densify(cs.reshape(y.T, -1, 1))])
    public = function if loops is None else _actuated_function(loops, function)
    return Regressor(columns, robot.actuated_names, public, BatchFunction(flat, compile=compile), loops)
