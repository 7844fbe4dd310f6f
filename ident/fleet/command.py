"""``ident fleet`` as functions: plan the fits of a manifest, run them with progress, report.

:func:`plan_fleet` reads the manifest, checks the outputs and finds the rows whose fit is up to
date; :meth:`FleetRun.fit` fits the others (here or on a Dask client) and yields a
:class:`FitProgress` per finished row (with the time left, estimated from the mean time per row
so far); :meth:`FleetRun.report` assembles one :class:`~ident.fleet.report.Row` per manifest row
and writes the fleet report. :func:`fit_fleet` does all three (``ident.fit_fleet``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ident.defaults import FLEET_K
from ident.estimation.options import FitOptions
from ident.estimation.run import check_cluster
from ident.files.outputs import check_outputs
from ident.fleet.report import Row, fleet_document, write_report
from ident.fleet.runs import Entry, Outcome, Task, plan, prepare_models, prepare_output, read_manifest, run_task, save
from ident.models.model_file import model_inputs
from ident.reports.tables import Shown, outliers_table
from ident.runtime.limits import local_workers
from ident.runtime.progress import Status, quiet
from ident.use.fit_file import read_fit

if TYPE_CHECKING:
    from dask.distributed import Client


def run(tasks: Sequence[Task], options: FitOptions, client: Client | None = None) -> Iterator[Outcome]:
    """Fit the tasks, here one after the other or on ``client``'s Dask workers (one task per row),
    and yield each outcome once its fit is written (:func:`ident.fleet.runs.save`), in the order they finish."""
    if client is None:
        results: Iterator[Outcome] = (run_task(task, options) for task in tasks)
    else:
        from ident.fleet.dask import outcomes

        results = outcomes(client, tasks, options)
    for outcome in results:
        save(outcome)
        yield outcome


@dataclass(frozen=True)
class FitProgress:
    """One row fitted (or failed) during :meth:`FleetRun.fit`."""

    done: int
    total: int
    outcome: Outcome
    failures: int
    elapsed: float

    @property
    def eta(self) -> float:
        """Seconds left: the mean time per row so far times the rows still to fit."""
        return self.elapsed / self.done * (self.total - self.done)

    def line(self) -> str:
        """``[done/total] robot date: fitted in N s · F failed · E s, ETA T s``."""
        o = self.outcome
        what = f"failed: {o.error}" if o.error else f"fitted in {o.seconds:.1f} s"
        return (f"[{self.done}/{self.total}] {o.entry.robot} {o.entry.date or ''}: {what}"
                f" · {self.failures} failed · {self.elapsed:.0f} s, ETA {self.eta:.0f} s")

    def warnings(self) -> list[str]:
        """The library's warnings during this row's fit, each prefixed with the row's folder."""
        return [f"{self.outcome.entry.folder}: {message}" for message in self.outcome.warnings]


@dataclass(frozen=True)
class FleetReport:
    """The fleet report (``ident.fleet/1`` document) after a run, written to the output directory."""

    document: dict[str, Any]
    out: Path
    rows: int

    def to_dict(self) -> dict[str, Any]:
        """The ``ident.fleet/1`` document (also ``fleet.json``)."""
        return self.document

    def tables(self) -> list[Shown]:
        """What ``ident fleet`` prints: the outliers (:func:`ident.reports.tables.outliers_table`)."""
        return [outliers_table(self.document)]

    def written(self) -> str:
        """The line naming the files written."""
        plots = sum(len(g["parameters"]) for g in self.document["groups"])
        return f"wrote {self.out / 'fleet.json'}, fleet.md, fleet.html and {plots} plots"

    def failures(self) -> str | None:
        """The one-line error of the rows that failed (``None``: none)."""
        failed = self.document["failed"]
        if not failed:
            return None
        return (f"{len(failed)} of {self.rows} fits failed: "
                + ", ".join(f"{f['robot']} {f['date'] or ''}".strip() for f in failed))


