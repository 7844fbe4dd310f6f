"""Command-line interface of ident (Typer). Thin: parse options, call the library, render.

Start-up is kept short (``ident --help`` must not wait for numpy, scipy or casadi): only typer,
rich and the light modules ``ident.defaults``, ``ident.errors`` and ``ident.files.outputs`` are
imported here at the top; each command imports the parts of the library it uses.

Every command follows one rule for its outputs (:mod:`ident.files.outputs`): an output that is one of
the command's inputs is refused whatever ``--force`` says, an existing output is replaced only
with ``--force``, missing parent directories are created, and files are written atomically (an
interrupted run, Ctrl-C or SIGTERM, leaves no partial or temporary file behind).
"""

from __future__ import annotations

import functools
import gc
import importlib
import inspect
import math
import shutil
import signal
import sys
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, Optional

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text
from typer.core import TyperGroup

from ident import __version__, defaults
from ident.errors import IdentifiabilityError, IdentWarning, ModelError
from ident.estimation import covariances, estimators
from ident.files.outputs import (
    OutputError,
    OutputExistsError,
    check_outputs,
    json_text,
    write_atomic,
)

if TYPE_CHECKING:
    import numpy as np

    from ident.dynamics.closure import LoopSystem
    from ident.estimation.options import FitOptions
    from ident.models.robot import Robot

#: The exceptions module of the click that typer uses (its own vendored copy since typer 0.22).
_click_errors = importlib.import_module(typer.BadParameter.__module__)


class _Group(TyperGroup):
    """The ``ident`` group: errors of the argument parser (unknown option or command, missing
    argument, bad value or choice) follow the rule of every other error of the CLI, one line
    ``error: ...`` on stderr and exit code 2, instead of typer's boxed panel."""

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _click_errors.UsageError as exc:
            if type(exc).__name__ != "NoArgsIsHelpError":  # its help is printed already
                path = self._command_path(exc, args, prog_name)
                message = " ".join(exc.format_message().split()).rstrip(".")
                _error_line(f"{path}: {message}; see '{path} --help'")
            sys.exit(exc.exit_code)
        except _click_errors.ClickException as exc:
            _error_line(" ".join(exc.format_message().split()))
            sys.exit(exc.exit_code)
        except typer.Abort:
            _error_line("aborted")
            sys.exit(1)
        # without standalone mode, typer returns the code of a typer.Exit, or the command's None
        sys.exit(code if isinstance(code, int) else 0)

    def _command_path(self, exc: Exception, args: Any, prog_name: str | None) -> str:
        """``ident <command>`` the usage error ``exc`` is about (some errors of click's option
        parser carry no context: then the command is the first word that is not an option)."""
        if exc.ctx is not None:  # type: ignore[attr-defined]
            return exc.ctx.command_path  # type: ignore[attr-defined]
        prog = prog_name or Path(sys.argv[0]).name
        words = sys.argv[1:] if args is None else [str(a) for a in args]
        name = next((w for w in words if not w.startswith("-")), None)
        return f"{prog} {name}" if name in self.commands else prog


app = typer.Typer(
    cls=_Group,
    help="System identification of robot dynamics: models, base parameters, excitation, fitting.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# Tables need room: use the terminal's width, or 160 columns when output is redirected.
out = Console(width=max(shutil.get_terminal_size((160, 24)).columns, 100))
err = Console(stderr=True)
_TERM_SYMBOL = {"viscous": "Fv", "coulomb": "Fc", "coulomb_positive": "Fcp", "coulomb_negative": "Fcn", "offset": "Fo"}

_FRICTION_HELP = (
    "Friction terms at every actuated joint: 'none' or a comma list of "
    f"{', '.join(defaults.FRICTION_TERMS)}. Default: the model file's choice (bare URDF: viscous,coulomb)."
)
Friction = Annotated[Optional[str], typer.Option("--friction", help=_FRICTION_HELP, show_default=False)]
RotorInertia = Annotated[
    Optional[bool],
    typer.Option("--rotor-inertia/--no-rotor-inertia", help="Model a rotor inertia Ia per actuated joint. Default: the model file's choice.", show_default=False),
]


FitFile = Annotated[Path, typer.Argument(metavar="FIT.json", help="Result written by 'ident fit --out'.", show_default=False)]
ModelOverride = Annotated[Optional[Path], typer.Option("--model", help="Model file to use instead of the one the fit records (found relative to FIT.json, then by its absolute path).", show_default=False)]


def _error_line(message: str) -> None:
    err.print(Text.assemble(("error:", "bold red"), " ", message), highlight=False, soft_wrap=True)


def _fail(message: str, code: int = 2) -> NoReturn:
    _error_line(message)
    raise typer.Exit(code)


def parse_friction(text: str | None) -> frozenset[str] | None:
    """``--friction`` value to a set of terms (``None`` keeps the model's choice)."""
    if text is None:
        return None
    if text.strip().lower() == "none":
        return frozenset()
    terms = frozenset(t.strip() for t in text.split(",") if t.strip())
    unknown = sorted(terms - set(defaults.FRICTION_TERMS))
    if unknown or not terms:
        _fail(f"--friction {text!r}: unknown term(s) {unknown}; use 'none' or a comma list of {', '.join(defaults.FRICTION_TERMS)}")
    return terms


def _show_warnings(caught: list[warnings.WarningMessage]) -> None:
    for w in caught:
        if issubclass(w.category, IdentWarning):
            err.print(Text.assemble(("warning:", "yellow"), " ", str(w.message)), highlight=False, soft_wrap=True)


#: Errors that mean bad input: shown as one line, never as a traceback.
_USER_ERRORS = (ModelError, IdentifiabilityError, ValueError, OSError)


def _collect_from_here() -> None:
    """Turn garbage collection back on if :func:`main` turned it off, leaving out everything
    allocated so far: the imported library and its dependencies (``gc.freeze``).

    The collector then never traverses those objects again: while a command imported them it
    ran full collections over an ever larger heap (0.2-0.3 s of an ``ident fit``'s start-up), and
    in local Dask workers forked later a collection would write into, and so copy, the memory
    pages they share with this process. Called when a command's work starts (:func:`_reported`).
    A command run otherwise (e.g. by a test's ``CliRunner``) leaves the collector as it is.
    """
    if not gc.isenabled():
        gc.freeze()
        gc.enable()


@contextmanager
def _reported(*errors: type[Exception], collect: bool = True) -> Iterator[None]:
    """Run a command's work: the library's warnings are shown once, and ``errors`` (default
    :data:`_USER_ERRORS`) end the command with a one-line message and exit code 2. The command's
    work starts here (:func:`_collect_from_here`) unless ``collect`` is false (checking options
    while the command still imports)."""
    if collect:
        _collect_from_here()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        except (errors or _USER_ERRORS) as exc:
            if _SIGNALLED:  # e.g. Dask's error for a worker the same SIGTERM (to the process group) ended first
                raise Terminated(128 + _SIGNALLED[0]) from None
            _show_warnings(caught)
            _fail(_message(exc))
    _show_warnings(caught)


#: How to fix the operating system's errors about a file the user named.
_OS_FIXES: dict[type[OSError], str] = {
    IsADirectoryError: "is a directory; give a file",
    NotADirectoryError: "a part of the path is not a directory; check the path",
    FileNotFoundError: "no such file; check the path",
    PermissionError: "permission denied; check the file's permissions",
}


def _message(exc: Exception) -> str:
    """The one-line message of a user error; an operating-system error about a named file says
    which file, what is wrong and how to fix it instead of Python's ``[Errno N] ...``."""
    if isinstance(exc, OSError) and exc.filename is not None:
        fix = next((text for kind, text in _OS_FIXES.items() if isinstance(exc, kind)),
                   f"{(exc.strerror or 'cannot be used').lower()}; check the path")
        return f"{exc.filename}: {fix}"
    return str(exc)


def _check_outputs(outputs: Iterable[Path | None], inputs: Iterable[Path | None], force: bool) -> None:
    """Refuse up front, before any long work, outputs that are inputs or exist without ``--force``."""
    try:
        check_outputs(outputs, inputs, force)
    except (OutputError, OutputExistsError) as exc:
        _fail(str(exc))


def _check_figure(path: Path | None) -> None:
    """Refuse up front, before any long work, a ``--plot`` name whose extension matplotlib cannot write."""
    if path is None:
        return
    from ident.errors import FigureFormatError
    from ident.files.figures import figure_format

    try:
        figure_format(path)
    except FigureFormatError as exc:
        _fail(f"--plot {exc}")


def _write(path: Path, data: str | bytes, force: bool) -> None:
    try:
        write_atomic(path, data, force)
    except (OutputError, OutputExistsError) as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"{path}: cannot write ({exc.strerror or exc})")


