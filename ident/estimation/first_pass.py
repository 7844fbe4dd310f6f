"""The first pass of a fit, log by log: processing a log's blocks into base-regressor rows and
folding them into per-joint QR factors.

:func:`partial_fit` processes one log (:class:`LogData` in memory, or a :class:`LogSource` read
block by block, e.g. :class:`ident.estimation.inputs.LogFile`) with
:class:`ident.logs.processing.LogProcessor` (resampling, filtering, differentiation, base
regressor, parallel filter, decimation) and folds its rows into the per-joint QR factors of
:class:`ident.estimation.least_squares.Accumulator`: memory stays bounded whatever the log's
length. Its picklable :class:`LogPartial` runs anywhere (this process, a Dask worker);
:func:`merge` combines the partials in the logs' order; :func:`replay_log` visits a log's used
rows again as the first pass saw them (for the passes of :mod:`ident.estimation.passes`).
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from queue import Empty, Queue
from typing import Any, Protocol

import casadi as cs
import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from ident.dynamics.base import BaseParameters
from ident.dynamics.regressor import Regressor
from ident.errors import IdentWarning
from ident.estimation.least_squares import Accumulator
from ident.estimation.passes import Budget, Forward, RowStore, Sink, observe
from ident.logs import NotStreamable
from ident.logs.processing import BLOCK, Block, LogProcessor, Processing, Rows
from ident.runtime import threads
from ident.runtime.compiled import BatchFunction


@dataclass(frozen=True)
class LogData:
    """One log's signals in memory, in model joint order, joint torques already in SI units."""

    path: str
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64] | None
    tau: NDArray[np.float64]
    notes: tuple[str, ...] = ()
    #: Seconds from the log's first sample to the first one read (all of it, here).
    start_s: float = 0.0

    def blocks(self, whole: bool = False, size: int = BLOCK) -> Iterator[Block]:
        """The samples in blocks of ``size``."""
        for s in range(0, len(self.t), size):
            sl = slice(s, s + size)
            yield Block(self.t[sl], self.q[sl], None if self.dq is None else self.dq[sl], self.tau[sl])

    def read_fraction(self) -> float:
        """In memory: all of it."""
        return 1.0


class LogSource(Protocol):
    """A log read block by block (e.g. :class:`ident.estimation.inputs.LogFile`); :class:`LogData` is one too.

    ``notes`` and ``path`` describe it; ``notes`` is complete once ``blocks`` is exhausted.
    ``read_fraction`` tells how much of it was read so far (for progress reports). ``start_s``,
    once ``blocks`` is exhausted: seconds from the log's first sample to the first sample read
    (a ``--fraction`` window's start; the closed-loop estimators' reference counts from the log's).
    """

    path: str
    start_s: float

    @property
    def notes(self) -> tuple[str, ...]: ...

    def blocks(self, whole: bool = False) -> Iterator[Block]: ...

    def read_fraction(self) -> float: ...


#: ``progress(fraction_done, message)``, called as the logs are processed.
Progress = Callable[[float, str], None]


class BaseRows:
    """Base-regressor rows of filtered samples (:class:`ident.logs.processing.Evaluate`).

    For the parallel filter, the entries of the base rows that are not the constant zero in the
    regressor's expression graph (a link's parameters seen from a joint beyond it are: 135 of
    the UR5's 288) are evaluated by a function of their own (generated C, see
    :mod:`ident.runtime.compiled`, of the regressor's batch inputs, so closed chains too) straight into
    the filter's buffer; the zeros need no filtering.
    """

    def __init__(self, regressor: Regressor, base: BaseParameters) -> None:
        self.regressor = regressor
        self.closed = regressor.loops is not None
        self.columns = np.asarray(base.independent)
        function = regressor.batch_function
        inputs = function.sx_in()
        (flat,) = function.call(inputs)  # one sample's Y, row-major
        p = len(regressor.columns)
        rows = cs.vertcat(*[flat[j * p + int(c)] for j in range(regressor.dof) for c in self.columns])
        self.order = np.array([k for k in range(rows.numel()) if not rows[k].is_zero()], dtype=np.intp)
        self._batch = BatchFunction(cs.Function("Yb", inputs, [cs.densify(rows[self.order.tolist()])]))

    def __call__(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64]) -> NDArray[np.float64]:
        """Rows ``(N, dof, r)``."""
        return np.take(self.regressor(q, dq, ddq), self.columns, axis=2)

    def active(self, q: NDArray[np.float64], dq: NDArray[np.float64], ddq: NDArray[np.float64],
               out: Callable[[int], NDArray[np.float64]]) -> NDArray[np.intp]:
        """See :meth:`ident.logs.processing.Evaluate.active`."""
        target = out(len(self.order))
        reg = self.regressor
        self._batch(*reg.batch_inputs(reg.coordinates(q), np.ascontiguousarray(dq), np.ascontiguousarray(ddq)), out=target)
        return self.order


