"""Newton's method for many small square systems at once, in generated C.

A CasADi function ``F(x, p) -> [phi(x, p); vec(J)]`` (``n`` residuals and their ``n x n``
Jacobian with respect to ``x``, column by column) is compiled together with a driver that runs
Newton's method for every sample: evaluate ``F``, stop when ``max |phi|`` is below the
tolerance, otherwise solve ``J dx = phi`` (Gaussian elimination with partial pivoting) and step
``x -= dx``, the step scaled down to at most ``max_step`` in any coordinate. Samples are
independent (split over threads) or, in *chain* mode, solved one after the other, each starting
from the previous sample's solution (continuation along a path). For every sample the driver
reports the final residual and the Hadamard ratio ``|det J| / prod ||columns of J||`` at the
solution (1: well conditioned, 0: singular).

This is the hot path of closed-chain mechanisms (:mod:`ident.dynamics.closure`): in Python the
per-iteration overhead of many small solves dominates; in C it does not (``bench/parallel.py``
times the compiled closed-chain regressor, these solves included). The drivers are generated and compiled by :mod:`ident.runtime.codegen`. Without a C
compiler :meth:`NewtonBatch.solve` returns ``None`` and the caller uses its NumPy path.
"""

from __future__ import annotations

import ctypes

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.runtime import codegen
from ident.runtime import threads as pools

#: Dense LU with partial pivoting for generated C drivers (row-major ``n x n``): this module's and
#: :mod:`ident.motion.compiled_loop`'s.
LU_SOURCE = """
#include <math.h>
#include <string.h>
static double ident_lu(double* a, int* piv, int n) {
  /* factorise a in place (row-major, pivots in piv); returns |det| / prod(column norms), 0 when
     singular (the Hadamard ratio: 1 for orthogonal columns). */
  double norms = 1.0;
  for (int j = 0; j < n; ++j) {
    double s = 0.0;
    for (int i = 0; i < n; ++i) s += a[i * n + j] * a[i * n + j];
    norms *= sqrt(s);
  }
  double det = 1.0;
  for (int c = 0; c < n; ++c) {
    int p = c;
    for (int i = c + 1; i < n; ++i) if (fabs(a[i * n + c]) > fabs(a[p * n + c])) p = i;
    piv[c] = p;
    if (a[p * n + c] == 0.0) return 0.0;
    if (p != c) for (int j = 0; j < n; ++j) { double t = a[c * n + j]; a[c * n + j] = a[p * n + j]; a[p * n + j] = t; }
    det *= fabs(a[c * n + c]);
    for (int i = c + 1; i < n; ++i) {
      double f = a[i * n + c] / a[c * n + c];
      a[i * n + c] = f;
      for (int j = c + 1; j < n; ++j) a[i * n + j] -= f * a[c * n + j];
    }
  }
  return norms > 0.0 ? det / norms : 0.0;
}
static void ident_lu_solve(const double* a, const int* piv, double* b, int n) {
  for (int c = 0; c < n; ++c) if (piv[c] != c) { double t = b[c]; b[c] = b[piv[c]]; b[piv[c]] = t; }
  for (int c = 0; c < n; ++c) for (int i = c + 1; i < n; ++i) b[i] -= a[i * n + c] * b[c];
  for (int i = n - 1; i >= 0; --i) {
    double s = b[i];
    for (int j = i + 1; j < n; ++j) s -= a[i * n + j] * b[j];
    b[i] = s / a[i * n + i];
  }
}
"""

_DRIVER = """
#define NX {n}
#define NP {m}
int ident_newton(const casadi_real* x0, const casadi_real* p, casadi_real* x_out, casadi_real* info,
                 long long n, int chain, int max_iter, double tol, double max_step) {{
{work}
  double fj[NX + NX * NX], a[NX * NX], dx[NX], x[NX];
  int piv[NX];
  for (long long k = 0; k < n; ++k) {{
    memcpy(x, (chain && k > 0) ? x_out + (k - 1) * NX : x0 + k * NX, sizeof x);
    double r = INFINITY, h = 0.0;
    for (int it = 0; ; ++it) {{
      arg[0] = x; arg[1] = p + k * NP; res[0] = fj;
      if ({name}(arg, res, iw, w, 0)) return 1;
      r = 0.0;
      for (int i = 0; i < NX; ++i) if (fabs(fj[i]) > r) r = fabs(fj[i]);
      for (int i = 0; i < NX; ++i) for (int j = 0; j < NX; ++j) a[i * NX + j] = fj[NX + j * NX + i];
      h = ident_lu(a, piv, NX);
      if (r <= tol || it >= max_iter || h == 0.0) break;
      memcpy(dx, fj, sizeof dx);
      ident_lu_solve(a, piv, dx, NX);
      double big = 0.0;
      for (int i = 0; i < NX; ++i) if (fabs(dx[i]) > big) big = fabs(dx[i]);
      double scale = big > max_step ? max_step / big : 1.0;
      for (int i = 0; i < NX; ++i) x[i] -= scale * dx[i];
    }}
    memcpy(x_out + k * NX, x, sizeof x);
    info[2 * k] = r;
    info[2 * k + 1] = h;
  }}
  return 0;
}}
"""

