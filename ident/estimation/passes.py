"""Passes over a fit's estimation rows after the first: rows kept in memory, or the logs processed again.

The first pass of :func:`ident.estimation.fit.fit` folds the rows into QR factors and forgets them. The
covariances of :mod:`ident.estimation.uncertainty` (HAC, bootstrap) and the robust estimator of
:mod:`ident.estimation.robust` need every row's residual at an estimate known only after that pass, so
they visit the rows again (:class:`Passes`):

* while the rows of all logs take at most :func:`row_budget` bytes (base rows
  ``samples × joints × parameters`` doubles, plus torques and masks: 64 MiB hold, e.g.,
  about 4.5 min of a 1 kHz log of a 7-joint, 64-parameter arm decimated by 40; the budget is
  a quarter of the memory available, at most :data:`ROW_BUDGET`, 2 GiB: about 2.4 h of that
  arm), the first pass keeps them (:class:`RowStore`) and a pass costs no more than
  arithmetic on them;
* beyond it the kept rows are dropped, and each further pass reads and processes the logs
  again exactly as the first pass did (same settings, same rows up to round-off): memory stays
  bounded whatever the logs' length, at the price of one more processing of the logs per pass.

A pass yields the rows that the first pass used, in time order, per log; rows of a stretch that
may turn out to be trailing rest (``tentative``, :mod:`ident.logs.processing`) wait, as in the first
pass, until a later row moves (a :class:`Sink` forks a pending sink and merges it).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, TypeVar

import numpy as np
import psutil
from numpy.typing import NDArray

from ident.logs.processing import Rows

#: The first pass keeps the estimation rows in memory up to this many bytes (over all logs; less
#: when memory is short, :func:`row_budget`).
ROW_BUDGET = 2 * 2**30

T = TypeVar("T")

#: ``replay(push)`` calls ``push`` with one log's used rows in time order (e.g. :meth:`Passes.replay`,
#: :func:`ident.estimation.first_pass.replay_log`).
Replay = Callable[[Callable[[Rows], None]], None]


class Sink(Protocol):
    """Receives a log's rows; rows that may be trailing rest go to a fork, merged once they are not."""

    def add(self, rows: Rows) -> None: ...

    def fork(self) -> Sink: ...

    def merge(self, other: Sink) -> None: ...


def observe(rows: Iterable[Rows], sinks: Sequence[Sink], report: Callable[[], None]) -> None:
    """Feed a log's processed rows to ``sinks``; tentative rows wait in forks until a later row is final."""
    pending = [s.fork() for s in sinks]
    waiting = False
    for chunk in rows:
        if waiting and not chunk.tentative:
            for sink, fork in zip(sinks, pending):
                sink.merge(fork)
            pending, waiting = [s.fork() for s in sinks], False
        for sink in pending if chunk.tentative else sinks:
            sink.add(chunk)
        waiting = waiting or chunk.tentative
        report()