#: The :class:`BaseRows` made last, by the identity of their regressor and base parameters (held, so
#: the identities stay theirs): a fit, its closed-loop settings, the next fit of the same model and
#: a Dask worker's jobs share one instead of building its expression and generated code again
#: (about 10 ms on the KR15).
_MADE: dict[tuple[int, int], tuple[Regressor, BaseParameters, BaseRows]] = {}
_MADE_LOCK = threading.Lock()
#: At most this many models' rows are kept (the oldest made is dropped first).
MADE_KEPT = 4


def base_rows(regressor: Regressor, base: BaseParameters) -> BaseRows:
    """Base-regressor rows of filtered samples, for :class:`ident.logs.processing.LogProcessor`
    (one per model, :data:`_MADE`)."""
    key = (id(regressor), id(base))
    with _MADE_LOCK:
        if key not in _MADE:
            while len(_MADE) >= MADE_KEPT:
                del _MADE[next(iter(_MADE))]
            _MADE[key] = (regressor, base, BaseRows(regressor, base))
        return _MADE[key][2]


def prefetched(items: Iterator[Block], depth: int = 2) -> Iterator[Block]:
    """The same items, produced by a background thread up to ``depth`` ahead (reading and
    decompressing overlap with processing; exceptions are re-raised here).

    A process allowed one thread (:func:`ident.runtime.threads.count`, e.g. each worker of
    ``ident fit --workers`` with one core) reads in the consuming thread instead: a reader thread
    could only take turns with it on that core, and the hand-overs cost CPU.
    """
    if threads.count() == 1:
        yield from items
        return
    queue: Queue[tuple[bool, Any]] = Queue(maxsize=depth)
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                if stop.is_set():
                    return
                queue.put((True, item))
            queue.put((False, None))
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            queue.put((False, exc))

    worker = threading.Thread(target=produce, name="ident-read", daemon=True)
    worker.start()
    try:
        while True:
            more, item = queue.get()
            if not more:
                if item is not None:
                    raise item
                return
            yield item
    finally:
        stop.set()
        while worker.is_alive():  # unblock a producer waiting on a full queue
            try:
                queue.get_nowait()
            except Empty:
                worker.join(0.01)


@dataclass
class _Fold:
    """A :class:`~ident.estimation.passes.Sink` folding rows into an accumulator."""

    acc: Accumulator

    def add(self, rows: Rows) -> None:
        """Fold ``rows``."""
        self.acc.add(rows.yb, rows.tau, rows.keep, rows.tau_raw)

    def fork(self) -> _Fold:
        """An empty accumulator for pending rows."""
        return _Fold(Accumulator(self.acc.names, self.acc.joints))

    def merge(self, other: Sink) -> None:
        """Fold a fork's rows."""
        assert isinstance(other, _Fold)
        self.acc.merge(other.acc)


def _observe(log: LogSource, processor: LogProcessor, sinks: Sequence[Sink], whole: bool, report: Callable[[], None]) -> None:
    """Feed one log's rows to ``sinks`` (trailing-rest rows wait, see :func:`ident.estimation.passes.observe`)."""
    observe(processor.rows(prefetched(log.blocks(whole))), sinks, report)