def _model_inputs(path: Path) -> tuple[Path, ...]:
    from ident.models.model_file import model_inputs

    return model_inputs(path)


def _fmt(value: float | None, unit: str = "") -> str:
    if value is None:
        return "–"
    return f"{value:.6g}" + (f" {unit}" if unit else "")


def _render_model(doc: dict[str, Any]) -> None:
    model = doc["model"]
    out.print(Text.assemble((model["name"], "bold"), f"  ({model['path']})"))
    joints = Table(title="Joints", title_justify="left")
    geared = any(j["gear_ratio"] != 1.0 for j in doc["joints"])
    for col in ("#", "joint", "type", "antecedent", "range", "max speed", "max torque") + (("gear",) if geared else ()) + ("drive terms",):
        joints.add_column(col, no_wrap=col in ("joint", "antecedent"), overflow="fold")
    for j in doc["joints"]:
        lim = j["limits"]
        rev = j["type"] == "revolute"
        pos = "–" if lim["position"] is None else f"[{lim['position'][0]:.4g}, {lim['position'][1]:.4g}] {'rad' if rev else 'm'}"
        terms = ((["Ia"] if j["rotor_inertia"] else []) + [_TERM_SYMBOL[t] for t in j["friction"]] + (["K"] if j["spring"] else [])
                 + ([f"Mcomp ({j['compensator']['mass']:g} kg)"] if j.get("compensator") else []))
        if "coupled" in j:
            coupled = " + ".join(f"{v:g}·{k}" for k, v in j["coupled"]["to"].items())
            terms = [f"coupled: q = {coupled}" + (f" + {j['coupled']['offset']:g}" if j["coupled"]["offset"] else "")] + terms
        elif j["passive"]:
            terms = [f"passive (loops), home {j['home']:.4g}"] + terms
        row = [
            str(j["index"]), j["name"], j["type"], j["antecedent"], pos,
            _fmt(lim["velocity"], "rad/s" if rev else "m/s"), _fmt(lim["torque"], "N·m" if rev else "N"),
        ]
        cells = [*row, *([_fmt(j["gear_ratio"])] if geared else []), ", ".join(terms) or "–"]
        joints.add_row(*(Text(c) for c in cells))
    out.print(joints)
    if doc["loops"]:
        loops = Table(title=f"Loop closures ({doc['degrees_of_freedom']} degrees of freedom, actuated joints only)",
                      title_justify="left")
        for col in ("loop", "type", "equations", "frame a (joint, xyz m)", "frame b (joint, xyz m)"):
            loops.add_column(col)
        for loop in doc["loops"]:
            ends = [f"{loop[side]['joint']}, [{', '.join(f'{x:.4g}' for x in loop[side]['xyz'])}]" for side in ("a", "b")]
            kind = loop["type"] + (f", cone {loop['cone']['angle']:.4g} rad" if "cone" in loop else "")
            loops.add_row(Text(loop["name"]), kind, str(loop["equations"]), Text(ends[0]), Text(ends[1]))
        out.print(loops)
    std = Table(title=f"Standard parameters ({len(doc['standard'])})", title_justify="left")
    for col in ("parameter", "nominal", "unit"):
        std.add_column(col, justify="right" if col == "nominal" else "left")
    unid = set(doc["unidentifiable"])
    for p in doc["standard"]:
        std.add_row(Text(p["name"] + (" (no effect)" if p["name"] in unid else "")), _fmt(p["nominal"]), p["unit"])
    out.print(std)
    base = Table(title=f"Base parameters ({len(doc['base'])})", title_justify="left")
    for col in ("base parameter", "nominal", "unit", "regrouping"):
        base.add_column(col, justify="right" if col == "nominal" else "left", overflow="fold")
    for b in doc["base"]:
        base.add_row(Text(b["name"]), _fmt(b["nominal"]), b["unit"], Text(b["expression"]))
    out.print(base)
    s = doc["settings"]
    out.print(Text(
        f"{len(doc['base'])} base parameters of {len(doc['standard'])} standard; "
        f"{len(unid)} have no effect on the torques: {', '.join(doc['unidentifiable']) or 'none'}.\n"
        f"Rank from {s['samples']} random states within the limits (seed {s['seed']}, rtol {s['rtol']:g})."
    ))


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
    model_file: Annotated[Path, typer.Argument(metavar="MODEL", help="YAML model file or URDF.", show_default=False)],
    friction: Friction = None,
    rotor_inertia: RotorInertia = None,
    json_: Annotated[bool, typer.Option("--json", help="Print the ident.model/1 JSON document instead of tables.")] = False,
    output: Annotated[Optional[Path], typer.Option("--out", help="Also write the ident.model/1 JSON document to this file.", show_default=False)] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite --out if it exists.")] = False,
    samples: Annotated[Optional[int], typer.Option(help="Random states for the rank decision (default: 4 per parameter, at least 100).", min=1, show_default=False)] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the random states.")] = 0,
    rtol: Annotated[float, typer.Option(help="Relative rank tolerance on unit-norm regressor columns (1e-12 to 0.01).")] = defaults.RTOL,
) -> None:
    """Show a model's joints, standard parameters and base parameters with their regrouping."""
    from ident.dynamics.describe import describe_model
    from ident.estimation.inputs import setup_model

    _check_outputs([output], _model_inputs(model_file), force)
    with _reported(ModelError, IdentifiabilityError, ValueError):
        setup = setup_model(model_file, parse_friction(friction), rotor_inertia, samples, seed, rtol)
        robot, regressor, base = setup.robot, setup.regressor, setup.base
    n_samples = samples or max(100, 4 * len(regressor.names))
    settings = {"samples": n_samples, "seed": seed, "rtol": rtol}
    doc = describe_model(robot, regressor, base, settings)
    text = json_text(doc)
    if output is not None:
        _write(output, text, force)
    if json_:
        typer.echo(text, nl=False)
    else:
        _render_model(doc)
        if output is not None:
            out.print(f"wrote {output}")


# -- shared options of the log commands ------------------------------------------------------
Topic = Annotated[str, typer.Option(help="JointState topic in MCAP logs.")]
EffortGain = Annotated[
    Optional[str],
    typer.Option(help="Logged effort to joint torque: one factor, one per actuated joint (comma list), or 'model' "
                      "(the model's gear_ratio × torque_constant). Default 1: the log holds joint torques.", show_default=False),
]
Fraction = Annotated[str, typer.Option(help="Part of each log to use, START:STOP as fractions of its duration (e.g. 0:0.6).")]
Force = Annotated[bool, typer.Option("--force", help="Overwrite output files that exist (never an input).")]

#: Start of simulated MCAP logs, s since 1970 (2024-01-01T00:00:00Z), fixed for reproducibility.
SIMULATION_EPOCH = 1_704_067_200.0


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
    min_speed_guard: Annotated[float, typer.Option(help="Also exclude this many cut-off periods on each side of a slow row, where the filters spread the stick (0: none; bench/defaults.py: a guard costs the real Panda log accuracy).")] = defaults.MIN_SPEED_GUARD,
    trim_rest: Annotated[bool, typer.Option("--trim-rest/--no-trim-rest", help="Drop rest at the start and end of each log.")] = True,
    logged_velocity: Annotated[bool, typer.Option("--logged-velocity/--differentiate", help="Use the logged velocities instead of differentiating positions.")] = False,
    parallel_filter: Annotated[bool, typer.Option("--parallel-filter/--no-parallel-filter", help="Filter the regressor columns like the torques.")] = True,
    clock: Annotated[str, typer.Option(help="Time stamps: auto (rebuilt from the controller's ticks when the log shows receive times: its position increments over its velocities span whole ticks that its stamps miss), logged (as logged) or ticks (always rebuilt from the ticks).")] = defaults.CLOCK,
) -> FitOptions:
    """The options of a fit (``ident fit``, ``ident fleet``), checked
    (:func:`ident.estimation.options.fit_options`): bad values end the command with a one-line
    error (exit code 2)."""
    if uncertainty not in covariances.METHODS:  # before the library is imported
        _fail(f"--uncertainty {uncertainty!r}: choose one of {', '.join(covariances.METHODS)}")
    with _reported(collect=False):  # the command then imports what it needs
        from ident.estimation.options import fit_options

        return fit_options(estimator, prior_weight, uncertainty, lags, draws, block_length, seed, topic,
                           parse_friction(friction), rotor_inertia, effort_gain, fraction, cutoff, order, rate, decimate,
                           min_speed, min_speed_guard, trim_rest, logged_velocity, parallel_filter, clock)