#: Samples per threaded task.
_BLOCK = 2_048


class _Driver(codegen.Compiled):
    """A compiled C driver (``_lib``, ``None`` without a compiler) run on up to ``threads``
    threads (:mod:`ident.runtime.threads`); pickles as :class:`ident.runtime.codegen.Compiled` does."""

    threads: int

    def _blocks(self, n: int, run, chain: bool = False) -> None:  # noqa: ANN001
        """``run(lo, hi)`` over ``n`` samples: at once, or in threaded blocks."""
        threads = pools.count(self.threads)
        if chain or n <= _BLOCK or threads == 1:
            run(0, n)
            return
        list(pools.pool("loops", threads).map(lambda lo: run(lo, min(lo + _BLOCK, n)), range(0, n, _BLOCK)))


class NewtonBatch(_Driver):
    """Newton's method over many samples for ``F(x, p) -> [phi; vec(J)]`` (module docstring).

    Parameters
    ----------
    function
        CasADi function of ``x`` (``n``) and ``p`` (``m``) with one dense output of ``n + n*n``.
    compile
        Compile to C; without it (or without a compiler) :meth:`solve` returns ``None``.
    """

    def __init__(self, function: cs.Function, compile: bool = True, threads: int = 2) -> None:
        self.n, self.m = function.size1_in(0), function.size1_in(1)
        if function.size1_out(0) != self.n + self.n**2 or not function.sparsity_out(0).is_dense():
            raise ValueError(f"{function.name()}: expected one dense output [phi; vec(J)] of {self.n + self.n**2}")
        self.function = function
        self.threads = threads
        self._lib = self._compile() if compile and self.n else None

    def _compile(self) -> ctypes.CDLL | None:
        f = self.function
        source = codegen.generate("ident_newton_model", [f]) + LU_SOURCE + _DRIVER.format(
            n=self.n, m=self.m, work=codegen.work_arrays([f]), name=f.name())
        return codegen.load(source, "ident_newton", [ctypes.c_void_p] * 4 + [ctypes.c_longlong, ctypes.c_int, ctypes.c_int,
                                                                             ctypes.c_double, ctypes.c_double],
                            "solving the loops with NumPy (slower)")

    def solve(self, x0: NDArray[np.float64], p: NDArray[np.float64], chain: bool = False, max_iter: int = 30,
              tol: float = 1e-12, max_step: float = 0.5,
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
        """Solve every sample: ``x0`` ``(N, n)`` starting points (chain mode: only ``x0[0]`` is
        used), ``p`` ``(N, m)`` parameters. Returns ``(x, residual, hadamard)``, or ``None``
        when the driver is not compiled."""
        if self._lib is None:
            return None
        lib = self._lib
        x0 = np.ascontiguousarray(x0, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        n = len(p)
        x = np.empty((n, self.n))
        info = np.empty((n, 2))

        def run(lo: int, hi: int) -> None:
            if lib.ident_newton(x0[lo:hi].ctypes.data, p[lo:hi].ctypes.data, x[lo:hi].ctypes.data, info[lo:hi].ctypes.data,
                                hi - lo, int(chain), max_iter, tol, max_step):
                raise RuntimeError(f"evaluation of {self.function.name()} failed")

        self._blocks(n, run, chain)
        return x, info[:, 0], info[:, 1]


_MOTION = """
#define NF {nf}
#define NA {na}
#define NPP {npp}
static const int act[NA] = {{{act}}};
static const int pas[NPP] = {{{pas}}};
int ident_motion(const casadi_real* q, const casadi_real* dqa, const casadi_real* ddqa, casadi_real* g_out,
                 casadi_real* dq_out, casadi_real* ddq_out, long long n) {{
{work}
  double jac[NPP * NF], a[NPP * NPP], b[NPP], gamma[NPP];
  int piv[NPP];
  for (long long k = 0; k < n; ++k) {{
    const double* qk = q + k * NF;
    double* g = g_out + k * NF * NA;
    double* dq = dq_out + k * NF;
    double* ddq = ddq_out + k * NF;
    arg[0] = qk; res[0] = jac;
    if ({jacobian}(arg, res, iw, w, 0)) return 1;
    for (int i = 0; i < NPP; ++i) for (int c = 0; c < NPP; ++c) a[i * NPP + c] = jac[i + pas[c] * NPP];
    if (ident_lu(a, piv, NPP) == 0.0) return 2;
    memset(g, 0, sizeof(double) * NF * NA);
    for (int c = 0; c < NA; ++c) {{
      g[act[c] * NA + c] = 1.0;
      for (int i = 0; i < NPP; ++i) b[i] = jac[i + act[c] * NPP];
      ident_lu_solve(a, piv, b, NPP);
      for (int i = 0; i < NPP; ++i) g[pas[i] * NA + c] = -b[i];
    }}
    for (int r = 0; r < NF; ++r) {{
      double s = 0.0;
      for (int c = 0; c < NA; ++c) s += g[r * NA + c] * dqa[k * NA + c];
      dq[r] = s;
    }}
    arg[0] = qk; arg[1] = dq; res[0] = gamma;
    if ({gamma}(arg, res, iw, w, 0)) return 1;
    for (int i = 0; i < NPP; ++i) {{
      double s = gamma[i];
      for (int c = 0; c < NA; ++c) s += jac[i + act[c] * NPP] * ddqa[k * NA + c];
      b[i] = s;
    }}
    ident_lu_solve(a, piv, b, NPP);
    for (int c = 0; c < NA; ++c) ddq[act[c]] = ddqa[k * NA + c];
    for (int i = 0; i < NPP; ++i) ddq[pas[i]] = -b[i];
  }}
  return 0;
}}
"""


class MotionBatch(_Driver):
    """``G``, free velocities and accelerations of solved closed-chain configurations, in C.

    ``jacobian(q) -> vec(J)`` (kept loop equations by free coordinates, column by column) and
    ``gamma(q, v) -> (d/dt J) v`` are compiled with a driver that, per sample, factorises the
    passive columns ``J_p``, solves ``G_p = -J_p^-1 J_a``, forms ``q̇ = G q̇_a``, evaluates ``γ``
    and solves ``q̈_p = -J_p^-1 (J_a q̈_a + γ)`` (:meth:`ident.dynamics.closure.LoopSystem.motion`).
    """

    def __init__(self, jacobian: cs.Function, gamma: cs.Function, actuated: tuple[int, ...], passive: tuple[int, ...],
                 compile: bool = True, threads: int = 2) -> None:
        self.actuated, self.passive = actuated, passive
        self.n_free = len(actuated) + len(passive)
        self.jacobian, self.gamma, self.threads = jacobian, gamma, threads
        self._lib = self._compile() if compile and passive else None

    def _compile(self) -> ctypes.CDLL | None:
        j, g = self.jacobian, self.gamma
        source = codegen.generate("ident_motion_model", [j, g]) + LU_SOURCE + _MOTION.format(
            nf=self.n_free, na=len(self.actuated), npp=len(self.passive), act=", ".join(map(str, self.actuated)),
            pas=", ".join(map(str, self.passive)), work=codegen.work_arrays([j, g]), jacobian=j.name(), gamma=g.name())
        return codegen.load(source, "ident_motion", [ctypes.c_void_p] * 6 + [ctypes.c_longlong],
                            "computing closed-chain motions with NumPy (slower)")

    def __call__(self, q: NDArray[np.float64], dq_a: NDArray[np.float64], ddq_a: NDArray[np.float64],
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
        """``(G (N, n_free, n_a), q̇ (N, n_free), q̈ (N, n_free))``, or ``None`` if not compiled."""
        if self._lib is None:
            return None
        lib = self._lib
        q, dq_a, ddq_a = (np.ascontiguousarray(x, dtype=float) for x in (q, dq_a, ddq_a))
        n, n_a = len(q), len(self.actuated)
        g, dq, ddq = np.empty((n, self.n_free, n_a)), np.empty((n, self.n_free)), np.empty((n, self.n_free))

        def run(lo: int, hi: int) -> None:
            status = lib.ident_motion(q[lo:hi].ctypes.data, dq_a[lo:hi].ctypes.data, ddq_a[lo:hi].ctypes.data,
                                      g[lo:hi].ctypes.data, dq[lo:hi].ctypes.data, ddq[lo:hi].ctypes.data, hi - lo)
            if status == 2:
                raise np.linalg.LinAlgError("singular passive-joint Jacobian")
            if status:
                raise RuntimeError("evaluation of the loop Jacobian failed")

        self._blocks(n, run)
        return g, dq, ddq

