"""Calibration study of the σ methods (``--uncertainty``): which covariance covers the truth.

For each candidate covariance (classical; HAC with Andrews' lags and with 1 s of lags; the
moving-block bootstrap with ``T^(1/3)`` blocks, 1 s blocks and Politis–White data-driven
blocks, :func:`ident.estimation.bootstrap.politis_white_block`) it prints Markdown tables of:

* **Panda halves** (real data, Gaz et al. 2019, ``../shared/realdata/panda_gaz2019``, converted
  by ``datasets/panda_gaz2019/to_csv.py``): each half of the log fitted alone (OLS, the
  library's default processing) and ``z_k = (β1_k − β2_k) / √(σ1_k² + σ2_k²)`` over the 64
  base parameters; honest σ and independent halves give 68.3 / 95.4 / 99.7 % within ±1/±2/±3.
  The band printed is the central 99 % binomial interval for 64 parameters (parameters of one
  fit are correlated, so the effective number is smaller and the true band wider). The same
  for total least squares (``--estimator tls``: classical and the default bootstrap; HAC does not
  apply to it).
* **Coloured noise** (simulation, known truth): the bundled 2-DOF pick-and-place model with
  viscous friction (the model class matches the simulation), a 48 s multisine at 500 Hz, torque
  noise that is white noise low-passed at 2 Hz (correlated over several used samples, as model
  errors are), OLS, default processing; coverage ``|β − truth| ≤ kσ`` over seeds × parameters.
* **Closed loop** (simulation): the KUKA KR15 along its designed excitation
  (``tests/data/kr15_cell_design.json``), 5 Hz PD servo with rigid-body feed-forward, 30 s,
  20-bit encoders, 1e-5 rad position noise and 1 % torque noise, one path and noise seeds, OLS,
  default processing (``tests/estimation/test_fit_roundtrip.py``'s round trip).
* **Closed chain** (simulation): the Delta (``datasets/delta``), open loop, 80 s platform
  multisine (``ident simulate --trajectory multisine --base-frequency 0.25 --torque-noise 0.01
  --encoder-counts 1048576``), WLS on the first half, default decimation, twice: with the
  library's default processing (for a closed chain, the ``--min-speed`` rows and a guard of
  ``defaults.MIN_SPEED_GUARD_CLOSED`` cut-off periods around them excluded) and with every row
  kept (``min_speed`` 0, as in ``tests/dynamics/test_closed_chains.py``): RMS of
  ``(β − truth)/σ`` (1 if honest) and coverage, over simulation seeds, and the error of fits of the
  same paths without torque noise (the bias the reversals leave).
* **Cost**: wall time of one fit of the whole Panda log per method over classical (in process).
  The cost on the 1 h UR5 fit is measured by ``bench/fit.py`` (``ratio`` lines).

Simulated coverages are over seeds × parameters, with a central 99 % binomial band for that
many independent draws: the parameters of one fit are correlated, so the effective number of
draws is smaller than the count and the true band is wider; a rate outside the printed band is
a strong sign, one inside it no proof. Processing: the library's defaults at run time
(:class:`ident.logs.processing.Processing`, values printed). Seeded throughout; ``--quick`` runs fewer
seeds (46 s measured on the 2-core machine, one thread; the full run about 6 min, of which the Delta over 10 seeds 178 s).

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/calibration.py [--quick] [--csv build/panda.csv]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from math import erf, sqrt
from pathlib import Path

import numpy as np
import scipy.linalg
import scipy.signal
import scipy.stats

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ident import base_parameters, build_regressor, defaults, load_model  # noqa: E402
from ident.dynamics.base import BaseParameters  # noqa: E402
from ident.estimation.first_pass import LogData  # noqa: E402
from ident.estimation.fit import fit  # noqa: E402
from ident.estimation.result import FitResult  # noqa: E402
from ident.estimation.inputs import effort_gains, load_logs, setup_model  # noqa: E402
from ident.dynamics.regressor import Regressor  # noqa: E402
from ident.logs.processing import Processing  # noqa: E402
from ident.motion.simulate import Noise, default_controller, measure, simulate  # noqa: E402
from ident.motion.trajectory import Multisine  # noqa: E402
from ident.estimation.uncertainty import UncertaintySettings  # noqa: E402

LEVELS = (1.0, 2.0, 3.0)
NORMAL = {k: erf(k / sqrt(2.0)) for k in LEVELS}
DATASETS = ROOT / "datasets"
REALDATA = ROOT.parent / "shared" / "realdata" / "panda_gaz2019"
PANDA = DATASETS / "panda_gaz2019" / "model.yaml"
PANDA_FRICTION = frozenset({"viscous", "coulomb", "offset"})
KR15 = DATASETS / "kuka_kr15" / "model.yaml"
KR15_DESIGN = ROOT / "tests" / "data" / "kr15_cell_design.json"
REALISTIC = Noise(encoder_counts=2**20, position_std=1e-5, torque_relative=0.01)
BIN = Path(sys.executable).parent

#: A candidate: label and settings given the used-sample rate (Hz) of the data.
Candidate = tuple[str, Callable[[float], UncertaintySettings]]
CANDIDATES: tuple[Candidate, ...] = (
    ("classical", lambda rate: UncertaintySettings("classical")),
    ("hac, Andrews lags", lambda rate: UncertaintySettings("hac")),
    ("hac, 1 s of lags", lambda rate: UncertaintySettings("hac", lags=round(rate))),
    ("bootstrap, T^(1/3) blocks", lambda rate: UncertaintySettings("bootstrap", block_rule="cube-root")),
    ("bootstrap, 1 s blocks", lambda rate: UncertaintySettings("bootstrap", block_s=1.0)),
    ("bootstrap, Politis–White blocks", lambda rate: UncertaintySettings("bootstrap", block_rule="politis-white")),
)


def used_rate(result: FitResult) -> float:
    """Rate of the used samples of a fit's first log (Hz, after decimation)."""
    log = result.logs[0]
    return float(log["rate_hz"] / log["decimate"])


