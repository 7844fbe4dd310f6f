"""One fit of log files, in this process or on Dask: what ``ident fit`` and :func:`ident.fit` run.

:func:`fit_files` builds the model, opens the logs as the options say
(:func:`ident.estimation.options.open_logs`: effort gains, time window, clock) and fits them:
serially (:func:`ident.estimation.options.fit_logs`), or with ``workers`` local Dask worker
processes or on the cluster of ``scheduler`` (:func:`ident.estimation.dask_fit.fit_on_cluster`);
the two give the same result up to round-off (the same fit engine,
:func:`ident.estimation.engine.second_stage`). On Dask the model is built here as the workers
build it, before local workers are forked (they start with it), and every worker is asked to
build it while the logs are opened; the local cluster is shut down when the fit ends, however it
ends (:func:`ident.estimation.dask_fit.connect`).

The caller follows the work through two callbacks: ``stage(message)``, a context manager around
steps without a measurable fraction (building the model, connecting to a scheduler: e.g. a
spinner), and ``progress(fraction, message)`` from the start of the fit (``0.0``, ``"fitting"``)
to its end (e.g. a progress bar with its time remaining). No stage is entered while local
workers start: a thread of the caller's (a spinner's) must not be running while they fork.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path

from ident.estimation import options as fitting
from ident.estimation.first_pass import Progress
from ident.estimation.inputs import model_record, setup_model
from ident.estimation.options import FitOptions
from ident.estimation.result import FitResult
from ident.files.command_outputs import write_output
from ident.files.outputs import check_outputs
from ident.models.model_file import model_inputs
from ident.runtime.progress import Status, quiet

def check_cluster(workers: int | None, scheduler: str | None, scheduler_timeout: float = 10.0) -> None:
    """Refuse ``workers``, ``scheduler`` and ``scheduler_timeout`` that do not go together.

    Raises
    ------
    ValueError
        Both ``workers`` and ``scheduler``, ``workers`` < 1, or a timeout that is not > 0.
    """
    if workers is not None and scheduler is not None:
        raise ValueError("--workers and --scheduler: give one (a local cluster of N processes, or an existing cluster's address)")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers {workers}: need at least 1 worker process")
    if scheduler is not None and not scheduler_timeout > 0:
        raise ValueError(f"--scheduler-timeout {scheduler_timeout:g}: must be > 0 seconds")


def fit_files(model: str | Path, logs: Sequence[str | Path], options: FitOptions, *, workers: int | None = None,
              scheduler: str | None = None, scheduler_timeout: float = 10.0, progress: Progress | None = None,
              stage: Status = quiet, out: str | Path | None = None, force: bool = False) -> FitResult:
    """Fit the logs at ``logs`` with the model file ``model`` as ``options`` say (module docstring).

    Parameters
    ----------
    model
        YAML model file or URDF.
    logs
        Log files (MCAP or CSV), fitted together.
    options
        How the logs are read and fitted.
    workers
        Fit on a local Dask cluster of this many worker processes (at most one per core, per log
        and per share of the memory: :func:`ident.runtime.limits.local_workers`).
    scheduler
        Fit on the Dask cluster whose scheduler is at this address (not with ``workers``).
    scheduler_timeout
        Seconds to wait for ``scheduler`` to answer.
    progress
        ``progress(fraction, message)`` as the logs are fitted.
    stage
        ``stage(message)``, a context manager around the steps before the fit.
    out, force
        Write the result here as ``fit.json`` (its model recorded relative to it), replacing an
        existing file only with ``force``; checked before any work (:mod:`ident.files.outputs`).

    Returns
    -------
    FitResult
        With the model it was made with (:attr:`ident.estimation.result.FitResult.setup`).

    Raises
    ------
    ValueError, OSError
        Bad logs or settings, cluster options that do not go together (:func:`check_cluster`; one-line messages).
    ident.errors.IdentifiabilityError
        The logs do not excite every base parameter.
    ident.estimation.dask_fit.ClusterError
        ``scheduler`` does not answer.
    """
    check_outputs([out], [*logs, *model_inputs(Path(model))], force)
    check_cluster(workers, scheduler, scheduler_timeout)
    result = _fit(model, logs, options, workers, scheduler, scheduler_timeout, progress, stage)
    if out is not None:
        write_output(out, result.with_model(model_record(result.model, out)).to_json(), force)
    return result


def _fit(model: str | Path, logs: Sequence[str | Path], options: FitOptions, workers: int | None, scheduler: str | None,
         scheduler_timeout: float, progress: Progress | None, stage: Status) -> FitResult:
    """:func:`fit_files` once its inputs are checked."""
    if workers is None and scheduler is None:
        with stage("building the model"):
            setup = setup_model(model, options.friction, options.rotor_inertia)
        data = fitting.open_logs(setup, logs, options)
        if progress is not None:
            progress(0.0, "fitting")
        return fitting.fit_logs(setup, data, options, progress)  # with the model fitted (Stribeck speeds chosen)
    from ident.estimation import dask_fit

    path = str(Path(model).resolve())
    with stage("building the model"):  # built as the workers build it, before local workers fork: they start with it
        setup = dask_fit.prepare(path, options.friction, options.rotor_inertia)
    if setup.robot.stribeck_joints:
        raise ValueError(f"{model}: Stribeck speed 'auto' ({', '.join(setup.robot.stribeck_joints)}) is chosen by the "
                         "serial fit only; drop --workers/--scheduler, or give the speeds in the model file")
    with ExitStack() as stack:
        if scheduler is None:
            client = stack.enter_context(dask_fit.connect(workers, tasks=len(logs)))
        else:
            with stage(f"connecting to {scheduler}"):
                client = stack.enter_context(dask_fit.connect(scheduler=scheduler, timeout=scheduler_timeout))
        warming = dask_fit.warm(client, path, options.friction, options.rotor_inertia)  # workers that did not fork
        data = fitting.open_logs(setup, logs, options)
        if progress is not None:
            progress(0.0, "fitting")
        result = dask_fit.fit_on_cluster(client, dask_fit.Job(path, options), [log.path for log in data], setup,
                                         progress, scheduler)
        del warming
        return dataclasses.replace(result, setup=setup)
