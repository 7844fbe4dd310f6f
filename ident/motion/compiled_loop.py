"""The closed loop of :class:`ident.motion.stick_slip.ClosedLoop` integrated in generated C.

``ident simulate --closed-loop`` integrates one closed loop; the closed-loop estimators
(``ident fit --estimator iv|didim``) integrate it again at every iteration, with each new
estimate as the plant. In Python a 6-DOF RK4 step costs about half a millisecond (four regressor
batches and four small solves, dominated by call overhead). Here the mass matrix and bias
``M(q)``, ``h(q, dq)`` of a tree (:func:`dynamics_function`, from the regressor: ``M = ∂τ/∂ddq``,
``h = τ(q, dq, 0)``, the plant's parameters an input so that one library serves every estimate)
are generated with CasADi and compiled together with a C driver that runs the same steps as
:meth:`~ident.motion.stick_slip.ClosedLoop.step`: the speeds below
:data:`~ident.motion.stick_slip.STICK_SPEED` of joints that can stick set to zero at each
sample, the Karnopp stick test at the step's start (the stuck joint with the largest excess
breaks away first), one RK4 step in that friction mode, the command logged at each sample. A
step in which a sliding joint's velocity crosses zero (a reversal, an *event*) is cut there, the
joint put at rest and tested for sticking, as :meth:`~ident.motion.stick_slip.ClosedLoop.step`
does; the stages in between need the reference at arbitrary instants, which the driver
interpolates between the samples (quintic Hermite of the positions, velocities and accelerations,
exact for quintics: on the bundled multisines below 1e-17 rad at 500 Hz) with their feedforward
``M(q_r; p_ff) q̈_r + h(q_r, q̇_r; p_ff)``, where Python evaluates the reference itself. Both paths
compute the same quantities in the same order, up to the round-off of the dense solves (C's LU
against LAPACK's) and that interpolation.

A closed chain's ``M`` and ``h`` come from the kernel of :mod:`ident.motion.compiled_chain`
instead: its passive positions solved by Newton's method at every stage from the configuration
solved at the step's start (``ClosedLoop.solved``, which the driver updates at each step as
:meth:`~ident.motion.stick_slip.ClosedLoop.step` does and hands over with each event step), then
the motion maps and the regressor; a loop that does not close, closes only near a singularity
or diverges raises :class:`~ident.dynamics.closure.LoopError` naming the sample. A closed chain's
event steps are handed back to :meth:`~ident.motion.stick_slip.ClosedLoop.step` (its reference
stages need a closure solve of their own), which runs them on the same C kernels
(:class:`LoopKernels`), and the driver continues from the next sample. Machines without
a C compiler use :meth:`~ident.motion.stick_slip.ClosedLoop.step` for every sample.
"""

from __future__ import annotations

import ctypes
import weakref
from collections.abc import Sequence

import casadi as cs
import numpy as np
from numpy.typing import NDArray

from ident.dynamics.regressor import Regressor
from ident.motion.compiled_chain import DIVERGED, FAILED, chain_kernel, raise_failure
from ident.motion.stick_slip import EVENTS_PER_STEP, STICK_SPEED, ClosedLoop, Stage
from ident.runtime import codegen
from ident.runtime.batch_newton import LU_SOURCE

_HEADER = """
#include <float.h>
#define ND {dof}
typedef struct {{
  const double *kp, *kd, *up, *down, *excess, *speed, *expo, *p;
  double *solved, *fail;  /* closed chains: the configuration solved at the step's start; a failed solve */
}} ident_ctx;
/* One stage's reference: positions, velocities, feedforward torque. */
typedef struct {{
  const double *q, *dq, *ff;
}} ident_stage;

static ident_ctx ident_context(const double* kp, const double* kd, const double* fr, const double* p, double* solved,
                               double* fail) {{
  ident_ctx c = {{kp, kd, fr, fr + ND, fr + 2 * ND, fr + 3 * ND, fr + 4 * ND, p, solved, fail}};
  return c;
}}

static double ident_sign(double a) {{ return (double)((a > 0.0) - (a < 0.0)); }}
"""

