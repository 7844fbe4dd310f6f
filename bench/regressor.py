"""Benchmark: samples/s of ident's regressor vs pinocchio's, same run, UR5 and Panda.

Peer: ``pinocchio.computeJointTorqueRegressor`` called per sample from a Python loop (the way
a Python identification script uses it). Ours: the compiled batch regressor on a batch of
1e5 samples, single-threaded and with the default worker threads. Also shows that a stacked
product over 1e6 samples (``Y @ p``) runs chunk by chunk with bounded memory.

Run: ``make bench`` or ``.venv/bin/python bench/regressor.py``. Prints one ``ratio X`` line per
comparison (X > 1: ident is faster).
"""

from __future__ import annotations

import sys
import sysconfig
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ident.models.model_file import load_model  # noqa: E402
from ident.dynamics.regressor import build_regressor  # noqa: E402
from ident.models.urdf import read_urdf  # noqa: E402

ROBOTS = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"
CASES = {
    "UR5": ("ur_description/urdf/ur5_robot.urdf", ()),
    "Panda": ("panda_description/urdf/panda.urdf", ("panda_finger_joint1", "panda_finger_joint2")),
}
N_OURS = 100_000
N_PEER = 20_000


def states(n: int, dof: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random joint states."""
    return rng.uniform(-3, 3, (n, dof)), rng.uniform(-2, 2, (n, dof)), rng.uniform(-8, 8, (n, dof))


def best_of(repeats: int, fn) -> float:  # noqa: ANN001
    """Best wall time of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    """Run every comparison and print the ratios."""
    rng = np.random.default_rng(0)
    for label, (rel, locked) in CASES.items():
        path = ROBOTS / rel
        model = pin.buildModelFromUrdf(str(path))
        if locked:
            model = pin.buildReducedModel(model, [model.getJointId(n) for n in locked], pin.neutral(model))
        data = model.createData()
        robot = read_urdf(path, locked={n: 0.0 for n in locked}).with_drive_terms(frozenset(), False)
        reg = build_regressor(robot)
        q, dq, ddq = states(N_OURS, robot.dof, rng)

        def peer() -> None:
            for k in range(N_PEER):
                pin.computeJointTorqueRegressor(model, data, q[k], dq[k], ddq[k])

        t_peer = best_of(3, peer) / N_PEER
        chunk = 10_000
        buffer = np.empty((chunk, robot.dof, len(reg.names)))  # reused, as pinocchio reuses its Data

        def ours_chunked() -> None:
            for s in range(0, N_OURS, chunk):
                reg(q[s : s + chunk], dq[s : s + chunk], ddq[s : s + chunk], out=buffer)

        threads = reg._batch.threads  # noqa: SLF001 - benchmark reports both settings
        reg._batch.threads = 1  # noqa: SLF001
        t_one = best_of(3, ours_chunked) / N_OURS
        reg._batch.threads = threads  # noqa: SLF001
        t_all = best_of(3, ours_chunked) / N_OURS
        print(f"{label}: pinocchio computeJointTorqueRegressor (Python loop) {t_peer * 1e6:.2f} us/sample, "
              f"{1 / t_peer:,.0f} samples/s")
        print(f"{label}: ident compiled, 1 thread {t_one * 1e6:.2f} us/sample, {1 / t_one:,.0f} samples/s; "
              f"ratio {t_peer / t_one:.2f}")
        print(f"{label}: ident compiled, {threads} threads {t_all * 1e6:.2f} us/sample, {1 / t_all:,.0f} samples/s; "
              f"ratio {t_peer / t_all:.2f}")

    # Memory: tau = Y @ p over 1e6 samples never holds all of Y (which would be 1e6*6*60*8 B = 2.9 GB).
    robot = load_model(ROBOTS / CASES["UR5"][0], frozenset(), False)
    reg = build_regressor(robot)
    n = 1_000_000
    q, dq, ddq = states(n, robot.dof, rng)
    tracemalloc.start()
    t0 = time.perf_counter()
    reg.torques(q, dq, ddq, reg.nominal)
    elapsed = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    full = n * robot.dof * len(reg.names) * 8
    print(f"UR5 1e6-sample Y@p: {elapsed:.2f} s, peak extra memory {peak / 2**20:.0f} MiB vs {full / 2**20:.0f} MiB "
          f"for the whole Y; ratio {full / peak:.1f}")


if __name__ == "__main__":
    main()
