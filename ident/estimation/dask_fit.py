"""``ident fit --workers N`` / ``--scheduler ADDRESS``: the logs of one fit processed on a Dask cluster.

Each log's first pass (reading, processing, QR accumulation: :func:`ident.estimation.first_pass.partial_fit`)
runs as one task on a worker; the small per-joint factors come back to the client, which merges
them in the logs' order (:func:`ident.estimation.first_pass.merge`, the same factors as the serial
fit). The client then runs the fit engine (:func:`ident.estimation.engine.second_stage`, the
same as the serial fit's) with :class:`_WorkerPasses`, this module's implementation of the
per-log pass interface (:class:`ident.estimation.passes.LogPasses`): whatever needs the rows
again runs per log on the worker of the log's first pass (from the rows it kept, while they fit
the worker's row budget, a quarter of its memory limit: :func:`worker_budget`; else by
processing the log again), and only small per-log results come back (for HAC the lag products
of the pilot samples and the score autocovariances, which add up over the logs; for the
bootstrap each log's whitened segment sums, the draws being made on the client; for IRLS, per
iteration, each log's residuals and then its reweighted QR factors). The result equals the
serial fit up to round-off (summation order).

Workers rebuild the model from its file (path, friction, rotor-inertia settings: a
:class:`Job`), once per worker process (cached by the file's hash), rather than receiving CasADi
objects.

Importing this module imports ``dask.distributed``; the serial path never does.
"""

from __future__ import annotations

import functools
import logging
import multiprocessing
import os
import sys
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from functools import cache
from typing import Any, TypeVar

import dask.config
import numpy as np
import psutil
from dask.distributed import Client, Future, LocalCluster, as_completed, get_worker
from threadpoolctl import threadpool_limits

from numpy.typing import NDArray

from ident.estimation.engine import Problem, rows_again, second_stage
from ident.estimation.first_pass import (
    BaseRows,
    LogPartial,
    Progress,
    base_rows,
    merge,
    partial_fit,
    partial_fit_keeping,
    replay_log,
)
from ident.estimation.inputs import LogFile, ModelSetup, built_model
from ident.estimation.options import FitOptions, estimator_settings, gains, with_clock
from ident.estimation.passes import Budget, Replay, row_budget
from ident.estimation.result import FitResult
from ident.logs import LogBlocks
from ident.logs.processing import BLOCK, Rows
from ident.runtime import threads, worker_guard
from ident.runtime.environ import environ, worker_environ
from ident.runtime.limits import local_workers

T = TypeVar("T")


class ClusterError(ConnectionError):
    """The Dask scheduler cannot be reached."""


@dataclass(frozen=True)
class Job:
    """What a worker needs to rebuild the model and read and fit a log as the client would (picklable).

    Parameters
    ----------
    model
        The model file.
    options
        How the logs are read and fitted (the same as the serial fit's, :func:`ident.estimation.options.fit_logs`).
    block
        Resampled samples processed at once.
    """

    model: str
    options: FitOptions
    block: int = BLOCK


def _build(model: str, friction: frozenset[str] | None, rotor_inertia: bool | None) -> tuple[ModelSetup, BaseRows]:
    """The model and its base rows, built once per worker process (per content of the model file and
    the files it names, e.g. a URDF, and settings: :func:`ident.estimation.inputs.built_model`;
    the rows by :func:`ident.estimation.first_pass.base_rows`)."""
    setup = built_model(model, friction, rotor_inertia)
    return setup, base_rows(setup.regressor, setup.base)


def prepare(model: str, friction: frozenset[str] | None, rotor_inertia: bool | None) -> ModelSetup:
    """The model built here as the workers build it (:class:`Job`), and kept: local workers forked
    afterwards (:func:`connect`) start with it, with nothing to import, generate or load."""
    return _build(model, friction, rotor_inertia)[0]


def _warm(model: str, friction: frozenset[str] | None, rotor_inertia: bool | None) -> None:
    _build(model, friction, rotor_inertia)


def warm(client: Client, model: str, friction: frozenset[str] | None, rotor_inertia: bool | None) -> list[Future]:
    """Have every worker build the model now (at once where it was inherited from :func:`prepare`),
    without waiting; keep the returned futures until the fit is submitted (dropped, pending ones
    are cancelled)."""
    return [client.submit(_warm, model, friction, rotor_inertia, workers=[address], pure=False)
            for address in client.scheduler_info().get("workers", {})]


def _model(job: Job) -> tuple[ModelSetup, BaseRows]:
    return _build(job.model, job.options.friction, job.options.rotor_inertia)


def _open(job: Job, path: str, setup: ModelSetup) -> LogFile:
    options = job.options
    return LogFile(path, LogBlocks(path, setup.robot.actuated_names, options.topic), gains(setup, options), options.fraction,
                   clock=options.clock)


