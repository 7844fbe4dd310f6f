"""Benchmark: start-up time of the ``ident`` command, against importing the whole library eagerly.

``ident --help`` (and each command's ``--help``) should answer at once: the target is <= 0.5 s.
The CLI imports typer, rich and the light modules ``ident.defaults``, ``ident.errors`` and
``ident.files.outputs`` only; every command imports the library parts it needs when it runs.

Peer, same run: a Python process that imports the modules the commands use (numpy, scipy,
casadi, pandas, matplotlib, mcap through ``ident.estimation.fit``, ``ident.logs``, ``ident.motion.simulate``,
``ident.reports.plots``, ``excitation.design``, ``excitation.plots``) before printing the help, which is
what ``ident --help`` did when cli.py imported everything at the top.

Run: ``.venv/bin/python bench/startup.py [--repeat N]``. Prints min and median wall time over N
runs of each, and ``ratio X`` = peer / ours (X > 1: the lazy start-up is faster).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EAGER = ("import ident.estimation.fit, ident.logs, ident.motion.simulate, ident.reports.plots, ident.use.validate, ident.reports.parameter_table, "
         "excitation.design, excitation.plots, excitation.files, cli; cli.app(['--help'])")


def wall_times(argv: list[str], repeat: int) -> list[float]:
    """Wall time of ``repeat`` runs of ``argv`` (output discarded)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
        times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    """Time ``ident --help``, every command's ``--help`` and the eager peer; print the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10, help="runs of each command (default 10)")
    args = parser.parse_args()
    lazy = [sys.executable, "-c", "import cli; cli.main()"]
    peer = wall_times([sys.executable, "-c", EAGER], args.repeat)
    print(f"peer (every module imported at start, then --help): min {min(peer):.3f} s, "
          f"median {statistics.median(peer):.3f} s")
    for command in ([], ["model"], ["fit"], ["report"], ["validate"], ["simulate"], ["design"], ["frame"]):
        ours = wall_times([*lazy, *command, "--help"], args.repeat)
        label = " ".join(["ident", *command, "--help"])
        print(f"{label}: min {min(ours):.3f} s, median {statistics.median(ours):.3f} s (target <= 0.5 s); "
              f"ratio {statistics.median(peer) / statistics.median(ours):.2f}")


if __name__ == "__main__":
    main()
