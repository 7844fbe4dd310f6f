"""Worker processes: the environment they start with (:mod:`ident.runtime.environ`) and the
pickles that carry CasADi expressions to them (:mod:`ident.runtime.processes`)."""

from __future__ import annotations

import os
import pickle

import casadi as cs
import pytest

from ident.runtime import environ, processes, threads


def _blas_environment() -> dict[str, str | None]:
    return {name: os.environ.get(name) for name in (*environ.BLAS_VARIABLES, threads.ENV)}


def test_worker_environment() -> None:
    assert environ.worker_environ() == {name: "1" for name in environ.BLAS_VARIABLES}
    assert environ.worker_environ(3)[threads.ENV] == "3"
    assert environ.worker_environ(0)[threads.ENV] == "1"  # a share of the cores rounds down to 0 on a small machine


def test_environ_restores_what_it_set(monkeypatch) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "7")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    with environ.environ(environ.worker_environ()):
        assert os.environ["OPENBLAS_NUM_THREADS"] == "1" and os.environ["MKL_NUM_THREADS"] == "1"
    assert os.environ["OPENBLAS_NUM_THREADS"] == "7" and "MKL_NUM_THREADS" not in os.environ


def test_spawned_workers_start_with_single_threaded_blas(monkeypatch) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    before = _blas_environment()
    with processes.spawn_pool(1) as pool:
        seen = pool.submit(_blas_environment).result(timeout=120)
    assert all(seen[name] == "1" for name in environ.BLAS_VARIABLES)
    assert _blas_environment() == before


def test_pickles_keep_shared_symbols_shared() -> None:
    """SX expressions pickle only in one CasADi context, which keeps a shared symbol one symbol."""
    x = cs.SX.sym("x")
    pair = (x, 2 * x + 1)
    with pytest.raises(Exception, match="casadi context"):
        pickle.dumps(pair)
    a, b = processes.loads(processes.dumps(pair))
    assert float(cs.Function("f", [a], [b])(3.0)) == 7.0