#: Per worker process: the rows first passes kept for the second, by token, within worker_budget() bytes in all.
_KEPT: dict[str, tuple[list[Rows], int]] = {}
_KEEPING = threading.Lock()


@cache
def worker_budget() -> int:
    """Bytes of rows this worker keeps for second passes: :func:`ident.estimation.passes.row_budget` of
    the smaller of the memory available and the worker's Dask memory limit (decided once per
    worker process)."""
    memory = psutil.virtual_memory().available
    try:
        limit = get_worker().memory_manager.memory_limit
    except ValueError:  # not on a worker (called directly)
        limit = None
    return row_budget(min(memory, int(limit)) if limit else memory)


def _first(job: Job, path: str, token: str | None) -> LogPartial:
    """Worker task: one log's first pass; with a ``token``, its rows are kept for the second
    pass if they fit what is left of :func:`worker_budget`."""
    setup, rows = _model(job)
    log = _open(job, path, setup)
    if token is None:
        return partial_fit(log, rows, setup.base, job.options.processing, job.block)
    with _KEEPING:  # a worker may run several threads (each then keeps within what was left when it started)
        left = worker_budget() - sum(size for _, size in _KEPT.values())
    budget = Budget(left=left)
    partial, kept = partial_fit_keeping(log, rows, setup.base, job.options.processing, budget, job.block)
    if kept is not None:
        with _KEEPING:
            _KEPT[token] = (kept, left - budget.left)
    return partial


def _forget(tokens: Sequence[str]) -> None:
    """Worker: drop the rows kept for these tokens (run on every worker once a fit is done)."""
    with _KEEPING:
        for token in tokens:
            _KEPT.pop(token, None)


def _replay(job: Job, path: str, partial: LogPartial, token: str) -> Replay:
    """The log's used rows again: kept by this worker's first pass, else processed again."""
    if token in _KEPT:
        kept = _KEPT[token][0]

        def from_memory(push: Callable[[Rows], None]) -> None:
            for chunk in kept:
                push(chunk)

        return from_memory
    setup, rows = _model(job)
    log = _open(job, path, setup)
    return lambda push: replay_log(log, rows, job.options.processing, partial, push, job.block)


def _again(job: Job, path: str, partial: LogPartial, token: str, work: Callable[[Replay], T]) -> tuple[T, bool]:
    """Worker task: ``work`` (a per-log piece of a second pass, e.g. :func:`ident.estimation.uncertainty.log_autocovariances`)
    on the log's used rows, and whether they came from this worker's memory."""
    kept = token in _KEPT
    with threadpool_limits(1, user_api="blas"):
        return work(_replay(job, path, partial, token)), kept


def _whole(work: Callable[[Replay, NDArray[np.float64] | None], NDArray[np.float64]], replay: Replay) -> NDArray[np.float64]:
    """One log's part of a sum, made on its own (:meth:`_WorkerPasses.summed`)."""
    return work(replay, total=None)


@dataclass
class _WorkerPasses:
    """The per-log passes of a fit on Dask (:class:`ident.estimation.passes.LogPasses`): each log's
    work runs on the worker that ran its first pass (which may have kept its rows)."""

    client: Client
    job: Job
    firsts: list[Future]
    tokens: list[str]
    samples: tuple[int, ...]
    rates: tuple[float, ...]
    paths: tuple[str, ...]
    in_memory: bool = True

    @property
    def count(self) -> int:
        """Number of logs."""
        return len(self.paths)

    def per_log(self, works: Sequence[Callable[[Replay], T] | None]) -> list[T | None]:
        """``works[i]`` on log ``i``'s rows, for every log given a work (``None``: skipped); results in order."""
        holders = self.client.who_has(self.firsts)  # the rows a first pass kept are on its worker: run there
        futures = [None if work is None else
                   self.client.submit(_again, self.job, path, first, token, work, pure=False,
                                      workers=list(holders.get(first.key, ())) or None, allow_other_workers=True)
                   for path, first, token, work in zip(self.paths, self.firsts, self.tokens, works)]
        done = self.client.gather([f for f in futures if f is not None])
        self.in_memory = self.in_memory and all(kept for _, kept in done)
        values = iter(value for value, _ in done)
        return [None if f is None else next(values) for f in futures]

    def summed(self, works: Sequence[Callable[[Replay, NDArray[np.float64] | None], NDArray[np.float64]]]
               ) -> NDArray[np.float64]:
        """Each log's part made on its worker, added here in the logs' order."""
        parts = self.per_log([functools.partial(_whole, work) for work in works])
        return sum(parts[1:], parts[0].copy())


#: Environment variable choosing how local workers start first: ``fork`` (default on Linux),
#: ``spawn`` (elsewhere) or ``forkserver``.
START_ENV = "IDENT_DASK_START"


