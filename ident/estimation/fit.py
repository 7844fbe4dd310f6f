"""Identification of base parameters from processed joint logs: ``ident fit``.

:func:`fit` takes one or more logs (time, positions, optional velocities, joint torques), in
memory (:class:`LogData`) or read block by block from files, processes each block by block
with :class:`ident.logs.processing.LogProcessor` (resampling, filtering, differentiation, base
regressor, parallel filter, decimation), folds the rows into per-joint QR factors
(:class:`ident.estimation.least_squares.Accumulator`) and solves by OLS or WLS: memory stays bounded whatever
the logs' length. The covariance is then computed by the chosen method of
:mod:`ident.estimation.uncertainty` and ``--estimator irls`` reweights by :mod:`ident.estimation.robust`; both visit the
used rows again (:mod:`ident.estimation.passes`: kept in memory up to 64 MiB, else the logs processed
again). The result is a frozen :class:`FitResult` that serialises to ``ident.fit/1``
JSON.

The pieces run log by log anywhere (another process, a Dask worker: :mod:`ident.estimation.dask_fit`):
:func:`partial_fit` gives one log's picklable :class:`LogPartial`, :func:`merge` combines them in
the logs' order into the factors :func:`fit` would have, :func:`estimate` solves them and
:func:`replay_log` visits a log's rows again for the per-log sums of :mod:`ident.estimation.uncertainty`.
"""

from __future__ import annotations

import dataclasses
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from queue import Empty, Queue
from typing import TYPE_CHECKING, Any, Protocol

import casadi as cs
import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from ident import defaults
from ident.runtime import threads
from ident.dynamics.base import BaseParameters
from ident.errors import IdentifiabilityError, IdentWarning
from ident.estimation.least_squares import (
    Accumulator,
    Estimate,
    relative_std,
    solve,
    unweighted_condition,
)
from ident.runtime.compiled import BatchFunction
from ident.files.outputs import json_text
from ident.estimation.inputs import recorded_processing
from ident.dynamics.regressor import Regressor
from ident.logs import NotStreamable
from ident.estimation.passes import Budget, Forward, Passes, RowStore, Sink, observe
from ident.estimation.robust import Reweighting, irls
from ident.logs.processing import BLOCK, Block, LogProcessor, Processing, Rows
from ident.estimation.uncertainty import JointWeights, Uncertainty, UncertaintySettings, covariance

if TYPE_CHECKING:
    from ident.estimation.physical import PhysicalOptions

SCHEMA = "ident.fit/1"


@dataclass(frozen=True)
class LogData:
    """One log's signals in memory, in model joint order, joint torques already in SI units."""

    path: str
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64] | None
    tau: NDArray[np.float64]
    notes: tuple[str, ...] = ()

    def blocks(self, whole: bool = False, size: int = BLOCK) -> Iterator[Block]:
        """The samples in blocks of ``size``."""
        for s in range(0, len(self.t), size):
            sl = slice(s, s + size)
            yield Block(self.t[sl], self.q[sl], None if self.dq is None else self.dq[sl], self.tau[sl])

    def read_fraction(self) -> float:
        """In memory: all of it."""
        return 1.0


@dataclass(frozen=True)
class Parameter:
    """One identified base parameter."""

    name: str
    value: float
    std: float
    rsd_percent: float
    nominal: float
    unit: str
    expression: str


@dataclass(frozen=True)
class StandardParameter:
    """One standard parameter of a physically consistent fit (``standard_parameters`` in fit.json)."""

    name: str
    value: float
    nominal: float
    unit: str