#: ``ident_dyn`` and ``ident_start`` of a tree (a closed chain's: :mod:`ident.motion.compiled_chain`).
#: A tree also locates its friction events in C (``IDENT_EVENTS``).
_TREE = """
#define IDENT_EVENTS 1
/* M (row-major) and h at (x, v); 0 on success, 2 when the model cannot be evaluated. */
static int ident_dyn(const ident_ctx* c, const double* x, const double* v, double* m, double* b) {{
{work}
  double out[ND * ND + ND];
  arg[0] = x; arg[1] = v; arg[2] = c->p; res[0] = out;
  if ({name}(arg, res, iw, w, 0)) return 2;
  for (int i = 0; i < ND; ++i) {{
    for (int j = 0; j < ND; ++j) m[i * ND + j] = out[j * ND + i];
    b[i] = out[ND * ND + i];
  }}
  return 0;
}}

/* The configuration a step starts from: a tree's positions are its coordinates. */
static int ident_start(ident_ctx* c, const double* x) {{ (void)c; (void)x; return 0; }}
"""

_STEPS = """
/* The controller's torque. */
static double ident_command(const ident_ctx* c, ident_stage s, int j, const double* x, const double* v) {{
  return s.ff[j] + c->kp[j] * (s.q[j] - x[j]) + c->kd[j] * (s.dq[j] - v[j]);
}}

/* Friction of joints sliding in direction dir at velocities v (Coulomb and Stribeck). */
static void ident_friction(const ident_ctx* c, const double* dir, const double* v, double* f) {{
  for (int j = 0; j < ND; ++j) {{
    double s = c->excess[j] * exp(-pow(fabs(v[j] / c->speed[j]), c->expo[j]));
    f[j] = (dir[j] > 0.0 ? c->up[j] + s : 0.0) - (dir[j] < 0.0 ? c->down[j] + s : 0.0);
  }}
}}

/* a = M^-1 r over the joints not stuck, 0 for the stuck ones; 1 when that block is singular. */
static int ident_reduced(const double* m, const double* r, const int* stuck, double* a) {{
  int idx[ND], piv[ND], nf = 0;
  double mm[ND * ND], rr[ND];
  for (int j = 0; j < ND; ++j) {{ a[j] = 0.0; if (!stuck[j]) idx[nf++] = j; }}
  if (nf == 0) return 0;
  for (int i = 0; i < nf; ++i) {{
    rr[i] = r[idx[i]];
    for (int k = 0; k < nf; ++k) mm[i * nf + k] = m[idx[i] * ND + idx[k]];
  }}
  if (ident_lu(mm, piv, nf) == 0.0) return 1;
  ident_lu_solve(mm, piv, rr, nf);
  for (int i = 0; i < nf; ++i) a[idx[i]] = rr[i];
  return 0;
}}

/* Accelerations with the stuck joints held (ClosedLoop.accel); 0, 3 (singular) or ident_dyn's status. */
static int ident_accel(const ident_ctx* c, ident_stage s, const double* x, const double* v, const int* stuck,
                       const double* dir, double* a) {{
  double m[ND * ND], b[ND], f[ND], r[ND];
  int e = ident_dyn(c, x, v, m, b);
  if (e) return e;
  ident_friction(c, dir, v, f);
  for (int j = 0; j < ND; ++j) r[j] = ident_command(c, s, j, x, v) - b[j] - f[j];
  return ident_reduced(m, r, stuck, a) ? 3 : 0;
}}

/* Karnopp stick test of the joints at rest (ClosedLoop.settle). */
static int ident_settle(const ident_ctx* c, ident_stage s, const double* x, const double* v, const int* at_rest,
                        int* stuck, double* dir) {{
  int any = 0;
  for (int j = 0; j < ND; ++j) {{ dir[j] = ident_sign(v[j]); stuck[j] = at_rest[j] != 0; any |= stuck[j]; }}
  if (!any) return 0;
  double m[ND * ND], b[ND], rhs[ND], f[ND], r[ND], a[ND], ups[ND], dns[ND], scale[ND];
  int e = ident_dyn(c, x, v, m, b);
  if (e) return e;
  for (int j = 0; j < ND; ++j) {{
    rhs[j] = ident_command(c, s, j, x, v) - b[j];
    ups[j] = c->up[j] + c->excess[j];
    dns[j] = c->down[j] + c->excess[j];
    scale[j] = fmax(fmax(ups[j], dns[j]), DBL_MIN);
  }}
  while (any) {{
    ident_friction(c, dir, v, f);
    for (int j = 0; j < ND; ++j) r[j] = rhs[j] - f[j];
    if (ident_reduced(m, r, stuck, a)) return 3;
    double best = -INFINITY, held = 0.0;
    int jb = -1;
    for (int j = 0; j < ND; ++j) {{
      if (!stuck[j]) continue;
      double hold = rhs[j];
      for (int k = 0; k < ND; ++k) hold -= m[j * ND + k] * a[k];
      double e = fmax(hold - ups[j], -dns[j] - hold) / scale[j];
      if (e > best) {{ best = e; jb = j; held = hold; }}
    }}
    if (best <= 0.0) break;
    stuck[jb] = 0;
    dir[jb] = ident_sign(held);
    any = 0;
    for (int j = 0; j < ND; ++j) any |= stuck[j];
  }}
  return 0;
}}

/* One RK4 step of length h over the stages s0, s1 (midpoint), s2 (ClosedLoop._rk4). */
static int ident_rk4(const ident_ctx* c, ident_stage s0, ident_stage s1, ident_stage s2, const double* x,
                     const double* v, double h, const int* stuck, const double* dir, double* x1, double* v1) {{
  double a1[ND], a2[ND], a3[ND], a4[ND], xs[ND], vs[ND];
  int e;
  if ((e = ident_accel(c, s0, x, v, stuck, dir, a1))) return e;
  for (int j = 0; j < ND; ++j) {{ xs[j] = x[j] + h / 2 * v[j]; vs[j] = v[j] + h / 2 * a1[j]; }}
  if ((e = ident_accel(c, s1, xs, vs, stuck, dir, a2))) return e;
  for (int j = 0; j < ND; ++j) {{ xs[j] = x[j] + h / 2 * (v[j] + h / 2 * a1[j]); vs[j] = v[j] + h / 2 * a2[j]; }}
  if ((e = ident_accel(c, s1, xs, vs, stuck, dir, a3))) return e;
  for (int j = 0; j < ND; ++j) {{ xs[j] = x[j] + h * (v[j] + h / 2 * a2[j]); vs[j] = v[j] + h * a3[j]; }}
  if ((e = ident_accel(c, s2, xs, vs, stuck, dir, a4))) return e;
  for (int j = 0; j < ND; ++j) {{
    x1[j] = x[j] + h * v[j] + h * h / 6 * (a1[j] + a2[j] + a3[j]);
    v1[j] = v[j] + h / 6 * (a1[j] + 2 * a2[j] + 2 * a3[j] + a4[j]);
  }}
  return 0;
}}

/* The kernels of a cut step, for ClosedLoop.step: stages given as 3 x 3 x ND (q, dq, ff of each). */
int ident_settle_at(const double* kp, const double* kd, const double* fr, const double* p, double* solved,
                    double* fail, const double* stage, const double* x, const double* v, const int* at_rest, int* stuck,
                    double* dir) {{
  ident_ctx c = ident_context(kp, kd, fr, p, solved, fail);
  ident_stage s = {{stage, stage + ND, stage + 2 * ND}};
  return ident_settle(&c, s, x, v, at_rest, stuck, dir);
}}

int ident_rk4_at(const double* kp, const double* kd, const double* fr, const double* p, double* solved, double* fail,
                 const double* stages, const double* x, const double* v, double h, const int* stuck, const double* dir,
                 double* x1, double* v1) {{
  ident_ctx c = ident_context(kp, kd, fr, p, solved, fail);
  ident_stage s[3];
  for (int i = 0; i < 3; ++i) {{ s[i].q = stages + 3 * i * ND; s[i].dq = s[i].q + ND; s[i].ff = s[i].q + 2 * ND; }}
  return ident_rk4(&c, s[0], s[1], s[2], x, v, h, stuck, dir, x1, v1);
}}

#ifdef IDENT_EVENTS
/* The reference of a tree's loop between samples, for the stages of a cut step. */
typedef struct {{
  const double *q, *dq, *ddq, *pff;  /* positions, velocities, accelerations at the samples; the feedforward's parameters */
  double h;
  double buf[3][3 * ND];  /* a cut step's stages: q, dq, ff of each */
}} ident_ref;

/* The reference at t_k + tau (0 <= tau <= h): the quintic Hermite interpolation of the positions,
   velocities and accelerations at samples k and k + 1, its feedforward M(q; p_ff) ddq + h(q, dq; p_ff)
   (the controller's parameters, as regressor.torques gives it), written to stage i of r->buf. */
static int ident_reference(const ident_ctx* c, ident_ref* r, long long k, double tau, int i, ident_stage* out) {{
  double h = r->h, s = tau / h, s2 = s * s, s3 = s2 * s, s4 = s3 * s, s5 = s4 * s;
  double w[3][6] = {{
    {{1 - 10 * s3 + 15 * s4 - 6 * s5, s - 6 * s3 + 8 * s4 - 3 * s5, 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5,
     10 * s3 - 15 * s4 + 6 * s5, -4 * s3 + 7 * s4 - 3 * s5, 0.5 * s3 - s4 + 0.5 * s5}},
    {{-30 * s2 + 60 * s3 - 30 * s4, 1 - 18 * s2 + 32 * s3 - 15 * s4, s - 4.5 * s2 + 6 * s3 - 2.5 * s4,
     30 * s2 - 60 * s3 + 30 * s4, -12 * s2 + 28 * s3 - 15 * s4, 1.5 * s2 - 4 * s3 + 2.5 * s4}},
    {{-60 * s + 180 * s2 - 120 * s3, -36 * s + 96 * s2 - 60 * s3, 1 - 9 * s + 18 * s2 - 10 * s3,
     60 * s - 180 * s2 + 120 * s3, -24 * s + 84 * s2 - 60 * s3, 3 * s - 12 * s2 + 10 * s3}}}};
  double *q = r->buf[i], *dq = q + ND, *ff = q + 2 * ND, ddq[ND], m[ND * ND], b[ND];
  for (int j = 0; j < ND; ++j) {{
    double a = r->q[k * ND + j], da = h * r->dq[k * ND + j], dda = h * h * r->ddq[k * ND + j];
    double e = r->q[(k + 1) * ND + j], de = h * r->dq[(k + 1) * ND + j], dde = h * h * r->ddq[(k + 1) * ND + j];
    double val[3];
    for (int d = 0; d < 3; ++d)
      val[d] = w[d][0] * a + w[d][1] * da + w[d][2] * dda + w[d][3] * e + w[d][4] * de + w[d][5] * dde;
    q[j] = val[0];
    dq[j] = val[1] / h;
    ddq[j] = val[2] / (h * h);
  }}
  ident_ctx f = *c;
  f.p = r->pff;
  int e = ident_dyn(&f, q, dq, m, b);
  if (e) return e;
  for (int i2 = 0; i2 < ND; ++i2) {{
    ff[i2] = b[i2];
    for (int j = 0; j < ND; ++j) ff[i2] += m[i2 * ND + j] * ddq[j];
  }}
  out->q = q; out->dq = dq; out->ff = ff;
  return 0;
}}

/* ClosedLoop.step in C: the state at sample k + 1 from (x, v) at sample k through the friction events
   (a reversal cuts the step at the crossing, the joint is put at rest and tested for sticking), the
   stages of the cut steps from ident_reference. */
static int ident_step(const ident_ctx* c, ident_ref* r, long long k, ident_stage s0, ident_stage s1, ident_stage s2,
                      const int* sticky, double* x, double* v) {{
  ident_stage st[3] = {{s0, s1, s2}}, cut_st[3];
  int stuck[ND], at_rest[ND], crossed[ND], reversing[ND], e;
  double dir[ND], x1[ND], v1[ND], share[ND], done = 0.0, h = r->h;
  for (int j = 0; j < ND; ++j) at_rest[j] = sticky[j] && v[j] == 0.0;
  if ((e = ident_settle(c, st[0], x, v, at_rest, stuck, dir))) return e;
  for (int it = 0; it < {events}; ++it) {{
    double left = h - done, first = INFINITY;
    if ((e = ident_rk4(c, st[0], st[1], st[2], x, v, left, stuck, dir, x1, v1))) return e;
    int any = 0;
    for (int j = 0; j < ND; ++j) {{
      crossed[j] = sticky[j] && !stuck[j] && v[j] != 0.0 && ident_sign(v1[j]) != ident_sign(v[j]);
      any |= crossed[j];
      share[j] = crossed[j] ? v[j] / (v[j] - v1[j]) : INFINITY;
      if (share[j] < first) first = share[j];
    }}
    if (!any) {{
      memcpy(x, x1, sizeof x1);
      memcpy(v, v1, sizeof v1);
      return 0;
    }}
    double cut = first * left;
    for (int i = 0; i < 3; ++i)
      if ((e = ident_reference(c, r, k, done + cut * i / 2.0, i, &cut_st[i]))) return e;
    if ((e = ident_rk4(c, cut_st[0], cut_st[1], cut_st[2], x, v, cut, stuck, dir, x1, v1))) return e;
    for (int j = 0; j < ND; ++j) {{
      reversing[j] = crossed[j] && share[j] <= first * (1 + 1e-9);
      x[j] = x1[j];
      v[j] = reversing[j] ? 0.0 : v1[j];
    }}
    done += cut;
    left = h - done;
    for (int i = 0; i < 3; ++i)
      if ((e = ident_reference(c, r, k, done + left * i / 2.0, i, &st[i]))) return e;
    for (int j = 0; j < ND; ++j) at_rest[j] = sticky[j] && (stuck[j] || reversing[j]);
    if ((e = ident_settle(c, st[0], x, v, at_rest, stuck, dir))) return e;
  }}
  if ((e = ident_rk4(c, st[0], st[1], st[2], x, v, h - done, stuck, dir, x1, v1))) return e;
  memcpy(x, x1, sizeof x1);
  memcpy(v, v1, sizeof v1);
  return 0;
}}
#endif

/* From sample k0 with state (x, v): log each sample and step, until the last sample or a step with a
   velocity reversal. *at is that sample (logged; x, v its state; a closed chain's solved, its configuration);
   a diverging state fills the rest with NaN and ends at the last sample. The reference rq, rdq, ff holds the
   n samples, then the n - 1 step midpoints. Returns 0, 2 or 3 (ident_accel), or a closed chain's 4 or 5. */
int ident_loop(const double* rq, const double* rdq, const double* ff, const double* kp, const double* kd,
               const double* fr, const double* p, double* solved, double* fail, long long n, long long k0, double h,
               double stick, double* x, double* v, double* q, double* dq, double* tau, long long* at,
               const double* rddq, const double* pff) {{
  ident_ctx c = ident_context(kp, kd, fr, p, solved, fail);
#ifdef IDENT_EVENTS
  ident_ref ref = {{rq, rdq, rddq, pff, h, {{{{0.0}}}}}};
#else
  (void)rddq; (void)pff;
#endif
  int sticky[ND], at_rest[ND], stuck[ND];
  double dir[ND], x1[ND], v1[ND];
  for (int j = 0; j < ND; ++j) sticky[j] = (c.up[j] + c.excess[j] > 0.0) || (c.down[j] + c.excess[j] > 0.0);
  for (long long k = k0; k < n; ++k) {{
    ident_stage s0 = {{rq + k * ND, rdq + k * ND, ff + k * ND}};
    *at = k;
    for (int j = 0; j < ND; ++j) {{
      if (sticky[j] && fabs(v[j]) < stick) v[j] = 0.0;
      q[k * ND + j] = x[j];
      dq[k * ND + j] = v[j];
      tau[k * ND + j] = ident_command(&c, s0, j, x, v);
    }}
    if (k == n - 1) break;
    ident_stage s1 = {{rq + (n + k) * ND, rdq + (n + k) * ND, ff + (n + k) * ND}};
    ident_stage s2 = {{rq + (k + 1) * ND, rdq + (k + 1) * ND, ff + (k + 1) * ND}};
    for (int j = 0; j < ND; ++j) at_rest[j] = sticky[j] && v[j] == 0.0;
    int e = ident_start(&c, x);
    if (!e) e = ident_settle(&c, s0, x, v, at_rest, stuck, dir);
    if (!e) e = ident_rk4(&c, s0, s1, s2, x, v, h, stuck, dir, x1, v1);
    if (e) return e;
    int finite = 1, crossed = 0;
    for (int j = 0; j < ND; ++j) {{
      finite &= isfinite(x1[j]) && isfinite(v1[j]);
      crossed |= sticky[j] && !stuck[j] && v[j] != 0.0 && ident_sign(v1[j]) != ident_sign(v[j]);
    }}
    if (!finite) {{  /* diverged: the rest of the log is not a number (the caller reports it) */
      for (long long i = (k + 1) * ND; i < n * ND; ++i) q[i] = dq[i] = tau[i] = NAN;
      *at = n - 1;
      return 0;
    }}
    if (crossed) {{
#ifdef IDENT_EVENTS
      if ((e = ident_step(&c, &ref, k, s0, s1, s2, sticky, x, v))) return e;
      continue;
#else
      return 0;
#endif
    }}
    memcpy(x, x1, sizeof x1);
    memcpy(v, v1, sizeof v1);
  }}
  return 0;
}}
"""