def band(n: int, level: float) -> tuple[float, float]:
    """Central 99 % binomial interval (in %) of the share within ±``level`` over ``n`` draws."""
    lo, hi = scipy.stats.binom.interval(0.99, n, NORMAL[level])
    return 100 * lo / n, 100 * hi / n


def coverage_row(label: str, z: np.ndarray, extra: str = "") -> str:
    """A Markdown row: the share of ``|z| ≤ 1, 2, 3`` (in %), flagged outside the binomial band."""
    cells = []
    for k in LEVELS:
        share = 100 * np.mean(np.abs(z) <= k)
        lo, hi = band(z.size, k)
        cells.append(f"{share:.1f} %" + ("" if lo <= share <= hi else " ✗"))
    return f"| {label} | " + " | ".join(cells) + f" | {np.median(np.abs(z)):.2f} | {extra}"


def header(what: str, n: int, extra: str = "") -> None:
    """Print a table header with the bands for ``n`` draws."""
    bands = ", ".join(f"±{k:g}: {band(n, k)[0]:.1f}..{band(n, k)[1]:.1f} %" for k in LEVELS)
    print(f"\n**{what}** ({n} parameter-draws; 99 % binomial bands {bands}; ✗ outside)\n")
    print(f"| σ from | within ±1 | within ±2 | within ±3 | median \\|z\\| |{' ' + extra if extra else ''}")
    print("|---|---:|---:|---:|---:|" + "---|" * extra.count("|"))


#: The candidates for total least squares (``--estimator tls``): HAC does not apply to it.
TLS_CANDIDATES: tuple[Candidate, ...] = (CANDIDATES[0], CANDIDATES[-1])


def panda_halves(csv: Path, estimator: str = "ols", candidates: tuple[Candidate, ...] = CANDIDATES) -> None:
    """The Panda halves table of ``estimator``, and the cost of each method on the whole log."""
    setup = setup_model(PANDA, PANDA_FRICTION, None)
    gains = effort_gains(None, setup.robot)

    def run(window: tuple[float, float], settings: UncertaintySettings) -> tuple[FitResult, float]:
        start = time.perf_counter()
        res = fit(setup.regressor, setup.base, load_logs([csv], setup.robot, "/joint_states", gains, window),
                  Processing(), estimator, setup.info, uncertainty=settings)
        return res, time.perf_counter() - start

    first, _ = run((0.0, 0.5), UncertaintySettings("classical"))
    rate = used_rate(first)
    n = len(first.values)
    header(f"Panda halves (real data, {estimator.upper()}, {first.samples} used samples per half at {rate:g} Hz)", n,
           "block or lags (halves) | cost on the whole log |")
    costs: dict[str, float] = {}
    for label, make in candidates:
        settings = make(rate)
        halves = [run(w, settings)[0] for w in ((0.0, 0.5), (0.5, 1.0))]
        times = [run((0.0, 1.0), settings)[1] for _ in range(3)]
        costs[label] = min(times)
        z = (halves[0].values - halves[1].values) / np.hypot(halves[0].std, halves[1].std)
        detail = ", ".join(str(h.uncertainty.get("block_samples", h.uncertainty.get("lags", ""))) for h in halves)
        print(coverage_row(label, z, f"{detail} | {costs[label] / costs['classical']:.2f}× classical |"))