@dataclass(frozen=True)
class FitResult:
    """Frozen result of a fit (see :func:`fit`); ``to_json``/``from_json`` round-trip it."""

    parameters: tuple[Parameter, ...]
    covariance: NDArray[np.float64]
    cond: float
    samples: int
    estimator: str
    joints: tuple[str, ...]
    residual_rms: dict[str, float]
    relative_error_percent: float
    relative_error_unfiltered_percent: float
    weights: dict[str, float]
    processing: dict[str, Any]
    model: dict[str, Any]
    logs: tuple[dict[str, Any], ...]
    success: bool = True
    message: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    standard_parameters: tuple[StandardParameter, ...] = ()
    physical: dict[str, Any] | None = None
    uncertainty: dict[str, Any] = field(default_factory=lambda: {"method": "classical"})
    robust: dict[str, Any] = field(default_factory=dict)
    compute: dict[str, Any] = field(default_factory=lambda: {"engine": "serial"})
    cond_unweighted: float | None = None

    @property
    def names(self) -> tuple[str, ...]:
        """Base parameter names."""
        return tuple(p.name for p in self.parameters)

    @property
    def values(self) -> NDArray[np.float64]:
        """Identified values."""
        return np.array([p.value for p in self.parameters])

    @property
    def std(self) -> NDArray[np.float64]:
        """Standard deviations."""
        return np.array([p.std for p in self.parameters])

    def to_dict(self) -> dict[str, Any]:
        """The ``ident.fit/1`` document."""
        return {
            "schema": SCHEMA,
            "success": self.success,
            "message": self.message,
            "estimator": self.estimator,
            "cond": self.cond,
            **({"cond_unweighted": self.cond_unweighted} if self.cond_unweighted is not None else {}),
            "samples": self.samples,
            "joints": list(self.joints),
            "residual_rms": self.residual_rms,
            "relative_error_percent": self.relative_error_percent,
            "relative_error_unfiltered_percent": self.relative_error_unfiltered_percent,
            "weights": self.weights,
            "parameters": [
                {"name": p.name, "value": p.value, "std": p.std, "rsd_percent": p.rsd_percent,
                 "nominal": p.nominal, "unit": p.unit, "expression": p.expression}
                for p in self.parameters
            ],
            "covariance": self.covariance.tolist(),
            "uncertainty": self.uncertainty,
            **({"robust": self.robust} if self.robust else {}),
            "compute": self.compute,
            "processing": self.processing,
            "model": self.model,
            "logs": list(self.logs),
            **({"extra": self.extra} if self.extra else {}),
            **({"standard_parameters": [dataclasses.asdict(p) for p in self.standard_parameters],
                "physical": self.physical} if self.physical is not None else {}),
        }

    def to_json(self) -> str:
        """``ident.fit/1`` JSON text (non-finite numbers as ``null``)."""
        return json_text(self.to_dict())

    def with_model(self, model: dict[str, Any]) -> FitResult:
        """The same result recording ``model`` (e.g. with paths relative to where it is written)."""
        return dataclasses.replace(self, model=dict(model))

    @classmethod
    def from_dict(cls, doc: Any) -> FitResult:
        """Rebuild a result from an ``ident.fit/1`` document (``null`` numbers read as NaN,
        a ``null`` σ % as infinite). The numbers a fit always writes finite (identified and
        nominal values, the sample count) must be finite, and the
        ``processing`` settings valid (:func:`ident.estimation.inputs.recorded_processing`): what reads
        them (validate, torque, size, report, export) would otherwise give NaN torques or metrics.

        Raises
        ------
        ValueError
            Not an ``ident.fit/1`` document, or a field is missing or malformed (the message
            names the field, e.g. ``parameters[3].value``).
        """
        if not isinstance(doc, dict):
            raise ValueError(f"expected an {SCHEMA} document (a JSON object), got a JSON {_json_kind(doc)}; "
                             "give a file written by 'ident fit --out'")
        if doc.get("schema") != SCHEMA:
            raise ValueError(f"schema is {doc.get('schema')!r}; expected {SCHEMA!r} (a file written by 'ident fit')")
        rd = _Reader(doc)
        params = []
        for i, raw in enumerate(rd.get("parameters", list)):
            p = _Reader(raw, f"parameters[{i}]")
            rsd = p.number("rsd_percent", null=float("inf"))
            params.append(Parameter(p.get("name", str), p.number("value", finite=True), p.number("std"), rsd,
                                    p.number("nominal", finite=True), p.get("unit", str), p.get("expression", str)))
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise ValueError(f"parameters: names repeat ({sorted({n for n in names if names.count(n) > 1})})")
        covariance = rd.matrix("covariance", len(params))
        physical = _physical_record(rd.get("physical", dict)) if "physical" in doc else None
        uncertainty = rd.get("uncertainty", dict) if "uncertainty" in doc else {"method": "classical"}  # older files
        if not isinstance(uncertainty.get("method"), str):
            raise ValueError("uncertainty.method: expected a string such as 'hac'")
        standard = []
        for i, raw in enumerate(rd.get("standard_parameters", list) if physical is not None else []):
            p = _Reader(raw, f"standard_parameters[{i}]")
            standard.append(StandardParameter(p.get("name", str), p.number("value", finite=True), p.number("nominal", finite=True),
                                              p.get("unit", str)))
        standard_names = [p.name for p in standard]
        if len(set(standard_names)) != len(standard_names):
            raise ValueError(f"standard_parameters: names repeat "
                             f"({sorted({n for n in standard_names if standard_names.count(n) > 1})})")
        processing = rd.get("processing", dict)
        try:
            recorded_processing(processing)
        except ValueError as exc:
            raise ValueError(f"processing: {exc}") from None
        return cls(
            tuple(params), covariance, rd.number("cond"), int(rd.number("samples", finite=True)),
            rd.get("estimator", str),
            tuple(rd.get("joints", list)), rd.numbers("residual_rms"), rd.number("relative_error_percent"),
            rd.number("relative_error_unfiltered_percent") if "relative_error_unfiltered_percent" in doc else float("nan"),
            rd.numbers("weights"), processing, rd.get("model", dict), tuple(rd.get("logs", list)),
            rd.get("success", bool), rd.get("message", str), dict(doc.get("extra") or {}), tuple(standard), physical,
            uncertainty=dict(uncertainty), robust=rd.get("robust", dict) if "robust" in doc else {},
            compute=rd.get("compute", dict) if "compute" in doc else {"engine": "serial"},  # older files: serial
            cond_unweighted=rd.number("cond_unweighted") if "cond_unweighted" in doc else None,  # older files: not recorded
        )


