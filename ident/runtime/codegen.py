"""Generated C, written once: CasADi functions (and hand-written C drivers) compiled into cached
shared libraries, loaded through :mod:`ctypes`, and compiled again when an object that holds
one is unpickled in another process.

Every compiled path of ident goes through here: the batched model evaluation
(:class:`ident.runtime.compiled.BatchFunction`), the closed-chain Newton and motion drivers
(:mod:`ident.runtime.batch_newton`) and the low-pass filter kernel (:mod:`ident.logs.lowpass`).

* :func:`generate` turns CasADi functions into C with one set of options (:data:`OPTIONS`:
  no header, ``double`` reals, ``long long`` integers, so that drivers index with 64 bits), and
  :func:`work_arrays` declares the arrays a driver passes them;
* :func:`compile_library` compiles a C source with the system compiler (``$CC``, else ``cc``,
  ``gcc`` or ``clang``) into ``$IDENT_CACHE_DIR`` (default ``$XDG_CACHE_HOME/ident`` or
  ``~/.cache/ident``), keyed by a hash of the source, the compiler and its flags, so each
  library compiles once per machine; without a compiler it returns ``None`` with a
  :class:`~ident.errors.CompilerWarning` and the caller falls back to slower code;
* :func:`load` does both and declares the entry point's C signature;
* :class:`Compiled` is the base of every object that holds a library: it pickles without the
  library (a ``ctypes`` handle is only valid in its own process) and compiles again, from the
  disk cache, when unpickled.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Sequence
from pathlib import Path

import casadi as cs

from ident.errors import CompilerWarning

#: Options of every :class:`casadi.CodeGenerator` (part of each library's cache key, through
#: the source they produce).
OPTIONS = {"with_header": False, "casadi_real": "double", "casadi_int": "long long"}
#: Optimisation flags of generated code.
OPTIMISATION = ("-O2",)


def cache_dir() -> Path:
    """Directory of compiled libraries."""
    if os.environ.get("IDENT_CACHE_DIR"):
        return Path(os.environ["IDENT_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ident"


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def generate(name: str, functions: Sequence[cs.Function]) -> str:
    """C source of ``functions`` from one :class:`casadi.CodeGenerator` named ``name`` (:data:`OPTIONS`)."""
    gen = cs.CodeGenerator(name, OPTIONS)
    for function in functions:
        gen.add(function)
    return gen.dump()


def work_arrays(functions: Sequence[cs.Function]) -> str:
    """C declarations of the argument, result and work arrays (``arg``, ``res``, ``iw``, ``w``) a
    driver passes to ``functions``, sized for the largest of them (it calls them one after the other)."""
    size = {name: max(getattr(f, name)() for f in functions) for name in ("sz_arg", "sz_res", "sz_iw", "sz_w")}
    return (f"  const casadi_real* arg[{size['sz_arg']}];\n  casadi_real* res[{size['sz_res']}];\n"
            f"  casadi_int iw[{size['sz_iw']} + 1];\n  casadi_real w[{size['sz_w']} + 1];")


def compile_library(source: str, optimisation: Sequence[str], fallback: str, stacklevel: int = 4) -> ctypes.CDLL | None:
    """Compile C ``source`` into a shared library cached by hash, and load it.

    Returns ``None`` with a :class:`~ident.errors.CompilerWarning` (ending in ``fallback``,
    what the caller does instead; ``stacklevel`` as for :func:`warnings.warn`) when no compiler
    is found or compiling fails.
    """
    cc = _compiler()
    if cc is None:
        warnings.warn(f"no C compiler found (set CC); {fallback}", CompilerWarning, stacklevel=stacklevel)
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
                stacklevel=stacklevel,
            )
            return None
    return ctypes.CDLL(str(lib_path))


def load(source: str, symbol: str, argtypes: Sequence[type], fallback: str, restype: type | None = ctypes.c_int,
         optimisation: Sequence[str] = OPTIMISATION, stacklevel: int = 5) -> ctypes.CDLL | None:
    """:func:`compile_library` of ``source`` with the signature of its entry point ``symbol``
    declared (``argtypes``, ``restype``); ``None`` without a compiler."""
    lib = compile_library(source, optimisation, fallback, stacklevel)
    if lib is not None:
        entry = getattr(lib, symbol)
        entry.argtypes = list(argtypes)
        entry.restype = restype
    return lib


class Compiled:
    """Holds a compiled library in ``_lib`` (``None`` when not compiled), built by
    :meth:`_compile`; pickles without it and, if it was compiled, compiles again (from the disk
    cache) when unpickled."""

    _lib: ctypes.CDLL | None

    @property
    def compiled(self) -> bool:
        """Whether calls run compiled C code."""
        return self._lib is not None

    def _compile(self) -> ctypes.CDLL | None:
        raise NotImplementedError

    def __getstate__(self) -> dict[str, object]:
        state = dict(self.__dict__)
        state["_recompile"] = state.pop("_lib") is not None
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        recompile = state.pop("_recompile", False)
        self.__dict__.update(state)
        self._lib = self._compile() if recompile else None
