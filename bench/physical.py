"""Benchmark: ``ident fit --estimator physical`` (the SDP) against the OLS fit of the same 1 h log.

Log: the 7-DOF Panda model ``datasets/panda_gaz2019/model.yaml`` (viscous, Coulomb and offset
friction: 70 standard, 64 base parameters), a random multisine at 1 kHz for 1 h written by
``ident simulate`` (MCAP, 1 % torque noise, 20-bit encoders), generated once into
``build/bench`` and reused. The truth is the model file's nominal, whose published viscous
friction ``Fv6`` is negative (Gaz et al.'s CLS value): the physical fit's ``Fv6 ≥ 0`` is active
and costs chi-square, as it should.

Both fits run end to end (start-up, model, reading, processing, estimation) in child
processes with single-threaded BLAS, alternately, ``--repeat`` times; wall time min and median.
The peer is ``ident fit --estimator ols`` on the same file; ``ratio`` = OLS time / physical
time (medians): below 1 since the physical fit does everything the OLS fit does (WLS included)
and then solves the SDP; the seconds it adds are printed beside it (the target: seconds, not
minutes). On a shared machine the end-to-end difference drowns in the noise of the processing
(tens of seconds), so the SDP is also timed alone: one more in-process physical fit captures its
inputs, then ``ident.estimation.physical.solve_physical`` (both solves of the no-prior case) runs
``--repeat`` times on them.

Run: ``make bench`` or ``.venv/bin/python bench/physical.py [--repeat N] [--minutes M]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit import BIN, log_file, measure  # noqa: E402 - bench/fit.py's simulated logs and timer

MODEL = ROOT / "datasets" / "panda_gaz2019" / "model.yaml"


def sdp_alone(log: Path, repeat: int) -> list[float]:
    """Seconds of ``repeat`` SDP solves (``ident.estimation.physical.solve_physical``) on the observations of
    one in-process physical fit of ``log``."""
    import ident.estimation.physical as physical
    from ident.estimation.fit import fit
    from ident.estimation.inputs import load_logs, setup_model
    from ident.logs.processing import Processing

    setup = setup_model(MODEL, None, None)
    inputs = []
    original = physical.solve_physical

    def capture(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        inputs.append(args)
        return original(*args, **kwargs)

    physical.solve_physical = capture
    try:
        fit(setup.regressor, setup.base, load_logs([log], setup.robot, "/joint_states", np.ones(setup.robot.dof)),
            Processing(), "physical")
    finally:
        physical.solve_physical = original
    seconds = []
    for _ in range(repeat):
        start = time.perf_counter()
        original(*inputs[0])
        seconds.append(time.perf_counter() - start)
    return seconds


def main() -> None:
    """Time both fits and print the ``ratio`` line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="timings per fit (min and median printed)")
    parser.add_argument("--minutes", type=int, default=60, help="log length")
    args = parser.parse_args()
    log = log_file(args.minutes, MODEL, "panda_gaz2019")
    label = f"Panda {args.minutes} min at 1 kHz ({log.stat().st_size / 2**20:.0f} MiB MCAP)"
    times: dict[str, list[float]] = {"ols": [], "physical": []}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            for estimator in times:
                out = Path(tmp) / f"{estimator}.json"
                wall, _ = measure([str(BIN / "ident"), "fit", str(log), "--model", str(MODEL), "--estimator", estimator,
                                   "--out", str(out), "--force"])
                times[estimator].append(wall)
        doc = json.loads((Path(tmp) / "physical.json").read_text())
    for estimator, walls in times.items():
        print(f"{label}: ident fit --estimator {estimator}: wall min {min(walls):.2f} s, median {np.median(walls):.2f} s")
    ols, phys = np.median(times["ols"]), np.median(times["physical"])
    print(f"{label}: time, OLS fit / physical fit (medians): ratio {ols / phys:.2f} "
          f"(min over min {min(times['ols']) / min(times['physical']):.2f}); the physical fit takes "
          f"{min(times['physical']) - min(times['ols']):+.2f} s more (minima), {phys - ols:+.2f} s (medians)")
    record = doc["physical"]
    print(f"{label}: physical fit: solver {record['solver']}, status {record['status']}, residual increase "
          f"{record['residual_increase_percent']:+.4f} points over WLS, {len(record['active_constraints'])} active "
          f"constraints, smallest pseudo-inertia eigenvalue {min(record['min_pseudo_inertia_eigenvalue'].values()):.3g}")
    seconds = sdp_alone(log, args.repeat)
    print(f"{label}: the SDP alone (in process, ident.estimation.physical.solve_physical, no prior: two solves): "
          f"min {min(seconds):.2f} s, median {np.median(seconds):.2f} s")

if __name__ == "__main__":
    main()
