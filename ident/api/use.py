"""``ident validate`` and ``ident export`` as functions: using a fit on a new log, and in a URDF or MJCF."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ident.defaults import PHYSICAL_TOLERANCE
from ident.estimation.inputs import effort_gains, load_logs, parse_fraction, recorded_clock, setup_from_fit
from ident.files.command_outputs import check_command_outputs, write_output
from ident.files.outputs import check_outputs, json_text
from ident.models.model_file import model_inputs
from ident.reports.tables import Shown, export_table, validation_tables
from ident.use.export import ExportError, body_parameters, check_physical, export_urdf, read_standard_parameters
from ident.use.fit_file import read_fit
from ident.use.mjcf import export_mjcf, urdf_links
from ident.use.validate import Validation
from ident.use.validate import validate as validate_fit


def model_files(path: str | Path | None) -> tuple[Path, ...]:
    """The files a model given instead of a fit's own (``--model``; ``None``: none) makes the loader read."""
    return () if path is None else model_inputs(path)


@dataclass(frozen=True)
class ValidationRun:
    """What ``ident validate`` computed: the validation and its ``ident.validation/1`` document."""

    validation: Validation
    document: dict[str, Any]
    log: str

    def to_dict(self) -> dict[str, Any]:
        """The ``ident.validation/1`` document (errors per joint and over all joints)."""
        return self.document

    def tables(self) -> list[Shown]:
        """What ``ident validate`` prints (:func:`ident.reports.tables.validation_tables`)."""
        return validation_tables(self.document, self.log)


def validate(fit: str | Path, log: str | Path, *, out: str | Path | None = None, plot: str | Path | None = None,
             model: str | Path | None = None, topic: str = "/joint_states", effort_gain: str | None = None,
             fraction: str = "0:1", force: bool = False) -> ValidationRun:
    """Predict the torques of a log not used for fitting and compare with the measurement (``ident validate``).

    Parameters
    ----------
    fit
        The fit's ``ident.fit/1`` file.
    log
        A log (MCAP or CSV), processed as the fit's logs were.
    out, plot, force
        Write the ``ident.validation/1`` document, and a figure of measured vs predicted torque
        (format from the extension); replace existing files only with ``force``.
    model
        Model file instead of the one the fit records.
    topic, effort_gain, fraction
        As for ``ident fit``: the JointState topic, logged effort to torque, part of the log used.

    Raises
    ------
    ValueError, OSError, ModelError
        Bad input, in one line (a fit file or log that cannot be used, an output that breaks the rules).
    """
    fit, log = Path(fit), Path(log)
    check_command_outputs([out, plot], [fit, log, *model_files(model)], force, plot)
    result = read_fit(fit)
    setup = setup_from_fit(result.model, fit, model)
    check_outputs([out, plot], model_inputs(Path(setup.info["path"])), force)
    gains = effort_gains(effort_gain, setup.robot)
    (data,) = load_logs([log], setup.robot, topic, gains, parse_fraction(fraction), recorded_clock(result.processing))
    validation = validate_fit(setup.regressor, setup.base, result, data)
    run = ValidationRun(validation, validation.to_dict(str(fit)), str(log))
    if out is not None:
        write_output(out, json_text(run.document), force)
    if plot is not None:
        from ident.reports.plots import plot_validation

        plot_validation(validation, plot, force)
    return run


@dataclass(frozen=True)
class ExportRun:
    """What ``ident export`` wrote: the identified URDF and/or MJCF and each body's physical-consistency margin."""

    urdf: bytes | None
    margins: dict[str, float]
    masses: dict[str, float]
    output: str | None
    mjcf: bytes | None = None
    mjcf_output: str | None = None
    inertia_changes: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Each moving joint's body: its mass (kg) and smallest pseudo-inertia eigenvalue over the largest."""
        return {joint: {"mass": self.masses[joint], "margin": margin} for joint, margin in self.margins.items()}

    def tables(self) -> list[Shown]:
        """What ``ident export`` prints (:func:`ident.reports.tables.export_table`)."""
        written = " and ".join(str(o) for o in (self.output, self.mjcf_output) if o is not None)
        return [export_table(written or "nothing (no output given)", self.margins, self.masses)]


def export(fit: str | Path, urdf: str | Path | None = None, out: str | Path | None = None, *,
           mjcf: str | Path | None = None, model: str | Path | None = None, tolerance: float = PHYSICAL_TOLERANCE,
           force: bool = False) -> ExportRun:
    """A physically consistent fit as the robot's URDF and/or a MuJoCo MJCF model (``ident export``).

    Parameters
    ----------
    fit
        An ``ident.fit/1`` file of ``ident fit --estimator physical``.
    urdf
        The robot's URDF: the fit's model's own, or one with the same moving joints and link frames
        (``None``: no URDF export).
    out, force
        Write the identified URDF here (``None``: only return it); replace it only with ``force``.
    mjcf
        Write the fit as MJCF here (:mod:`ident.use.mjcf`; loop closures included), replaced only with ``force``.
    model
        Model file instead of the one the fit records.
    tolerance
        Accept pseudo-inertia eigenvalues down to minus this times the body's largest.

    Raises
    ------
    ExportError, ValueError, ModelError, OSError
        Not a physical fit, bodies not physically consistent, frames that differ, a mechanism
        MJCF cannot describe, bad files, neither output asked for.
    """
    fit = Path(fit)
    if urdf is None and mjcf is None:
        raise ValueError("nothing to export: give --urdf URDF --out OUT.urdf, --mjcf OUT.xml, or both")
    if out is not None and urdf is None:
        raise ValueError(f"--out {out}: the identified URDF needs the robot's URDF, give --urdf too")
    check_command_outputs([out, mjcf], [fit, urdf, *model_files(model)], force)
    if not 0 <= tolerance < 1:
        raise ValueError(f"--tolerance {tolerance:g}: give a relative tolerance in [0, 1)")
    result = read_fit(fit)
    try:
        standard = read_standard_parameters(result)
    except ValueError as exc:
        raise ExportError(f"{fit}: {exc}") from None
    setup = setup_from_fit(result.model, fit, model)
    files = model_inputs(Path(setup.info["path"]))
    check_outputs([out, mjcf], files, force)
    margins = check_physical(setup.regressor, setup.base, result, standard, tolerance)
    provenance = f"{fit.name} (estimator {result.estimator})"
    data = None if urdf is None else export_urdf(setup.robot, setup.regressor, standard, urdf, provenance)
    scene, changes = (None, {}) if mjcf is None else export_mjcf(
        setup.robot, setup.regressor, standard, provenance, urdf_links(files, setup.robot))
    for path, content in ((out, data), (mjcf, scene)):
        if path is not None and content is not None:
            write_output(path, content, force)
    bodies = body_parameters(setup.regressor, standard)
    return ExportRun(data, margins, {joint: float(bodies[joint][9]) for joint in margins},
                     None if out is None else str(out), scene, None if mjcf is None else str(mjcf), changes)


def export_files(fit: str | Path, urdf: str | Path | None = None, out: str | Path | None = None, **options: Any,
                 ) -> ExportRun:
    """:func:`export` as ``ident export`` runs it: every export is written, so ``--urdf`` needs ``--out``."""
    if urdf is not None and out is None:
        raise ValueError(f"--urdf {urdf}: say where the identified URDF goes with --out")
    return export(fit, urdf, out, **options)
