"""Fast batched evaluation of CasADi functions in generated C.

A CasADi ``Function`` with column-vector inputs and one column-vector output is turned into C,
wrapped in a small loop over samples, compiled into a cached shared library
(:mod:`ident.runtime.codegen`: compiled once per machine, about a second for a 7-DOF arm) and
called through :mod:`ctypes` on NumPy arrays without copies. Batches are split over threads:
``ctypes`` releases the GIL during the call.

Without a compiler, evaluation falls back to CasADi's virtual machine (``Function.map``),
several times slower, with a :class:`~ident.errors.CompilerWarning`.
"""

from __future__ import annotations

import ctypes

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.runtime import codegen
from ident.runtime import threads as pools

_DRIVER = """
#include <stddef.h>
int ident_batch(const casadi_real* const* inputs, casadi_real* out, long long n) {{
{work}
  static const long long in_dim[{n_in}] = {{{in_dims}}};
  for (long long k = 0; k < n; ++k) {{
    for (int i = 0; i < {n_in}; ++i) arg[i] = inputs[i] + k * in_dim[i];
    res[0] = out + k * {out_dim};
    if ({name}(arg, res, iw, w, 0)) return 1;
  }}
  return 0;
}}
"""

#: Samples per task: small enough that a task's output stays in cache.
_BLOCK = 1_024


class BatchFunction(codegen.Compiled):
    """Evaluate a CasADi function over many samples at once.

    Parameters
    ----------
    function
        Dense column-vector inputs ``(d_i, 1)`` and one dense column-vector output.
    compile
        Try to compile to C (falls back to CasADi's VM with a warning if no compiler works).
    threads
        Worker threads for large batches; default (decided at each call) ``min(ident.runtime.threads.count(), 4)``.
    """

    def __init__(self, function: cs.Function, compile: bool = True, threads: int | None = None) -> None:
        if function.n_out() != 1 or not function.sparsity_out(0).is_dense() or function.size2_out(0) != 1:
            raise ValueError(f"{function.name()}: a batch function needs one dense column-vector output (cs.densify it)")
        self.function = function
        self.in_dims = [function.size1_in(i) for i in range(function.n_in())]
        self.out_dim = function.size1_out(0)
        self.threads = threads
        self._lib: ctypes.CDLL | None = None
        if compile:
            self._lib = self._compile()

    # -- compilation ------------------------------------------------------------------------
    def _source(self) -> str:
        f = self.function
        return codegen.generate("ident_model", [f]) + _DRIVER.format(
            work=codegen.work_arrays([f]), n_in=f.n_in(), in_dims=", ".join(map(str, self.in_dims)),
            out_dim=self.out_dim, name=f.name(),
        )

    def _compile(self) -> ctypes.CDLL | None:
        return codegen.load(self._source(), "ident_batch", [ctypes.POINTER(ctypes.c_void_p), ctypes.c_void_p, ctypes.c_longlong],
                            "evaluating the model with CasADi's slower VM")

    # -- evaluation -------------------------------------------------------------------------
    def __call__(self, *inputs: NDArray[np.float64], out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Evaluate over ``N`` samples.

        Parameters
        ----------
        *inputs
            One ``(N, d_i)`` array per function input.
        out
            Optional C-contiguous ``(N, d_out)`` array to write into (reused buffers avoid
            page faults on large batches).

        Returns
        -------
        numpy.ndarray
            ``(N, d_out)``.
        """
        n = len(inputs[0])
        arrays = [np.ascontiguousarray(a, dtype=float) for a in inputs]
        if out is None:
            out = np.empty((n, self.out_dim))
        elif out.shape != (n, self.out_dim) or not out.flags.c_contiguous or out.dtype != np.float64:
            raise ValueError(f"out must be a C-contiguous float64 array of shape {(n, self.out_dim)}")
        if self._lib is None:
            if n:
                out[:] = np.asarray(self.function.map(n, "serial")(*[a.T for a in arrays])).T
            return out
        starts = range(0, n, _BLOCK)
        threads = self.threads or pools.count(4)
        if threads == 1 or n <= _BLOCK:
            self._run(arrays, out, 0, n)
        else:
            list(pools.pool("eval", threads).map(lambda s: self._run(arrays, out, s, min(s + _BLOCK, n)), starts))
        return out

    def _run(self, arrays: list[NDArray[np.float64]], out: NDArray[np.float64], start: int, stop: int) -> None:
        assert self._lib is not None
        ptrs = (ctypes.c_void_p * len(arrays))(*[a[start:stop].ctypes.data for a in arrays])
        if self._lib.ident_batch(ptrs, out[start:stop].ctypes.data, stop - start):
            raise RuntimeError(f"evaluation of {self.function.name()} failed")