def coloured(rng: np.random.Generator, shape: tuple[int, int], std: float, rate: float) -> np.ndarray:
    """White noise through a 2nd-order 2 Hz low-pass, scaled to ``std`` per joint."""
    sos = scipy.signal.butter(2, 2.0, fs=rate, output="sos")
    x = scipy.signal.sosfilt(sos, rng.standard_normal((shape[0] + 2000, shape[1])), axis=0)[2000:]
    return std * x / x.std(axis=0)


def truth_coverage(title: str, reg: Regressor, base: BaseParameters, logs: list[LogData], truth: np.ndarray) -> None:
    """Print the table of every candidate's coverage of the known ``truth`` over ``logs`` (one
    fit each, OLS, default processing)."""
    used = used_rate(fit(reg, base, logs[:1], Processing(), uncertainty=UncertaintySettings("classical")))
    header(title, len(logs) * base.count)
    for label, make in candidates:
        z = np.array([(r.values - truth) / r.std for r in
                      (fit(reg, base, [log], Processing(), uncertainty=make(used)) for log in logs)])
        print(coverage_row(label, z))


def coloured_noise(seeds: int) -> None:
    """Coverage of the truth on the 2-DOF model with coloured torque noise."""
    robot = load_model(DATASETS / "pick_and_place_2dof" / "model.yaml", frozenset({"viscous"}), None)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.2, 5, np.random.default_rng(1))
    rate = 500.0
    t, q, _, tau = simulate(reg, reg.nominal, traj.evaluate, 48.0, rate, np.random.default_rng(0))
    truth = base.beta(reg.nominal)
    logs = [LogData("coloured", t, q, None, tau + coloured(np.random.default_rng(seed), tau.shape, 0.5, rate))
            for seed in range(seeds)]
    truth_coverage(f"Coloured torque noise (2-DOF, 48 s, 2 Hz low-passed noise, {seeds} seeds)", reg, base, logs, truth)


def closed_loop(seeds: int) -> None:
    """Coverage of the truth on the KR15 closed-loop round trip."""
    from excitation.files import read_design

    robot = load_model(KR15)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    traj, _ = read_design(KR15_DESIGN)
    ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0])
    t, q, dq, tau = simulate(reg, reg.nominal, traj.evaluate, 30.0, 1000.0, np.random.default_rng(1), controller=ctl)
    truth = base.beta(reg.nominal)
    logs = []
    for seed in range(seeds):
        t_n, q_n, _, tau_n = measure(t, q, dq, tau, REALISTIC, np.random.default_rng(100 + seed))
        logs.append(LogData("noisy", t_n, q_n, None, tau_n))
    truth_coverage(f"Closed loop (KR15, designed excitation, 5 Hz PD, 30 s, {seeds} noise seeds, OLS)", reg, base, logs,
                   truth)


def _wishart_inflation(draws: int, p: int) -> float:
    """``E[S⁻¹] = D/(D − p − 1) Σ⁻¹`` for a covariance ``S`` estimated from ``D`` draws of ``p`` values."""
    return draws / (draws - p - 1)


