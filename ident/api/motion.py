"""``ident simulate``, ``ident torque`` and ``ident size`` as functions: motions of a model.

Each takes a trajectory specification (:mod:`excitation.reference`): ``'multisine'``,
``'ptp:q_start;q_end;duration'``, a ``design.json`` or a trajectory CSV.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rich.text import Text

from excitation.reference import file_reference, reference, spec_file
from ident.api.closed_loop import controller_paths, write_controller
from ident.api.use import model_files
from ident.dynamics.regressor import build_regressor
from ident.estimation.inputs import setup_from_fit, setup_model
from ident.estimation.stribeck import StribeckDefaultSpeedWarning, default_speed_note
from ident.files.command_outputs import check_command_outputs, write_output
from ident.files.outputs import check_outputs, json_text
from ident.frame.inputs import parse_marker
from ident.logs import write_joint_csv, write_joint_states_mcap
from ident.logs.csv_reader import write_columns_csv
from ident.models.model_file import load_model, model_inputs
from ident.models.terms import parse_friction
from ident.motion.limit_check import ClosureLimits, warn_limits, warn_reference_limits
from ident.motion.ptp import PREFIX
from ident.motion.simulate import Noise, check_length, default_controller
from ident.motion.simulate import simulate as run_simulation
from ident.motion.trajectory import check_nyquist, csv_motion, read_trajectory_csv
from ident.reports.tables import Shown, sizing_tables
from ident.runtime.limits import check_harmonics
from ident.runtime.progress import Status, quiet
from ident.use.feedforward import Feedforward, feedforward
from ident.use.fit_file import read_fit
from ident.use.sizing import AxisSizing, load_motors, payload_parameters, size_axes, sizing_document
from ident.use.validate import check_base_names

#: Start of simulated MCAP logs, s since 1970 (2024-01-01T00:00:00Z), fixed for reproducibility.
SIMULATION_EPOCH = 1_704_067_200.0


@dataclass(frozen=True)
class SimulationRun:
    """A simulated log: time stamps (s from 0), joint positions, velocities and torques."""

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    tau: NDArray[np.float64]
    joints: tuple[str, ...]
    output: str | None
    #: The limits the motion leaves, one line each (also issued as warnings, which the CLI prints):
    #: the actuated joints' (:class:`ident.motion.limit_check.JointLimitWarning`) and a closed
    #: chain's passive joints, cones and singularity margin (:class:`ident.motion.limit_check.ClosureLimitWarning`).
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The log's columns by name: ``t``, ``q_<joint>``, ``dq_<joint>``, ``tau_<joint>``."""
        columns: dict[str, Any] = {"t": self.t.tolist()}
        for kind, values in (("q", self.q), ("dq", self.dq), ("tau", self.tau)):
            columns |= {f"{kind}_{name}": values[:, k].tolist() for k, name in enumerate(self.joints)}
        return columns

    def summary(self) -> str:
        """The line ``ident simulate`` prints."""
        return (f"wrote {self.output}: {len(self.t)} samples, {self.t[-1] - self.t[0]:.4g} s, "
                f"joints {', '.join(self.joints)}")