_FAILURES = {2: "the compiled dynamics could not be evaluated", 3: "Singular matrix"}


def dynamics_function(regressor: Regressor) -> cs.Function:
    """``F(q, dq, p) -> [vec(M); h]`` of a tree: ``M = ∂τ/∂ddq`` column by column and ``h = τ(q, dq, 0)``,
    ``τ = Y(q, dq, ddq) p`` (the torque is linear in ``ddq``, so ``M`` is exact)."""
    q, dq, ddq = regressor.function.sx_in()
    p = cs.SX.sym("p", len(regressor.columns))
    tau = cs.mtimes(regressor.function(q, dq, ddq), p)
    bias = cs.substitute(tau, ddq, cs.SX.zeros(regressor.dof))
    return cs.Function("ident_dynamics", [q, dq, p], [cs.densify(cs.vertcat(cs.vec(cs.jacobian(tau, ddq)), bias))])


def _check(status: int, where: str) -> None:
    """Raise what the Python path raises for a failed C kernel."""
    if status:
        raise np.linalg.LinAlgError(f"{_FAILURES[status]} {where}")


def _pointer(a: NDArray[np.float64] | NDArray[np.int32]) -> int:
    return int(a.ctypes.data)


class CompiledLoop(codegen.Compiled):
    """The C driver of one robot's closed loop (module docstring); ``_lib`` is ``None`` without a compiler."""

    def __init__(self, regressor: Regressor) -> None:
        self.dof = regressor.dof
        if regressor.loops is None:
            self.functions = [dynamics_function(regressor)]
            self.dynamics = _TREE.format(work=codegen.work_arrays(self.functions), name=self.functions[0].name())
        else:
            self.functions, self.dynamics = chain_kernel(regressor)
        self._lib = self._compile()

    def _compile(self) -> ctypes.CDLL | None:
        source = (codegen.generate("ident_loop_model", self.functions) + LU_SOURCE + _HEADER.format(dof=self.dof)
                  + self.dynamics + _STEPS.format(events=EVENTS_PER_STEP))
        p, n, d = ctypes.c_void_p, ctypes.c_longlong, ctypes.c_double
        lib = codegen.load(source, "ident_loop", [p] * 9 + [n, n, d, d] + [p] * 8,
                           "the closed loop is integrated in Python (slower)")
        if lib is not None:
            lib.ident_settle_at.argtypes, lib.ident_settle_at.restype = [p] * 12, ctypes.c_int
            lib.ident_rk4_at.argtypes, lib.ident_rk4_at.restype = [p] * 9 + [d] + [p] * 4, ctypes.c_int
        return lib

    def kernels(self, loop: ClosedLoop) -> LoopKernels:
        """This driver's stick test and RK4 step bound to ``loop``'s controller, friction and plant."""
        assert self._lib is not None
        return LoopKernels(self._lib, loop)


