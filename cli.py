"""Command-line interface of ident (Typer): each command parses its options, calls one function
of the Python API (:mod:`ident.api`; its parameters are named after the function's keywords),
prints the result's tables (:mod:`ident.reports.tables`) and names the files the library wrote.
Bad input ends a command with one line ``error: ...`` and exit code 2. ``ident --help`` must not
wait for numpy, scipy or casadi: only light modules are imported at the top.
"""

from __future__ import annotations

import gc
import importlib
import shutil
import signal
import warnings
from collections.abc import Iterable, Iterator
from contextlib import ExitStack, closing, contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, Optional

import typer
from rich.console import Console
from rich.text import Text

from ident import __version__, defaults
from ident.api.command_line import (
    SIGNALLED,
    CommandGroup,
    Terminated,
    collect_from_here,
    end_on_signals,
    user_message,
    with_options,
)
from ident.errors import IdentifiabilityError, IdentWarning, ModelError
from ident.estimation import covariances, estimators
from ident.files.outputs import OutputExistsError
from ident.models.terms import FRICTION_HELP, parse_friction

if TYPE_CHECKING:
    from ident.estimation.options import FitOptions

class _Group(CommandGroup):
    """The ``ident`` group: its parse errors are one ``error:`` line on stderr, like every other."""

    def report_error(self, message: str) -> None:
        _error_line(message)


app = typer.Typer(
    cls=_Group,
    help="System identification of robot dynamics: models, base parameters, excitation, fitting.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# Tables need room: use the terminal's width, or 160 columns when output is redirected.
stdout = Console(width=max(shutil.get_terminal_size((160, 24)).columns, 100))
err = Console(stderr=True)

Friction = Annotated[Optional[str], typer.Option("--friction", help=FRICTION_HELP, show_default=False)]
RotorInertia = Annotated[Optional[bool], typer.Option("--rotor-inertia/--no-rotor-inertia", help="Model a rotor inertia Ia per actuated joint. Default: the model file's choice.", show_default=False)]


FitFile = Annotated[Path, typer.Argument(metavar="FIT.json", help="Result written by 'ident fit --out'.", show_default=False)]
ModelOverride = Annotated[Optional[Path], typer.Option("--model", help="Model file to use instead of the one the fit records (found relative to FIT.json, then by its absolute path).", show_default=False)]
ModelArg = Annotated[Path, typer.Argument(metavar="MODEL", help="YAML model file or URDF.", show_default=False)]
Format = Annotated[str, typer.Option("--format", help="Table format: text, md, csv, tex or html.")]
_FIGURE = "Write a figure (format from the extension: .png, .pdf, .svg, ...)"


def _opt(help_text: str, *names: str, **more: Any) -> Any:
    """A ``typer.Option`` that shows no default (an optional file or value)."""
    return typer.Option(*names, help=help_text, show_default=False, **more)


def _error_line(message: str) -> None:
    err.print(Text.assemble(("error:", "bold red"), " ", message), highlight=False, soft_wrap=True)


def _fail(message: str, code: int = 2) -> NoReturn:
    _error_line(message)
    raise typer.Exit(code)


def _show_warnings(caught: list[warnings.WarningMessage]) -> None:
    for w in caught:
        if issubclass(w.category, IdentWarning):
            err.print(Text.assemble(("warning:", "yellow"), " ", str(w.message)), highlight=False, soft_wrap=True)


def _show(items: Iterable[Any]) -> None:
    """Print a result's tables and texts (:mod:`ident.reports.tables`) on stdout."""
    for item in items:
        stdout.print(item)


def _wrote(*paths: Path | None) -> None:
    for path in paths:
        if path is not None:
            err.print(Text(f"wrote {path}"))


#: Errors that mean bad input: shown as one line, never as a traceback.
_USER_ERRORS = (ModelError, IdentifiabilityError, ValueError, OSError)


@contextmanager
def _reported(*errors: type[Exception], collect: bool = True) -> Iterator[None]:
    """Run a command's work (garbage collection resumes unless ``collect`` is false): the library's
    warnings are shown once; ``errors`` (default :data:`_USER_ERRORS`) end it with one line, exit code 2."""
    if collect:
        collect_from_here()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        except (errors or _USER_ERRORS) as exc:
            if SIGNALLED:  # e.g. Dask's error for a worker the same SIGTERM (to the process group) ended first
                raise Terminated(128 + SIGNALLED[0]) from None
            _show_warnings(caught)
            _fail(user_message(exc))
    _show_warnings(caught)


def _call(module: str, name: str, params: dict[str, Any], **more: Any) -> Any:
    """Import a command's library ``module``, then run its ``name(**params, **more)`` as the
    command's work (:func:`_reported`); the command's parameters are named as its keywords."""
    function = getattr(importlib.import_module(module), name)
    with _reported():
        return function(**params, **more)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"ident {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", help="Print the version and exit.", callback=_version, is_eager=True)] = False,
) -> None:
    """System identification of robot dynamics: models, base parameters, excitation, fitting."""