def _physical_record(raw: dict[str, Any]) -> dict[str, Any]:
    """The ``physical`` record of a fit.json, its fields checked (:mod:`ident.estimation.physical`)."""
    rd = _Reader(raw, "physical")
    for key in ("solver", "status", "prior", "reference_estimator"):
        rd.get(key, str)
    for key in ("prior_weight", "residual_increase_percent"):
        rd.number(key)
    if not all(isinstance(c, str) for c in rd.get("active_constraints", list)):
        raise ValueError("physical.active_constraints: expected a JSON array of strings")
    return {**raw, "min_pseudo_inertia_eigenvalue": rd.numbers("min_pseudo_inertia_eigenvalue")}


class _Reader:
    """Typed reads of one object of a JSON document; errors name the field."""

    def __init__(self, data: Any, where: str = "") -> None:
        if not isinstance(data, dict):
            raise ValueError(f"{where or 'document'}: expected a JSON object, got a JSON {_json_kind(data)}")
        self.data, self.where = data, where

    def _path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def get(self, key: str, kind: type) -> Any:
        """A field of JSON type ``kind`` (``str``, ``bool``, ``list``, ``dict``)."""
        if key not in self.data:
            raise ValueError(f"{self._path(key)}: missing; the file is not a complete {SCHEMA} document")
        value = self.data[key]
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise ValueError(f"{self._path(key)}: expected a JSON {_json_kind(kind())}, got {_json_kind(value)}")
        return value

    def number(self, key: str, null: float = float("nan"), finite: bool = False) -> float:
        """A number; ``null`` reads as ``null`` (NaN by default); with ``finite``, ``null`` and non-finite numbers are refused."""
        if key not in self.data:
            raise ValueError(f"{self._path(key)}: missing; the file is not a complete {SCHEMA} document")
        value = _to_float(self.data[key], self._path(key), null)
        if finite and not np.isfinite(value):
            raise ValueError(f"{self._path(key)}: {'null' if self.data[key] is None else value} where 'ident fit' writes "
                             "a finite number; the file was edited or damaged: fit again (ident fit --out)")
        return value

    def numbers(self, key: str) -> dict[str, float]:
        """An object of numbers, e.g. ``{"A1": 0.3}``."""
        return {str(k): _to_float(v, f"{self._path(key)}.{k}") for k, v in self.get(key, dict).items()}

    def matrix(self, key: str, n: int) -> NDArray[np.float64]:
        """An ``n x n`` list of lists of numbers."""
        rows = self.get(key, list)
        if len(rows) != n or not all(isinstance(r, list) and len(r) == n for r in rows):
            raise ValueError(f"{self._path(key)}: expected {n} rows of {n} numbers (one per parameter)")
        return np.array([[_to_float(v, f"{self._path(key)}[{i}][{j}]") for j, v in enumerate(r)]
                         for i, r in enumerate(rows)], dtype=float).reshape(n, n)


def _to_float(value: Any, where: str, null: float = float("nan")) -> float:
    if value is None:
        return null
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: expected a number, got {_json_kind(value)} {str(value)[:40]!r}")
    return float(value)


def _json_kind(value: Any) -> str:
    names = {dict: "object", list: "array", str: "string", bool: "boolean", int: "number", float: "number"}
    return "null" if value is None else names.get(type(value), type(value).__name__)


