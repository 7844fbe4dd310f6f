"""The dynamics of a closed chain at an actuated state, in generated C, for :mod:`ident.motion.compiled_loop`.

:meth:`~ident.motion.stick_slip.ClosedLoop.step` evaluates every RK4 stage of a closed chain at
the actuated state ``(x, v)`` in three parts, all continued from the configuration solved at
the step's start (``ClosedLoop.solved``): the passive positions by Newton's method
(:meth:`ident.dynamics.closure.LoopSystem.positions`, one solve from the last solution),
the motion maps ``G``, ``q̇ = G v`` and the free acceleration ``c`` at zero actuated
acceleration (:meth:`~ident.dynamics.closure.LoopSystem.motion`), then the mass matrix and bias
from the regressor (:func:`~ident.motion.stick_slip.mass_and_bias`). The C kernel here
(``ident_dyn``, with ``ident_start`` for the solve at a step's start) runs the same three parts:

* Newton on the kept loop equations with the loop system's own function ``F(q_p, q_a) -> [φ; vec J_p]``
  and the iteration of :class:`~ident.runtime.batch_newton.NewtonBatch` (its tolerance
  :data:`~ident.dynamics.closure.CLOSURE_TOL`, :data:`~ident.dynamics.closure.MAX_ITER` steps,
  the step limit), failing as :meth:`~ident.dynamics.closure.LoopSystem.check` does (a residual above
  :data:`~ident.dynamics.closure.FAIL_TOL`, a Hadamard ratio below :data:`~ident.dynamics.closure.SINGULAR`);
* ``G`` and ``c = [0; -J_p⁻¹ γ(q, G v)]`` with the loop system's ``vec J(q)`` and ``γ(q, v)``, in the
  order of :class:`~ident.runtime.batch_newton.MotionBatch`;
* ``[τ; vec(∂τ/∂q̈)]`` of ``τ = Y(q, G, q̇, q̈) p`` (:func:`chain_dynamics_function`, from the
  regressor's batch function, the plant's parameters an input): ``h = τ(q, G, G v, c)`` and
  ``M = (∂τ/∂q̈) G`` (``τ`` is affine in the free accelerations ``q̈ = G a + c``).

Where the Python path continues a configuration farther than
:data:`~ident.dynamics.closure.CONTINUATION_STEP` in actuated coordinates in many solves (a
path as long as the jump, which a diverging state makes arbitrarily long), the kernel stops:
an actuated stage position that far from the configuration solved at the step's start (or not
a number) is a diverged loop (:func:`raise_failure`). Its status codes: 4, a failed solve; 5, a
diverged loop; the failing configuration is written to the context's ``fail`` array (free
coordinates, then the residual and the Hadamard ratio, or the jump).
"""

from __future__ import annotations

import inspect
from typing import NoReturn

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.dynamics.closure import CLOSURE_TOL, CONTINUATION_STEP, FAIL_TOL, MAX_ITER, SINGULAR, LoopError, LoopSystem
from ident.dynamics.regressor import Regressor
from ident.runtime import codegen
from ident.runtime.batch_newton import NewtonBatch

#: Newton's step limit (rad or m): the default of :meth:`NewtonBatch.solve`, which
#: :meth:`~ident.dynamics.closure.LoopSystem.solve` uses.
_MAX_STEP = inspect.signature(NewtonBatch.solve).parameters["max_step"].default

#: Status of the C kernel: a solve that failed; a diverged loop.
FAILED, DIVERGED = 4, 5