def first_start() -> str:
    """How local worker processes start: forked from this process on Linux (a fork is over long
    before a fresh interpreter has imported ident and Dask), a fresh interpreter elsewhere
    (forking is unsafe on macOS), or as :data:`START_ENV` says. Only the first start forks, from
    a process with no threads of ident's running; a worker restarted later (e.g. after it died)
    starts fresh.

    Raises
    ------
    ValueError
        :data:`START_ENV` names no start method of this platform.
    """
    methods = multiprocessing.get_all_start_methods()
    chosen = os.environ.get(START_ENV, "").strip()
    if chosen:
        if chosen not in methods:
            raise ValueError(f"environment variable {START_ENV}={chosen!r}: choose one of {', '.join(methods)}, or unset it")
        return chosen
    return "fork" if sys.platform.startswith("linux") and "fork" in methods else "spawn"


def _worker_environ(workers: int) -> dict[str, Any]:
    """Environment of local worker processes: Dask's, without its fixed ``MALLOC_TRIM_THRESHOLD_``
    (it turns off glibc's adaptive mmap threshold, so every block's arrays were mapped and
    unmapped again, in system time), with what every worker process of ident inherits
    (:func:`ident.runtime.environ.worker_environ`: single-threaded BLAS, the cores per worker as
    ident's thread count) (``N`` workers' pools would oversubscribe the cores otherwise), and this
    process's id, which the workers watch (:mod:`ident.runtime.worker_guard`)."""
    env = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items() if k != "MALLOC_TRIM_THRESHOLD_"}
    env.update(worker_environ(threads.count() // workers))  # single-threaded BLAS, the pools' share of the cores
    env[worker_guard.PARENT_ENV] = str(os.getpid())
    return env


#: Seconds the local cluster may take to close after an interruption before its workers are killed.
CLOSE_TIMEOUT = 5.0


@contextmanager
def connect(workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0,
            tasks: int | None = None) -> Iterator[Client]:
    """A client of a local cluster of ``workers`` processes (one Dask thread each, the cores
    shared out between their own threads), or of the scheduler at ``scheduler``.

    Local workers are at most one per core, per task (``tasks``: logs or fleet rows, when given)
    and per share of the memory (:func:`ident.runtime.limits.local_workers`, a
    :class:`~ident.runtime.limits.LimitWarning` says when fewer start than asked). They never outlive
    this process: on any exit (an exception, SIGTERM turned into one by ``cli.py``, Ctrl-C) the
    cluster is closed without Dask's own error logs, and workers still running after
    :data:`CLOSE_TIMEOUT` are killed; if this process is killed outright, each worker ends by
    itself (:mod:`ident.runtime.worker_guard`).

    Raises
    ------
    ValueError
        Neither or both given, ``workers`` < 1, or a bad :data:`START_ENV`.
    ident.runtime.limits.LimitError
        Not even one worker process fits in memory.
    ClusterError
        The scheduler does not answer within ``timeout`` seconds.
    """
    if (workers is None) == (scheduler is None):
        raise ValueError("give either a number of local workers or a scheduler address, not both")
    if scheduler is None:
        assert workers is not None
        start = first_start()  # a bad setting is an error before any warning about the count
        with _local(local_workers("--workers", workers, tasks if tasks is not None else workers), start) as client:
            yield client
        return
    try:
        client = Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"--scheduler {scheduler}: no Dask scheduler answered within {timeout:g} s ({type(exc).__name__}); "
                           "check the address (e.g. tcp://host:8786) and that the scheduler runs") from None
    with client:
        yield client


@contextmanager
def _local(workers: int, start: str | None = None) -> Iterator[Client]:
    """A client of a local cluster of ``workers`` processes started by ``start`` (default
    :func:`first_start`), shut down on exit (:func:`connect`)."""
    start, env = start or first_start(), _worker_environ(workers)
    # Dask's nanny sets its workers' environment in this process before starting them (with its
    # own PYTHONHASHSEED, and its mark for child processes' titles): undone on exit.
    restore = [*env, "PYTHONHASHSEED", "__DASK_PARENT_PID"]
    with dask.config.set({"distributed.nanny.pre-spawn-environ": env}), environ(restore=restore):
        # No work stealing: it moved second-pass tasks away from the worker holding their log's
        # rows (which then processed the log again); the scheduler's queue balances the first passes.
        # No statistical profiler: it samples every thread's stack every 10 ms, for a dashboard
        # that is not started (bench/fleet.py measures the workers' CPU time).
        # The preload makes each worker watch this process (ident.runtime.worker_guard).
        with dask.config.set({"distributed.worker.multiprocessing-method": start,
                              "distributed.scheduler.work-stealing": False,
                              "distributed.worker.profile.enabled": False,
                              "distributed.worker.preload": [worker_guard.__name__]}):
            # No dashboard; the scheduler's HTTP server (health and metrics) on a free port of the
            # loopback interface, not on 8787, which the user's own Dask may hold. Dask's logs only
            # when critical: a failed task reaches the client as its exception, and a worker that
            # dies (killed, or with its process group on SIGTERM) made the scheduler log one
            # "broadcast ... failed" error per connection before the command's own one line.
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                   scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, silence_logs=logging.CRITICAL)
        client = None
        try:
            client = Client(cluster)
            yield client
        except BaseException:
            _shut_down(cluster, client, quiet=True)
            raise
        _shut_down(cluster, client, quiet=False)