@dataclass(frozen=True)
class LogPartial:
    """One log's first pass (:func:`partial_fit`), picklable: its per-joint QR factors, what
    ``fit.json`` records about it, and what a second pass over it needs (:func:`replay_log`).

    Attributes
    ----------
    acc
        The log's QR factors (merge them with :func:`merge`).
    info
        The log's record in ``fit.json`` (path, duration, rate, decimation, notes).
    whole
        Whether the log had to be read whole (a second pass reads it the same way).
    """

    acc: Accumulator
    info: dict[str, Any]
    whole: bool

    @property
    def samples(self) -> int:
        """Used samples."""
        return self.acc.samples

    @property
    def rate(self) -> float:
        """Rate of the used samples (Hz, after decimation)."""
        return float(self.info["rate_hz"] / self.info["decimate"])


def first_pass(log: LogSource, evaluate: BaseRows, base: BaseParameters, settings: Processing, block: int,
                report: Callable[[], None], budget: Budget | None) -> tuple[LogPartial, RowStore | None]:
    """One log's factors, and its rows kept on ``budget`` (if given)."""
    joints = evaluate.regressor.joint_names
    for read_whole in (False, True):
        processor = LogProcessor(settings, evaluate, log.path, block=block)
        mine = Accumulator(base.names, joints)
        store = None if budget is None else RowStore(budget)
        try:
            _observe(log, processor, [_Fold(mine)] + ([store] if store is not None else []), read_whole, report)
            break
        except NotStreamable:  # the log needs reading whole (e.g. samples far out of time order)
            if read_whole:
                raise
            if store is not None:
                store.release()
    info = {"path": log.path, "start_s": float(log.start_s), "duration_s": processor.duration_s, "rate_hz": processor.rate_hz,
            "decimate": processor.decimate, "notes": list(log.notes) + processor.notes}
    return LogPartial(mine, info, read_whole), store


def partial_fit(log: LogSource, rows: BaseRows, base: BaseParameters, settings: Processing, block: int = BLOCK,
                report: Callable[[], None] | None = None) -> LogPartial:
    """Process one log and fold its rows into per-joint QR factors: the first pass of :func:`fit`
    for one log, to run anywhere (e.g. on a Dask worker) and combine with :func:`merge`.

    Parameters
    ----------
    log
        The log, in ``rows``' joint order, torques in SI.
    rows
        The base rows (:func:`base_rows`; build them once per process, they compile C code).
    base
        The base parameters.
    settings
        Signal processing.
    block
        Resampled samples processed at once.
    report
        Called after each processed chunk.

    Raises
    ------
    ident.logs.processing.SignalError
        The log is too short or does not move.
    """
    with threadpool_limits(1, user_api="blas"):
        return first_pass(log, rows, base, settings, block, report or (lambda: None), None)[0]


def partial_fit_keeping(log: LogSource, rows: BaseRows, base: BaseParameters, settings: Processing, budget: Budget,
                        block: int = BLOCK) -> tuple[LogPartial, list[Rows] | None]:
    """:func:`partial_fit`, also keeping the log's used rows for a second pass while they fit
    ``budget`` (``None`` when they do not: the second pass then processes the log again)."""
    with threadpool_limits(1, user_api="blas"):
        partial, store = first_pass(log, rows, base, settings, block, lambda: None, budget)
    return partial, None if budget.exceeded or store is None else store.rows


def merge(partials: Sequence[LogPartial]) -> Accumulator:
    """The QR factors of all logs, merged in the given order (equal to :func:`fit`'s for the logs in that order).

    Raises
    ------
    ValueError
        No partials, or partials of different parameters or joints.
    """
    if not partials:
        raise ValueError("no log partials to merge; give at least one log")
    acc = Accumulator(partials[0].acc.names, partials[0].acc.joints)
    for partial in partials:
        acc.merge(partial.acc)
    return acc


def replay_log(log: LogSource, rows: BaseRows, settings: Processing, partial: LogPartial,
               push: Callable[[Rows], None], block: int = BLOCK) -> None:
    """Process a log again as its first pass did (:func:`partial_fit`), calling ``push`` with its
    used rows in time order (the rows a second pass visits, :mod:`ident.estimation.uncertainty`)."""
    with warnings.catch_warnings():  # the first pass showed them
        warnings.simplefilter("ignore", IdentWarning)
        _observe(log, LogProcessor(settings, rows, log.path, block=block), [Forward(push)], partial.whole, lambda: None)