_KERNEL = """
#define NF {nf}
#define NPP {npp}
static const int ident_act[ND] = {{{act}}};
static const int ident_pas[NPP] = {{{pas}}};

/* Free coordinates q at actuated positions x, the passive ones by Newton from those of c->solved
   (NewtonBatch's iteration); 0, 2 (evaluation), 4 (no closure, or near a singularity) or 5 (x farther than
   the continuation step from c->solved, or not a number). */
static int ident_close(const ident_ctx* c, const double* x, double* q) {{
{work}
  double fj[NPP + NPP * NPP], a[NPP * NPP], dx[NPP], qp[NPP], jump = 0.0;
  int piv[NPP];
  for (int j = 0; j < ND; ++j) {{
    double d = fabs(x[j] - c->solved[ident_act[j]]);
    if (!isnan(jump) && !(d <= jump)) jump = d;
  }}
  if (!(jump <= {step})) {{
    memcpy(c->fail, c->solved, sizeof(double) * NF);
    for (int j = 0; j < ND; ++j) c->fail[ident_act[j]] = x[j];
    c->fail[NF] = jump;
    return 5;
  }}
  for (int i = 0; i < NPP; ++i) qp[i] = c->solved[ident_pas[i]];
  double r = INFINITY, h = 0.0;
  for (int it = 0; ; ++it) {{
    arg[0] = qp; arg[1] = x; res[0] = fj;
    if ({newton}(arg, res, iw, w, 0)) return 2;
    r = 0.0;
    for (int i = 0; i < NPP; ++i) if (fabs(fj[i]) > r) r = fabs(fj[i]);
    for (int i = 0; i < NPP; ++i) for (int j = 0; j < NPP; ++j) a[i * NPP + j] = fj[NPP + j * NPP + i];
    h = ident_lu(a, piv, NPP);
    if (r <= {tol} || it >= {max_iter} || h == 0.0) break;
    memcpy(dx, fj, sizeof dx);
    ident_lu_solve(a, piv, dx, NPP);
    double big = 0.0;
    for (int i = 0; i < NPP; ++i) if (fabs(dx[i]) > big) big = fabs(dx[i]);
    double scale = big > {max_step} ? {max_step} / big : 1.0;
    for (int i = 0; i < NPP; ++i) qp[i] -= scale * dx[i];
  }}
  for (int j = 0; j < ND; ++j) q[ident_act[j]] = x[j];
  for (int i = 0; i < NPP; ++i) q[ident_pas[i]] = qp[i];
  if (r > {fail} || h < {singular}) {{
    memcpy(c->fail, q, sizeof(double) * NF);
    c->fail[NF] = r;
    c->fail[NF + 1] = h;
    return 4;
  }}
  return 0;
}}

/* M (row-major) and h at (x, v), the passive positions continued from c->solved; 0 on success. */
static int ident_dyn(const ident_ctx* c, const double* x, const double* v, double* m, double* b) {{
{work}
  double q[NF], jac[NPP * NF], a[NPP * NPP], col[NPP], g[NF * ND], gv[NF * ND], dq[NF], gamma[NPP], ddq[NF];
  double out[ND + ND * NF];
  int piv[NPP], e;
  if ((e = ident_close(c, x, q))) return e;
  arg[0] = q; res[0] = jac;
  if ({jacobian}(arg, res, iw, w, 0)) return 2;
  for (int i = 0; i < NPP; ++i) for (int k = 0; k < NPP; ++k) a[i * NPP + k] = jac[i + ident_pas[k] * NPP];
  if (ident_lu(a, piv, NPP) == 0.0) return 3;
  memset(g, 0, sizeof g);
  for (int k = 0; k < ND; ++k) {{
    g[ident_act[k] * ND + k] = 1.0;
    for (int i = 0; i < NPP; ++i) col[i] = jac[i + ident_act[k] * NPP];
    ident_lu_solve(a, piv, col, NPP);
    for (int i = 0; i < NPP; ++i) g[ident_pas[i] * ND + k] = -col[i];
  }}
  for (int r = 0; r < NF; ++r) {{
    double s = 0.0;
    for (int k = 0; k < ND; ++k) s += g[r * ND + k] * v[k];
    dq[r] = s;
    for (int k = 0; k < ND; ++k) gv[k * NF + r] = g[r * ND + k];  /* vec G, column by column */
  }}
  arg[0] = q; arg[1] = dq; res[0] = gamma;
  if ({gamma}(arg, res, iw, w, 0)) return 2;
  memcpy(col, gamma, sizeof col);
  ident_lu_solve(a, piv, col, NPP);
  for (int k = 0; k < ND; ++k) ddq[ident_act[k]] = 0.0;
  for (int i = 0; i < NPP; ++i) ddq[ident_pas[i]] = -col[i];
  arg[0] = q; arg[1] = gv; arg[2] = dq; arg[3] = ddq; arg[4] = c->p; res[0] = out;
  if ({dynamics}(arg, res, iw, w, 0)) return 2;
  for (int i = 0; i < ND; ++i) {{
    b[i] = out[i];
    for (int j = 0; j < ND; ++j) {{
      double s = 0.0;
      for (int r = 0; r < NF; ++r) s += out[ND + i + r * ND] * g[r * ND + j];
      m[i * ND + j] = s;
    }}
  }}
  return 0;
}}

/* The configuration a step starts from (ClosedLoop.step): solved at x from the last one. */
static int ident_start(ident_ctx* c, const double* x) {{
  double q[NF];
  int e = ident_close(c, x, q);
  if (!e) memcpy(c->solved, q, sizeof q);
  return e;
}}
"""