class LogSource(Protocol):
    """A log read block by block (e.g. :class:`ident.estimation.inputs.LogFile`); :class:`LogData` is one too.

    ``notes`` and ``path`` describe it; ``notes`` is complete once ``blocks`` is exhausted.
    ``read_fraction`` tells how much of it was read so far (for progress reports).
    """

    path: str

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


def base_rows(regressor: Regressor, base: BaseParameters) -> BaseRows:
    """Base-regressor rows of filtered samples, for :class:`ident.logs.processing.LogProcessor`."""
    return BaseRows(regressor, base)


def prefetched(items: Iterator[Block], depth: int = 2) -> Iterator[Block]:
    """The same items, produced by a background thread up to ``depth`` ahead (reading and
    decompressing overlap with processing; exceptions are re-raised here).

    A process allowed one thread (:func:`ident.runtime.threads.count`, e.g. each worker of
    ``ident fit --workers`` with one core) reads in the consuming thread instead: a reader thread
    could only take turns with it on that core, and the hand-overs cost CPU (about 0.2 s per
    ten-minute 1 kHz log measured, 10 %).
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


def fit(
    regressor: Regressor,
    base: BaseParameters,
    logs: Sequence[LogSource],
    settings: Processing,
    estimator: str = "ols",
    model_info: dict[str, Any] | None = None,
    progress: Progress | None = None,
    block: int = BLOCK,
    physical: PhysicalOptions | None = None,
    uncertainty: UncertaintySettings | None = None,
) -> FitResult:
    """Identify the base parameters from logs.

    Parameters
    ----------
    regressor, base
        The model's regressor and its base parameters (the columns to estimate).
    logs
        Logs in the regressor's joint order, torques in SI: :class:`LogData` in memory, or
        sources read block by block (memory stays bounded whatever their length).
    settings
        Signal processing (recorded in the result).
    estimator
        ``"ols"``, ``"wls"``, ``"physical"`` (physically consistent standard parameters,
        :mod:`ident.estimation.physical`, with WLS weights and WLS as the reference fit) or ``"irls"``
        (outlier-robust, :mod:`ident.estimation.robust`).
    model_info
        What to record about the model (path, hash, drive terms).
    progress
        Called with the fraction done and a message as the logs are processed.
    block
        Resampled samples processed at once.
    physical
        Prior weight, bounds and solver of ``"physical"`` (default: no prior, no bounds).
    uncertainty
        How the covariance is computed (:mod:`ident.estimation.uncertainty`; default: the default method);
        for ``"physical"``, that of the reference WLS fit.

    Raises
    ------
    ident.errors.IdentifiabilityError
        The data do not excite every base parameter (the message names them).
    ident.logs.processing.SignalError
        A log is too short or does not move.
    ident.estimation.physical.PhysicalFitError
        ``"physical"``: bad bounds or prior, or the solver failed.
    """
    if estimator not in defaults.ESTIMATORS:
        raise ValueError(f"estimator {estimator!r}: choose one of {', '.join(defaults.ESTIMATORS)}")
    with threadpool_limits(1, user_api="blas"):  # its threads only spin on these small QR factors
        return _fit(regressor, base, logs, settings, estimator, model_info, progress, block, physical,
                    uncertainty or UncertaintySettings())


#: A joint that keeps fewer rows than this share of the samples is named when the fit fails.
_STARVED = 0.2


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


def _first_pass(log: LogSource, evaluate: BaseRows, base: BaseParameters, settings: Processing, block: int,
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
    info = {"path": log.path, "duration_s": processor.duration_s, "rate_hz": processor.rate_hz,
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
        return _first_pass(log, rows, base, settings, block, report or (lambda: None), None)[0]


def partial_fit_keeping(log: LogSource, rows: BaseRows, base: BaseParameters, settings: Processing, budget: Budget,
                        block: int = BLOCK) -> tuple[LogPartial, list[Rows] | None]:
    """:func:`partial_fit`, also keeping the log's used rows for a second pass while they fit
    ``budget`` (``None`` when they do not: the second pass then processes the log again)."""
    with threadpool_limits(1, user_api="blas"):
        partial, store = _first_pass(log, rows, base, settings, block, lambda: None, budget)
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


def estimate(acc: Accumulator, settings: Processing, estimator: str) -> Estimate:
    """The OLS or WLS estimate of merged factors (WLS for ``"physical"``, OLS for ``"irls"``' start).

    Raises
    ------
    ident.errors.IdentifiabilityError
        The data do not excite every base parameter (names the joints ``--min-speed`` starved).
    """
    try:
        return solve(acc, {"physical": "wls", "irls": "ols"}.get(estimator, estimator))
    except IdentifiabilityError as exc:
        starved = [f"{name} ({100 * f.rows / max(acc.samples, 1):.0f} % of its rows kept)"
                   for name, f in zip(acc.joints, acc.factors) if f.rows < _STARVED * acc.samples]
        if settings.min_speed > 0 and starved:
            raise IdentifiabilityError(f"{exc}; --min-speed {settings.min_speed:g} excluded most rows of slow joints: "
                                       f"{', '.join(starved)}; lower it (0 keeps every row) or move them faster") from None
        raise


def _fit(regressor: Regressor, base: BaseParameters, logs: Sequence[LogSource], settings: Processing,
         estimator: str, model_info: dict[str, Any] | None, progress: Progress | None, block: int,
         physical: PhysicalOptions | None, uncertainty: UncertaintySettings) -> FitResult:
    evaluate = base_rows(regressor, base)
    replay = estimator == "irls" or uncertainty.method != "classical"
    budget = Budget()
    partials, stores = [], []
    for i, log in enumerate(logs):
        def report(i: int = i, log: LogSource = log) -> None:
            if progress is not None:
                progress((i + min(log.read_fraction(), 1.0)) / len(logs), f"fitting {log.path}")

        partial, store = _first_pass(log, evaluate, base, settings, block, report, budget if replay else None)
        partials.append(partial)
        stores.append(store)
    acc = merge(partials)
    if progress is not None:
        progress(1.0, "estimating")
    est = estimate(acc, settings, estimator)

    def reprocess(i: int, push: Callable[[Rows], None]) -> None:
        replay_log(logs[i], evaluate, settings, partials[i], push, block)

    passes = Passes(None if budget.exceeded or not replay else [s.rows for s in stores], reprocess, len(logs),
                    tuple(p.samples for p in partials), tuple(p.rate for p in partials), regressor.dof)
    weights, robust = JointWeights(np.array([est.weights[j] for j in acc.joints])), {}
    if estimator == "irls":
        fitted = irls(acc, Reweighting(passes.per_log, passes.count, acc.names, acc.joints, lambda: passes.in_memory), est)
        est, weights, robust = fitted.estimate, fitted.weights, fitted.details
    unc = covariance(uncertainty, est.covariance, passes, est.values, est.r_inv, weights,
                     sum(f.rows for f in acc.factors), tuple(p.info["path"] for p in partials))
    if replay:
        unc = Uncertainty(unc.covariance, {**unc.details, "rows_in_memory": passes.in_memory})
    return result(regressor, base, settings, estimator, acc, est, unc, partials, model_info, progress, physical,
                  robust, {"engine": "serial"})


def result(regressor: Regressor, base: BaseParameters, settings: Processing, estimator: str, acc: Accumulator,
           est: Estimate, unc: Uncertainty, partials: Sequence[LogPartial], model_info: dict[str, Any] | None,
           progress: Progress | None, physical: PhysicalOptions | None, robust: dict[str, Any],
           compute: dict[str, Any]) -> FitResult:
    """The :class:`FitResult` of an estimate and its covariance (``"physical"``: solved here from ``acc``).

    Raises
    ------
    ident.estimation.physical.PhysicalFitError
        ``"physical"``: bad bounds or prior, or the solver failed.
    """
    standard: tuple[StandardParameter, ...] = ()
    record = None
    if estimator == "physical":
        from ident.estimation.physical import solve_physical

        if progress is not None:
            progress(1.0, "solving the physically consistent fit")
        solution = solve_physical(acc, est, regressor.columns, base, physical)
        est, record = solution.estimate, solution.record
        standard = tuple(StandardParameter(c.name, float(v), c.nominal, c.unit)
                         for c, v in zip(regressor.columns, solution.standard))
    std = np.sqrt(np.diag(unc.covariance))
    rsd = relative_std(std, est.values)
    nominal = base.nominal_beta(regressor.nominal)
    params = tuple(
        Parameter(name, float(est.values[i]), float(std[i]), float(rsd[i]), float(nominal[i]),
                  base.units[i], base.expression(i))
        for i, name in enumerate(base.names)
    )
    return FitResult(
        params, unc.covariance, est.cond, est.samples, est.estimator, regressor.joint_names, est.residual_rms,
        est.relative_error_percent, est.relative_error_unfiltered_percent, est.weights, settings.to_dict(), dict(model_info or {}),
        tuple(p.info for p in partials),
        True, f"identified {len(params)} base parameters from {est.samples} samples", {}, standard, record,
        uncertainty=unc.details, robust=robust, compute=dict(compute), cond_unweighted=unweighted_condition(acc),
    )
