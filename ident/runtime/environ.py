"""The environment worker processes start with, written once for every parallel engine.

ident runs work in parallel three ways: its own thread pools (:mod:`ident.runtime.threads`),
a pool of spawned processes (:mod:`ident.runtime.processes`, the starts of ``ident design``) and
Dask worker processes (:mod:`ident.estimation.dask_fit`, used by ``ident fit --workers`` and
``ident fleet``). Worker processes share the machine's cores, so each one's BLAS library runs
single-threaded (its threads would only spin next to the other workers) and, when given, ident's
own pools get the worker's share of the cores: :func:`worker_environ` says what a worker
process inherits, :func:`environ` sets it around the start of the workers, and
:func:`single_threaded_blas` limits a BLAS library that is already loaded.

BLAS libraries read their thread count when they load, which in a spawned process is while it
imports numpy, before any initializer runs: the variables must be in the environment the
process starts with, not only set by :func:`single_threaded_blas` afterwards.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager

from threadpoolctl import threadpool_limits

from ident.runtime import threads

#: Environment variables that set the thread count of BLAS and OpenMP libraries when they load.
BLAS_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def worker_environ(pool_threads: int | None = None) -> dict[str, str]:
    """What a worker process inherits: single-threaded BLAS and, when ``pool_threads`` is given,
    that many threads for ident's own pools (:data:`ident.runtime.threads.ENV`)."""
    values = {name: "1" for name in BLAS_VARIABLES}
    if pool_threads is not None:
        values[threads.ENV] = str(max(1, pool_threads))
    return values


def single_threaded_blas() -> None:
    """Limit the BLAS libraries loaded in this process to one thread (a worker initializer)."""
    threadpool_limits(1)


@contextmanager
def environ(values: Mapping[str, str] | None = None, restore: Iterable[str] = ()) -> Iterator[None]:
    """Set ``values`` in the environment; on exit put them, and the variables named in ``restore``
    (which something else may set meanwhile), back as they were (unset if they were unset)."""
    values = dict(values or {})
    saved = {name: os.environ.get(name) for name in {*values, *restore}}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