def _with_fit_options(command: Callable[..., None]) -> Callable[..., None]:
    """``command`` with the fit options (the parameters of :func:`_fit_options`) after its own;
    it is called with them checked and gathered in its keyword ``options``, so that every command
    that fits takes the same options with the same help and defaults."""
    lazy = {"FitOptions": Any}  # imported for type checking only
    own = [p for p in inspect.signature(command, eval_str=True, locals=lazy).parameters.values() if p.name != "options"]
    shared = list(inspect.signature(_fit_options, eval_str=True, locals=lazy).parameters.values())

    @functools.wraps(command)
    def run(**kwargs: Any) -> None:
        command(**{p.name: kwargs[p.name] for p in own}, options=_fit_options(**{p.name: kwargs[p.name] for p in shared}))

    run.__signature__ = inspect.Signature(own + shared)  # type: ignore[attr-defined]  # what Typer reads
    run.__annotations__ = {p.name: p.annotation for p in own + shared}
    return run


def _check_cluster(workers: int | None, scheduler: str | None, scheduler_timeout: float) -> None:
    """One-line errors for ``--workers``, ``--scheduler`` and ``--scheduler-timeout`` that do not go together."""
    from ident.estimation.run import check_cluster

    try:
        check_cluster(workers, scheduler, scheduler_timeout)
    except ValueError as exc:
        _fail(str(exc))


def _connect(stack: ExitStack, workers: int | None, scheduler: str | None, scheduler_timeout: float,
             tasks: int) -> Any:  # a dask Client, imported lazily
    """A Dask client of a local cluster of ``workers`` processes (at most one per core and per
    one of the ``tasks``) or of ``scheduler``, closed with ``stack``. A command ended by SIGTERM or
    SIGHUP while it has a local cluster says so in one line once the cluster is shut down."""
    from ident.estimation.dask_fit import connect

    if scheduler is None:  # no spinner: its thread must not be running while the local workers fork
        stack.push(_say_terminated)  # runs after the cluster's shutdown (an exit stack unwinds in reverse)
        return stack.enter_context(connect(workers, tasks=tasks))
    with err.status(f"connecting to {scheduler}"):
        return stack.enter_context(connect(scheduler=scheduler, timeout=scheduler_timeout))


def _say_terminated(_kind: type[BaseException] | None, _exc: BaseException | None, _tb: object) -> bool:
    """Exit-stack callback: one line on stderr when the command is ending on a signal (:func:`_terminate`)."""
    if _SIGNALLED:
        _error_line(f"ended by {signal.Signals(_SIGNALLED[0]).name}; the local Dask cluster is shut down")
    return False


SchedulerTimeout = Annotated[float, typer.Option(help="--scheduler: give up connecting after this many seconds.")]


@app.command()
@_with_fit_options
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

    from ident.estimation.inputs import model_record
    from ident.estimation.run import fit_files
    from ident.reports.parameter_table import summarize

    _check_outputs([output], [*logs, *_model_inputs(model_file)], force)
    if fmt not in defaults.FORMATS:
        _fail(f"--format {fmt!r}: choose one of {', '.join(defaults.FORMATS)}")
    _check_cluster(workers, scheduler, scheduler_timeout)
    if workers is not None or scheduler is not None:  # imports Dask, with the rest of the library (before _reported: see _collect_from_here)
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

        result = fit_files(model_file, logs, options, workers=workers, scheduler=scheduler,
                           scheduler_timeout=scheduler_timeout, progress=progress, stage=err.status)
        stack.close()  # the bar ends before the notes are printed
    for log in result.logs:
        for note in log["notes"]:
            err.print(Text(f"note: {log['path']}: {note}"), highlight=False, soft_wrap=True)
    typer.echo(summarize(result).render(fmt), nl=False)
    if output is not None:
        _write(output, result.with_model(model_record(result.model, output)).to_json(), force)
        err.print(Text(f"wrote {output}"))


@app.command()
@_with_fit_options
def fleet(
    manifest: Annotated[Path, typer.Argument(metavar="MANIFEST", help="CSV or YAML file: per row a robot id, its model file, its logs (globs allowed), optionally a date (YYYY-MM-DD) and a label.", show_default=False)],
    out_dir: Annotated[Path, typer.Option("--out", help="Directory of the fits (<robot>/<date>/fit.json) and the fleet report (fleet.json, fleet.md, fleet.html, plots/); a rerun keeps the fits whose inputs are unchanged.", show_default=False)],
    k: Annotated[float, typer.Option("--k", help="Outlier threshold: a robot is flagged on a base parameter when |x − median| > k·√(s² + σ²), s the fleet's robust spread (1.4826·MAD).")] = defaults.FLEET_K,
    workers: Annotated[Optional[int], typer.Option(help="Fit the robots in parallel on a local Dask cluster of this many worker processes (one task per robot and date).", show_default=False)] = None,
    scheduler: Annotated[Optional[str], typer.Option(help="Fit the robots on the existing Dask cluster whose scheduler is at this address (its workers must see the same paths).", show_default=False)] = None,
    scheduler_timeout: SchedulerTimeout = 10.0,
    redo: Annotated[bool, typer.Option("--redo", help="Fit every row again, also those whose inputs are unchanged.")] = False,
    rehash: Annotated[bool, typer.Option("--rehash", help="Read every input file again to compare its sha256 (default: a file with its recorded size and modification time is unchanged).")] = False,
    *,
    options: FitOptions,
) -> None:
    """Fit a fleet from a manifest, one fit per robot and date (resumable), and report each base parameter across the robots with the robots outside the fleet's spread.

    Exit code 0 when every row is fitted, 1 when some failed (the others are fitted and the report is written), 2 for bad input.
    """
    import time

    from ident.fleet.runs import plan, prepare_models, prepare_output, read_manifest, run
    from ident.fleet.report import Row, fleet_document, write_report

    _check_cluster(workers, scheduler, scheduler_timeout)
    if not (math.isfinite(k) and k > 0):
        _fail(f"--k {k:g}: the outlier threshold must be a finite number > 0 (e.g. {defaults.FLEET_K:g})")
    with _reported():
        entries = read_manifest(manifest)
        models = {file for model in dict.fromkeys(e.model for e in entries) for file in _model_inputs(Path(model))}
        inputs = [manifest, *models, *(Path(log) for e in entries for log in e.logs)]
        _check_outputs([out_dir / e.folder / "fit.json" for e in entries]
                       + [out_dir / name for name in ("fleet.json", "fleet.md", "fleet.html")], inputs, True)
        prepare_output(out_dir, manifest)
        with err.status("comparing the inputs with the fits already made"):
            todo, kept = plan(entries, out_dir, options, redo, rehash)
    if todo and workers is not None:  # the count the line below names (connect() then keeps it)
        from ident.runtime.limits import local_workers

        with _reported():
            workers = local_workers("--workers", workers, len(todo), "rows to fit")
    where = "" if not todo or (workers is None and scheduler is None) else (
        f" on {workers} local Dask workers" if scheduler is None else f" on the Dask cluster at {scheduler}")
    err.print(Text(f"{len(entries)} fits: {len(kept)} up to date, {len(todo)} to fit{where}"), highlight=False)
    outcomes = {}
    with _reported(), ExitStack() as stack:
        client = None
        if todo and (workers is not None or scheduler is not None):
            with err.status("building the models"):  # before local workers fork: they start with them
                prepare_models(todo, options)
            client = _connect(stack, workers, scheduler, scheduler_timeout, len(todo))
        start, failures = time.monotonic(), 0
        for done, outcome in enumerate(run(todo, options, client), start=1):
            outcomes[outcome.entry.folder] = outcome
            failures += outcome.error is not None
            elapsed = time.monotonic() - start
            eta = elapsed / done * (len(todo) - done)
            what = f"failed: {outcome.error}" if outcome.error else f"fitted in {outcome.seconds:.1f} s"
            err.print(Text(f"[{done}/{len(todo)}] {outcome.entry.robot} {outcome.entry.date or ''}: {what}"
                           f" · {failures} failed · {elapsed:.0f} s, ETA {eta:.0f} s"), highlight=False, soft_wrap=True)
            for message in outcome.warnings:
                err.print(Text.assemble(("warning:", "yellow"), f" {outcome.entry.folder}: {message}"), highlight=False,
                          soft_wrap=True)
    with _reported():
        rows = []
        for e in entries:
            o = outcomes.get(e.folder)
            status = "up to date" if o is None else ("failed" if o.error else "fitted")
            result = None if status == "failed" else _read_fit(out_dir / e.folder / "fit.json")
            rows.append(Row(e.robot, e.date, e.label, f"{e.folder}/fit.json", status, result, o and o.error,
                            o and o.seconds, o.warnings if o else ()))
        doc = fleet_document(rows, k, str(manifest), options.to_dict())
        write_report(out_dir, doc)
    _render_outliers(doc)
    err.print(Text(f"wrote {out_dir / 'fleet.json'}, fleet.md, fleet.html and {sum(len(g['parameters']) for g in doc['groups'])} "
                   "plots"), highlight=False)
    if doc["failed"]:
        err.print(Text.assemble(("error:", "bold red"), f" {len(doc['failed'])} of {len(entries)} fits failed: "
                                + ", ".join(f"{f['robot']} {f['date'] or ''}".strip() for f in doc["failed"])), highlight=False,
                  soft_wrap=True)
        raise typer.Exit(1)