@app.command()
def model(
    model_file: ModelArg,
    friction: Friction = None,
    rotor_inertia: RotorInertia = None,
    json_: Annotated[bool, typer.Option("--json", help="Print the ident.model/1 JSON document instead of tables.")] = False,
    output: Annotated[Optional[Path], _opt("Also write the ident.model/1 JSON document to this file.", "--out")] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite --out if it exists.")] = False,
    samples: Annotated[Optional[int], _opt("Random states for the rank decision (default: 4 per parameter, at least 100).", min=1)] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the random states.")] = 0,
    rtol: Annotated[float, typer.Option(help="Relative rank tolerance on unit-norm regressor columns (1e-12 to 0.01).")] = defaults.RTOL,
) -> None:
    """Show a model's joints, standard parameters and base parameters with their regrouping."""
    from ident.api.model import model as describe

    with _reported(ModelError, IdentifiabilityError, ValueError, OutputExistsError):
        summary = describe(model_file, friction, rotor_inertia, samples, seed, rtol, out=output, force=force)
    if json_:
        typer.echo(summary.to_json(), nl=False)
    else:
        _show(summary.tables())
        if output is not None:
            stdout.print(f"wrote {output}")


# -- shared options of the log commands ------------------------------------------------------
Topic = Annotated[str, typer.Option(help="JointState topic in MCAP logs.")]
EffortGain = Annotated[Optional[str], typer.Option(help="Logged effort to joint torque: one factor, one per actuated joint (comma list), or 'model' (the model's gear_ratio × torque_constant). Default 1: the log holds joint torques.", show_default=False)]
Fraction = Annotated[str, typer.Option(help="Part of each log to use, START:STOP as fractions of its duration (e.g. 0:0.6).")]
Force = Annotated[bool, typer.Option("--force", help="Overwrite output files that exist (never an input).")]