def simulate(model: str | Path, trajectory: str, out: str | Path | None = None, *, rate: float = 1000.0,
             seed: int = 0, duration: float | None = None, harmonics: int = 5, base_frequency: float = 0.1,
             closed_loop: bool = False, feedforward: str = "full", torque_noise: float = 0.0,
             torque_noise_abs: float = 0.0, position_noise: float = 0.0, encoder_counts: int = 0, jitter: float = 0.0,
             drop: float = 0.0, topic: str = "/joint_states", friction: str | list[str] | None = None,
             rotor_inertia: bool | None = None, force: bool = False, status: Status = quiet) -> SimulationRun:
    """A synthetic log of a model moving along a trajectory, with realistic defects (``ident simulate``).

    Parameters
    ----------
    model
        Model file (its nominal parameters are the truth).
    trajectory
        ``'multisine'``, ``'ptp:q_start;q_end;duration'``, a design.json or a trajectory CSV.
    out, force
        The log to write, ``.mcap`` (rosbag2-style) or ``.csv`` (``None``: only return it).
    rate, seed, duration
        Sample rate (Hz), seed of every random choice, length in s (default: 60 for a
        multisine, the trajectory's own otherwise).
    harmonics, base_frequency
        A multisine's harmonics and base frequency (Hz).
    closed_loop, feedforward
        PD + feedforward tracking with integrated forward dynamics; the controller's
        feedforward, ``'full'`` or ``'rigid'``. With ``out``, the controller file of the run is
        written beside the log (``<log>.controller.yaml`` and its reference ``<log>.reference.csv``:
        ``ident fit --controller``, :mod:`ident.api.closed_loop`).
    torque_noise, torque_noise_abs, position_noise, encoder_counts, jitter, drop
        The defects (see ``ident simulate --help``).
    topic, friction, rotor_inertia
        The MCAP topic and the model's drive terms.
    status
        Shown while the simulation runs.

    Raises
    ------
    ValueError, ModelError, OSError
        Bad input, in one line.
    """
    beside = controller_paths(out) if closed_loop and out is not None else ()  # the controller file and its reference
    check_command_outputs([out, *beside], [*model_inputs(model), spec_file(trajectory)], force)
    suffix = None if out is None else Path(out).suffix.lower()
    if out is not None and suffix not in (".mcap", ".csv"):
        raise ValueError(f"--out {out}: use a .mcap or .csv file name")
    if feedforward not in ("full", "rigid"):
        raise ValueError(f"--feedforward {feedforward}: use full or rigid")
    rng = np.random.default_rng(seed)
    noise = Noise(encoder_counts, position_noise, 0.0, torque_noise_abs, torque_noise, jitter, drop)
    robot = load_model(model, parse_friction(friction), rotor_inertia)
    note = default_speed_note(robot, "ident simulate")
    if note is not None:
        warnings.warn(note, StribeckDefaultSpeedWarning, stacklevel=2)
    if duration is not None:  # refuse nonsense before any work; a trajectory's own length is checked later
        check_length(duration, rate, robot.dof)
    if trajectory == "multisine" and harmonics >= 1 and math.isfinite(base_frequency) and base_frequency > 0:
        check_nyquist(base_frequency, harmonics, rate, f"--base-frequency {base_frequency:g} with --harmonics {harmonics}")
        check_harmonics(harmonics, check_length(duration or 60.0, rate, robot.dof), robot.dof)
    reg = build_regressor(robot)
    ref, length = reference(trajectory, robot, harmonics, base_frequency, rng, reg.loops, duration, rate)
    length = length if duration is None else duration
    ctl = default_controller(reg, reg.nominal, ref(np.zeros(1))[0][0],
                             friction_feedforward=feedforward == "full") if closed_loop else None
    with status(f"simulating {length:g} s at {rate:g} Hz" + (" (closed loop)" if closed_loop else "")):
        t, q, dq, tau = run_simulation(reg, reg.nominal, ref, length, rate, rng, noise, ctl)
    # the motion asked for (for a closed chain also its passive joints, cones and singularity margin, as
    # ident design keeps them), and the torques logged
    closure = ClosureLimits.of(reg.loops) if reg.loops is not None else None
    warned = warn_reference_limits(robot, ref, np.arange(check_length(length, rate, robot.dof)) / rate, t, tau,
                                   closure=closure)
    if suffix == ".mcap":  # ROS time stamps are epoch seconds
        write_joint_states_mcap(out, t + SIMULATION_EPOCH, robot.actuated_names, q, dq, tau, topic=topic)
    elif suffix == ".csv":
        write_joint_csv(out, t, robot.actuated_names, q, dq, tau)
    if beside and ctl is not None:
        write_controller(out, ctl, tuple(robot.actuated_names), feedforward, ref,
                         np.arange(check_length(length, rate, robot.dof)) / rate, force)
    return SimulationRun(t, q, dq, tau, tuple(robot.actuated_names), None if out is None else str(out), tuple(warned))


