#!/usr/bin/env python3
"""Do the reported σ explain how much the Panda's parameters move between the two halves of its log?

Fits the first and the second half of the Gaz et al. (2019) log (``--fraction 0:0.5`` and
``0.5:1``, the README's model and friction, default processing) with each uncertainty method
and compares ``z_k = (β1_k - β2_k) / sqrt(σ1_k² + σ2_k²)`` over the 64 base parameters. If the
σ were honest and the halves' errors independent, ``z`` would be standard normal: 68.3 / 95.4 /
99.7 % of the parameters within ±1/±2/±3, a median ``|z|`` of 0.674. Prints a Markdown table
(``bench/calibration.py`` prints this one with binomial bands, for every candidate, next to
simulations).

Usage::

    python datasets/panda_gaz2019/to_csv.py ../shared/realdata/panda_gaz2019 build/panda.csv
    python datasets/panda_gaz2019/halves.py build/panda.csv [--estimator ols|wls]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from ident.estimation.fit import fit  # noqa: E402
from ident.estimation.inputs import effort_gains, load_logs, setup_model  # noqa: E402
from ident.logs.processing import Processing  # noqa: E402
from ident.estimation.uncertainty import UncertaintySettings  # noqa: E402

MODEL = Path(__file__).resolve().parent / "model.yaml"
FRICTION = frozenset({"viscous", "coulomb", "offset"})
#: (label, settings) per row of the table.
METHODS = (
    ("classical", UncertaintySettings("classical")),
    ("hac (default: Andrews lags)", UncertaintySettings("hac")),
    ("hac, 25 lags (1 s)", UncertaintySettings("hac", lags=25)),
    ("bootstrap, T^(1/3) blocks", UncertaintySettings("bootstrap", block_rule="cube-root", seed=0)),
    ("bootstrap, 1 s blocks", UncertaintySettings("bootstrap", block_s=1.0, seed=0)),
    ("bootstrap (default: Politis–White blocks)", UncertaintySettings("bootstrap", block_rule="politis-white", seed=0)),
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("csv", type=Path, help="the log converted by to_csv.py")
    parser.add_argument("--estimator", default="ols", choices=("ols", "wls", "irls"))
    args = parser.parse_args(argv)
    setup = setup_model(MODEL, FRICTION, None)
    gains = effort_gains(None, setup.robot)
    print(f"| σ from ({args.estimator.upper()}) | within ±1 | within ±2 | within ±3 | median \\|z\\| | largest \\|z\\| "
          "| details (first half) |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for label, settings in METHODS:
        halves = [fit(setup.regressor, setup.base, load_logs([args.csv], setup.robot, "/joint_states", gains, window),
                      Processing(), args.estimator, setup.info, uncertainty=settings)
                  for window in ((0.0, 0.5), (0.5, 1.0))]
        z = np.abs(halves[0].values - halves[1].values) / np.hypot(halves[0].std, halves[1].std)
        details = {k: v for k, v in halves[0].uncertainty.items() if k in ("lags", "draws", "block_s", "failed_draws")}
        within = " | ".join(f"{100 * np.mean(z <= k):.1f} %" for k in (1, 2, 3))
        print(f"| {label} | {within} | {np.median(z):.2f} | {z.max():.1f} | {details or ''} |")
    print(f"\n{len(halves[0].values)} base parameters; {halves[0].samples} and {halves[1].samples} used samples; "
          "standard normal: 68.3 / 95.4 / 99.7 % within ±1/±2/±3, median 0.67")
    return 0


if __name__ == "__main__":
    sys.exit(main())
