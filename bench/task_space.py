"""Benchmark: ``ident design --space platform`` against the joint-space design, same run.

Problem (the same for both spaces): the Isoglide-4 T3R1 (``datasets/isoglide4_t3r1``, seed 001's
machine, driven in Cartesian space) and the Delta (``datasets/delta``) with their files' friction,
rotor terms and limits, no obstacles, a multisine of ``--harmonics`` harmonics over one
``--duration`` s period on a ``--grid``-point grid, ``--starts`` seeded starts in one process
(``workers=1``, so the timings are not those of a shared pool), the best feasible start kept;
every design is checked on the 1 kHz grid (``Designer.design``). The only difference is
``DesignSettings.space``: ``"joints"`` (the multisine on the actuated joints, the passive ones
solved at the grid points) or ``"platform"`` (on the platform's coordinates, every joint by
inverse kinematics with exact derivatives, :mod:`excitation.task_space`).

Timed end to end (problem set-up, compilation included), ``--repeats`` times with the first
seed, alternating between the spaces; min and median printed. The condition number is deterministic for given seeds but depends
much on where the starts begin (the two spaces draw different random starts), so it is compared
over the designs of every seed of ``--seeds`` (``--starts`` starts from each): the median and
the best.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/task_space.py [--quick]``. Prints one
``ratio X`` line per comparison, X = cond joints / cond platform and X = time joints / time
platform (X > 1: the platform space is better).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from excitation.design import Design, Designer, DesignSettings  # noqa: E402
from excitation.environment import Environment  # noqa: E402
from ident.estimation.inputs import setup_model  # noqa: E402

MODELS = {"isoglide4_t3r1": ROOT / "datasets/isoglide4_t3r1/model.yaml", "delta": ROOT / "datasets/delta/model.yaml"}
SPACES = ("joints", "platform")


def run(model: Path, space: str, seed: int, args: argparse.Namespace) -> tuple[Design, float]:
    """One design, timed from the model file to the checked result."""
    t0 = time.perf_counter()
    setup = setup_model(model, None, None)
    settings = DesignSettings(duration=args.duration, harmonics=args.harmonics, grid=args.grid, starts=args.starts,
                              seed=seed, workers=1, space=space)
    design = Designer(setup.robot, setup.regressor, setup.base, Environment(), settings).design()
    return design, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 harmonics, 40 grid points, 1 start, 2 repeats")
    parser.add_argument("--harmonics", type=int, default=4)
    parser.add_argument("--grid", type=int, default=60)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--starts", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", default="0,10,20", help="first seed of each design compared (comma list)")
    args = parser.parse_args()
    if args.quick:
        args.harmonics, args.grid, args.starts, args.repeats, args.seeds = 2, 40, 1, 2, "0"
    seeds = [int(s) for s in args.seeds.split(",")]
    print(f"settings: {args.harmonics} harmonics, {args.duration:g} s period, grid {args.grid}, {args.starts} starts "
          f"per design, seeds {seeds}, {args.repeats} timed repeats")
    with threadpool_limits(1):
        for name, model in MODELS.items():
            cond, times = {}, {}
            # the timed repeats alternate between the spaces, so that a change of the machine's load
            # (it is shared) weighs on both alike
            runs = {space: [] for space in SPACES}
            for _ in range(args.repeats):
                for space in SPACES:
                    runs[space].append(run(model, space, seeds[0], args))
            for space in SPACES:
                designs = [runs[space][0][0]] + [run(model, space, seed, args)[0] for seed in seeds[1:]]
                cond[space], times[space] = [d.cond for d in designs], [seconds for _, seconds in runs[space]]
                for seed, design in zip(seeds, designs):
                    iterations = sum(s["iterations"] for s in design.starts)
                    print(f"{name} {space} seed {seed}: cond {design.cond:.4g} ({design.predicted_rsd:.3g} % predicted "
                          f"mean σ, {iterations} IPOPT iterations)")
                print(f"{name} {space}: time min {min(times[space]):.2f} s, median {statistics.median(times[space]):.2f} s")
            for stat, f in (("median", statistics.median), ("best", min)):
                cj, cp = f(cond["joints"]), f(cond["platform"])
                print(f"{name}: cond {stat} over seeds joints {cj:.4g} / platform {cp:.4g}: ratio {cj / cp:.3g}")
            for stat, f in (("min", min), ("median", statistics.median)):
                tj, tp = f(times["joints"]), f(times["platform"])
                print(f"{name}: time {stat} joints {tj:.2f} s / platform {tp:.2f} s: ratio {tj / tp:.3g}")


if __name__ == "__main__":
    main()
