"""Benchmark: condition number of ident's excitation design vs two peers, same run, KUKA KR15.

Problem (the same for everyone): the KR15 of ``datasets/kuka_kr15/model.yaml`` with the file's
friction and rotor terms and limits, a multisine of L = 5 harmonics over one 10 s period, a table
in front of the robot, a pillar beside it and the floor (z = 0), clearance 0.05 m; every result
is checked on the 1 kHz grid (``Designer.fine_check``) and only feasible ones count.

- Ours: ``Designer(...).design()`` (3 starts in parallel processes, default settings), timed
  end to end (problem set-up included) for each seed of ``--seeds``; min and median printed.
- Peer 1, random search: ``Multisine.random_within`` draws until 200 are feasible; best cond.
  Draws violating a limit on a 10 Hz or 100 Hz subset of the 1 kHz grid are rejected without the
  full check: a subset violation is a fine-grid violation, so the result is that of checking all.
- Peer 2, ``scipy.optimize.differential_evolution`` over the Designer's scaled decision vector
  (``Designer.pack``/``unpack``, bounds [-1, 1]), started from a population of random multisines,
  objective the cond at 100 Hz plus a large penalty for any violated limit, stopped after our
  median wall time; its population is then checked on the 1 kHz grid and the best feasible
  member counts. Both peers' ratios are taken against our worst cond over the seeds.

Round trip (the σ criterion): our design and the random-best multisine are each run in a
30 s closed-loop simulation (``ident.motion.simulate``: 5 Hz PD servo with the full-model feedforward,
friction included, as ``ident simulate --closed-loop`` runs it; Karnopp stick–slip friction;
1 kHz, 1 % torque noise, 2^20-count encoders) and identified (``ident.estimation.fit``: WLS with the
library's processing and σ defaults, as ``ident fit --estimator wls``); printed: the mean σ % over the base parameters
whose truth is not zero, the share of parameters whose truth is within ±3σ, and the ratio of
the mean σ %.

Run: ``.venv/bin/python bench/design.py [--quick] [--seeds 0,3,6]``. Prints one ``ratio X`` line per
comparison, X = peer cond / our cond, or peer σ / our σ (X > 1: ident's design is better).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import differential_evolution
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from excitation.design import Designer, DesignSettings, relative_weights  # noqa: E402
from excitation.environment import load_environment  # noqa: E402
from ident.estimation.first_pass import LogData  # noqa: E402
from ident.estimation.fit import fit  # noqa: E402
from ident.estimation.inputs import ModelSetup, setup_model  # noqa: E402
from ident.logs.processing import Processing  # noqa: E402
from ident.motion.simulate import Noise, default_controller, simulate  # noqa: E402
from ident.motion.trajectory import Multisine  # noqa: E402

MODEL = ROOT / "datasets/kuka_kr15/model.yaml"
ENV = load_environment(ROOT / "datasets/kuka_kr15/obstacles.yaml")  # table, pillar, floor z = 0, margin 0.05 m
#: Objective of an infeasible DE candidate: PENALTY * (1 + summed violations, SI units).
PENALTY = 1e6
#: DE population size and the rate (Hz) of its objective's grid, a subset of the 1 kHz grid.
DE_POPULATION = 100
DE_RATE = 100.0


def random_draw(designer: Designer, rng: np.random.Generator) -> Multisine:
    """A random multisine within the model's limits (the peers' common starting point)."""
    s = designer.s
    return Multisine.random_within(designer.robot.actuated_names, list(zip(designer.lo, designer.hi)),
                                   designer.vel, designer.acc, s.frequency, s.harmonics, rng)


def random_search(designer: Designer, target: int, rng: np.random.Generator,
                  max_draws: int) -> tuple[int, int, float, Multisine | None]:
    """Draw until ``target`` draws are feasible on the fine grid; (drawn, feasible, best cond, best)."""
    t = designer.fine_times()
    steps = [int(round(designer.s.fine_rate / rate)) for rate in (10.0, 100.0)]
    drawn, feasible, best, best_traj = 0, 0, np.inf, None
    while feasible < target and drawn < max_draws:
        traj = random_draw(designer, rng)
        drawn += 1
        if not all(designer.margins_at(*traj.evaluate(t[::step])).feasible for step in steps):
            continue
        margins, cond = designer.fine_check(traj)
        if margins.feasible:
            feasible += 1
            if cond < best:
                best, best_traj = cond, traj
    return drawn, feasible, best, best_traj


def de_search(designer: Designer, budget: float, rng: np.random.Generator) -> tuple[float, int, int]:
    """Differential evolution for ``budget`` seconds; (best fine-grid feasible cond, evaluations,
    generations)."""
    t = designer.fine_times()[:: int(round(designer.s.fine_rate / DE_RATE))]
    unpack, evaluations = designer.unpack, 0
    deadline = time.perf_counter() + budget

    def objective(x: NDArray[np.float64]) -> float:
        nonlocal evaluations
        if time.perf_counter() > deadline:  # out of time: reject without evaluating
            return 10 * PENALTY
        evaluations += 1
        q, dq, ddq = unpack(x).evaluate(t)
        violation = -sum(min(v, 0.0) for v in designer.margins_at(q, dq, ddq).values.values())
        return PENALTY * (1 + violation) if violation > 0 else designer.condition(q, dq, ddq)

    def out_of_time(intermediate_result: object) -> bool:
        return time.perf_counter() > deadline

    init = np.array([designer.pack(random_draw(designer, rng)) for _ in range(DE_POPULATION)])
    res = differential_evolution(objective, [(-1.0, 1.0)] * init.shape[1], init=np.clip(init, -1, 1),
                                 callback=out_of_time, polish=False, maxiter=10**6, tol=0, rng=rng)
    for k in np.argsort(res.population_energies):
        if res.population_energies[k] >= PENALTY:
            break
        margins, cond = designer.fine_check(unpack(res.population[k]))
        if margins.feasible:
            return cond, evaluations, res.nit
    return np.inf, evaluations, res.nit


def round_trip(setup: ModelSetup, traj: Multisine) -> tuple[float, float]:
    """Closed-loop simulation along ``traj`` and fit (module doc); (mean σ %, share within ±3σ)."""
    reg, base = setup.regressor, setup.base
    truth = base.beta(reg.nominal)
    nonzero = relative_weights(truth) > 0
    noise = Noise(encoder_counts=2**20, position_std=1e-5, torque_relative=0.01)
    ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0])
    t, q, _, tau = simulate(reg, reg.nominal, traj.evaluate, 30.0, 1000.0, np.random.default_rng(1), noise, ctl)
    res = fit(reg, base, [LogData("round trip", t, q, None, tau)], Processing(), "wls")
    within = float(np.mean(np.abs(res.values - truth) <= 3 * res.std))
    return float(np.mean(100 * res.std[nonzero] / np.abs(truth[nonzero]))), within


def main() -> None:
    """Design for every seed, run both peers with the same problem and print the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: seed 0 only, 1 start of 50 iterations, "
                                                               "20 feasible random draws")
    parser.add_argument("--seeds", default="0,3,6", help="comma list of design seeds (the first also seeds both peers)")
    args = parser.parse_args()
    seeds = [0] if args.quick else [int(v) for v in args.seeds.split(",")]
    setup = setup_model(MODEL, None, None)
    quick = {"starts": 1, "max_iter": 50} if args.quick else {}
    runs = []
    for seed in seeds:
        t0 = time.perf_counter()
        settings = DesignSettings(duration=10.0, harmonics=5, seed=seed, **quick)
        designer = Designer(setup.robot, setup.regressor, setup.base, ENV, settings)
        ours = designer.design()
        runs.append((time.perf_counter() - t0, ours, designer))
        label = (f"{setup.robot.name}, {setup.base.count} base parameters, L = {settings.harmonics}, "
                 f"{settings.duration:g} s, checked at {settings.fine_rate:g} Hz")
        print(f"{label}: ident Designer (seed {seed}, starts={settings.starts}, {designer._workers()} processes) cond "
              f"{ours.cond:.4g} in {runs[-1][0]:.1f} s; {ours.status}; IPOPT per start: "
              f"{', '.join(s['ipopt_status'] for s in ours.starts)}", flush=True)
    times = np.array([r[0] for r in runs])
    conds = np.array([r[1].cond for r in runs])
    elapsed, worst = float(np.median(times)), float(conds.max())
    print(f"{label}: wall time over seeds {','.join(map(str, seeds))}: min {times.min():.1f} s, median {elapsed:.1f} s "
          f"(target <= 30 s); cond min {conds.min():.4g}, median {np.median(conds):.4g}, max {worst:.4g}")
    _, ours, designer = runs[0]

    target = 20 if args.quick else 200
    drawn, feasible, best, best_traj = random_search(designer, target, np.random.default_rng(seeds[0]), 1000 * target)
    print(f"{label}: random search (Multisine.random_within) {drawn} drawn, {feasible} feasible, "
          f"best cond {best:.4g}; ratio {best / worst:.2f} against our worst cond over the seeds (target >= 2.5)",
          flush=True)

    de_cond, evaluations, generations = de_search(designer, elapsed, np.random.default_rng(seeds[0]))
    print(f"{label}: scipy differential_evolution ({elapsed:.1f} s = our median, {evaluations} evaluations at "
          f"{DE_RATE:g} Hz, {generations} generations) best feasible cond {de_cond:.4g}; ratio {de_cond / worst:.2f} "
          "against our worst cond over the seeds (target >= 2.5)", flush=True)

    if best_traj is not None:
        ours_rsd, ours_in = round_trip(setup, ours.trajectory)
        rand_rsd, rand_in = round_trip(setup, best_traj)
        print(f"{label}: closed-loop round trip (seed {seeds[0]} design), mean σ {ours_rsd:.3g} % (truth within ±3σ: "
              f"{100 * ours_in:.0f} %) vs random best {rand_rsd:.3g} % ({100 * rand_in:.0f} %); ratio "
              f"{rand_rsd / ours_rsd:.2f} (target > 1)")


if __name__ == "__main__":
    with threadpool_limits(1):  # BLAS threads only spin on this 2-core machine (every method alike)
        main()
