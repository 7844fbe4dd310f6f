"""``ident design`` as a function: check the request, build the problem, design, write the files."""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from excitation.design import Design, Designer, DesignError, DesignSettings
from excitation.environment import Environment, apply_limits, load_environment
from excitation.files import check_trajectory_rate, design_document, write_trajectory_csv
from excitation.task_space import check_platform
from ident.defaults import SIGMA_WEIGHT, SINGULARITY
from ident.estimation.inputs import ModelSetup, joint_values, setup_model
from ident.estimation.stribeck import StribeckDefaultSpeedWarning, default_speed_note
from ident.files.command_outputs import check_command_outputs, write_output
from ident.files.outputs import json_text
from ident.models.model_file import model_inputs
from ident.models.terms import parse_friction
from ident.runtime.progress import Status, quiet


@dataclass(frozen=True)
class DesignRun:
    """A designed trajectory (``ident design``) and its ``ident.design/1`` document."""

    design: Design
    designer: Designer
    setup: ModelSetup
    document: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The ``ident.design/1`` document (``ident design --out``)."""
        return self.document

    def plot(self, path: str | Path, force: bool = False) -> Path:
        """Write the figure (joint trajectories and the 3-D tool path) in the format of ``path``'s extension."""
        from excitation.plots import plot_design

        return plot_design(self.designer, self.design, path, force)


def check_request(periods: int, duration: float, trajectory: str | Path | None, rate: float) -> None:
    """Refuse, before any work, a design request that cannot be met.

    Raises
    ------
    DesignError
        Fewer than one period, or a duration that is not a finite number > 0.
    ValueError
        A trajectory CSV's rate that gives no rows or too many (:func:`excitation.files.check_trajectory_rate`).
    """
    if periods < 1:
        raise DesignError(f"--periods {periods}: need at least 1 period")
    if not (math.isfinite(duration) and duration > 0):
        raise DesignError(f"--duration {duration!r}: the duration (s) must be a finite number > 0")
    if trajectory is not None:
        check_trajectory_rate(duration, rate)


def design(model: str | Path, out: str | Path | None = None, *, duration: float = 10.0, harmonics: int = 5,
           base_frequency: float | None = None, periods: int = 1, obstacles: str | Path | None = None,
           limits: str | Path | None = None, tool_speed: float | None = None, rest_at: str | None = None,
           criterion: str = "cond", sigma_weight: float = SIGMA_WEIGHT, singularity: float = SINGULARITY, space: str = "joints",
           seed: int = 0, starts: int = 3, workers: int = 0, grid: int = 100, max_iter: int = 500,
           trajectory: str | Path | None = None, rate: float = 1000.0, plot: str | Path | None = None,
           friction: str | list[str] | None = None, rotor_inertia: bool | None = None, force: bool = False,
           status: Status = quiet, progress: Callable[[str], None] | None = None) -> DesignRun:
    """Design an exciting multisine trajectory within joint, torque, speed and collision limits (``ident design``).

    Parameters
    ----------
    model
        YAML model file or URDF.
    out, force
        Write the ``ident.design/1`` document here (``None``: only return it).
    duration, harmonics, base_frequency, periods
        Trajectory length (s), harmonics of the multisine, base frequency (Hz; default
        ``periods / duration``) and periods in the duration.
    obstacles, limits, tool_speed, rest_at
        Obstacle file, limit file overriding the model's, Cartesian speed limit of the tool
        point (m/s), a configuration (comma list) to start and end at rest at.
    criterion, sigma_weight, singularity
        ``'cond'`` or ``'logdet'``; weight of the predicted σ next to cond; closed chains' share
        of the singularity measure to keep.
    space
        ``'joints'``: the multisine on the actuated joints; ``'platform'``: on the platform's
        coordinates of a model written as a platform and legs (:mod:`excitation.task_space`).
    seed, starts, workers, grid, max_iter
        Seed of the first start, seeded starts, processes, grid points per period, IPOPT iterations.
    trajectory, rate
        Also write t, q, dq, ddq per joint as CSV at ``rate``.
    plot
        Write a figure (format from the extension).
    friction, rotor_inertia
        The model's drive terms.
    status, progress
        Shown while the problem is built and solved; called with each start's outcome.

    Raises
    ------
    DesignError, ValueError, ModelError, OSError
        A request that cannot be met or bad input, in one line.
    """
    check_command_outputs([out, trajectory, plot], [*model_inputs(model), obstacles, limits], force, plot)
    check_request(periods, duration, trajectory, rate)
    frequency = base_frequency if base_frequency is not None else periods / duration
    settings = DesignSettings(duration / periods, harmonics, frequency, criterion, starts, seed, grid, 1000.0,
                              tool_speed, None, max_iter, sigma_weight=sigma_weight, workers=workers,
                              singularity=singularity, space=space)
    setup = setup_model(model, parse_friction(friction), rotor_inertia)
    note = default_speed_note(setup.robot, "ident design")
    if note is not None:
        warnings.warn(note, StribeckDefaultSpeedWarning, stacklevel=2)
    robot = apply_limits(setup.robot, limits) if limits is not None else setup.robot
    env = load_environment(obstacles) if obstacles is not None else Environment()
    if space == "platform":
        check_platform(robot, rest_at is not None)
    if rest_at is not None:
        settings = dataclasses.replace(settings, rest=joint_values(rest_at, robot, "--rest-at"))
    with status("building the design problem"):
        designer = Designer(robot, setup.regressor, setup.base, env, settings, progress=progress)
    with status(f"optimising {starts} start(s) with IPOPT"):
        result = designer.design()
    doc = design_document(result, {"model": setup.info, "base_parameters": list(setup.base.names), "periods": periods,
                                   "total_duration": duration,
                                   "obstacles": None if obstacles is None else str(obstacles),
                                   "limits": None if limits is None else str(limits), "tool_speed": tool_speed})
    if space == "platform":  # the multisine's coordinates are the platform's: the joints it drives
        doc["actuated_joints"] = list(robot.actuated_names)
    doc["duration"] = duration
    run = DesignRun(result, designer, setup, doc)
    if out is not None:
        write_output(out, json_text(doc), force)
    if trajectory is not None:
        write_trajectory_csv(trajectory, result.trajectory, duration, rate, force, designer)
    if plot is not None:
        run.plot(plot, force)
    return run
