"""The controller of a closed-loop log, as the closed-loop estimators need it (``ident fit --controller``).

IDIM-IV and DIDIM (:mod:`ident.estimation.closed_loop`) simulate the closed loop again with an
estimate of the parameters, driven by the same reference and controller as the robot was
(Janot, Vandanjon, Gautier, "A generic instrumental variable approach for industrial robot
identification", IEEE TCST 22(1), 2014; Gautier, Janot, Vandanjon, "A new closed-loop output
error method for parameter identification of robot dynamics", IEEE TCST 21(2), 2013). The
controller file (``docs/files/controller.md``) gives that controller: the control law that
``ident simulate --closed-loop`` runs (:class:`ident.motion.stick_slip.Controller`, PD +
model-based feedforward), its per-joint gains, the feedforward's parameters and the reference.

:class:`ControllerSpec` is the file as read (picklable; a ``design.json`` reference already read
into its multisine by :func:`ident.api.closed_loop.load_controller`, which lives above the
design package); :func:`closed_loop_model` binds it to a model, and :func:`simulated_rows`
simulates the loop with a parameter vector and processes the simulated log exactly as the
measured one (:class:`ident.logs.processing.LogProcessor`), giving base-regressor rows of the
simulated motion at the measured rows' sample indices.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline

from ident.dynamics.closure import LoopError
from ident.dynamics.regressor import Regressor
from ident.estimation.first_pass import BaseRows, LogData
from ident.estimation.passes import Replay
from ident.logs.processing import LogProcessor, Processing, Rows
from ident.models.robot import Robot
from ident.motion.compiled_loop import integrate
from ident.motion.simulate import Controller, Reference, SimulationError, check_finite, check_length, default_controller
from ident.motion.stick_slip import STEP_TIMES_MODE, ClosedLoop, fastest_mode
from ident.motion.trajectory import Multisine, csv_reference

#: Control laws a controller file may name (the one ``ident simulate --closed-loop`` runs).
LAWS = ("pd_feedforward",)
#: What the feedforward is made of: the model's nominal parameters (all, rigid-body only) or nothing.
FEEDFORWARDS = ("full", "rigid", "none")
#: ``schema`` of a controller file.
SCHEMA = "ident.controller/1"
#: Instants of the reference at which the plant's fastest closed-loop mode is checked.
MODE_SAMPLES = 33
#: The auxiliary loop is integrated at most this many times faster than asked (:func:`integration_rate`).
MAX_RATE_FACTOR = 16
#: Where the closed-loop iteration starts: the WLS fit or the model's nominal (CAD) parameters.
STARTS = ("wls", "cad")


class DivergenceError(ValueError):
    """The closed loop simulated with an estimate diverged (:func:`simulated_log`)."""


class RateError(DivergenceError):
    """The closed loop with an estimate would need a faster integration than allowed (:func:`integration_rate`)."""


@dataclass(frozen=True)
class ControllerSpec:
    """A controller file, read (``docs/files/controller.md``).

    Attributes
    ----------
    path
        The file (for messages and ``fit.json``).
    law
        One of :data:`LAWS`.
    gains
        Per joint name, ``(kp, kd)`` (N·m/rad, N·m·s/rad; N/m, N·s/m for prismatic joints).
    feedforward
        One of :data:`FEEDFORWARDS`.
    reference
        The reference trajectory's file (design.json or CSV of positions), as a path.
    design
        A design.json reference's multisine (``None`` for a CSV: read with the model's joints).
    rate
        Rate (Hz) at which the auxiliary closed loop is integrated (``None``: the log's rate);
        positions in between come from cubic Hermite interpolation.
    start
        One of :data:`STARTS`: the estimate the closed-loop iteration simulates first.
    """

    path: str
    law: str
    gains: dict[str, tuple[float, float]]
    feedforward: str
    reference: str
    design: Multisine | None = None
    rate: float | None = None
    start: str = "wls"

    def __post_init__(self) -> None:
        if self.start not in STARTS:
            raise ValueError(f"{self.path}: start {self.start!r}: choose {' or '.join(STARTS)}")
        if self.law not in LAWS:
            raise ValueError(f"{self.path}: law {self.law!r}: choose {' or '.join(LAWS)}")
        if self.feedforward not in FEEDFORWARDS:
            raise ValueError(f"{self.path}: feedforward {self.feedforward!r}: choose one of {', '.join(FEEDFORWARDS)}")
        for name, (kp, kd) in self.gains.items():
            if not (np.isfinite(kp) and np.isfinite(kd) and kp > 0 and kd >= 0):
                raise ValueError(f"{self.path}: joint {name}: kp {kp:g}, kd {kd:g}: need kp > 0 and kd ≥ 0")
        if self.rate is not None and not (np.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"{self.path}: simulation_rate {self.rate!r}: must be a number of Hz > 0")

    def to_dict(self) -> dict[str, Any]:
        """What ``fit.json`` records about the controller (the file's content, not the multisine; ``start``
        only when not the default, so that settings recorded before it existed still compare equal)."""
        doc = {"path": self.path, "law": self.law, "feedforward": self.feedforward, "reference": self.reference,
               "simulation_rate": self.rate, "gains": {n: {"kp": kp, "kd": kd} for n, (kp, kd) in self.gains.items()}}
        return doc if self.start == STARTS[0] else {**doc, "start": self.start}


@dataclass(frozen=True)
class ClosedLoopModel:
    """A controller file bound to a model: the controller and reference ``ident simulate`` would use."""

    spec: ControllerSpec
    controller: Controller
    reference: Reference
    #: The loops integrated so far, by sample count and rate (:func:`simulated_log` reuses their
    #: reference and feedforward: only the plant changes from one iteration to the next).
    loops: dict[tuple[int, float], ClosedLoop] = dataclasses.field(default_factory=dict, compare=False, repr=False)
    #: The last rows :func:`simulated_rows` made, by what determines them (plant, window, rate, rate bound and rows):
    #: the σ passes ask for the last iteration's loop again (the simulation is deterministic). One
    #: log's rows at most, beside the rows the fit keeps.
    last: dict[bytes, NDArray[np.float64]] = dataclasses.field(default_factory=dict, compare=False, repr=False)


def closed_loop_model(robot: Robot, regressor: Regressor, spec: ControllerSpec) -> ClosedLoopModel:
    """The controller and reference of ``spec`` for the model's actuated joints.

    Raises
    ------
    ValueError
        Gains missing for (or given for unknown) actuated joints, a reference for other joints.
    """
    names = tuple(robot.actuated_names)
    if set(spec.gains) != set(names):
        missing, extra = sorted(set(names) - set(spec.gains)), sorted(set(spec.gains) - set(names))
        raise ValueError(f"{spec.path}: gains must be given for the actuated joints {', '.join(names)}"
                         + (f"; missing {', '.join(missing)}" if missing else "") + (f"; unknown {', '.join(extra)}" if extra else ""))
    if spec.design is not None:
        if spec.design.joint_names != names:
            raise ValueError(f"{spec.path}: reference {spec.reference} is designed for joints {list(spec.design.joint_names)}, "
                             f"the model has {list(names)}")
        reference: Reference = spec.design.evaluate
    else:
        reference = csv_reference(spec.reference, names)[0]
    kp = np.array([spec.gains[n][0] for n in names])
    kd = np.array([spec.gains[n][1] for n in names])
    if spec.feedforward == "none":
        feedforward = np.zeros(len(regressor.columns))
    else:
        feedforward = default_controller(regressor, regressor.nominal, reference(np.zeros(1))[0][0],
                                         friction_feedforward=spec.feedforward == "full").feedforward
    return ClosedLoopModel(spec, Controller(kp, kd, feedforward), reference)


def integration_rate(model: ClosedLoopModel, regressor: Regressor, params: NDArray[np.float64], duration: float,
                     rate_hz: float, max_factor: float = MAX_RATE_FACTOR) -> float:
    """The rate (Hz) at which the closed loop with the plant ``params`` is integrated: the controller
    file's ``simulation_rate`` (default the log's ``rate_hz``), raised in quarters of it to what the
    plant's fastest mode needs for its RK4 step (in steps, so that the iterations' estimates share a
    few loops, :attr:`ClosedLoopModel.loops`; :func:`ident.motion.stick_slip.fastest_mode` at :data:`MODE_SAMPLES`
    instants of the reference; :data:`ident.motion.stick_slip.STEP_TIMES_MODE`). An estimate whose
    inertia along some direction is far below the truth's speeds its PD loop up (``Kd/M`` grows) until
    RK4 at the log's rate diverges, although the loop it describes is stable.

    Raises
    ------
    DivergenceError
        The estimate's mass matrix is not positive definite along the reference, or its fastest mode
        would need more than ``max_factor`` times the rate (1: the estimate must run at the asked
        rate; :class:`RateError`).
    """
    base = model.spec.rate or rate_hz
    fastest = fastest_mode(regressor, params, model.controller, model.reference(np.linspace(0.0, duration, MODE_SAMPLES))[0])
    if not np.isfinite(fastest):
        raise DivergenceError("the current estimate's mass matrix is not positive definite along the reference, so the "
                              "closed loop it describes diverges; start from a physically consistent estimate")
    if fastest / STEP_TIMES_MODE > max_factor * base:
        raise RateError(f"the closed loop with the current estimate has a mode at {fastest:.3g} rad/s, which needs "
                              f"integration at {fastest / STEP_TIMES_MODE:.3g} Hz, more than {max_factor:g} times "
                              f"{base:g} Hz; the estimate's inertia is far below the controller's (start from a physically "
                              "consistent estimate)")
    return base * max(1.0, np.ceil(4 * fastest / STEP_TIMES_MODE / base) / 4)


def simulated_log(model: ClosedLoopModel, regressor: Regressor, params: NDArray[np.float64], duration: float,
                  rate_hz: float, max_factor: float = MAX_RATE_FACTOR, start: float = 0.0) -> LogData:
    """The noise-free closed loop with the plant ``params`` from the reference's ``t = 0``, sampled at
    ``rate_hz`` over ``duration`` s from ``start`` s (a ``--fraction`` window of the log); integrated at
    :func:`integration_rate`, at most ``max_factor`` times the asked rate.

    Raises
    ------
    DivergenceError
        The simulation diverges (e.g. an estimate whose mass matrix is not positive definite), or
        fails :func:`integration_rate`'s checks.
    """
    sim_rate = integration_rate(model, regressor, params, start + duration, rate_hz, max_factor)
    try:
        n = check_length(start + duration, sim_rate, regressor.dof)
        if (n, sim_rate) not in model.loops:
            model.loops[n, sim_rate] = ClosedLoop(regressor, regressor.nominal, np.arange(n) / sim_rate, model.reference,
                                                  model.controller)
        loop = model.loops[n, sim_rate].with_plant(params)
        with np.errstate(all="ignore"):  # a diverging loop is reported below, not by numpy's warnings
            q, dq, tau = integrate(loop)
        check_finite(q, dq, tau)
        t = loop.t
    except (SimulationError, LoopError, np.linalg.LinAlgError, MemoryError) as exc:
        # MemoryError: the Python path's closure solver, should a diverging chain still ask it for too long a path
        raise DivergenceError(f"the closed loop simulated with the current estimate diverged ({str(exc) or type(exc).__name__}); "
                              "check the controller file's gains and reference, or integrate it at a higher "
                              "simulation_rate") from None
    grid = start + np.arange(check_length(duration, rate_hz, regressor.dof)) / rate_hz
    if sim_rate != rate_hz or start:
        times = np.clip(grid, t[0], t[-1])
        spline = CubicHermiteSpline(t, q, dq, axis=0)
        q, dq = spline(times), spline(times, 1)
        tau = np.stack([np.interp(times, t, tau[:, j]) for j in range(tau.shape[1])], axis=1)
    return LogData("simulated closed loop", grid, q, dq, tau)


def simulated_rows(model: ClosedLoopModel, evaluate: BaseRows, settings: Processing, params: NDArray[np.float64],
                   duration: float, rate_hz: float, index: NDArray[np.intp], max_factor: float = MAX_RATE_FACTOR,
                   start: float = 0.0) -> NDArray[np.float64]:
    """Base-regressor rows ``(len(index), dof, r)`` of the closed loop simulated with ``params``,
    processed as the measured log (same rate, filter and parallel filter; no rest trimming, no
    decimation) and taken at the measured rows' grid indices ``index`` (sorted); the last rows made
    are returned again when asked for again (:attr:`ClosedLoopModel.last`; not to be modified). The loop
    is integrated at most ``max_factor`` times faster than asked (:func:`integration_rate`); ``start``:
    the log's window starts that many seconds after the reference's ``t = 0`` (:func:`simulated_log`).

    Raises
    ------
    ValueError
        The simulation diverges, or the simulated log lacks a measured row (a log longer than its reference).
    """
    key = np.asarray(params, dtype=float).tobytes() + np.array([duration, rate_hz, start, max_factor]).tobytes() + index.tobytes()
    if key in model.last:
        return model.last[key]
    log = simulated_log(model, evaluate.regressor, params, duration, rate_hz, max_factor, start)
    plain = dataclasses.replace(settings, rate_hz=rate_hz, trim_rest=False, min_speed=0.0, min_speed_guard=0.0)
    out = np.full((len(index), evaluate.regressor.dof, len(evaluate.columns)), np.nan)
    for rows in LogProcessor(plain, evaluate, log.path, decimate=1).rows(log.blocks()):
        at = np.searchsorted(index, rows.index)
        hit = (at < len(index)) & (index[np.minimum(at, len(index) - 1)] == rows.index)
        out[at[hit]] = rows.yb[hit]
    if np.isnan(out).any():
        raise ValueError("the simulated closed loop does not cover every measured row; give a log no longer than "
                         "its reference (or the reference the robot followed)")
    model.last.clear()
    model.last[key] = out
    return out


def measured_rows(replay: Replay) -> list[Rows]:
    """One log's used rows (a :data:`ident.estimation.passes.Replay`), kept for a closed-loop iteration."""
    kept: list[Rows] = []
    replay(kept.append)
    return kept


def check_segments(rows: Sequence[Rows], path: str) -> None:
    """Refuse a log split by a gap (its grid indices then no longer count from the reference's ``t = 0``).

    Raises
    ------
    ValueError
        Rows of a segment after a gap.
    """
    if any(r.segment != 0 for r in rows):
        raise ValueError(f"{path}: the log is split by a gap; the closed-loop estimators need logs without gaps")