class LoopKernels:
    """The C stick test and RK4 step of one loop (:class:`~ident.motion.stick_slip.StepKernels`), and its
    run over the samples (:meth:`run`)."""

    def __init__(self, lib: ctypes.CDLL, loop: ClosedLoop) -> None:
        f = loop.friction
        self.lib, self.loop, self.dof, self.loops = lib, loop, len(f.up), loop.regressor.loops
        self.gains = [np.ascontiguousarray(a, dtype=float) for a in (loop.ctl.kp, loop.ctl.kd)]
        self.levels = np.ascontiguousarray(np.concatenate([f.up, f.down, f.excess, f.speed, f.exponent]), dtype=float)
        self.plant = np.ascontiguousarray(f.rest, dtype=float)
        #: A closed chain's failed solve, as the C kernel reports it (compiled_chain).
        self.fail = np.zeros(0 if self.loops is None else self.loops.n_free + 2)
        #: The sample of the step :meth:`run` handed back (the one :meth:`settle` and :meth:`rk4` then serve).
        self.at = 0
        self._common = [*map(_pointer, self.gains), _pointer(self.levels), _pointer(self.plant)]

    def _chain(self, solved: NDArray[np.float64] | None) -> list[int | None]:
        """The arguments ``solved`` and ``fail`` of the C functions (``NULL`` for a tree)."""
        return [None, None] if solved is None else [_pointer(solved), _pointer(self.fail)]

    def _solved(self) -> NDArray[np.float64] | None:
        """A closed chain's configuration solved at the step's start (``ClosedLoop.solved``), a copy."""
        return None if self.loops is None else np.array(self.loop.solved, dtype=float)

    def _check(self, status: int, where: str) -> None:
        """Raise what the Python path raises for a failed C kernel at sample :attr:`at`."""
        if status in (FAILED, DIVERGED):
            assert self.loops is not None
            raise_failure(self.loops, status, self.fail, self.at)
        _check(status, where)

    def settle(self, stage: Stage, x: NDArray[np.float64], v: NDArray[np.float64], at_rest: NDArray[np.bool_]
               ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """The joints that stay stuck and the friction directions (:meth:`ClosedLoop.settle`)."""
        packed = np.ascontiguousarray(np.concatenate(stage), dtype=float)
        x, v = (np.ascontiguousarray(a, dtype=float) for a in (x, v))
        rest = np.ascontiguousarray(at_rest, dtype=np.int32)
        stuck, direction = np.zeros(self.dof, np.int32), np.zeros(self.dof)
        solved = self._solved()
        self._check(self.lib.ident_settle_at(*self._common, *self._chain(solved), _pointer(packed), _pointer(x), _pointer(v),
                                             _pointer(rest), _pointer(stuck), _pointer(direction)),
                    "in a stick test of the closed loop")
        return stuck.astype(bool), direction

    def rk4(self, stages: Sequence[Stage], x: NDArray[np.float64], v: NDArray[np.float64], h: float,
            stuck: NDArray[np.bool_], direction: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One RK4 step of length ``h`` in a friction mode (:meth:`ClosedLoop._rk4`)."""
        packed = np.ascontiguousarray(np.concatenate([np.concatenate(s) for s in stages]), dtype=float)
        x, v, direction = (np.ascontiguousarray(a, dtype=float) for a in (x, v, direction))
        held = np.ascontiguousarray(stuck, dtype=np.int32)
        x1, v1 = np.empty(self.dof), np.empty(self.dof)
        solved = self._solved()
        self._check(self.lib.ident_rk4_at(*self._common, *self._chain(solved), _pointer(packed), _pointer(x), _pointer(v),
                                          h, _pointer(held), _pointer(direction), _pointer(x1), _pointer(v1)),
                    "in a step of the closed loop")
        return x1, v1

    def run(self, k: int, x: NDArray[np.float64], v: NDArray[np.float64], q: NDArray[np.float64],
            dq: NDArray[np.float64], tau: NDArray[np.float64]) -> int:
        """Log samples from ``k`` (state ``x``, ``v``, updated in place) into ``q``, ``dq``, ``tau`` and
        step, up to the last sample or a step with a velocity reversal; returns that sample (a closed
        chain's ``ClosedLoop.solved`` is then its configuration, as the steps in between left it).

        Raises
        ------
        numpy.linalg.LinAlgError
            A singular mass matrix (as :func:`numpy.linalg.solve` raises on the Python path).
        ident.dynamics.closure.LoopError
            A closed chain's loops do not close, or only near a singularity, at a stage (as
            :meth:`~ident.dynamics.closure.LoopSystem.positions` raises it), or the loop diverged
            (:mod:`ident.motion.compiled_chain`).
        """
        loop = self.loop
        reference = [np.ascontiguousarray(a, dtype=float) for a in (loop.r_q, loop.r_dq, loop.ff, loop.r_ddq, loop.ctl.feedforward)]
        at = ctypes.c_longlong(k)
        solved = self._solved()
        status = self.lib.ident_loop(*map(_pointer, reference[:3]), *self._common, *self._chain(solved), loop.n, k, loop.h,
                                     STICK_SPEED, _pointer(x), _pointer(v), _pointer(q), _pointer(dq), _pointer(tau),
                                     ctypes.byref(at), *map(_pointer, reference[3:]))
        self.at = at.value
        if solved is not None:
            loop.solved = solved
        self._check(status, f"at sample {at.value} of the closed loop")
        return at.value


#: Drivers built, by the identity of their regressor (a regressor need not be hashable).
_DRIVERS: dict[int, tuple[weakref.ref[Regressor], CompiledLoop | None]] = {}


def compiled_loop(regressor: Regressor) -> CompiledLoop | None:
    """The compiled driver of a robot's closed loop, built once per regressor; ``None`` without a C
    compiler (or for loops that leave no passive joint to solve)."""
    if regressor.loops is not None and not regressor.loops.passive:
        return None
    known = _DRIVERS.get(id(regressor))
    if known is None or known[0]() is not regressor:
        for key in [key for key, (ref, _) in _DRIVERS.items() if ref() is None]:
            del _DRIVERS[key]
        driver = CompiledLoop(regressor)
        known = (weakref.ref(regressor), driver if driver.compiled else None)
        _DRIVERS[id(regressor)] = known
    return known[1]


def integrate(loop: ClosedLoop, start: NDArray[np.float64] | None = None, compiled: bool = True
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Positions, velocities and logged commands ``(n, dof)`` of ``loop`` at its samples, from the
    positions ``start`` (default: the reference's first) at the reference's velocity: the C driver
    where there is one (and ``compiled``), :meth:`~ident.motion.stick_slip.ClosedLoop.step` for the
    steps it hands back and everywhere else.

    The logged torque is the instantaneous command at each sample, so samples satisfy the
    dynamics exactly where no joint sticks; a zero-order-held command would instead lag the
    differentiated motion by half a sample and bias the fit.
    """
    n, dof = loop.n, loop.regressor.dof
    q, dq, tau = np.empty((n, dof)), np.empty((n, dof)), np.empty((n, dof))
    x = np.array(loop.r_q[0] if start is None else start, dtype=float)
    v = loop.r_dq[0].copy()
    driver = compiled_loop(loop.regressor) if compiled else None
    kernels = None if driver is None else driver.kernels(loop)
    loop.kernels = kernels
    sticky = loop.friction.sticky
    k = 0
    while True:
        if kernels is not None:
            k = kernels.run(k, x, v, q, dq, tau)
        else:
            v = np.where(sticky & (np.abs(v) < STICK_SPEED), 0.0, v)
            q[k], dq[k], tau[k] = x, v, loop.command(loop.stage(k), x, v)
        if k == n - 1:
            return q, dq, tau
        x, v = (np.array(a, dtype=float) for a in loop.step(k, x, v))
        k += 1