@dataclass(frozen=True)
class TorqueRun:
    """Feedforward torques along a trajectory (``ident torque``)."""

    t: NDArray[np.float64]
    feedforward: Feedforward
    joints: tuple[str, ...]
    how: str
    output: str | None

    def to_dict(self) -> dict[str, Any]:
        """The CSV's columns by name: ``t``, ``tau_<joint>`` (with ``split``, also the rigid and friction parts)."""
        return {name: np.asarray(values).tolist() for name, values in self.feedforward.columns().items()}

    def summary(self) -> Text:
        """The line ``ident torque`` prints: samples, duration, how the derivatives were made, peak torques."""
        peak = ", ".join(f"{n} {v:.4g}" for n, v in zip(self.joints, np.abs(self.feedforward.total).max(axis=0)))
        return Text(f"wrote {self.output}: {len(self.t)} samples over {self.t[-1] - self.t[0]:.4g} s ({self.how}); "
                    f"peak |torque|: {peak}")


def torque(fit: str | Path, trajectory: str | Path, out: str | Path | None = None, *, rate: float = 1000.0,
           duration: float | None = None, split: bool = False, model: str | Path | None = None,
           force: bool = False) -> TorqueRun:
    """Feedforward (computed-torque) joint torques of a trajectory from a fit, friction included (``ident torque``).

    Parameters
    ----------
    fit
        The fit's ``ident.fit/1`` file.
    trajectory
        A design.json (exact multisine derivatives, on a ``rate`` grid) or a CSV: ``t`` and
        ``q_<joint>`` per actuated joint, optionally ``dq_<joint>`` and ``ddq_<joint>``.
    out, force
        The CSV to write: ``t``, ``tau_<joint>`` (``None``: only return the torques).
    rate, duration
        Sample rate and length for a design.json (or a CSV of platform coordinates).
    split
        Also the rigid-body and friction parts, ``tau_rigid_<joint>`` and ``tau_friction_<joint>``.
    model
        Model file instead of the one the fit records.

    Raises
    ------
    ValueError, ModelError, OSError
        Bad input, in one line.
    """
    fit = Path(fit)
    check_command_outputs([out], [fit, trajectory, *model_files(model)], force)
    if out is not None and Path(out).suffix.lower() != ".csv":
        raise ValueError(f"--out {out}: use a .csv file name")
    result = read_fit(fit)
    setup = setup_from_fit(result.model, fit, model)
    check_outputs([out], model_inputs(Path(setup.info["path"])), force)
    check_base_names(setup.base, result, "compute torques")
    robot, reg, spec = setup.robot, setup.regressor, str(trajectory)
    design = spec.lower().endswith(".json")
    if design or (reg.loops is not None and robot.platform and read_trajectory_csv(spec, robot.platform, required=False)):
        ref, length = file_reference(spec, robot, reg.loops, duration, rate)
        t = np.arange(check_length(length if duration is None else duration, rate, robot.dof)) / rate
        q, dq, ddq = ref(t)
        how = "exact multisine derivatives" if design else "inverse kinematics of the platform coordinates, cubic spline"
    else:
        if duration is not None:
            raise ValueError(f"--duration: applies to a design.json; the rows of {spec} give the times")
        rows, given = csv_motion(spec, robot.actuated_names)
        t, q, dq, ddq = rows.t, rows.q, rows.dq, rows.ddq
        how = "velocities and accelerations from the file" if given else "velocities and accelerations from a cubic spline"
    ff = feedforward(reg, setup.base, result.values, t, q, dq, ddq, split)
    warn_limits(robot, t, q, dq, ddq, ff.total)
    if out is not None:
        write_columns_csv(out, ff.columns())
    return TorqueRun(t, ff, tuple(robot.actuated_names), how, None if out is None else str(out))