def _render_outliers(doc: dict[str, Any]) -> None:
    """The fleet's outliers as a table on stdout."""
    if not doc["outliers"]:
        out.print(f"No robot outside its fleet's spread by more than k = {doc['k']:g} (|z| > k).")
        return
    table = Table(title=f"Outliers: |z| > {doc['k']:g}, z = (x − median) / √(s² + σ²)", title_justify="left")
    for col in ("robot", "date", "parameter", "value", "σ", "fleet median", "spread s", "unit", "z"):
        table.add_column(col, justify="left" if col in ("robot", "date", "parameter", "unit") else "right")
    for o in doc["outliers"]:
        table.add_row(Text(o["robot"]), o["date"] or "–", o["parameter"], _fmt(o["value"]), _fmt(o["std"]),
                      _fmt(o["median"]), _fmt(o["spread"]), o["unit"], f"{o['z']:+.3g}")
    out.print(table)


def _read_fit(path: Path):  # noqa: ANN202 - FitResult, imported lazily
    """The fit result in ``path``, or a one-line error."""
    import json

    from ident.estimation.fit import FitResult

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        _fail(f"{path}: cannot read ({exc.strerror})")
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        _fail(f"{path}: not a JSON file ({exc}); give a file written by 'ident fit --out'")
    try:
        return FitResult.from_dict(doc)
    except ValueError as exc:
        _fail(f"{path}: {exc}")


@app.command()
def report(
    fit_file: FitFile,
    fmt: Annotated[str, typer.Option("--format", help="Table format: text, md, csv, tex or html.")] = "text",
    output: Annotated[Optional[Path], typer.Option("--out", help="Write the table to this file instead of stdout.", show_default=False)] = None,
    force: Force = False,
) -> None:
    """Print a fit's parameter table from its JSON file alone."""
    from ident.reports.parameter_table import summarize

    _check_outputs([output], [fit_file], force)
    if fmt not in defaults.FORMATS:
        _fail(f"--format {fmt!r}: choose one of {', '.join(defaults.FORMATS)}")
    with _reported():
        text = summarize(_read_fit(fit_file)).render(fmt)
    if output is None:
        typer.echo(text, nl=False)
    else:
        _write(output, text, force)


@app.command()
def validate(
    fit_file: FitFile,
    log: Annotated[Path, typer.Argument(metavar="LOG", help="A log not used for fitting (MCAP or CSV).", show_default=False)],
    output: Annotated[Optional[Path], typer.Option("--out", help="Write the ident.validation/1 document here.", show_default=False)] = None,
    plot: Annotated[Optional[Path], typer.Option(help="Write a figure (format from the extension: .png, .pdf, .svg, ...) of measured vs predicted torque per joint.", show_default=False)] = None,
    model_file: ModelOverride = None,
    topic: Topic = "/joint_states",
    effort_gain: EffortGain = None,
    fraction: Fraction = "0:1",
    force: Force = False,
) -> None:
    """Predict the torques of a validation log with a fit and compare with the measurement."""
    from ident.estimation.inputs import (
        effort_gains,
        load_logs,
        parse_fraction,
        recorded_clock,
        setup_from_fit,
    )
    from ident.reports.plots import plot_validation
    from ident.use.validate import validate as run_validate

    _check_outputs([output, plot], [fit_file, log, *(_model_inputs(model_file) if model_file else ())], force)
    _check_figure(plot)
    result = _read_fit(fit_file)
    with _reported():
        setup = setup_from_fit(result.model, fit_file, model_file)
        _check_outputs([output, plot], _model_inputs(Path(setup.info["path"])), force)
        gains = effort_gains(effort_gain, setup.robot)
        (data,) = load_logs([log], setup.robot, topic, gains, parse_fraction(fraction), recorded_clock(result.processing))
        val = run_validate(setup.regressor, setup.base, result, data)
    doc = val.to_dict(str(fit_file))
    table = Table(title=f"Validation on {log} ({doc['samples']} samples)", title_justify="left")
    for col in ("joint", "RMS error", "relative error %", "NRMS %"):
        table.add_column(col, justify="left" if col == "joint" else "right")
    for name, m in doc["joints"].items():
        table.add_row(Text(name), f"{m['rms']:.4g}", f"{m['relative_error_percent']:.3g}", f"{m['nrms_percent']:.3g}")
    out.print(table)
    out.print(f"relative error over all joints: {doc['relative_error_percent']:.3g} % (100·‖τ − τ̂‖/‖τ‖, filtered torque)")
    if output is not None:
        _write(output, json_text(doc), force)
        err.print(Text(f"wrote {output}"))
    if plot is not None:
        with _reported():
            plot_validation(val, plot, force)
        err.print(Text(f"wrote {plot}"))