@dataclass
class FleetRun:
    """A fleet's planned fits: the manifest's rows, those to fit and those up to date."""

    manifest: Path
    out: Path
    options: FitOptions
    k: float
    entries: tuple[Entry, ...]
    todo: list[Task]
    kept: list[Entry]
    workers: int | None = None
    scheduler: str | None = None
    outcomes: dict[str, Outcome] = field(default_factory=dict)

    @property
    def distributed(self) -> bool:
        """Whether the rows to fit go to Dask workers (local ones or a cluster's)."""
        return bool(self.todo) and (self.workers is not None or self.scheduler is not None)

    def summary(self) -> str:
        """``N fits: K up to date, M to fit`` and where they are fitted."""
        where = "" if not self.distributed else (
            f" on {self.workers} local Dask workers" if self.scheduler is None else f" on the Dask cluster at {self.scheduler}")
        return f"{len(self.entries)} fits: {len(self.kept)} up to date, {len(self.todo)} to fit{where}"

    def prepare_models(self) -> None:
        """Build the models of the rows to fit here, before local Dask workers fork (they start with them)."""
        prepare_models(self.todo, self.options)

    def fit(self, client: Client | None = None) -> Iterator[FitProgress]:
        """Fit the rows to fit, here or on ``client``'s workers, yielding each as it finishes."""
        start, failures = time.monotonic(), 0
        for done, outcome in enumerate(run(self.todo, self.options, client), start=1):
            self.outcomes[outcome.entry.folder] = outcome
            failures += outcome.error is not None
            yield FitProgress(done, len(self.todo), outcome, failures, time.monotonic() - start)

    def fit_all(self, scheduler_timeout: float = 10.0, status: Status = quiet) -> Iterator[FitProgress]:
        """:meth:`fit` here, or on Dask: the models built before local workers fork (they start
        with them), then a client of the local cluster or of :attr:`scheduler`, closed when the
        iteration ends however it ends (close the iterator: ``contextlib.closing``).

        Raises
        ------
        ident.estimation.dask_fit.ClusterError
            The scheduler does not answer within ``scheduler_timeout`` seconds.
        """
        if not self.distributed:
            yield from self.fit()
            return
        from ident.estimation.dask_fit import connect

        with status("building the models"):
            self.prepare_models()
        with ExitStack() as stack:
            if self.scheduler is None:  # no status: its thread must not run while the local workers fork
                client = stack.enter_context(connect(self.workers, tasks=len(self.todo)))
            else:
                with status(f"connecting to {self.scheduler}"):
                    client = stack.enter_context(connect(scheduler=self.scheduler, timeout=scheduler_timeout))
            yield from self.fit(client)

    def report(self) -> FleetReport:
        """One row per manifest row (fitted, up to date or failed) and the fleet report, written.

        Raises
        ------
        ValueError
            A fit file of a row cannot be read (:func:`ident.use.fit_file.read_fit`).
        """
        rows = []
        for e in self.entries:
            o = self.outcomes.get(e.folder)
            status = "up to date" if o is None else ("failed" if o.error else "fitted")
            result = None if status == "failed" else read_fit(self.out / e.folder / "fit.json")
            rows.append(Row(e.robot, e.date, e.label, f"{e.folder}/fit.json", status, result, o and o.error,
                            o and o.seconds, o.warnings if o else ()))
        doc = fleet_document(rows, self.k, str(self.manifest), self.options.to_dict())
        write_report(self.out, doc)
        return FleetReport(doc, self.out, len(self.entries))


def plan_fleet(manifest: str | Path, out: str | Path, options: FitOptions | None = None, *, k: float = FLEET_K,
               redo: bool = False, rehash: bool = False, workers: int | None = None, scheduler: str | None = None,
               scheduler_timeout: float = 10.0, status: Status = quiet) -> FleetRun:
    """Read a manifest, check the outputs and find the rows whose fit is up to date.

    Parameters
    ----------
    manifest
        CSV or YAML file: per row a robot id, its model file, its logs, optionally a date and a label.
    out
        Directory of the fits (``<robot>/<date>/fit.json``) and the fleet report.
    options
        The fit's options (default: ``ident fit``'s).
    k
        Outlier threshold of the report.
    redo, rehash
        Fit every row again; read every input again to compare its sha256.
    workers, scheduler, scheduler_timeout
        Where the rows will be fitted: on a local Dask cluster of ``workers`` processes (lowered
        to one per core, per row to fit and per share of the memory, with a warning), or on the
        cluster at ``scheduler``, waiting this many seconds for it to answer
        (:func:`ident.estimation.run.check_cluster`).
    status
        Shown while the inputs are compared with the fits already made.

    Raises
    ------
    ValueError, OSError
        A bad threshold, cluster options that do not go together, a bad manifest or output
        directory, in one line.
    """
    check_cluster(workers, scheduler, scheduler_timeout)
    if not (math.isfinite(k) and k > 0):
        raise ValueError(f"--k {k:g}: the outlier threshold must be a finite number > 0 (e.g. {FLEET_K:g})")
    manifest, out, options = Path(manifest), Path(out), options or FitOptions()
    entries = read_manifest(manifest)
    models = {file for model in dict.fromkeys(e.model for e in entries) for file in model_inputs(Path(model))}
    inputs = [manifest, *models, *(Path(log) for e in entries for log in e.logs)]
    check_outputs([out / e.folder / "fit.json" for e in entries]
                  + [out / name for name in ("fleet.json", "fleet.md", "fleet.html")], inputs, True)
    prepare_output(out, manifest)
    with status("comparing the inputs with the fits already made"):
        todo, kept = plan(entries, out, options, redo, rehash)
    if todo and workers is not None:  # the count FleetRun.summary names (connect() then keeps it)
        workers = local_workers("--workers", workers, len(todo), "rows to fit")
    return FleetRun(manifest, out, options, k, entries, todo, kept, workers, scheduler)


def fit_fleet(manifest: str | Path, out: str | Path, options: FitOptions | None = None, *, k: float = FLEET_K,
              workers: int | None = None, scheduler: str | None = None, scheduler_timeout: float = 10.0,
              redo: bool = False, rehash: bool = False,
              progress: Callable[[FitProgress], None] | None = None) -> FleetReport:
    """Fit a fleet from a manifest, one fit per robot and date (resumable), and write its report (``ident fleet``).

    Parameters
    ----------
    manifest, out, options, k, redo, rehash
        See :func:`plan_fleet`.
    workers, scheduler, scheduler_timeout
        Fit on a local Dask cluster of ``workers`` processes, or on the cluster at ``scheduler``.
    progress
        Called with each row once fitted.

    Returns
    -------
    FleetReport
        Rows that failed are in its document's ``failed`` (:meth:`FleetReport.failures`).
    """
    fleet = plan_fleet(manifest, out, options, k=k, redo=redo, rehash=rehash, workers=workers, scheduler=scheduler,
                       scheduler_timeout=scheduler_timeout)
    with closing(fleet.fit_all(scheduler_timeout)) as steps:
        for step in steps:
            if progress is not None:
                progress(step)
    return fleet.report()