@dataclass(frozen=True)
class SizingRun:
    """Motor-side speed, torque and power per axis along a motion (``ident size``)."""

    t: NDArray[np.float64]
    axes: tuple[AxisSizing, ...]
    checked: bool
    document: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The ``ident.sizing/1`` document."""
        return self.document

    def curves(self) -> dict[str, NDArray[np.float64]]:
        """The motor-side curves by name, as ``--curves`` writes them: ``t``, ``speed_<joint>``, ..."""
        return {"t": self.t} | {f"{kind}_{a.joint}": getattr(a, kind) for kind in ("speed", "torque", "power")
                                for a in self.axes}

    def tables(self) -> list[Shown]:
        """What ``ident size`` prints (:func:`ident.reports.tables.sizing_tables`)."""
        return sizing_tables(self.axes, self.checked)


def size(model: str | Path, trajectory: str, *, payload: float = 0.0, payload_at: str | None = None,
         motors: str | Path | None = None, fit: str | Path | None = None, out: str | Path | None = None,
         plot: str | Path | None = None, curves: str | Path | None = None, rate: float = 1000.0,
         duration: float | None = None, friction: str | list[str] | None = None, rotor_inertia: bool | None = None,
         force: bool = False) -> SizingRun:
    """Motor speed, torque and power per axis along a motion, checked against motor datasheets (``ident size``).

    Parameters
    ----------
    model
        Model file.
    trajectory
        ``'ptp:q_start;q_end;duration'``, a design.json or a CSV (``t`` and ``q_<joint>``).
    payload, payload_at
        Mass held by the tool (kg) and where: ``JOINT:x,y,z`` or ``JOINT`` (default the tool point).
    motors
        Motor datasheets per axis (YAML): checks each axis.
    fit
        Use this fit's identified parameters instead of the model's nominal ones.
    out, plot, curves, force
        Write the ``ident.sizing/1`` document, a figure, the motor-side curves (CSV).
    rate, duration
        Sample rate of the motion (Hz) and its length (default: its own).
    friction, rotor_inertia
        The model's drive terms (not with ``fit``: the fit's are used).

    Raises
    ------
    ValueError, ModelError, OSError
        Bad input, in one line.
    """
    trajectory_file = None if trajectory.startswith(PREFIX) else Path(trajectory)  # 'multisine' is no motion to size
    check_command_outputs([out, plot, curves], [*model_inputs(model), trajectory_file, motors, fit], force, plot)
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"--rate {rate!r}: the sample rate (Hz) must be a finite number > 0")
    result = read_fit(fit) if fit is not None else None
    if result is not None:
        if friction is not None or rotor_inertia is not None:
            raise ValueError("--friction/--rotor-inertia: a fit's model settings are used with --fit; leave them out")
        setup = setup_from_fit(result.model, fit, model)  # type: ignore[arg-type]
        check_base_names(setup.base, result, "size")
    else:
        setup = setup_model(model, parse_friction(friction), rotor_inertia)
    robot, reg, base = setup.robot, setup.regressor, setup.base
    table = load_motors(motors, robot.actuated_names) if motors is not None else None
    where = parse_marker(payload_at, robot, "--payload-at")
    delta = payload_parameters(reg, where.name, payload, where.xyz)
    beta = (result.values if result is not None else base.beta(reg.nominal)) + base.beta(delta)
    ref, length = reference(trajectory, robot, 1, 1.0, np.random.default_rng(0), reg.loops, duration, rate)
    length = length if duration is None else duration
    t = np.arange(check_length(length, rate, robot.dof)) / rate
    q, dq, ddq = ref(t)
    tau = feedforward(reg, base, beta, t, q, dq, ddq).total
    warn_limits(robot, t, q, dq, ddq, tau)
    axes = tuple(size_axes(robot, dq, tau, table))
    doc = sizing_document(axes, {
        "model": setup.info, "trajectory": trajectory, "duration": float(length), "rate": rate,
        "parameters": "nominal" if fit is None else str(fit), "motors": None if motors is None else str(motors),
        "payload": {"mass": payload, "joint": where.name, "xyz": [float(x) for x in where.xyz]}})
    run = SizingRun(t, axes, table is not None, doc)
    if out is not None:
        write_output(out, json_text(doc), force)
    if curves is not None:
        write_columns_csv(curves, run.curves())
    if plot is not None:
        from ident.reports.plots import plot_sizing

        plot_sizing(t, axes, table, plot, force)
    return run