@app.command()
def simulate(
    model_file: Annotated[Path, typer.Argument(metavar="MODEL", help="YAML model file or URDF (nominal parameters are the truth).", show_default=False)],
    trajectory: Annotated[str, typer.Option(help="design.json (from 'ident design'), a CSV (t + one position column per joint, named q_<joint> or <joint>), 'multisine', or a rest-to-rest move 'ptp:q_start;q_end;duration' (comma lists per joint, minimum-jerk profile).")],
    output: Annotated[Path, typer.Option("--out", help="Log to write: .mcap (rosbag2-style) or .csv.", show_default=False)],
    rate: Annotated[float, typer.Option(help="Sample rate of the log, Hz.")] = 1000.0,
    seed: Annotated[int, typer.Option(min=0, help="Seed of every random choice (trajectory and noise).")] = 0,
    duration: Annotated[Optional[float], typer.Option(help="Length in s (default: 60 for a multisine, the trajectory's length otherwise).", show_default=False)] = None,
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
    import numpy as np

    from ident.motion.limit_check import warn_reference_limits
    from ident.runtime.limits import check_harmonics
    from ident.logs import write_joint_csv, write_joint_states_mcap
    from ident.models.model_file import load_model
    from ident.dynamics.regressor import build_regressor
    from ident.motion.simulate import Noise, check_length, default_controller
    from ident.motion.simulate import simulate as run_simulation
    from ident.motion.trajectory import check_nyquist

    trajectory_file = None if trajectory == "multisine" or trajectory.startswith("ptp:") else Path(trajectory)
    _check_outputs([output], [*_model_inputs(model_file), trajectory_file], force)
    if output.suffix.lower() not in (".mcap", ".csv"):
        _fail(f"--out {output}: use a .mcap or .csv file name")
    if feedforward not in ("full", "rigid"):
        _fail(f"--feedforward {feedforward}: use full or rigid")
    rng = np.random.default_rng(seed)
    with _reported():
        noise = Noise(encoder_counts, position_noise, 0.0, torque_noise_abs, torque_noise, jitter, drop)
        robot = load_model(model_file, parse_friction(friction), rotor_inertia)
        if duration is not None:  # refuse nonsense before any work; a trajectory's own length is checked later
            check_length(duration, rate, robot.dof)
        if trajectory == "multisine" and harmonics >= 1 and math.isfinite(base_frequency) and base_frequency > 0:
            check_nyquist(base_frequency, harmonics, rate, f"--base-frequency {base_frequency:g} with --harmonics {harmonics}")
            check_harmonics(harmonics, check_length(duration or 60.0, rate, robot.dof), robot.dof)
        reg = build_regressor(robot)
        reference, length = _reference(trajectory, robot, harmonics, base_frequency, rng, reg.loops, duration, rate)
        length = length if duration is None else duration
        ctl = default_controller(reg, reg.nominal, reference(np.zeros(1))[0][0],
                                 friction_feedforward=feedforward == "full") if closed_loop else None
        with err.status(f"simulating {length:g} s at {rate:g} Hz" + (" (closed loop)" if closed_loop else "")):
            t, q, dq, tau = run_simulation(reg, reg.nominal, reference, length, rate, rng, noise, ctl)
        # the motion asked for, and the torques logged
        warn_reference_limits(robot, reference, np.arange(check_length(length, rate, robot.dof)) / rate, t, tau)
        if output.suffix.lower() == ".mcap":  # ROS time stamps are epoch seconds
            write_joint_states_mcap(output, t + SIMULATION_EPOCH, robot.actuated_names, q, dq, tau, topic=topic)
        else:
            write_joint_csv(output, t, robot.actuated_names, q, dq, tau)
    out.print(f"wrote {output}: {len(t)} samples, {t[-1] - t[0]:.4g} s, joints {', '.join(robot.actuated_names)}")


def _reference(spec: str, robot: Robot, harmonics: int, base_frequency: float, rng: np.random.Generator,  # noqa: ANN202
               loops: LoopSystem | None, duration: float | None, rate: float):
    """Reference trajectory ``t -> (q, dq, ddq)`` of the actuated joints and its natural length.

    A random multisine of a closed chain stays where the mechanism can go; for a platform robot
    it moves the platform (task space) and inverse kinematics gives the actuated motion, as does
    a CSV of platform coordinates.
    """
    from ident.motion.ptp import PREFIX, parse_ptp
    from ident.motion.simulate import platform_multisine, platform_reference, reachable_multisine
    from ident.motion.trajectory import Multisine, check_nyquist

    if spec.startswith(PREFIX):
        move = parse_ptp(spec, robot.actuated_names)
        return move.evaluate, move.duration
    if spec == "multisine":
        check_nyquist(base_frequency, harmonics, rate, f"--base-frequency {base_frequency:g} with --harmonics {harmonics}")
        if loops is not None and robot.platform:
            pose = platform_multisine(robot, loops, base_frequency, harmonics, rng)
            length = 60.0 if duration is None else duration
            return platform_reference(robot, loops, lambda t: pose.evaluate(t)[0], length, rate), length
        traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), base_frequency, harmonics, rng)
        return (traj if loops is None else reachable_multisine(traj, loops)).evaluate, 60.0
    return _file_reference(spec, robot, loops, duration, rate)


def _file_reference(spec: str, robot: Robot, loops: LoopSystem | None, duration: float | None, rate: float):  # noqa: ANN202
    """Reference ``t -> (q, dq, ddq)`` of the actuated joints from a design.json or a trajectory
    CSV (actuated joints, or a platform's coordinates: inverse kinematics), and its length."""
    from excitation.files import read_design
    from ident.motion.simulate import platform_reference
    from ident.motion.trajectory import check_nyquist, csv_reference, csv_spline

    if spec.lower().endswith(".json"):
        traj, length = read_design(spec)
        if traj.joint_names != robot.actuated_names:
            raise ValueError(f"{spec}: designed for joints {list(traj.joint_names)}, the model has {list(robot.actuated_names)}")
        check_nyquist(traj.base_frequency, traj.harmonics, rate, spec, designed=True)
        return traj.evaluate, length
    if loops is not None and robot.platform:
        spline, length = csv_spline(spec, robot.platform, required=False)
        if spline is not None:  # platform coordinates: inverse kinematics
            length = length if duration is None else duration
            return platform_reference(robot, loops, spline, length, rate), length
    return csv_reference(spec, robot.actuated_names)


@app.command()
def design(
    model_file: Annotated[Path, typer.Argument(metavar="MODEL", help="YAML model file or URDF.", show_default=False)],
    output: Annotated[Path, typer.Option("--out", help="Write the ident.design/1 document here.", show_default=False)],
    duration: Annotated[float, typer.Option(help="Trajectory length, s (> 0).")] = 10.0,
    harmonics: Annotated[int, typer.Option(help="Harmonics L of the multisine (≥ 1).")] = 5,
    base_frequency: Annotated[Optional[float], typer.Option(help="Base frequency f, Hz (> 0; default: periods / duration).", show_default=False)] = None,
    periods: Annotated[int, typer.Option(help="Periods in the duration (repeat for averaging, ≥ 1).")] = 1,
    obstacles: Annotated[Optional[Path], typer.Option(help="Obstacle file (boxes, floor, margin, self_margin, self_collision).", show_default=False)] = None,
    limits: Annotated[Optional[Path], typer.Option(help="Limit file overriding the model's limits.", show_default=False)] = None,
    tool_speed: Annotated[Optional[float], typer.Option("--tool-speed", help="Cartesian speed limit of the tool point, m/s (> 0).", show_default=False)] = None,
    rest_at: Annotated[Optional[str], typer.Option(help="Start and end at rest at this configuration: comma list, one value per joint.", show_default=False)] = None,
    criterion: Annotated[str, typer.Option(help="cond (condition number) or logdet (D-optimality).")] = "cond",
    sigma_weight: Annotated[float, typer.Option(help="Weight of the predicted mean relative σ next to the condition number (--criterion cond): 0 minimises cond alone, larger values trade cond for lower σ %.")] = defaults.SIGMA_WEIGHT,
    singularity: Annotated[float, typer.Option(help="Closed chains: keep the singularity measure (σ_min/σ_max of the scaled passive-joint Jacobian) above this share of its value at the reference configuration, in (0, 1).")] = defaults.SINGULARITY,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the first start (≥ 0).")] = 0,
    starts: Annotated[int, typer.Option(help="Seeded starts; the best feasible is kept (≥ 1).")] = 3,
    workers: Annotated[int, typer.Option(help="Processes running the starts in parallel (0: one per start, at most one per CPU core).")] = 0,
    grid: Annotated[int, typer.Option(help="Optimisation grid points per period (≥ 10 and ≥ 4 per harmonic).")] = 100,
    max_iter: Annotated[int, typer.Option(help="IPOPT iterations per solve (≥ 1).")] = 500,
    trajectory: Annotated[Optional[Path], typer.Option(help="Also write t, q, dq, ddq per joint as CSV at --rate.", show_default=False)] = None,
    rate: Annotated[float, typer.Option(help="Controller rate for --trajectory, Hz (> 0).")] = 1000.0,
    plot: Annotated[Optional[Path], typer.Option(help="Write a figure (format from the extension: .png, .pdf, .svg, ...): joint trajectories and the 3-D tool path.", show_default=False)] = None,
    friction: Friction = None,
    rotor_inertia: RotorInertia = None,
    force: Force = False,
) -> None:
    """Design an exciting multisine trajectory within joint, torque, speed and collision limits."""
    import dataclasses

    from excitation.design import Designer, DesignError, DesignSettings
    from excitation.environment import Environment, apply_limits, load_environment
    from excitation.files import check_trajectory_rate, design_document, write_trajectory_csv
    from excitation.plots import plot_design
    from ident.estimation.inputs import joint_values, setup_model

    _check_outputs([output, trajectory, plot], [*_model_inputs(model_file), obstacles, limits], force)
    _check_figure(plot)
    with _reported():
        if periods < 1:
            raise DesignError(f"--periods {periods}: need at least 1 period")
        if not (math.isfinite(duration) and duration > 0):
            raise DesignError(f"--duration {duration!r}: the duration (s) must be a finite number > 0")
        if trajectory is not None:
            check_trajectory_rate(duration, rate)
        frequency = base_frequency if base_frequency is not None else periods / duration
        settings = DesignSettings(duration / periods, harmonics, frequency, criterion, starts, seed, grid, 1000.0,
                                  tool_speed, None, max_iter, sigma_weight=sigma_weight, workers=workers,
                                  singularity=singularity)
        setup = setup_model(model_file, parse_friction(friction), rotor_inertia)
        robot = apply_limits(setup.robot, limits) if limits is not None else setup.robot
        env = load_environment(obstacles) if obstacles is not None else Environment()
        if rest_at is not None:
            settings = dataclasses.replace(settings, rest=joint_values(rest_at, robot, "--rest-at"))
        with err.status("building the design problem"):
            designer = Designer(robot, setup.regressor, setup.base, env, settings,
                                progress=lambda m: err.print(Text(m), highlight=False))
        with err.status(f"optimising {starts} start(s) with IPOPT"):
            result = designer.design()
    for note in result.notes:
        err.print(Text(f"note: {note}"), highlight=False)
    doc = design_document(result, {"model": setup.info, "base_parameters": list(setup.base.names), "periods": periods,
                                   "total_duration": duration,
                                   "obstacles": None if obstacles is None else str(obstacles),
                                   "limits": None if limits is None else str(limits), "tool_speed": tool_speed})
    doc["duration"] = duration
    _write(output, json_text(doc), force)
    table = Table(title=f"Design: condition number {result.cond:.4g} ({len(setup.base.names)} base parameters), "
                        f"predicted mean σ {result.predicted_rsd:.3g} % at 1 % torque noise, {result.solve_time:.0f} s; "
                        f"{result.status}",
                  title_justify="left")
    table.add_column("constraint")
    table.add_column("worst margin on the 1 kHz grid", justify="right")
    for name, value in result.margins.values.items():
        table.add_row(name, f"{value:.4g}")
    out.print(table)
    err.print(Text(f"wrote {output}"))
    if trajectory is not None:
        with _reported():
            write_trajectory_csv(trajectory, result.trajectory, duration, rate, force)
        err.print(Text(f"wrote {trajectory}"))
    if plot is not None:
        with _reported():
            plot_design(designer, result, plot, force)
        err.print(Text(f"wrote {plot}"))




