"""The one path to compiled C (:mod:`ident.runtime.codegen`): cached by source, compiled again
from the cache when unpickled, and a warned fallback without a compiler.

The same library (from the cache, or compiled again from the same source) gives the same bits;
CasADi's VM runs the same operations as the generated C, but the compiler may evaluate some
differently (fused multiply-adds where the target has them), so C and VM agree to round-off
(1e-13 relative).
"""

from __future__ import annotations

import pickle

import casadi as cs
import numpy as np
import pytest

from ident.errors import CompilerWarning
from ident.runtime import codegen
from ident.runtime.batch_newton import NewtonBatch
from ident.runtime.compiled import BatchFunction


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("IDENT_CACHE_DIR", str(tmp_path))
    return tmp_path


def _function() -> cs.Function:
    x, y = cs.SX.sym("x", 3), cs.SX.sym("y", 2)
    return cs.Function("toy", [x, y], [cs.densify(cs.vertcat(cs.sin(x) * y[0], cs.dot(x, x) + y[1]))])


def _inputs() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    return rng.standard_normal((5000, 3)), rng.standard_normal((5000, 2))


def test_a_library_is_compiled_once_and_reloaded_from_the_cache_when_unpickled(cache) -> None:
    batch = BatchFunction(_function(), threads=1)
    assert batch.compiled
    libraries = sorted(cache.glob("model_*.so"))
    assert len(libraries) == 1
    stamp = libraries[0].stat().st_mtime_ns
    again = pickle.loads(pickle.dumps(batch))
    assert again.compiled
    assert sorted(cache.glob("model_*.so")) == libraries and libraries[0].stat().st_mtime_ns == stamp
    x, y = _inputs()
    assert np.array_equal(again(x, y), batch(x, y))
    assert BatchFunction(_function()).compiled and sorted(cache.glob("model_*.so")) == libraries


def test_the_cache_key_follows_the_generated_source(cache) -> None:
    """Same function: same library; another function: another library."""
    BatchFunction(_function())
    x = cs.SX.sym("x", 3)
    BatchFunction(cs.Function("other", [x], [cs.densify(cs.cos(x))]))
    assert len(list(cache.glob("model_*.so"))) == 2


def test_generated_source_uses_one_set_of_options() -> None:
    f = _function()
    gen = cs.CodeGenerator("ident_model", {"with_header": False, "casadi_real": "double", "casadi_int": "long long"})
    gen.add(f)
    assert codegen.generate("ident_model", [f]) == gen.dump()
    assert "long long" in codegen.generate("ident_model", [f])


def test_without_a_compiler_the_vm_answers_with_a_warning(cache, monkeypatch) -> None:
    compiled = BatchFunction(_function(), threads=1)
    monkeypatch.setenv("CC", str(cache / "no-such-compiler"))
    with pytest.warns(CompilerWarning, match="CasADi's slower VM"):
        fallback = BatchFunction(_function(), threads=1)
    assert not fallback.compiled
    x, y = _inputs()
    np.testing.assert_allclose(fallback(x, y), compiled(x, y), rtol=1e-13, atol=1e-15)
    assert not pickle.loads(pickle.dumps(fallback)).compiled  # nothing to compile again


def test_a_newton_driver_pickles_and_solves_the_same(cache) -> None:
    """x^2 = p per sample: Newton's method from 1, compiled, then unpickled (recompiled from the cache)."""
    x, p = cs.SX.sym("x", 1), cs.SX.sym("p", 1)
    phi = x**2 - p
    solver = NewtonBatch(cs.Function("square", [x, p], [cs.densify(cs.vertcat(phi, cs.jacobian(phi, x)))]))
    assert solver.compiled
    targets = np.linspace(0.5, 4.0, 9)[:, None]
    result = solver.solve(np.ones_like(targets), targets)
    assert result is not None
    np.testing.assert_allclose(result[0], np.sqrt(targets), rtol=1e-12)
    again = pickle.loads(pickle.dumps(solver)).solve(np.ones_like(targets), targets)
    assert again is not None and all(np.array_equal(a, b) for a, b in zip(again, result))