def chain_dynamics_function(regressor: Regressor) -> cs.Function:
    """``F(q, vec G, q̇, q̈, p) -> [τ; vec(∂τ/∂q̈)]`` of a closed chain in its free coordinates
    (the inputs of the regressor's batch function, then the parameters), ``τ = Y p``."""
    batch = regressor.batch_function
    q, g, dq, ddq = batch.sx_in()
    p = cs.SX.sym("p", len(regressor.columns))
    (rows,) = batch.call([q, g, dq, ddq])  # Y row-major as a column
    tau = cs.mtimes(cs.reshape(rows, len(regressor.columns), regressor.dof).T, p)
    return cs.Function("ident_chain_dynamics", [q, g, dq, ddq, p],
                       [cs.densify(cs.vertcat(tau, cs.vec(cs.jacobian(tau, ddq))))])


def chain_kernel(regressor: Regressor) -> tuple[list[cs.Function], str]:
    """The CasADi functions and the C source of ``ident_dyn`` and ``ident_start`` of a closed chain
    (module docstring); the source expects ``ND``, ``ident_ctx`` and the LU routines before it."""
    loops = regressor.loops
    assert loops is not None and loops.passive
    newton, jacobian, gamma = loops.solver_functions
    dynamics = chain_dynamics_function(regressor)
    functions = [newton, jacobian, gamma, dynamics]
    source = _KERNEL.format(
        nf=loops.n_free, npp=len(loops.passive), act=", ".join(map(str, loops.actuated)),
        pas=", ".join(map(str, loops.passive)), work=codegen.work_arrays(functions), step=repr(CONTINUATION_STEP),
        tol=repr(CLOSURE_TOL), max_iter=MAX_ITER, max_step=repr(float(_MAX_STEP)), fail=repr(FAIL_TOL),
        singular=repr(SINGULAR), newton=newton.name(), jacobian=jacobian.name(), gamma=gamma.name(),
        dynamics=dynamics.name())
    return functions, source


def raise_failure(loops: LoopSystem, status: int, fail: NDArray[np.float64], sample: int) -> NoReturn:
    """Raise the :class:`~ident.dynamics.closure.LoopError` of a kernel's status ``FAILED`` (as
    :meth:`~ident.dynamics.closure.LoopSystem.positions` raises it) or ``DIVERGED``, naming ``sample``.

    Raises
    ------
    LoopError
        Always.
    """
    n = loops.n_free
    q = fail[:n]
    if status == FAILED:  # the kernel fails where check does: this raises
        loops.check(q[None], fail[n : n + 1], fail[n + 1 : n + 2], np.array([sample]))
    reached = np.round(q[list(loops.actuated)], 6).tolist()
    raise LoopError(f"sample {sample}: the closed loop diverged: within one step the actuated positions reached "
                    f"{reached}, {fail[n]:.3g} rad or m from the configuration solved at the step's start (the passive "
                    f"joints are continued over at most {CONTINUATION_STEP:g}); the controller's gains are too high for "
                    "the integration rate, or the plant is unstable (an estimate whose mass matrix is not positive definite)")