@app.command()
def export(
    fit_file: FitFile,
    urdf: Annotated[Path, typer.Option("--urdf", help="The robot's URDF: the fit's model's own, or one with the same moving joints and link frames.", show_default=False)],
    output: Annotated[Path, typer.Option("--out", help="Write the identified URDF here.", show_default=False)],
    model_file: ModelOverride = None,
    tolerance: Annotated[float, typer.Option(help="Accept pseudo-inertia eigenvalues down to minus this times the body's largest (solver round-off).")] = defaults.PHYSICAL_TOLERANCE,
    force: Force = False,
) -> None:
    """Write the robot's URDF with a physically consistent fit's link inertials and joint friction."""
    from ident.use.export import (
        body_parameters,
        check_physical,
        export_urdf,
        read_standard_parameters,
    )
    from ident.estimation.inputs import setup_from_fit

    _check_outputs([output], [fit_file, urdf, *(_model_inputs(model_file) if model_file else ())], force)
    if not 0 <= tolerance < 1:
        _fail(f"--tolerance {tolerance:g}: give a relative tolerance in [0, 1)")
    result = _read_fit(fit_file)
    try:
        standard = read_standard_parameters(result)
    except ValueError as exc:
        _fail(f"{fit_file}: {exc}")
    with _reported():
        setup = setup_from_fit(result.model, fit_file, model_file)
        _check_outputs([output], _model_inputs(Path(setup.info["path"])), force)
        margins = check_physical(setup.regressor, setup.base, result, standard, tolerance)
        data = export_urdf(setup.robot, setup.regressor, standard, urdf, f"{fit_file.name} (estimator {result.estimator})")
    _write(output, data, force)
    table = Table(title=f"Identified bodies written to {output}", title_justify="left")
    for col in ("joint", "mass", "smallest pseudo-inertia eigenvalue / largest"):
        table.add_column(col, justify="left" if col == "joint" else "right")
    bodies = body_parameters(setup.regressor, standard)
    for joint, margin in margins.items():
        table.add_row(Text(joint), f"{bodies[joint][9]:.6g} kg", f"{margin:.3g}")
    out.print(table)
    err.print(Text(f"wrote {output}"))


@app.command()
def torque(
    fit_file: FitFile,
    trajectory: Annotated[Path, typer.Option(help="design.json (exact multisine derivatives, on a --rate grid) or a CSV: t (s), per actuated joint q_<joint> (or <joint>), optionally dq_<joint> and ddq_<joint> (used if both are given for every joint; else a cubic spline through the positions).", show_default=False)],
    output: Annotated[Path, typer.Option("--out", help="Write the torques here (.csv): t, tau_<joint>.", show_default=False)],
    rate: Annotated[float, typer.Option(help="Sample rate for a design.json (or a CSV of platform coordinates), Hz.")] = 1000.0,
    duration: Annotated[Optional[float], typer.Option(help="Length for a design.json, s (default: its duration).", show_default=False)] = None,
    split: Annotated[bool, typer.Option("--split/--no-split", help="Also write tau_rigid_<joint> (all but friction) and tau_friction_<joint>.")] = False,
    model_file: ModelOverride = None,
    force: Force = False,
) -> None:
    """Feedforward (computed-torque) joint torques of a trajectory from a fit, friction included."""
    import numpy as np

    from ident.use.feedforward import feedforward
    from ident.motion.limit_check import warn_limits
    from ident.logs.csv_reader import write_columns_csv
    from ident.estimation.inputs import setup_from_fit
    from ident.motion.simulate import check_length
    from ident.motion.trajectory import csv_motion, read_trajectory_csv
    from ident.use.validate import check_base_names

    _check_outputs([output], [fit_file, trajectory, *(_model_inputs(model_file) if model_file else ())], force)
    if output.suffix.lower() != ".csv":
        _fail(f"--out {output}: use a .csv file name")
    result = _read_fit(fit_file)
    with _reported():
        setup = setup_from_fit(result.model, fit_file, model_file)
        _check_outputs([output], _model_inputs(Path(setup.info["path"])), force)
        check_base_names(setup.base, result, "compute torques")
        robot, reg, spec = setup.robot, setup.regressor, str(trajectory)
        design = spec.lower().endswith(".json")
        if design or (reg.loops is not None and robot.platform and read_trajectory_csv(spec, robot.platform, required=False)):
            reference, length = _file_reference(spec, robot, reg.loops, duration, rate)
            t = np.arange(check_length(length if duration is None else duration, rate, robot.dof)) / rate
            q, dq, ddq = reference(t)
            how = "exact multisine derivatives" if design else "inverse kinematics of the platform coordinates, cubic spline"
        else:
            if duration is not None:
                raise ValueError(f"--duration: applies to a design.json; the rows of {spec} give the times")
            rows, given = csv_motion(spec, robot.actuated_names)
            t, q, dq, ddq = rows.t, rows.q, rows.dq, rows.ddq
            how = "velocities and accelerations from the file" if given else "velocities and accelerations from a cubic spline"
        ff = feedforward(reg, setup.base, result.values, t, q, dq, ddq, split)
        warn_limits(robot, t, q, dq, ddq, ff.total)
        write_columns_csv(output, ff.columns())
    peak = ", ".join(f"{n} {v:.4g}" for n, v in zip(robot.actuated_names, np.abs(ff.total).max(axis=0)))
    out.print(Text(f"wrote {output}: {len(t)} samples over {t[-1] - t[0]:.4g} s ({how}); peak |torque|: {peak}"))