def closed_chain(seeds: int, settings: Processing, rows: str) -> None:
    """RMS of error/σ and coverage on the Delta's open-loop round trip, and the noise-free bias.

    Parameters
    ----------
    seeds
        Simulation seeds (one path and noise draw each).
    settings
        The processing of every fit.
    rows
        What ``settings`` keeps, for the table's title.
    """
    model = DATASETS / "delta" / "model.yaml"
    setup = setup_model(model, None, None)
    gains = effort_gains(None, setup.robot)
    zs: dict[str, list[np.ndarray]] = {label: [] for label, _ in CANDIDATES}
    whitened: dict[str, list[np.ndarray]] = {label: [] for label, _ in CANDIDATES}
    bias: dict[str, list[np.ndarray]] = {"clean": [], "quantised": []}

    def first_half(log: Path, uncertainty: UncertaintySettings) -> FitResult:
        return fit(setup.regressor, setup.base, load_logs([log], setup.robot, "/joint_states", gains, (0.0, 0.5)),
                   settings, "wls", setup.info, uncertainty=uncertainty)

    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, seeds + 1):
            logs = {}
            for kind, noise in (("noisy", ["--torque-noise", "0.01", "--encoder-counts", str(2**20)]),
                                ("quantised", ["--encoder-counts", str(2**20)]), ("clean", [])):
                logs[kind] = Path(tmp) / f"delta_{seed}_{kind}.mcap"
                subprocess.run([str(BIN / "ident"), "simulate", str(model), "--trajectory", "multisine", "--duration", "80",
                                "--base-frequency", "0.25", "--seed", str(seed), *noise, "--out", str(logs[kind])],
                               check=True, stdout=subprocess.DEVNULL)
            probe = first_half(logs["noisy"], UncertaintySettings("classical"))
            truth = np.array([p.nominal for p in probe.parameters])
            used = used_rate(probe)
            for label, make in candidates:
                res = first_half(logs["noisy"], make(used))
                zs[label].append((res.values - truth) / res.std)
                whitened[label].append(scipy.linalg.solve_triangular(np.linalg.cholesky(res.covariance),
                                                                     res.values - truth, lower=True))
                if label == "bootstrap, Politis–White blocks":
                    for kind, errors in bias.items():
                        errors.append((first_half(logs[kind], UncertaintySettings("classical")).values - truth) / res.std)
    n = sum(len(z) for z in zs["classical"])
    header(f"Closed chain (Delta, open loop, 80 s, first half, WLS, {rows}, {seeds} seeds)", n,
           "RMS of z (1 if honest) | mean whitened z² (99 % band if honest) |")
    dof = sum(len(w) for w in whitened["classical"])
    low, high = (scipy.stats.chi2.ppf(q, dof) / dof for q in (0.005, 0.995))
    for label, _ in CANDIDATES:
        z, w = np.concatenate(zs[label]), np.concatenate(whitened[label])
        mark = "" if low <= np.mean(w**2) <= high else " ✗"
        print(coverage_row(label, z, f"{np.sqrt(np.mean(z**2)):.2f} | {np.mean(w**2):.2f}{mark} ({low:.2f}..{high:.2f}) |"))
    print(f"\nThe parameters of one fit are correlated, so the per-parameter bands above assume more independent "
          f"draws than there are; the whitened errors L⁻¹(β − truth) (L: Cholesky factor of the fit's covariance) are "
          f"independent standard normal for honest σ, and their mean square follows χ²({dof})/{dof}. A covariance "
          f"estimated from {defaults.BOOTSTRAP_DRAWS} bootstrap draws is itself noisy, and whitening with it inflates "
          f"that mean by about D/(D − p − 1) = {_wishart_inflation(defaults.BOOTSTRAP_DRAWS, dof // seeds):.2f} "
          f"even for honest σ (the mean of an inverse Wishart matrix): read the bootstrap rows against that.")
    for kind, what in (("clean", "noise-free"), ("quantised", "20-bit encoders only, no torque noise")):
        b = np.concatenate(bias[kind])
        print(f"\nThe same paths simulated {what}: error of the estimate in σ of the default (Politis–White) "
              f"bootstrap: RMS {np.sqrt(np.mean(b**2)):.2f}, largest {np.abs(b).max():.2f}, "
              f"{100 * np.mean(np.abs(b) > 1):.0f} % of the parameters beyond 1σ.")


def main() -> None:
    """Print every table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer seeds (about a third of the run time)")
    parser.add_argument("--csv", type=Path, default=ROOT / "build" / "panda.csv",
                        help="the Panda log converted by datasets/panda_gaz2019/to_csv.py (made if absent)")
    args = parser.parse_args()
    processing = Processing()
    print(f"Processing (library defaults): cut-off {processing.cutoff_hz} Hz, order {processing.order}, "
          f"min speed {processing.min_speed}, guard {defaults.MIN_SPEED_GUARD} periods "
          f"(closed chains {defaults.MIN_SPEED_GUARD_CLOSED}); "
          f"default σ: {defaults.UNCERTAINTY} (block rule {defaults.BOOTSTRAP_BLOCK_RULE}), {defaults.BOOTSTRAP_DRAWS} draws")
    if not args.csv.exists() and REALDATA.is_dir():
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, str(DATASETS / "panda_gaz2019" / "to_csv.py"), str(REALDATA), str(args.csv)],
                       check=True, stdout=subprocess.DEVNULL)
    if args.csv.exists():
        panda_halves(args.csv)
        panda_halves(args.csv, "tls", TLS_CANDIDATES)
    else:
        print(f"\n(Panda halves skipped: {REALDATA} not present)")
    coloured_noise(8 if args.quick else 24)
    closed_loop(3 if args.quick else 8)
    for settings, rows in ((processing, f"default processing (guard {defaults.MIN_SPEED_GUARD_CLOSED:g} periods)"),
                           (dataclasses.replace(processing, min_speed=0.0), "every row kept")):
        closed_chain(1 if args.quick else 10, settings, rows)


if __name__ == "__main__":
    main()