def _fit_options(
    estimator: Annotated[str, typer.Option(help=estimators.help_text())] = "ols",
    prior_weight: Annotated[float, typer.Option(help="--estimator physical: weight W ≥ 0 of the pull towards the nominal (CAD) parameters, like W extra observations of each parameter (0: none).")] = 0.0,
    uncertainty: Annotated[str, typer.Option(help=covariances.help_text())] = defaults.UNCERTAINTY,
    lags: Annotated[Optional[int], typer.Option(help="HAC: lags of the Bartlett window, in used samples; default: Andrews' AR(1) rule, at most 64.", show_default=False)] = None,
    draws: Annotated[int, typer.Option(help="Bootstrap: number of draws.")] = defaults.BOOTSTRAP_DRAWS,
    block_length: Annotated[Optional[float], typer.Option(help="Bootstrap: block length in seconds; default: Politis–White's data-driven length per log.", show_default=False)] = None,
    seed: Annotated[int, typer.Option(min=0, help="Bootstrap: seed of the random draws.")] = 0,
    topic: Topic = "/joint_states",
    friction: Friction = None,
    rotor_inertia: RotorInertia = None,
    effort_gain: EffortGain = None,
    fraction: Fraction = "0:1",
    cutoff: Annotated[float, typer.Option(help="Low-pass cut-off (Hz) for positions, torques and regressor columns.")] = defaults.CUTOFF_HZ,
    order: Annotated[int, typer.Option(help="Butterworth filter order.")] = defaults.FILTER_ORDER,
    rate: Annotated[Optional[float], typer.Option(help="Resampling rate (Hz); default: the log's median rate.", show_default=False)] = None,
    decimate: Annotated[Optional[int], typer.Option(help="Decimation factor after filtering; default: 2.5 samples per cut-off period.", show_default=False)] = None,
    min_speed: Annotated[float, typer.Option(help="Exclude joint rows slower than this (rad/s or m/s): a joint that slow sticks and its friction is not Fc·sign(dq); 0 keeps every row (bench/defaults.py: the default costs nothing on the real Panda log).")] = defaults.MIN_SPEED,
    min_speed_guard: Annotated[Optional[float], typer.Option(help=f"Also exclude this many cut-off periods on each side of a slow row, where the filters spread the stick. Default: {defaults.MIN_SPEED_GUARD:g} for a serial model (a guard costs the real Panda log accuracy), {defaults.MIN_SPEED_GUARD_CLOSED:g} for a closed chain (it removes the bias reversals leave, bench/calibration.py).", show_default=False)] = None,
    trim_rest: Annotated[bool, typer.Option("--trim-rest/--no-trim-rest", help="Drop rest at the start and end of each log.")] = True,
    logged_velocity: Annotated[bool, typer.Option("--logged-velocity/--differentiate", help="Use the logged velocities instead of differentiating positions.")] = False,
    parallel_filter: Annotated[bool, typer.Option("--parallel-filter/--no-parallel-filter", help="Filter the regressor columns like the torques.")] = True,
    clock: Annotated[str, typer.Option(help="Time stamps: auto (rebuilt from the controller's ticks when the log shows receive times: its position increments over its velocities span whole ticks that its stamps miss), logged (as logged) or ticks (always rebuilt from the ticks).")] = defaults.CLOCK,
    controller: Annotated[Optional[Path], typer.Option(help="--estimator iv/didim: the logs' controller file (gains, control law, reference; docs/files/controller.md), e.g. the <log>.controller.yaml of 'ident simulate --closed-loop'.", show_default=False)] = None,
) -> FitOptions:
    """The options of a fit (``ident fit``, ``ident fleet``), checked
    (:func:`ident.estimation.options.fit_options`): bad values end the command with a one-line
    error (exit code 2)."""
    given = dict(locals())  # the options, by their names in the library
    if uncertainty not in covariances.METHODS:  # before the library is imported
        _fail(f"--uncertainty {uncertainty!r}: choose one of {', '.join(covariances.METHODS)}")
    with _reported(collect=False):  # the command then imports what it needs
        from ident.api.closed_loop import load_controller
        from ident.estimation.options import fit_options

        return fit_options(**{**given, "friction": parse_friction(friction), "controller": load_controller(controller)})


def _say_terminated(_kind: type[BaseException] | None, _exc: BaseException | None, _tb: object) -> bool:
    """Exit-stack callback: one line on stderr when the command is ending on a signal (:func:`ident.api.command_line.end_on_signals`)."""
    if SIGNALLED:
        _error_line(f"ended by {signal.Signals(SIGNALLED[0]).name}; the local Dask cluster is shut down")
    return False


SchedulerTimeout = Annotated[float, typer.Option(help="--scheduler: give up connecting after this many seconds.")]


@app.command()
@with_options(_fit_options)
def fit(
    logs: Annotated[list[Path], typer.Argument(metavar="LOG...", help="Logs (MCAP or CSV) to fit together.", show_default=False)],
    model_file: Annotated[Path, typer.Option("--model", help="YAML model file or URDF.", show_default=False)],
    output: Annotated[Optional[Path], typer.Option("--out", help="Write the ident.fit/1 result here.", show_default=False)] = None,
    fmt: Annotated[str, typer.Option("--format", help="Table format: text, md, csv, tex or html.")] = "text",
    workers: Annotated[Optional[int], typer.Option(help="Process the logs in parallel on a local Dask cluster of this many worker processes (same result as without).", show_default=False)] = None,
    scheduler: Annotated[Optional[str], typer.Option(help="Process the logs on the existing Dask cluster whose scheduler is at this address (e.g. tcp://host:8786).", show_default=False)] = None,
    scheduler_timeout: SchedulerTimeout = 10.0,
    force: Force = False,
    *,
    options: FitOptions,
) -> None:
    """Identify the base parameters from recorded logs and print the parameter table."""
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn

    from ident.estimation.run import fit_files
    from ident.reports.parameter_table import summarize

    if fmt not in defaults.FORMATS:
        _fail(f"--format {fmt!r}: choose one of {', '.join(defaults.FORMATS)}")
    if workers is not None or scheduler is not None:  # imports Dask, with the rest of the library (before _reported: see collect_from_here)
        from ident.estimation import dask_fit  # noqa: F401
    with _reported(), ExitStack() as stack:
        if workers is not None:
            stack.push(_say_terminated)  # runs after the local cluster's shutdown (within fit_files)
        columns = (TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(), TimeRemainingColumn())
        bars: list[tuple[Progress, Any]] = []

        def progress(done: float, what: str) -> None:
            if not bars:  # started with the fit: its thread must not run while local workers fork
                bar = stack.enter_context(Progress(*columns, console=err, transient=True, disable=not err.is_terminal))
                bars.append((bar, bar.add_task("fitting", total=1.0)))
            bar, task = bars[0]
            bar.update(task, completed=done, description=what)

        result = fit_files(model_file, logs, options, workers=workers, scheduler=scheduler, scheduler_timeout=scheduler_timeout,
                           progress=progress, stage=err.status, out=output, force=force)
        stack.close()  # the bar ends before the notes are printed
    for log in result.logs:
        for note in log["notes"]:
            err.print(Text(f"note: {log['path']}: {note}"), highlight=False, soft_wrap=True)
    typer.echo(summarize(result).render(fmt), nl=False)
    _wrote(output)