@app.command()
def size(
    model_file: Annotated[Path, typer.Argument(metavar="MODEL", help="YAML model file or URDF.", show_default=False)],
    trajectory: Annotated[str, typer.Option(help="The motion: 'ptp:q_start;q_end;duration' (rest to rest, minimum-jerk), a design.json or a CSV (t + q_<joint> per joint, cubic spline).", show_default=False)],
    payload: Annotated[float, typer.Option(help="Mass held by the tool, kg (a point mass at --payload-at).")] = 0.0,
    payload_at: Annotated[Optional[str], typer.Option(help="Where the payload sits: JOINT:x,y,z (m, in that joint's link frame) or JOINT (its origin); default the tool point (as ident design's).", show_default=False)] = None,
    motors: Annotated[Optional[Path], typer.Option(help="Motor datasheets per axis (YAML; see the README): checks each axis.", show_default=False)] = None,
    fit_file: Annotated[Optional[Path], typer.Option("--fit", help="Use this fit's identified parameters instead of the model's nominal ones.", show_default=False)] = None,
    output: Annotated[Optional[Path], typer.Option("--out", help="Write the ident.sizing/1 document here.", show_default=False)] = None,
    plot: Annotated[Optional[Path], typer.Option(help="Write a figure (format from the extension: .png, .pdf, .svg, ...): speed, torque and power per axis against the limits.", show_default=False)] = None,
    curves: Annotated[Optional[Path], typer.Option(help="Write the motor-side curves as CSV: t, speed_<joint>, torque_<joint>, power_<joint>.", show_default=False)] = None,
    rate: Annotated[float, typer.Option(help="Sample rate of the motion, Hz (> 0).")] = 1000.0,
    duration: Annotated[Optional[float], typer.Option(help="Length in s (default: the motion's own).", show_default=False)] = None,
    friction: Friction = None,
    rotor_inertia: RotorInertia = None,
    force: Force = False,
) -> None:
    """Motor speed, torque and power per axis along a motion, checked against motor datasheets."""
    import numpy as np

    from ident.use.feedforward import feedforward
    from ident.frame.inputs import parse_marker
    from ident.motion.limit_check import warn_limits
    from ident.logs.csv_reader import write_columns_csv
    from ident.estimation.inputs import setup_from_fit, setup_model
    from ident.reports.plots import plot_sizing
    from ident.motion.ptp import PREFIX
    from ident.motion.simulate import check_length
    from ident.use.sizing import load_motors, payload_parameters, size_axes, sizing_document
    from ident.use.validate import check_base_names

    trajectory_file = None if trajectory.startswith(PREFIX) else Path(trajectory)
    _check_outputs([output, plot, curves], [*_model_inputs(model_file), trajectory_file, motors, fit_file], force)
    _check_figure(plot)
    if not (math.isfinite(rate) and rate > 0):
        _fail(f"--rate {rate!r}: the sample rate (Hz) must be a finite number > 0")
    result = _read_fit(fit_file) if fit_file is not None else None
    with _reported():
        if result is not None:
            if friction is not None or rotor_inertia is not None:
                raise ValueError("--friction/--rotor-inertia: a fit's model settings are used with --fit; leave them out")
            setup = setup_from_fit(result.model, fit_file, model_file)
            check_base_names(setup.base, result, "size")
        else:
            setup = setup_model(model_file, parse_friction(friction), rotor_inertia)
        robot, reg, base = setup.robot, setup.regressor, setup.base
        table = load_motors(motors, robot.actuated_names) if motors is not None else None
        where = parse_marker(payload_at, robot, "--payload-at")
        delta = payload_parameters(reg, where.name, payload, where.xyz)
        beta = (result.values if result is not None else base.beta(reg.nominal)) + base.beta(delta)
        reference, length = _reference(trajectory, robot, 1, 1.0, np.random.default_rng(0), reg.loops, duration, rate)
        length = length if duration is None else duration
        t = np.arange(check_length(length, rate, robot.dof)) / rate
        q, dq, ddq = reference(t)
        tau = feedforward(reg, base, beta, t, q, dq, ddq).total
        warn_limits(robot, t, q, dq, ddq, tau)
        axes = size_axes(robot, dq, tau, table)
    doc = sizing_document(axes, {
        "model": setup.info, "trajectory": trajectory, "duration": float(length), "rate": rate,
        "parameters": "nominal" if fit_file is None else str(fit_file), "motors": None if motors is None else str(motors),
        "payload": {"mass": payload, "joint": where.name, "xyz": [float(x) for x in where.xyz]}})
    _print_sizing(axes, table is not None)
    if output is not None:
        _write(output, json_text(doc), force)
        err.print(Text(f"wrote {output}"))
    with _reported():
        if curves is not None:
            write_columns_csv(curves, {"t": t} | {f"{kind}_{a.joint}": getattr(a, kind) for kind in ("speed", "torque", "power")
                                                  for a in axes})
            err.print(Text(f"wrote {curves}"))
        if plot is not None:
            plot_sizing(t, axes, table, plot, force)
            err.print(Text(f"wrote {plot}"))


def _percent(share: float) -> str:
    """A share as a percentage: whole percents, or 3 significant digits beyond ±10⁵ %."""
    return f"{100 * share:.0f} %" if abs(share) < 1e3 else f"{100 * share:.3g} %"


def _print_sizing(axes, checked: bool) -> None:  # noqa: ANN001 - AxisSizing, imported lazily
    table = Table(title="Motor sizing (motor side: speed rad/s, torque N·m, power W)", title_justify="left")
    for col in ("axis", "gear ratio", "peak speed", "peak torque", "RMS torque", "peak power", "mean power"):
        table.add_column(col, justify="left" if col == "axis" else "right")
    if checked:
        table.add_column("checks (margin = 1 - value/limit)")
    for a in axes:
        st = a.stats()
        row = [Text(a.joint), f"{a.gear_ratio:g}", f"{st['speed']['peak']:.4g}", f"{st['torque']['peak']:.4g}",
               f"{st['torque']['rms']:.4g}", f"{st['power']['peak']:.4g}", f"{st['power']['mean']:.4g}"]
        if checked:
            row.append(Text("; ".join(f"{c.name} {'pass' if c.passed else 'FAIL'} " + (f"({c.note})" if c.note else _percent(c.margin))
                                      for c in a.checks), style=None if a.passed else "bold red"))
        table.add_row(*row)
    out.print(table)
    if checked:
        failed = [f"{a.joint} ({', '.join(c.name for c in a.checks if not c.passed)})" for a in axes if not a.passed]
        out.print(Text("every axis passes" if not failed else "FAILS: " + "; ".join(failed),
                       style="bold green" if not failed else "bold red"))


