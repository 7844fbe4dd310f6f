"""``ident fleet --workers N`` / ``--scheduler ADDRESS``: one Dask task per robot and date.

Each task is :func:`ident.fleet.runs.run_task` (it reads the files, fits, and returns the document;
workers write nothing, so they may run elsewhere, seeing the same paths). The outcomes come
back in the order they finish and are written by the client at once (:func:`ident.fleet.command.run`).
A worker that dies is replaced by its nanny and the scheduler runs its task again elsewhere;
a task that Dask itself gives up on (e.g. its worker died several times) becomes that row's
one-line failure while the others go on.

Importing this module imports ``dask.distributed``; the serial path never does.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from dask.distributed import Client, as_completed

from ident.estimation.options import FitOptions
from ident.fleet.runs import Outcome, Task, one_line, run_task


def outcomes(client: Client, tasks: Sequence[Task], options: FitOptions) -> Iterator[Outcome]:
    """Submit one task per row (in the manifest's order) and yield their outcomes as they finish."""
    futures = {client.submit(run_task, task, options, pure=False): task for task in tasks}
    for future in as_completed(futures):
        task = futures.pop(future)
        try:
            outcome = future.result()
        except Exception as exc:  # noqa: BLE001 - Dask's own failure of one task (e.g. KilledWorker)
            outcome = Outcome(task.entry, task.path, None, f"Dask: {one_line(exc)}", 0.0)
        future.release()
        yield outcome