@app.command()
@with_options(_fit_options)
def fleet(
    manifest: Annotated[Path, typer.Argument(metavar="MANIFEST", help="CSV or YAML file: per row a robot id, its model file, its logs (globs allowed), optionally a date (YYYY-MM-DD) and a label.", show_default=False)],
    out_dir: Annotated[Path, _opt("Directory of the fits (<robot>/<date>/fit.json) and the fleet report (fleet.json, fleet.md, fleet.html, plots/); a rerun keeps the fits whose inputs are unchanged.", "--out")],
    k: Annotated[float, typer.Option("--k", help="Outlier threshold: a robot is flagged on a base parameter when |x − median| > k·√(s² + σ²), s the fleet's robust spread (1.4826·MAD).")] = defaults.FLEET_K,
    workers: Annotated[Optional[int], _opt("Fit the robots in parallel on a local Dask cluster of this many worker processes (one task per robot and date).")] = None,
    scheduler: Annotated[Optional[str], _opt("Fit the robots on the existing Dask cluster whose scheduler is at this address (its workers must see the same paths).")] = None,
    scheduler_timeout: SchedulerTimeout = 10.0,
    redo: Annotated[bool, typer.Option("--redo", help="Fit every row again, also those whose inputs are unchanged.")] = False,
    rehash: Annotated[bool, typer.Option("--rehash", help="Read every input file again to compare its sha256 (default: a file with its recorded size and modification time is unchanged).")] = False,
    *,
    options: FitOptions,
) -> None:
    """Fit a fleet from a manifest, one fit per robot and date (resumable), and report each base parameter across the robots with the robots outside the fleet's spread.

    Exit code 0 when every row is fitted, 1 when some failed (the others are fitted and the report is written), 2 for bad input.
    """
    from ident.fleet.command import plan_fleet

    with _reported():
        run = plan_fleet(manifest, out_dir, options, k=k, redo=redo, rehash=rehash, workers=workers, scheduler=scheduler,
                         scheduler_timeout=scheduler_timeout, status=err.status)
    err.print(Text(run.summary()), highlight=False)
    with _reported(), ExitStack() as stack:
        if run.distributed and scheduler is None:
            stack.push(_say_terminated)  # runs after the local cluster's shutdown
        for step in stack.enter_context(closing(run.fit_all(scheduler_timeout, status=err.status))):
            err.print(Text(step.line()), highlight=False, soft_wrap=True)
            for message in step.warnings():
                err.print(Text.assemble(("warning:", "yellow"), f" {message}"), highlight=False, soft_wrap=True)
    with _reported():
        fleet_report = run.report()
    _show(fleet_report.tables())
    err.print(Text(fleet_report.written()), highlight=False)
    if (failed := fleet_report.failures()) is not None:
        err.print(Text.assemble(("error:", "bold red"), f" {failed}"), highlight=False, soft_wrap=True)
        raise typer.Exit(1)


@app.command()
def report(
    fit: FitFile,
    format: Format = "text",  # noqa: A002 - the library's keyword
    out: Annotated[Optional[Path], _opt("Write the table to this file instead of stdout.", "--out")] = None,
    force: Force = False,
) -> None:
    """Print a fit's parameter table from its JSON file alone."""
    text = _call("ident.api.model", "report", locals())
    if out is None:
        typer.echo(text, nl=False)


