"""Benchmark: ``ident fit --estimator physical`` (the SDP) against the OLS fit of the same 1 h log.

Log: the 7-DOF Panda model ``datasets/panda_gaz2019/model.yaml`` (viscous, Coulomb and offset
friction: 70 standard, 64 base parameters), a random multisine at 1 kHz for 1 h written by
``ident simulate`` (MCAP, 1 % torque noise, 20-bit encoders), generated once into
``build/bench`` and reused.

Both fits run end to end (start-up, model, reading, processing, estimation) in child
processes with single-threaded BLAS, alternately, ``--repeat`` times; wall time min and median.
The peer is ``ident fit --estimator ols`` on the same file; ``ratio`` = OLS time / physical
time (medians): below 1 since the physical fit does everything the OLS fit does (WLS included)
and then solves the SDP; the seconds it adds are printed beside it (the target: seconds, not
minutes). One more in-process physical fit times the SDP alone (``ident.physical.solve_physical``,
both solves of the no-prior case) and prints the solver, status and residual increase.

Run: ``make bench`` or ``.venv/bin/python bench/physical.py [--repeat N] [--minutes M]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit import BIN, CACHE, ENV, SIMULATE, measure  # noqa: E402 - bench/fit.py's log settings and timer

MODEL = ROOT / "datasets" / "panda_gaz2019" / "model.yaml"


def log_file(minutes: int) -> Path:
    """The simulated Panda log of that length, written once."""
    path = CACHE / f"panda_gaz2019_{minutes * 60}s.mcap"
    if not path.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        subprocess.run([str(BIN / "ident"), "simulate", str(MODEL), *SIMULATE, "--duration", str(minutes * 60),
                        "--out", str(path)], check=True, stdout=subprocess.DEVNULL, env=ENV)
    return path


def sdp_alone(log: Path) -> tuple[float, dict]:
    """Seconds of the SDP in one in-process physical fit of ``log``, and its ``physical`` record."""
    import ident.physical as physical
    from ident.fit import fit
    from ident.pipeline import load_logs, setup_model
    from ident.signals import Processing

    setup = setup_model(MODEL, None, None)
    seconds = []
    original = physical.solve_physical

    def timed(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        start = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            seconds.append(time.perf_counter() - start)

    physical.solve_physical = timed
    try:
        result = fit(setup.regressor, setup.base, load_logs([log], setup.robot, "/joint_states", np.ones(setup.robot.dof)),
                     Processing(), "physical")
    finally:
        physical.solve_physical = original
    assert result.physical is not None
    return seconds[0], result.physical


def main() -> None:
    """Time both fits and print the ``ratio`` line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="timings per fit (min and median printed)")
    parser.add_argument("--minutes", type=int, default=60, help="log length")
    args = parser.parse_args()
    log = log_file(args.minutes)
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
          f"(min over min {min(times['ols']) / min(times['physical']):.2f}); the SDP adds {phys - ols:.2f} s")
    record = doc["physical"]
    print(f"{label}: physical fit: solver {record['solver']}, status {record['status']}, residual increase "
          f"{record['residual_increase_percent']:+.4f} points over WLS, {len(record['active_constraints'])} active "
          f"constraints, smallest pseudo-inertia eigenvalue {min(record['min_pseudo_inertia_eigenvalue'].values()):.3g}")
    seconds, _ = sdp_alone(log)
    print(f"{label}: the SDP alone (in process, ident.physical.solve_physical): {seconds:.2f} s")


if __name__ == "__main__":
    main()