def row_budget(memory: int | None = None) -> int:
    """Bytes of rows a fit's first pass may keep: a quarter of ``memory`` (default: the memory
    available now), at most :data:`ROW_BUDGET`. Only time depends on it (a second pass reads
    kept rows or processes the logs again to the same rows), never a result."""
    if memory is None:
        memory = psutil.virtual_memory().available
    return max(0, min(ROW_BUDGET, memory // 4))


def _size(rows: Rows) -> int:
    """Bytes of ``rows``' arrays."""
    return sum(a.nbytes for a in (rows.index, rows.t, rows.yb, rows.tau, rows.tau_raw, rows.keep))


@dataclass
class Budget:
    """Bytes of rows that may still be kept; once more are offered, every store on it drops its rows."""

    left: int = field(default_factory=row_budget)
    exceeded: bool = False
    stores: list[RowStore] = field(default_factory=list)

    def exceed(self) -> None:
        """Give up keeping rows: free what every store kept."""
        self.exceeded = True
        for store in self.stores:
            store.rows = []
        self.stores = []


@dataclass
class RowStore:
    """Keeps one log's rows within a shared :class:`Budget` (all of them dropped once it is exceeded)."""

    budget: Budget
    rows: list[Rows] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.budget.exceeded:
            self.budget.stores.append(self)

    def add(self, rows: Rows) -> None:
        """Keep ``rows`` if the budget allows."""
        if self.budget.exceeded:
            return
        self.budget.left -= _size(rows)
        if self.budget.left < 0:
            self.budget.exceed()
            return
        self.rows.append(rows)

    def release(self) -> None:
        """Forget the kept rows and give their bytes back to the budget."""
        self.budget.left += sum(_size(rows) for rows in self.rows)
        self.rows = []

    def fork(self) -> RowStore:
        """A store for pending rows, on the same budget."""
        return RowStore(self.budget)

    def merge(self, other: Sink) -> None:
        """Append the rows of a fork."""
        assert isinstance(other, RowStore)
        for rows in other.rows:
            self.add(rows)


@dataclass
class Forward:
    """Passes each final row on to ``push`` (a pass that processes a log again)."""

    push: Callable[[Rows], None]

    def add(self, rows: Rows) -> None:
        """Pass ``rows`` on."""
        self.push(rows)

    def fork(self) -> RowStore:
        """Pending rows wait in memory (a stop in the middle of a log: bounded by the stop's length)."""
        return RowStore(Budget(left=2**62))

    def merge(self, other: Sink) -> None:
        """Pass the pending rows on."""
        assert isinstance(other, RowStore)
        for rows in other.rows:
            self.push(rows)


class LogPasses(Protocol):
    """The per-log passes of one fit after the first, as the fit engine
    (:func:`ident.estimation.engine.second_stage`) uses them: implemented in this process
    (:class:`Passes`) and on Dask workers (:mod:`ident.estimation.dask_fit`), so that the
    estimators and σ methods are written once for both.

    A *work* is a function of one log's :data:`Replay` (e.g.
    :func:`ident.estimation.uncertainty.log_autocovariances`); it must be picklable to run on
    Dask (a module-level function, or a :func:`functools.partial` of one).
    """

    #: Number of logs.
    count: int
    #: Per log, the number of used samples.
    samples: tuple[int, ...]
    #: Per log, the rate of the used samples (Hz, after decimation).
    rates: tuple[float, ...]
    #: Per log, its path (for messages).
    paths: tuple[str, ...]

    @property
    def in_memory(self) -> bool:
        """Whether every pass so far read kept rows (otherwise logs were processed again)."""

    def per_log(self, works: Sequence[Callable[[Replay], T] | None]) -> list[T | None]:
        """``works[i]`` on log ``i``'s rows, for every log given a work (``None``: skipped, its result ``None``)."""

    def summed(self, works: Sequence[Callable[[Replay, NDArray[np.float64] | None], NDArray[np.float64]]]
               ) -> NDArray[np.float64]:
        """``Σ_i works[i]``, each work ``work(replay, total=total)`` adding log ``i``'s part to ``total``
        (``None``: a new array) and returning it. In one process the logs add to one running
        total in order; on Dask each log's part is made apart and the parts are added in the
        logs' order (the two differ by round-off only)."""


@dataclass(frozen=True)
class Passes:
    """The used rows of every log, visited again in time order, in this process (:class:`LogPasses`).

    Parameters
    ----------
    stored
        Per log, the rows kept by the first pass, or ``None`` when they exceeded the budget.
    reprocess
        ``reprocess(log_index, push)`` processes log ``log_index`` again, calling ``push`` with
        its final rows in order (used when ``stored`` is ``None``).
    count
        Number of logs.
    samples
        Per log, the number of used samples (rows of ``(joints, parameters)``).
    rates
        Per log, the rate of the used samples (Hz, after decimation).
    paths
        Per log, its path.
    """

    stored: Sequence[Sequence[Rows]] | None
    reprocess: Callable[[int, Callable[[Rows], None]], None]
    count: int
    samples: tuple[int, ...]
    rates: tuple[float, ...]
    paths: tuple[str, ...]

    @property
    def in_memory(self) -> bool:
        """Whether a pass reads kept rows (otherwise it processes the logs again)."""
        return self.stored is not None

    def replay(self, i: int) -> Replay:
        """``replay(push)``: calls ``push`` with log ``i``'s used rows in time order."""
        def run(push: Callable[[Rows], None]) -> None:
            if self.stored is not None:
                for rows in self.stored[i]:
                    push(rows)
            else:
                self.reprocess(i, push)

        return run

    def per_log(self, works: Sequence[Callable[[Replay], T] | None]) -> list[T | None]:
        """``works[i]`` called with log ``i``'s :meth:`replay`, for every log given a work; the results in order."""
        return [None if work is None else work(self.replay(i)) for i, work in enumerate(works)]

    def summed(self, works: Sequence[Callable[[Replay, NDArray[np.float64] | None], NDArray[np.float64]]]
               ) -> NDArray[np.float64]:
        """Every log's part added to one running total, log by log (:meth:`LogPasses.summed`)."""
        total = None
        for i, work in enumerate(works):
            total = work(self.replay(i), total=total)
        if total is None:
            raise ValueError("no logs to sum over")
        return total