@app.command()
def validate(
    fit: FitFile,
    log: Annotated[Path, typer.Argument(metavar="LOG", help="A log not used for fitting (MCAP or CSV).", show_default=False)],
    out: Annotated[Optional[Path], _opt("Write the ident.validation/1 document here.", "--out")] = None,
    plot: Annotated[Optional[Path], _opt(f"{_FIGURE} of measured vs predicted torque per joint.")] = None,
    model: ModelOverride = None,
    topic: Topic = "/joint_states",
    effort_gain: EffortGain = None,
    fraction: Fraction = "0:1",
    force: Force = False,
) -> None:
    """Predict the torques of a validation log with a fit and compare with the measurement."""
    _show(_call("ident.api.use", "validate", locals()).tables())
    _wrote(out, plot)


@app.command()
def simulate(
    model: Annotated[Path, typer.Argument(metavar="MODEL", help="YAML model file or URDF (nominal parameters are the truth).", show_default=False)],
    trajectory: Annotated[str, typer.Option(help="design.json (from 'ident design'), a CSV (t + one position column per joint, named q_<joint> or <joint>), 'multisine', or a rest-to-rest move 'ptp:q_start;q_end;duration' (comma lists per joint, minimum-jerk profile).")],
    out: Annotated[Path, _opt("Log to write: .mcap (rosbag2-style) or .csv.", "--out")],
    rate: Annotated[float, typer.Option(help="Sample rate of the log, Hz.")] = 1000.0,
    seed: Annotated[int, typer.Option(min=0, help="Seed of every random choice (trajectory and noise).")] = 0,
    duration: Annotated[Optional[float], _opt("Length in s (default: 60 for a multisine, the trajectory's length otherwise).")] = None,
    harmonics: Annotated[int, typer.Option(help="Multisine harmonics L.")] = 5,
    base_frequency: Annotated[float, typer.Option(help="Multisine base frequency f, Hz.")] = 0.1,
    closed_loop: Annotated[bool, typer.Option("--closed-loop/--open-loop", help="PD + feedforward tracking with integrated forward dynamics.")] = False,
    feedforward: Annotated[str, typer.Option(help="Closed loop: the controller's feedforward, full (the model with its drive and friction terms, as industrial controllers compensate friction) or rigid (rigid-body terms only, friction left to the PD loop).")] = "full",
    torque_noise: Annotated[float, typer.Option(help="Torque noise, fraction of each joint's RMS torque.")] = 0.0,
    torque_noise_abs: Annotated[float, typer.Option(help="Torque noise, absolute std (N·m or N).")] = 0.0,
    position_noise: Annotated[float, typer.Option(help="Position noise std (rad or m).")] = 0.0,
    encoder_counts: Annotated[int, typer.Option(help="Encoder counts per revolution for quantisation (0: none).")] = 0,
    jitter: Annotated[float, typer.Option(help="Time-stamp jitter std, s.")] = 0.0,
    drop: Annotated[float, typer.Option(help="Fraction of samples repeated as dropped packets (0 to < 1).")] = 0.0,
    topic: Topic = "/joint_states",
    friction: Friction = None,
    rotor_inertia: RotorInertia = None,
    force: Force = False,
) -> None:
    """Write a synthetic log of a model moving along a trajectory, with realistic defects."""
    stdout.print(_call("ident.api.motion", "simulate", locals(), status=err.status).summary())