@app.command()
def frame(
    points: Annotated[Optional[Path], typer.Argument(metavar="POINTS.csv", help="Point pairs: x0,y0,z0 (or q_<joint> per actuated joint, with --model) and xc,yc,zc; m, rad.", show_default=False)] = None,
    output: Annotated[Optional[Path], typer.Option("--out", help="Write the ident.frame/1 result here; with --design the poses (.csv, or .json for ident.frame_design/1).", show_default=False)] = None,
    model_file: Annotated[Optional[Path], typer.Option("--model", help="Model whose forward kinematics gives the marker's robot-frame positions (q_<joint> columns, --log, --design).", show_default=False)] = None,
    marker: Annotated[Optional[str], typer.Option(help="The marker: JOINT:x,y,z (m, in that joint's link frame) or JOINT (its origin). Default: the model's tool point.", show_default=False)] = None,
    log: Annotated[Optional[Path], typer.Option(help="Joint log (MCAP or CSV): joint positions at the --camera time stamps, interpolated.", show_default=False)] = None,
    camera: Annotated[Optional[Path], typer.Option(help="Camera samples of the marker for --log: CSV t,xc,yc,zc (s on the log's clock, m).", show_default=False)] = None,
    topic: Topic = "/joint_states",
    design_count: Annotated[Optional[int], typer.Option("--design", metavar="N", help="Instead of fitting, choose N poses within the joint limits that the camera sees and that minimise the condition number.", show_default=False)] = None,
    view: Annotated[Optional[Path], typer.Option(help="View file for --design: the camera's approximate pose, field of view, blind boxes.", show_default=False)] = None,
    candidates: Annotated[int, typer.Option(help="--design: random configurations sampled within the joint limits.")] = 2000,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the random draws (--design candidates; four-point subsets above 20000).")] = 0,
    force: Force = False,
) -> None:
    """Identify the camera-to-robot frame H_c0 (P0 = H_c0 Pc) from marker positions, or design the poses."""
    sources = {"POINTS.csv": points, "--log": log}
    given = [k for k, v in sources.items() if v is not None]
    if design_count is not None:
        given = [k for k, v in {**sources, "--camera": camera}.items() if v is not None]
        if given:
            _fail(f"--design chooses poses and reads no measurements; drop {', '.join(given)}")
        if model_file is None or view is None:
            _fail("--design needs --model MODEL and --view VIEW.yaml (the camera's approximate pose)")
        if output is not None and output.suffix.lower() not in (".csv", ".json"):
            _fail(f"--out {output}: with --design use a .csv or .json file name")
    elif len(given) != 1:
        _fail("give the point pairs: POINTS.csv, or --log LOG with --camera CAMERA.csv" if not given
              else "give POINTS.csv or --log, not both")
    elif (log is None) != (camera is None):
        _fail("--log and --camera go together: the camera's samples are matched with the log by time stamp")
    elif log is not None and model_file is None:
        _fail("--log needs --model MODEL: the marker's robot-frame positions come from its forward kinematics")
    if view is not None and design_count is None:
        _fail("--view is for --design")
    if marker is not None and model_file is None:
        _fail("--marker needs --model MODEL")
    _check_outputs([output], [points, log, camera, view, *(_model_inputs(model_file) if model_file else ())], force)
    if design_count is not None:
        _frame_design(model_file, view, marker, design_count, candidates, seed, output, force)  # type: ignore[arg-type]
        return

    import numpy as np

    from ident.dynamics.describe import file_sha256
    from ident.frame.solve import FrameError, fit_frame
    from ident.frame.inputs import (
        marker_positions,
        match_log,
        parse_marker,
        read_camera,
        read_points,
    )
    from ident.logs import read_log
    from ident.models.model_file import load_model

    inputs: dict[str, Any] = {"points": None if points is None else str(points), "log": None if log is None else str(log),
                              "camera": None if camera is None else str(camera), "model": None, "marker": None}
    with _reported():
        if model_file is None:
            p0, pc = read_points(points)  # type: ignore[arg-type]
        else:
            robot = load_model(model_file)
            spot = parse_marker(marker, robot)
            inputs.update(model={"path": str(model_file), "sha256": file_sha256(model_file)}, marker=spot.to_dict())
            if log is None:
                q, pc = read_points(points, robot.actuated_names)  # type: ignore[arg-type]
                p0, ok = marker_positions(robot, spot, q)
                if not ok.all():
                    raise FrameError(f"{points}: the mechanism's loops do not close at the joint positions of line(s) "
                                     f"{', '.join(str(k + 2) for k in np.flatnonzero(~ok)[:10])}; check the q_ columns")
            else:
                joints = read_log(log, robot.actuated_names, topic)
                t, pc = read_camera(camera)  # type: ignore[arg-type]
                q = match_log(joints.t, joints.q, t, str(camera), str(log))
                p0, _ = marker_positions(robot, spot, q, motion=True)
                inputs.update(topic=topic, log_notes=list(joints.notes))
        result = fit_frame(p0, pc, np.random.default_rng(seed))
    doc = result.to_dict(inputs)
    for note in inputs.get("log_notes", ()):
        err.print(Text(f"note: {log}: {note}"), highlight=False)
    _render_frame(doc)
    if output is not None:
        _write(output, json_text(doc), force)
        err.print(Text(f"wrote {output}"))


def _render_frame(doc: dict[str, Any]) -> None:
    lin, rig, spread = doc["linear"], doc["rigid"], doc["four_point_subsets"]
    table = Table(title=f"H_c0 from {doc['points']} point pairs (P0 = H_c0 Pc): linear least squares, cond "
                        f"{lin['cond']:.4g}, and rigid motion (rotation orthonormal)", title_justify="left")
    cols = ["element", "linear", "σ", "σ %", "rigid", "σ rigid", "rigid − linear (σ)"]
    if spread is not None:
        cols += ["4-point mean", "4-point std", "std / σ"]
    for col in cols:
        table.add_column(col, justify="left" if col == "element" else "right")
    for k, e in enumerate(doc["elements"]):
        diff = (e["rigid"] - e["linear"]) / e["std"] if e["std"] else math.nan
        row = [e["name"], f"{e['linear']:.6g}", *map(_finite, (e["std"], e["rsd_percent"])), f"{e['rigid']:.6g}",
               _finite(e["rigid_std"]), _finite(diff)]
        if spread is not None:
            row += [f"{spread['mean'][k]:.6g}", *map(_finite, (spread["std"][k], spread["std_over_sigma"][k]))]
        table.add_row(*row)
    out.print(table)
    mm = [f"{1000 * v:.3g}" for v in lin["residual_rms"]], [f"{1000 * v:.3g}" for v in rig["residual_rms"]]
    out.print(Text(f"residual RMS x, y, z: linear {', '.join(mm[0])} mm (largest {1000 * lin['residual_max']:.3g} mm); "
                   f"rigid {', '.join(mm[1])} mm (largest {1000 * rig['residual_max']:.3g} mm)"))
    out.print(Text(f"rigid rotation: det {rig['det']:.12f}, ‖RᵀR − 1‖ {rig['orthonormality_error']:.2g}; linear 3x3 "
                   f"block singular values {', '.join(f'{v:.5g}' for v in lin['block_singular_values'])} (1 for a rotation)"))
    if spread is None:
        out.print(Text("4 points determine the 12 elements exactly: no residual, so no σ; measure at least 5 poses."))
        return
    ratio = sorted(r for r in spread["std_over_sigma"] if math.isfinite(r))
    drawn = (f"{spread['drawn']} random four-point subsets of the C({doc['points']}, 4) = {spread['total']}"
             if spread["sampled"] else f"all C({doc['points']}, 4) = {spread['total']} four-point subsets")
    out.print(Text(f"exact solutions of {drawn} ({spread['degenerate']} coplanar, skipped) scatter "
                   f"{ratio[0]:.3g} to {ratio[-1]:.3g} times the σ of the fit over all points (median "
                   f"{ratio[len(ratio) // 2]:.3g}): fit all the points at once (seed 002, Fig. 9)"))


def _finite(value: float) -> str:
    return f"{value:.4g}" if math.isfinite(value) else "–"


def _frame_design(model_file: Path, view_file: Path, marker: str | None, count: int, candidates: int, seed: int,
                  output: Path | None, force: bool) -> None:
    """``ident frame --design N``: choose the poses, print them, write them as CSV or JSON."""
    import numpy as np

    from ident.frame.poses import design_document, design_poses, load_view, poses_csv
    from ident.dynamics.describe import file_sha256
    from ident.frame.inputs import parse_marker
    from ident.models.model_file import load_model

    with _reported():
        robot = load_model(model_file)
        spot = parse_marker(marker, robot)
        view = load_view(view_file)
        with err.status(f"choosing {count} poses among {candidates} candidates"):
            result = design_poses(robot, spot, view, count, np.random.default_rng(seed), candidates)
    table = Table(title=f"{count} poses for H_c0: cond {result.cond:.4g}; best of 200 random sets of {count} visible "
                        f"poses {result.random_cond:.4g} (ratio {result.random_cond / result.cond:.3g}); "
                        f"the camera sees {result.visible} of {result.candidates} candidates", title_justify="left")
    for col in ("pose", *result.joints, "x0", "y0", "z0", "xc predicted", "yc predicted", "zc predicted"):
        table.add_column(col, justify="right")
    for k, row in enumerate(np.hstack([result.q, result.p0, result.pc])):
        table.add_row(str(k + 1), *(f"{v:.4f}" for v in row))
    out.print(table)
    if output is None:
        return
    if output.suffix.lower() == ".csv":
        text = poses_csv(result)
    else:
        text = json_text(design_document(result, {
            "model": {"path": str(model_file), "sha256": file_sha256(model_file)}, "marker": spot.to_dict(),
            "view": {"path": str(view_file), **view.to_dict()}, "seed": seed}))
    _write(output, text, force)
    err.print(Text(f"wrote {output}"))


class Terminated(SystemExit):
    """Raised in the main thread when the process receives SIGTERM or SIGHUP."""


#: Signals received (:func:`_terminate`): the command is ending, whatever error the work raises meanwhile.
_SIGNALLED: list[int] = []


def _terminate(signum: int, _frame: object) -> None:
    _SIGNALLED.append(signum)
    raise Terminated(128 + signum)


def main() -> None:
    """Entry point of the ``ident`` command.

    SIGTERM and SIGHUP become an exception (exit code 128 + signal number) instead of ending the
    process at once, so that partly written outputs are removed on the way out, as on Ctrl-C.
    """
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _terminate)
    gc.disable()  # while the command imports what it needs; on again when its work starts (_collect_from_here)
    app()


if __name__ == "__main__":
    main()
