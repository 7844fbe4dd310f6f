"""Study: where the Delta's σ falls short, by separating the torque noise from everything else.

One noise-free Delta log (``datasets/delta``, ``ident simulate --trajectory multisine --duration 80
--base-frequency 0.25``, optionally with 2^20-count encoders) is fitted ``--draws`` times, each
time with a fresh draw of white torque noise (1 % of each joint's RMS torque, as
``ident simulate --torque-noise 0.01`` adds it) on the first half, WLS. With the path fixed, the
estimate's spread over the draws is the part of its error the torque noise makes, which σ is
meant to cover, and the mean of the draws minus the truth is the part it does not: a bias that
the path, the encoders and the processing make, the same in every draw.

Printed per σ method (classical; the default, bootstrap with Politis–White blocks): the ratio of
the empirical variance over the draws to the mean reported variance (median over the base
parameters: 1 if σ is right about the noise), the RMS of the bias in reported σ, and the RMS of
(estimate − truth)/σ over draws and parameters (1 if honest); and the base parameters whose
bias is largest.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/closed_chain_bias.py [--draws 20] [--seed 1]
[--encoders | --no-encoders] [--min-speed 0] [--guard 0]`` (a few minutes per run).
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ident.estimation.first_pass import LogData  # noqa: E402
from ident.estimation.fit import fit  # noqa: E402
from ident.estimation.inputs import effort_gains, load_logs, setup_model  # noqa: E402
from ident.estimation.uncertainty import UncertaintySettings  # noqa: E402
from ident.logs.processing import Processing  # noqa: E402

MODEL = ROOT / "datasets" / "delta" / "model.yaml"
METHODS = (("classical", UncertaintySettings("classical")),
           ("bootstrap, Politis–White blocks (default)", UncertaintySettings("bootstrap", block_rule="politis-white")))


def clean_log(path: Path, seed: int, encoders: bool) -> None:
    """The noise-free log (its path and its encoders are what stays the same in every draw)."""
    subprocess.run([str(Path(sys.executable).parent / "ident"), "simulate", str(MODEL), "--trajectory", "multisine",
                    "--duration", "80", "--base-frequency", "0.25", "--seed", str(seed),
                    *(["--encoder-counts", str(2**20)] if encoders else []), "--out", str(path)],
                   check=True, stdout=subprocess.DEVNULL)


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=20, help="torque-noise draws on the one path")
    parser.add_argument("--seed", type=int, default=1, help="seed of the path (and of the draws)")
    parser.add_argument("--encoders", action=argparse.BooleanOptionalAction, default=True, help="2^20-count encoders")
    parser.add_argument("--min-speed", type=float, default=0.0, help="--min-speed of the fits (the calibration study keeps every row)")
    parser.add_argument("--guard", type=float, default=0.0, help="--min-speed-guard of the fits, cut-off periods")
    args = parser.parse_args()
    setup = setup_model(MODEL, None, None)
    settings = dataclasses.replace(Processing(), min_speed=args.min_speed, min_speed_guard=args.guard)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "clean.mcap"
        clean_log(log, args.seed, args.encoders)
        source = load_logs([log], setup.robot, "/joint_states", effort_gains(None, setup.robot))[0]
        blocks = list(source.blocks(whole=True))
    t, q, tau = (np.concatenate([getattr(b, k) for b in blocks]) for k in ("t", "q", "tau"))
    dq = None if blocks[0].dq is None else np.concatenate([b.dq for b in blocks])
    sigma = 0.01 * np.sqrt(np.mean(tau**2, axis=0))
    half = t < t[0] + (t[-1] - t[0]) / 2
    rng = np.random.default_rng(1000 + args.seed)
    values, variances = [], {name: [] for name, _ in METHODS}
    truth, names = None, None
    for _ in range(args.draws):
        noisy = tau + sigma * rng.standard_normal(tau.shape)
        data = [LogData("draw", t[half], q[half], None if dq is None else dq[half], noisy[half])]
        for k, (name, method) in enumerate(METHODS):
            res = fit(setup.regressor, setup.base, data, settings, "wls", setup.info, uncertainty=method)
            variances[name].append(res.std**2)
            if k == 0:
                values.append(res.values)
                truth = np.array([p.nominal for p in res.parameters])
                names = [p.name for p in res.parameters]
    values = np.array(values)
    bias = values.mean(axis=0) - truth
    print(f"Delta, seed {args.seed}, {'2^20-count encoders' if args.encoders else 'exact positions'}, "
          f"--min-speed {args.min_speed:g} --min-speed-guard {args.guard:g}, {args.draws} torque-noise draws, "
          f"{len(truth)} base parameters\n")
    print("| σ from | empirical / reported variance (median) | RMS bias / σ | RMS (β − truth) / σ |")
    print("|---|---|---|---|")
    for name, _ in METHODS:
        reported = np.mean(variances[name], axis=0)
        ratio = values.var(axis=0, ddof=1) / reported
        z = (values - truth) / np.sqrt(reported)
        print(f"| {name} | {np.median(ratio):.2f} | {np.sqrt(np.mean(bias**2 / reported)):.2f} | {np.sqrt(np.mean(z**2)):.2f} |")
    reported = np.mean(variances[METHODS[-1][0]], axis=0)
    worst = np.argsort(np.abs(bias) / np.sqrt(reported))[::-1][:5]
    print("\nLargest biases (in the default's σ): "
          + ", ".join(f"{names[i]} {bias[i] / np.sqrt(reported[i]):+.2f}" for i in worst))


if __name__ == "__main__":
    main()