@app.command()
def design(
    model: ModelArg,
    out: Annotated[Path, _opt("Write the ident.design/1 document here.", "--out")],
    duration: Annotated[float, typer.Option(help="Trajectory length, s (> 0).")] = 10.0,
    harmonics: Annotated[int, typer.Option(help="Harmonics L of the multisine (≥ 1).")] = 5,
    base_frequency: Annotated[Optional[float], _opt("Base frequency f, Hz (> 0; default: periods / duration).")] = None,
    periods: Annotated[int, typer.Option(help="Periods in the duration (repeat for averaging, ≥ 1).")] = 1,
    obstacles: Annotated[Optional[Path], _opt("Obstacle file (boxes, floor, margin, self_margin, self_collision).")] = None,
    limits: Annotated[Optional[Path], _opt("Limit file overriding the model's limits.")] = None,
    tool_speed: Annotated[Optional[float], _opt("Cartesian speed limit of the tool point, m/s (> 0).", "--tool-speed")] = None,
    rest_at: Annotated[Optional[str], _opt("Start and end at rest at this configuration: comma list, one value per joint.")] = None,
    criterion: Annotated[str, typer.Option(help="cond (condition number) or logdet (D-optimality).")] = "cond",
    sigma_weight: Annotated[float, typer.Option(help="Weight of the predicted mean relative σ next to the condition number (--criterion cond): 0 minimises cond alone, larger values trade cond for lower σ %.")] = defaults.SIGMA_WEIGHT,
    singularity: Annotated[float, typer.Option(help="Closed chains: keep the singularity measure (σ_min/σ_max of the scaled passive-joint Jacobian) above this share of its value at the reference configuration, in (0, 1).")] = defaults.SINGULARITY,
    space: Annotated[str, typer.Option(help="joints (the multisine on the actuated joints) or platform (on the platform's coordinates of a model with a 'platform:' key; inverse kinematics to the joints).")] = "joints",
    seed: Annotated[int, typer.Option(min=0, help="Seed of the first start (≥ 0).")] = 0,
    starts: Annotated[int, typer.Option(help="Seeded starts; the best feasible is kept (≥ 1).")] = 3,
    workers: Annotated[int, typer.Option(help="Processes running the starts in parallel (0: one per start, at most one per CPU core).")] = 0,
    grid: Annotated[int, typer.Option(help="Optimisation grid points per period (≥ 10 and ≥ 4 per harmonic).")] = 100,
    max_iter: Annotated[int, typer.Option(help="IPOPT iterations per solve (≥ 1).")] = 500,
    trajectory: Annotated[Optional[Path], _opt("Also write t, q, dq, ddq per joint as CSV at --rate.")] = None,
    rate: Annotated[float, typer.Option(help="Controller rate for --trajectory, Hz (> 0).")] = 1000.0,
    plot: Annotated[Optional[Path], _opt(f"{_FIGURE}: joint trajectories and the 3-D tool path.")] = None,
    friction: Friction = None,
    rotor_inertia: RotorInertia = None,
    force: Force = False,
) -> None:
    """Design an exciting multisine trajectory within joint, torque, speed and collision limits."""
    result = _call("excitation.command", "design", locals(), status=err.status,
                   progress=lambda m: err.print(Text(m), highlight=False))
    from ident.reports.tables import design_table

    for note in result.design.notes:
        err.print(Text(f"note: {note}"), highlight=False)
    stdout.print(design_table(result.design, len(result.setup.base.names)))
    _wrote(out, trajectory, plot)


@app.command()
def export(
    fit: FitFile,
    urdf: Annotated[Optional[Path], _opt("The robot's URDF: the fit's model's own, or one with the same moving joints and link frames.", "--urdf")] = None,
    out: Annotated[Optional[Path], _opt("Write the identified URDF here (with --urdf).", "--out")] = None,
    mjcf: Annotated[Optional[Path], _opt("Write the fit as a MuJoCo MJCF model here (closed chains included); with or without --urdf.", "--mjcf")] = None,
    model: ModelOverride = None,
    tolerance: Annotated[float, typer.Option(help="Accept pseudo-inertia eigenvalues down to minus this times the body's largest (solver round-off).")] = defaults.PHYSICAL_TOLERANCE,
    force: Force = False,
) -> None:
    """Write the robot's URDF and/or an MJCF model with a physically consistent fit's bodies and joint friction."""
    _show(_call("ident.api.use", "export_files", locals()).tables())
    _wrote(out, mjcf)


@app.command()
def torque(
    fit: FitFile,
    trajectory: Annotated[Path, _opt("design.json (exact multisine derivatives, on a --rate grid) or a CSV: t (s), per actuated joint q_<joint> (or <joint>), optionally dq_<joint> and ddq_<joint> (used if both are given for every joint; else a cubic spline through the positions).")],
    out: Annotated[Path, _opt("Write the torques here (.csv): t, tau_<joint>.", "--out")],
    rate: Annotated[float, typer.Option(help="Sample rate for a design.json (or a CSV of platform coordinates), Hz.")] = 1000.0,
    duration: Annotated[Optional[float], _opt("Length for a design.json, s (default: its duration).")] = None,
    split: Annotated[bool, typer.Option("--split/--no-split", help="Also write tau_rigid_<joint> (all but friction) and tau_friction_<joint>.")] = False,
    model: ModelOverride = None,
    force: Force = False,
) -> None:
    """Feedforward (computed-torque) joint torques of a trajectory from a fit, friction included."""
    stdout.print(_call("ident.api.motion", "torque", locals()).summary())