def _shut_down(cluster: LocalCluster, client: Client | None, quiet: bool) -> None:
    """Close ``client`` and ``cluster``, then kill any of its worker processes still running.

    ``quiet`` (an exception is on its way out, e.g. SIGTERM): Dask's logs are silenced and errors
    of closing (workers already gone, broken connections) ignored, so that only the exception
    that ended the command is reported.
    """
    pids = [nanny.pid for nanny in cluster.workers.values() if getattr(nanny, "pid", None)]
    loggers = [logging.getLogger(name) for name in ("distributed", "tornado", "asyncio")] if quiet else []
    levels = [logger.level for logger in loggers]
    if quiet:  # the workers hold nothing to save (they write no file): end them first, then the cluster
        for logger in loggers:
            logger.setLevel(logging.CRITICAL + 1)
        _kill(pids)
    limit = {"timeout": CLOSE_TIMEOUT} if quiet else {}  # Dask's own defaults after a normal end, as before
    try:
        if client is not None:
            client.close(**limit)
        cluster.close(**limit)
    except Exception:
        if not quiet:
            raise
    finally:
        _kill(pids)
        for logger, level in zip(loggers, levels):  # the process may start other clusters
            logger.setLevel(level)


def _kill(pids: Sequence[int]) -> None:
    """SIGKILL those of ``pids`` that are still this process's running children."""
    me = os.getpid()
    for pid in pids:
        try:
            child = psutil.Process(pid)
            if child.ppid() == me and child.status() != psutil.STATUS_ZOMBIE:
                child.kill()
                child.wait(CLOSE_TIMEOUT)
        except (psutil.Error, ChildProcessError):
            continue


def fit_on_cluster(client: Client, job: Job, paths: Sequence[str], setup: ModelSetup, progress: Progress | None = None,
                   scheduler: str | None = None) -> FitResult:
    """:func:`ident.estimation.options.fit_logs` of the logs at ``paths`` with every pass over the rows on
    ``client``'s workers (any estimator and uncertainty method of ``job.options``): the first
    passes as one task per log, then the fit engine (:func:`ident.estimation.engine.second_stage`)
    with per-log passes on the workers.

    Parameters
    ----------
    client
        A Dask client (:func:`connect`).
    job
        The model, reading and fitting settings the workers rebuild from.
    paths
        Log files, fitted together.
    setup
        The model as the client built it (the result's names, units, nominal values).
    progress
        Called per finished log.
    scheduler
        Recorded in ``fit.json``'s ``compute`` (``"local"`` when ``None``).
    """
    options = replace(job.options, processing=job.options.processing.for_model(setup.regressor.loops is not None))
    job = replace(job, options=options)
    again = rows_again(options.estimator, options.uncertainty)
    tokens = [uuid.uuid4().hex for _ in paths] if again else [None] * len(paths)
    try:
        firsts = [client.submit(_first, job, str(path), token, pure=False) for path, token in zip(paths, tokens)]
        done = 0
        for future in as_completed(firsts):
            done += 1
            if progress is not None:
                progress(done / len(paths), f"fitted {paths[firsts.index(future)]} ({done} of {len(paths)} logs)")
        partials = [f.result() for f in firsts]
        names = tuple(setup.base.names)
        if partials[0].acc.names != names:
            raise ValueError(f"the workers built base parameters {partials[0].acc.names[:3]}... unlike the client's "
                             f"{names[:3]}...; give the workers the same model file and package version")
        passes = _WorkerPasses(client, job, firsts, tokens, tuple(p.samples for p in partials),
                               tuple(p.rate for p in partials), tuple(str(path) for path in paths))
        problem = Problem(setup.regressor, setup.base, options.processing, merge(partials), partials, setup.info)
        compute = {"engine": "dask", "workers": len(client.scheduler_info().get("workers", {})),
                   "scheduler": scheduler or "local"}
        return with_clock(second_stage(problem, passes, options.estimator, options.uncertainty,
                                       estimator_settings(setup, options), progress, compute), options)
    finally:
        if again:
            client.run(_forget, tokens)
