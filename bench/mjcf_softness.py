"""Study: how stiff the equality constraints of an exported MJCF model can be, simulated forward.

For every closed-chain dataset (five-bar, Delta, hexapod, Isoglide-4, pick-and-place 4-DOF) a fit
of known consistent parameters (``tests/fit_builders.py``, seed 5) is exported and simulated from
its ``home`` key as ``tests/mjcf_simulation.py`` describes (``ident torque`` plus a PD loop along
a smooth trajectory from home, Coulomb friction applied, frictionloss and limits off).

Per setting (``solimp`` impedance d = dmin = dmax, width 0.001; ``solref`` time constant tc,
damping ratio 1; time step h) and integrator (Euler, implicitfast), printed: the largest tracking
error of the actuated joints over the trajectory's amplitude, the largest equality violation
(norm of ``efc_pos`` of one equality, m or rad), the largest kinetic energy over the trajectory's
(``mjENBL_ENERGY``), and whether the state stayed finite.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/mjcf_softness.py [--duration 3]`` (a few minutes).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
from pathlib import Path

import mujoco

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from mjcf_simulation import CASES, Case  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--impedance", type=float, nargs="+", default=[0.9, 0.99, 0.999, 0.9999, 0.99999])
    parser.add_argument("--timeconst", type=float, nargs="+", default=[0.02, 0.008, 0.004, 0.002])
    parser.add_argument("--step", type=float, nargs="+", default=[0.002, 0.001])
    parser.add_argument("--cases", nargs="+", default=list(CASES))
    args = parser.parse_args()
    integrators = {"Euler": mujoco.mjtIntegrator.mjINT_EULER, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
    fine = min(args.step) / 2
    with tempfile.TemporaryDirectory() as tmp:
        cases = {n: Case(ROOT / "datasets" / n / "model.yaml", CASES[n], Path(tmp), args.duration, fine)
                 for n in args.cases}
    print("case | integrator | h | solimp d | solref tc | tracking/amplitude | violation | KE/KE_ref | finite")
    for (name, case), (label, integ), h, d, tc in itertools.product(cases.items(), integrators.items(), args.step,
                                                                     args.impedance, args.timeconst):
        e, v, ke, ok = case.simulate(d, tc, h, integ)
        print(f"{name} | {label} | {h:g} | {d:g} | {tc:g} | {e:.3e} | {v:.3e} | {ke:.3f} | {ok}", flush=True)


if __name__ == "__main__":
    main()