@app.command()
def size(
    model: ModelArg,
    trajectory: Annotated[str, _opt("The motion: 'ptp:q_start;q_end;duration' (rest to rest, minimum-jerk), a design.json or a CSV (t + q_<joint> per joint, cubic spline).")],
    payload: Annotated[float, typer.Option(help="Mass held by the tool, kg (a point mass at --payload-at).")] = 0.0,
    payload_at: Annotated[Optional[str], _opt("Where the payload sits: JOINT:x,y,z (m, in that joint's link frame) or JOINT (its origin); default the tool point (as ident design's).")] = None,
    motors: Annotated[Optional[Path], _opt("Motor datasheets per axis (YAML; see the README): checks each axis.")] = None,
    fit: Annotated[Optional[Path], _opt("Use this fit's identified parameters instead of the model's nominal ones.", "--fit")] = None,
    out: Annotated[Optional[Path], _opt("Write the ident.sizing/1 document here.", "--out")] = None,
    plot: Annotated[Optional[Path], _opt(f"{_FIGURE}: speed, torque and power per axis against the limits.")] = None,
    curves: Annotated[Optional[Path], _opt("Write the motor-side curves as CSV: t, speed_<joint>, torque_<joint>, power_<joint>.")] = None,
    rate: Annotated[float, typer.Option(help="Sample rate of the motion, Hz (> 0).")] = 1000.0,
    duration: Annotated[Optional[float], _opt("Length in s (default: the motion's own).")] = None,
    friction: Friction = None,
    rotor_inertia: RotorInertia = None,
    force: Force = False,
) -> None:
    """Motor speed, torque and power per axis along a motion, checked against motor datasheets."""
    _show(_call("ident.api.motion", "size", locals()).tables())
    _wrote(out, curves, plot)


@app.command()
def frame(
    points: Annotated[Optional[Path], typer.Argument(metavar="POINTS.csv", help="Point pairs: x0,y0,z0 (or q_<joint> per actuated joint, with --model) and xc,yc,zc; m, rad.", show_default=False)] = None,
    out: Annotated[Optional[Path], _opt("Write the ident.frame/1 result here; with --design the poses (.csv, or .json for ident.frame_design/1).", "--out")] = None,
    model: Annotated[Optional[Path], _opt("Model whose forward kinematics gives the marker's robot-frame positions (q_<joint> columns, --log, --design).", "--model")] = None,
    marker: Annotated[Optional[str], _opt("The marker: JOINT:x,y,z (m, in that joint's link frame) or JOINT (its origin). Default: the model's tool point.")] = None,
    log: Annotated[Optional[Path], _opt("Joint log (MCAP or CSV): joint positions at the --camera time stamps, interpolated.")] = None,
    camera: Annotated[Optional[Path], _opt("Camera samples of the marker for --log: CSV t,xc,yc,zc (s on the log's clock, m).")] = None,
    topic: Topic = "/joint_states",
    design: Annotated[Optional[int], _opt("Instead of fitting, choose N poses within the joint limits that the camera sees and that minimise the condition number.", "--design", metavar="N")] = None,
    view: Annotated[Optional[Path], _opt("View file for --design: the camera's approximate pose, field of view, blind boxes.")] = None,
    candidates: Annotated[int, typer.Option(help="--design: random configurations sampled within the joint limits.")] = 2000,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the random draws (--design candidates; four-point subsets above 20000).")] = 0,
    force: Force = False,
) -> None:
    """Identify the camera-to-robot frame H_c0 (P0 = H_c0 Pc) from marker positions, or design the poses."""
    result = _call("ident.frame.command", "camera_frame", locals(), status=err.status)
    from ident.reports.tables import frame_design_table, frame_tables

    if design is not None:
        stdout.print(frame_design_table(result.design, result.count))
    else:
        for note in result.notes:
            err.print(Text(f"note: {log}: {note}"), highlight=False)
        _show(frame_tables(result.document))
    _wrote(out)


def main() -> None:
    """Entry point of the ``ident`` command: SIGTERM and SIGHUP end it like Ctrl-C (outputs
    removed on the way out); garbage collection is off while it imports (on again, imports frozen,
    when its work starts)."""
    end_on_signals()
    gc.disable()
    app()


if __name__ == "__main__":
    main()
