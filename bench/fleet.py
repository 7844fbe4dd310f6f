"""Benchmark: ``ident fit`` of many logs serially against ``--workers 2`` (a local Dask cluster).

Logs: the bundled KUKA KR15 (6 DOF), ``ident simulate`` multisines at 1 kHz with 1 % torque noise
and 20-bit encoders, one seed per log (distinct logs: a fit refuses the same log twice), written
once into ``build/bench`` and reused.

1. ``ident fit LOG... --model KR15`` (default uncertainty: HAC) in a child process, against the same
   command with ``--workers 2`` (cluster start-up included), on this 2-core machine; target
   ratio ≥ 1.6. Also the serial fit with ``IDENT_THREADS=1``: the work on one thread that each
   local worker does with its share of the cores; the serial fit overlaps part of it on the
   second core by itself (its reader thread and thread pools), which bounds any 2-worker ratio
   at ``2 × serial / one thread``.
2. Dask's overhead on one log: the serial fit against ``--workers 1``; target ratio ≥ 0.9.

3. What the machine gives two processes: one serial fit of a log alone, against two serial fits
   of two logs at once (two processes); printed as the ``ceiling`` of ``--workers 2``' ratio on
   this machine (2 × alone / together: 2.0 when the cores do not slow each other down).

Both with single-threaded BLAS (``OPENBLAS_NUM_THREADS=1``; the machine is shared), the runs of a
comparison interleaved, each repeated; min and median wall times printed, ``ratio`` lines are
serial / Dask (> 1: Dask faster), of the minima (the medians' ratio in brackets). The two fits'
parameters and σ are compared as a check (largest relative difference).

Run: ``.venv/bin/python bench/fleet.py [--logs 16] [--minutes 10] [--repeat 3]`` (about 7 min).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
KR15 = ROOT / "datasets" / "kuka_kr15" / "model.yaml"
CACHE = ROOT / "build" / "bench"
SIMULATE = ["--trajectory", "multisine", "--torque-noise", "0.01", "--encoder-counts", "1048576"]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def logs(count: int, minutes: float) -> list[Path]:
    """The simulated logs (seeds 1..count), written once, two at a time."""
    paths = [CACHE / f"fleet_kr15_{round(minutes * 60)}s_{seed}.mcap" for seed in range(1, count + 1)]
    missing = [(seed, p) for seed, p in enumerate(paths, 1) if not p.exists()]
    CACHE.mkdir(parents=True, exist_ok=True)
    for first in range(0, len(missing), 2):
        children = [subprocess.Popen([str(BIN / "ident"), "simulate", str(KR15), *SIMULATE, "--seed", str(seed),
                                      "--duration", str(minutes * 60), "--out", str(path)],
                                     stdout=subprocess.DEVNULL, env=ENV) for seed, path in missing[first:first + 2]]
        if any(child.wait() != 0 for child in children):
            raise RuntimeError("ident simulate failed")
    return paths


def wall(command: list[str], env: dict[str, str] = ENV) -> float:
    """Wall time (s) of a child process run with environment ``env``."""
    start = time.perf_counter()
    proc = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed: {proc.stderr.strip()[-500:]}")
    return time.perf_counter() - start


def compare(label: str, paths: list[Path], workers: int, repeat: int, out: Path, bound: bool = False) -> None:
    """Time the serial fit of ``paths`` against ``--workers``, print min/median and the ratio;
    with ``bound``, also the serial fit confined to one thread (module docstring, 1)."""
    fit = [str(BIN / "ident"), "fit", *map(str, paths), "--model", str(KR15), "--force"]
    serial, dask, single = [], [], []
    for _ in range(repeat):
        serial.append(wall([*fit, "--out", str(out / "serial.json")]))
        dask.append(wall([*fit, "--workers", str(workers), "--out", str(out / "dask.json")]))
        if bound:
            single.append(wall([*fit, "--out", str(out / "single.json")], {**ENV, "IDENT_THREADS": "1"}))
    docs = [json.loads((out / name).read_text()) for name in ("serial.json", "dask.json")]
    values = [np.array([[p["value"], p["std"]] for p in doc["parameters"]]) for doc in docs]
    diff = float(np.max(np.abs(values[1] - values[0]) / np.abs(values[0])))
    print(f"{label}: serial min {min(serial):.2f} s, median {statistics.median(serial):.2f} s; "
          f"--workers {workers} min {min(dask):.2f} s, median {statistics.median(dask):.2f} s "
          f"(largest relative difference of values and σ {diff:.1e}, compute {docs[1]['compute']})")
    print(f"{label}: ratio {min(serial) / min(dask):.2f} (medians {statistics.median(serial) / statistics.median(dask):.2f})")
    if bound:
        print(f"{label}: serial on one thread (IDENT_THREADS=1) min {min(single):.2f} s, median "
              f"{statistics.median(single):.2f} s: its own threads make the serial fit {min(single) / min(serial):.2f}x faster "
              f"(medians {statistics.median(single) / statistics.median(serial):.2f}x); {workers} one-thread workers sharing "
              f"that work perfectly, start-up included, would reach a bound of ratio {workers * min(serial) / min(single):.2f} "
              f"(medians {workers * statistics.median(serial) / statistics.median(single):.2f})")


def ceiling(paths: list[Path], repeat: int, out: Path) -> None:
    """Print how much two concurrent serial fits slow each other down (module docstring, 3)."""
    fits = [[str(BIN / "ident"), "fit", str(path), "--model", str(KR15), "--force", "--out", str(out / f"c{i}.json")]
            for i, path in enumerate(paths[:2])]
    alone, together = [], []
    for _ in range(repeat):
        alone.append(wall(fits[0]))
        start = time.perf_counter()
        children = [subprocess.Popen(f, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV) for f in fits]
        if any(child.wait() != 0 for child in children):
            raise RuntimeError("ident fit failed")
        together.append(time.perf_counter() - start)
    print(f"machine: one serial fit alone min {min(alone):.2f} s, median {statistics.median(alone):.2f} s; two at once "
          f"min {min(together):.2f} s, median {statistics.median(together):.2f} s: ceiling of a 2-worker ratio "
          f"{2 * min(alone) / min(together):.2f} (medians {2 * statistics.median(alone) / statistics.median(together):.2f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=16, help="number of logs")
    parser.add_argument("--minutes", type=float, default=10.0, help="length of each log")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions of each timing")
    args = parser.parse_args()
    paths = logs(args.logs, args.minutes)
    with tempfile.TemporaryDirectory() as tmp:
        compare(f"{args.logs} logs x {args.minutes:g} min, 2 workers", paths, 2, args.repeat, Path(tmp), bound=True)
        compare(f"1 log x {args.minutes:g} min, Dask overhead (1 worker)", paths[:1], 1, args.repeat, Path(tmp))
        ceiling(paths, args.repeat, Path(tmp))


if __name__ == "__main__":
    main()
