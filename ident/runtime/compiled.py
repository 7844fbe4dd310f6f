"""Fast batched evaluation of CasADi functions: generated C, compiled once, cached on disk.

A CasADi ``Function`` with column-vector inputs and one column-vector output is turned into C
(``Function.generate``), wrapped in a small loop over samples, compiled with the system C
compiler into a shared library and called through :mod:`ctypes` on NumPy arrays without
copies. Libraries are cached under ``$IDENT_CACHE_DIR`` (default ``$XDG_CACHE_HOME/ident`` or
``~/.cache/ident``), keyed by a hash of the generated source, so a model compiles once per
machine (about a second for a 7-DOF arm). Batches are split over threads: ``ctypes`` releases
the GIL during the call.

Without a compiler, evaluation falls back to CasADi's virtual machine (``Function.map``),
several times slower, with a :class:`~ident.errors.CompilerWarning`.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.runtime import threads as pools
from ident.errors import CompilerWarning

_DRIVER = """
#include <stddef.h>
int ident_batch(const casadi_real* const* inputs, casadi_real* out, long long n) {{
  const casadi_real* arg[{sz_arg}];
  casadi_real* res[{sz_res}];
  casadi_int iw[{sz_iw} + 1];
  casadi_real w[{sz_w} + 1];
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



def cache_dir() -> Path:
    """Directory of compiled models."""
    if os.environ.get("IDENT_CACHE_DIR"):
        return Path(os.environ["IDENT_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ident"


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def compile_library(source: str, optimisation: list[str], fallback: str) -> ctypes.CDLL | None:
    """Compile C ``source`` into a shared library cached by hash, and load it.

    Returns ``None`` with a :class:`~ident.errors.CompilerWarning` (ending in ``fallback``,
    what the caller does instead) when no compiler is found or compiling fails.
    """
    cc = _compiler()
    if cc is None:
        warnings.warn(f"no C compiler found (set CC); {fallback}", CompilerWarning, stacklevel=4)
        return None
    flags = [*optimisation, "-shared", "-fPIC", "-fno-math-errno"]
    key = hashlib.sha256((source + cc + " ".join(flags)).encode()).hexdigest()[:24]
    lib_path = cache_dir() / f"model_{key}.so"
    if not lib_path.exists():
        try:
            lib_path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=lib_path.parent) as tmp:
                src, tmp_lib = Path(tmp) / "model.c", Path(tmp) / "model.so"
                src.write_text(source)
                subprocess.run([cc, *flags, str(src), "-o", str(tmp_lib), "-lm"], check=True, capture_output=True, text=True)
                os.replace(tmp_lib, lib_path)
        except (OSError, subprocess.CalledProcessError) as exc:
            detail = getattr(exc, "stderr", "") or str(exc)
            warnings.warn(
                f"compiling with {cc} failed ({detail.strip().splitlines()[-1] if detail.strip() else exc}); {fallback}",
                CompilerWarning,
                stacklevel=4,
            )
            return None
    return ctypes.CDLL(str(lib_path))


class BatchFunction:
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
            self._lib = self._load_compiled()

    @property
    def compiled(self) -> bool:
        """Whether evaluation runs compiled C code."""
        return self._lib is not None

    # -- compilation ------------------------------------------------------------------------
    def _source(self) -> str:
        f = self.function
        gen = cs.CodeGenerator("ident_model", {"with_header": False, "casadi_real": "double", "casadi_int": "long long"})
        gen.add(f)
        return gen.dump() + _DRIVER.format(
            sz_arg=f.sz_arg(), sz_res=f.sz_res(), sz_iw=f.sz_iw(), sz_w=f.sz_w(), n_in=f.n_in(),
            in_dims=", ".join(map(str, self.in_dims)), out_dim=self.out_dim, name=f.name(),
        )

    def _load_compiled(self) -> ctypes.CDLL | None:
        lib = compile_library(self._source(), ["-O2"], "evaluating the model with CasADi's slower VM")
        if lib is not None:
            lib.ident_batch.argtypes = [ctypes.POINTER(ctypes.c_void_p), ctypes.c_void_p, ctypes.c_longlong]
            lib.ident_batch.restype = ctypes.c_int
        return lib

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

    def __getstate__(self) -> dict[str, object]:
        state = dict(self.__dict__)
        state["_lib"] = None
        state["_recompile"] = self._lib is not None
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        recompile = state.pop("_recompile", False)
        self.__dict__.update(state)
        if recompile:
            self._lib = self._load_compiled()
