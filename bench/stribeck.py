"""Round trip: logs simulated with Stribeck friction, fitted with and without the Stribeck term.

The 2-DOF pick-and-place (``datasets/pick_and_place_2dof``) with Stribeck friction of known
shape on both joints (``Fst·exp(-|dq/vs|^2)·sign(dq)``: ``z0b`` vs 0.05 m/s, Fst 10 N over Fc 15 N;
``alpha`` vs 0.1 rad/s, Fst 0.8 N·m over Fc 1 N·m) is simulated twice with ``ident simulate
--trajectory multisine --closed-loop`` (stick–slip friction, static level ``Fc + Fst``; 1 %
torque noise): a log to fit (``--seed``) and a held-out one (``--seed`` + 1). A multisine passes
through low speeds at every reversal (here about a fifth of ``z0b``'s and half of ``alpha``'s
samples are slower than 3 vs). Three fits of the first log (``ident.fit``, OLS, default σ):

* without the term (viscous + Coulomb, what a model without it can do),
* with the term, ``speed: auto`` (vs chosen by the search of :mod:`ident.estimation.stribeck`),
* with the term at the true vs (the best the term can do).

Printed: per fit the held-out torque error (``ident validate``'s, filtered torque) over all
samples and over the samples slower than 3 vs of each joint (velocities of the held-out log),
the speeds found against the truth, and the fit times (min and median of ``--repeats``); then
``ratio X`` lines, X > 1 where the fit with the searched term is better: errors and times
without / with (a time ratio below 1 is the price of the search).

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/stribeck.py [--duration 40] [--seed 1]
[--repeats 3] [--open-loop]`` (about three minutes: the two closed-loop simulations take most).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import ident  # noqa: E402
from cli import app  # noqa: E402
from ident.estimation.inputs import effort_gains, load_logs  # noqa: E402
from ident.use.validate import validate  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
SPEEDS = {"z0b": 0.05, "alpha": 0.1}
FRICTION = {"z0b": {"viscous": 20.0, "coulomb": 15.0, "excess": 10.0},
            "alpha": {"viscous": 0.5, "coulomb": 1.0, "excess": 0.8}}
#: Samples slower than this many vs of their joint count as low speed.
LOW = 3.0


def model(directory: Path, name: str, stribeck: str | None) -> Path:
    """The model with the truth's friction: ``stribeck`` ``"truth"`` (given vs), ``"auto"``, or ``None`` (no term)."""
    doc = yaml.safe_load(MODEL.read_text())
    for joint in doc["joints"]:
        f = FRICTION[joint["name"]]
        joint["friction"] = {"viscous": f["viscous"], "coulomb": f["coulomb"]}
        if stribeck is not None:
            speed = SPEEDS[joint["name"]] if stribeck == "truth" else "auto"
            joint["friction"]["stribeck"] = {"speed": speed, "exponent": 2.0, "excess": f["excess"]}
    path = directory / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def simulate(truth: Path, out: Path, seed: int, duration: float, closed: bool) -> None:
    """``ident simulate`` of the truth."""
    res = CliRunner().invoke(app, ["simulate", str(truth), "--trajectory", "multisine", "--out", str(out),
                                   "--duration", str(duration), "--seed", str(seed), "--torque-noise", "0.01",
                                   "--closed-loop" if closed else "--open-loop"])
    if res.exit_code != 0:
        raise RuntimeError(res.output)


def held_out(result: ident.FitResult, log: Path) -> dict[str, float]:
    """Held-out relative error % over all samples and over each joint's slow samples (|dq| < LOW·vs)."""
    setup = result.setup
    source = load_logs([log], setup.robot, "/joint_states", effort_gains(None, setup.robot))[0]
    check = validate(setup.regressor, setup.base, result, source)
    logged = np.genfromtxt(log, delimiter=",", names=True)
    out = {"all": check.relative_error_percent}
    err = check.measured - check.predicted
    for j, name in enumerate(check.joints):
        speed = np.interp(check.t, logged["t"], logged[f"dq_{name}"])
        slow = np.abs(speed) < LOW * SPEEDS[name]
        out[name] = float(100 * np.linalg.norm(err[slow, j]) / np.linalg.norm(check.measured[slow, j]))
        out[f"{name} share"] = float(slow.mean())
    return out


def timed(path: Path, log: Path, repeats: int) -> tuple[ident.FitResult, list[float]]:
    """The fit of ``log`` with the model at ``path``, and its wall times over ``repeats`` runs."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = ident.fit(path, log, estimator="ols")
        times.append(time.perf_counter() - start)
    assert result is not None
    return result, times


def main() -> None:
    """Print the table and the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=40.0, help="seconds of each simulated log")
    parser.add_argument("--seed", type=int, default=1, help="seed of the fitted log (held-out: seed + 1)")
    parser.add_argument("--repeats", type=int, default=3, help="fits of each model, for the times")
    parser.add_argument("--closed-loop", action=argparse.BooleanOptionalAction, default=True,
                        help="closed-loop simulation (stick–slip friction)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        truth = model(directory, "truth", "truth")
        fitted, check = directory / "fit.csv", directory / "held_out.csv"
        start = time.perf_counter()
        for out, seed in ((fitted, args.seed), (check, args.seed + 1)):
            simulate(truth, out, seed, args.duration, args.closed_loop)
        print(f"simulated 2 x {args.duration:g} s ({'closed' if args.closed_loop else 'open'} loop) in "
              f"{time.perf_counter() - start:.1f} s")
        fits = {"without the term": model(directory, "without", None), "with the term, vs searched": model(directory, "auto", "auto"),
                "with the term, true vs": truth}
        rows = {}
        for label, path in fits.items():
            result, times = timed(path, fitted, args.repeats)
            rows[label] = (result, times, held_out(result, check))
    share = rows["without the term"][2]
    print(f"low speed: |dq| < {LOW:g} vs; share of the held-out samples: "
          + ", ".join(f"{j} {100 * share[f'{j} share']:.1f} %" for j in SPEEDS))
    print(f"{'fit':28s} {'held-out %':>10s} " + " ".join(f"{'slow ' + j + ' %':>12s}" for j in SPEEDS)
          + f" {'time min s':>10s} {'median s':>9s}")
    for label, (result, times, err) in rows.items():
        print(f"{label:28s} {err['all']:10.4g} " + " ".join(f"{err[j]:12.4g}" for j in SPEEDS)
              + f" {min(times):10.3g} {statistics.median(times):9.3g}")
    searched = rows["with the term, vs searched"][0].model["stribeck_search"]
    print("vs searched / true: " + ", ".join(f"{j} {searched['speeds'][j]:.4g} / {SPEEDS[j]:g} "
                                              f"({100 * (searched['speeds'][j] / SPEEDS[j] - 1):+.2f} %)" for j in SPEEDS)
          + f" in {searched['fits']} fits")
    without, found = rows["without the term"], rows["with the term, vs searched"]
    print(f"ratio {without[2]['all'] / found[2]['all']:.3g}  held-out error, all samples (without / with, vs searched)")
    for j in SPEEDS:
        print(f"ratio {without[2][j] / found[2][j]:.3g}  held-out error, {j} slower than {LOW:g} vs (without / with)")
    print(f"ratio {min(without[1]) / min(found[1]):.3g}  fit time, min (without the term / with the search; "
          "< 1: the search makes the fit this much slower)")
    print(f"ratio {statistics.median(without[1]) / statistics.median(found[1]):.3g}  fit time, median (without / with)")


if __name__ == "__main__":
    main()
