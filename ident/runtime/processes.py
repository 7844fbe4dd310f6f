"""A pool of fresh worker processes, and pickles of objects that hold CasADi expressions.

:func:`spawn_pool` starts workers as fresh interpreters (``spawn``: the same on every
platform, and safe from a process that runs threads), with the environment of
:func:`ident.runtime.environ.worker_environ`. Work is handed to them pickled; objects holding
SX expressions (the loop constraints of a closed chain) pickle only within one CasADi pickle
context, in which symbols shared between expressions stay shared: :func:`dumps` and
:func:`loads` pickle a whole object in one. Compiled libraries inside it compile again, from
the disk cache, when it is unpickled (:class:`ident.runtime.codegen.Compiled`).
"""

from __future__ import annotations

import multiprocessing
import pickle
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

import casadi as cs

from ident.runtime.environ import environ, single_threaded_blas, worker_environ


@contextmanager
def spawn_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """``workers`` spawned processes with single-threaded BLAS from their start, shut down on exit."""
    context = multiprocessing.get_context("spawn")
    with environ(worker_environ()), ProcessPoolExecutor(workers, mp_context=context,
                                                        initializer=single_threaded_blas) as pool:
        yield pool


def dumps(obj: object) -> bytes:
    """``obj`` pickled in one CasADi pickle context (its SX expressions included)."""
    with cs.global_pickle_context():
        return pickle.dumps(obj)


def loads(data: bytes) -> Any:
    """The object :func:`dumps` pickled."""
    with cs.global_unpickle_context():
        return pickle.loads(data)
