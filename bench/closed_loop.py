"""Study: estimators for closed-loop logs (OLS, WLS, IDIM-IV, DIDIM, TLS) where least squares is biased.

A robot identified under its own controller, its logged positions noisy: the regressor built
from them has errors in its variables, and least squares is biased. Two scenarios
(:data:`SCENARIOS`): ``sensed``, the controller acts on the noisy positions it logs, so the noise
also reaches the torque (``kp·n``); ``logged``, the noise is only in the log (a controller on
another sensor; ``ident simulate --position-noise``'s model). The noise is white noise through a
2nd-order low-pass at 5 Hz, inside the fit's 10 Hz cut-off (white noise is filtered out: at
2e-5 to 3e-4 rad it biased nothing measurable here). ``ident simulate --closed-loop``
adds its measurement defects after the loop (the controller sees the true state: the logged
scenario, with band-limited noise); for the sensed scenario this study drives the same closed loop (:class:`ident.motion.stick_slip.ClosedLoop`, in C where it can: PD +
full-model feedforward, RK4, stick–slip Coulomb friction) with a controller that sees the
position noise ``n`` it logs: its reference positions are offset by ``-n`` held over each
sample (``kp (q_ref − n − q)`` is ``kp (q_ref − (q + n))``), the feedforward unchanged. The logged
positions are ``q + n`` quantised by 2^20-count encoders, time stamps get 50 µs jitter, torques
1 % white noise. Gains: a 20 Hz bandwidth per joint (``default_controller``), four times
``ident simulate``'s 5 Hz.

Robots: the KUKA KR15 (6R, ``datasets/kuka_kr15``, viscous and Coulomb friction, rotor inertia)
and the five-bar closed chain (``datasets/five_bar``). Per robot, scenario and position-noise level (three
levels): ``--seeds`` fit logs (the same reference and controller, independent noise) and one
held-out log (another multisine). Beside the estimators, two reference rows (:data:`FLOORS`): WLS
of the same torques on the regressor of the true positions, and on that of the reference
positions. Per estimator, pooled over the seeds' base parameters: the
median and worst ``|β̂ − β|/σ``, the median and worst error in % of ``|β|`` (parameters whose
truth is not 0), the **bias**, the RMS over the parameters of the seed-mean of the signed
``(β̂ − β)/σ`` (about ``1/√seeds`` without bias, when σ is honest), the held-out relative torque
error ``‖τ − Yβ̂‖/‖τ‖`` (processed rows, median over seeds), the share within ±3σ, the
iterations (median), and the wall time (min and median of every fit made) with its **cost**, the
median wall time over WLS's. σ (``--uncertainty``): the fit's default, the moving-block bootstrap, for
every estimator (it accounts for the residuals' correlation in time, which the band-limited noise
gives them; the classical σ does not, so the bias column in classical σ also counts σ that are
too small); at the middle noise level the cost of IV and DIDIM is also timed with the other σ
(classical with the default, the default with another) for all three. After the table,
per robot, one closed loop integrated by the compiled driver against its Python steps (``integrate(..., compiled=False)``)
(:mod:`ident.motion.compiled_loop`), min and median of 3, and ``ratio`` lines for every
comparison (X > 1: better or faster than the other).

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/closed_loop.py --quick [--robot NAME]`` (10 s
logs, the auxiliary closed loops integrated at 500 Hz, 3 seeds)
or without ``--quick`` (30 s logs, the auxiliary loops at the log's 1 kHz, 5 seeds). An
estimate whose fastest closed-loop mode needs it is integrated faster
(:func:`ident.estimation.controller.integration_rate`). The figures measured are in
``docs/concepts/closed-loop.md``.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np
import scipy.signal

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ident.estimation import covariances  # noqa: E402
from ident.estimation.controller import ControllerSpec  # noqa: E402
from ident.estimation.first_pass import LogData, base_rows, partial_fit  # noqa: E402
from ident.estimation.inputs import ModelSetup, setup_model  # noqa: E402
from ident.estimation.least_squares import residual_statistics  # noqa: E402
from ident.estimation.options import FitOptions, fit_logs  # noqa: E402
from ident.estimation.uncertainty import UncertaintySettings  # noqa: E402
from ident.motion.compiled_loop import integrate  # noqa: E402
from ident.motion.simulate import Noise, check_length, default_controller, measure, reachable_multisine  # noqa: E402
from ident.motion.stick_slip import ClosedLoop, Controller  # noqa: E402
from ident.motion.trajectory import Multisine  # noqa: E402

#: Per robot: its model, and per mode the log length (s) and the auxiliary loop's rate (Hz; ``None``:
#: the log's). The quick mode integrates both at 500 Hz (the truth's fastest modes, 245 and 173
#: rad/s, need 245 and 173 Hz at h·|s| = 1; an estimate that needs more is integrated faster).
ROBOTS = {"KR15 (6R)": (ROOT / "datasets" / "kuka_kr15" / "model.yaml", {"quick": (10.0, 500.0), "full": (30.0, None)}),
          "five-bar (closed chain)": (ROOT / "datasets" / "five_bar" / "model.yaml",
                                      {"quick": (10.0, 500.0), "full": (30.0, None)})}
ESTIMATORS = ("ols", "wls", "iv", "didim", "tls")
#: Reference rows beside the estimators: WLS of the same torques on the regressor of the robot's
#: true positions (no error in the variables: what the processing and the torque noise alone
#: leave), and on that of the reference positions (noise-free states, as the auxiliary loop's:
#: the floor of estimators built on a noise-free simulation where the noise moves the robot).
FLOORS = {"wls, true q": "true", "wls, reference q": "reference"}
#: Position noise the controller sees and logs (rad std), beside the 2^20-count quantisation.
LEVELS = (1e-3, 3e-3, 6e-3)
#: Band of that noise (Hz): white noise through a 2nd-order Butterworth low-pass, inside the fit's
#: 10 Hz cut-off (encoder eccentricity, elastic deflection): white noise is mostly filtered out.
NOISE_BAND_HZ = 5.0
RATE = 1000.0
BANDWIDTH_HZ = 20.0


#: Where the position noise is: ``sensed``, in the positions the controller acts on and logs (its
#: noise reaches the torque, ``kp·n``); ``logged``, only in the logged positions (a controller on
#: another sensor, or a log of positions measured apart; ``ident simulate --position-noise``'s model).
SCENARIOS = ("sensed", "logged")


def band_noise(rng: np.random.Generator, samples: int, dof: int, std: float) -> np.ndarray:
    """White noise through the 2nd-order low-pass at :data:`NOISE_BAND_HZ`, scaled to ``std`` per joint."""
    white = rng.standard_normal((samples + int(RATE), dof))  # a second more, for the filter to settle
    n = scipy.signal.sosfilt(scipy.signal.butter(2, NOISE_BAND_HZ, fs=RATE, output="sos"), white, axis=0)[int(RATE):]
    return n * (std / n.std(axis=0))


def noisy_loop(reg, params, traj: Multisine, duration: float, ctl, noise_std: float, rng: np.random.Generator,
               scenario: str = "sensed"):
    """The closed loop with band-limited position noise (:data:`SCENARIOS`; sensed: held over each sample);
    returns the exact time stamps, the logged positions, velocities, torques and the true positions."""
    t = np.arange(check_length(duration, RATE, reg.dof)) / RATE
    loop = ClosedLoop(reg, params, t, traj.evaluate, ctl)
    n = band_noise(rng, len(t), reg.dof, noise_std)
    if scenario == "sensed":
        loop.r_q[: len(t)] -= n
        loop.r_q[len(t):] -= n[:-1]  # the step midpoints hold the sample's measurement
        q, dq, tau = integrate(loop, start=loop.r_q[0] + n[0])  # the loop starts on the reference
    else:
        q, dq, tau = integrate(loop)
    return t, q + n, dq, tau, q


def trajectory(setup, seed: int) -> Multisine:
    """A random multisine of the robot's actuated joints (closed chains: within reach)."""
    robot, reg = setup.robot, setup.regressor
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, np.random.default_rng(seed))
    return traj if reg.loops is None else reachable_multisine(traj, reg.loops)


def log(setup, traj, duration, noise_std, seed, name, scenario: str = "sensed") -> tuple[LogData, object, dict[str, LogData]]:
    """A simulated closed-loop log with the position noise of ``scenario`` and the measurement defects, its
    controller, and (:data:`FLOORS`) the same torques and time stamps with the true and the reference positions."""
    reg = setup.regressor
    ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0], bandwidth_hz=BANDWIDTH_HZ)
    rng = np.random.default_rng(seed)
    exact, q, dq, tau, true = noisy_loop(reg, reg.nominal, traj, duration, ctl, noise_std, rng, scenario)
    t, q, dq, tau = measure(exact, q, dq, tau, Noise(encoder_counts=2**20, torque_relative=0.01, jitter_std=5e-5), rng)
    true = np.column_stack([np.interp(t, exact, true[:, j]) for j in range(reg.dof)])
    floors = {"true": LogData(name, t, true, None, tau), "reference": LogData(name, t, traj.evaluate(t)[0], None, tau)}
    return LogData(name, t, q, dq, tau), ctl, floors


def spec(setup, ctl, traj, rate) -> ControllerSpec:
    """The controller file of the loop (in memory: gains, full feedforward, the multisine)."""
    gains = {n: (float(ctl.kp[j]), float(ctl.kd[j])) for j, n in enumerate(setup.robot.actuated_names)}
    return ControllerSpec("bench", "pd_feedforward", gains, "full", "multisine", traj, rate)


def held_out_error(setup, data: LogData, beta) -> float:
    """Relative torque error % of ``beta`` on a held-out log's processed rows."""
    partial = partial_fit(data, base_rows(setup.regressor, setup.base), setup.base, FitOptions().processing)
    return residual_statistics(partial.acc, beta)[1]


def loop_speed(setup, traj, duration: float, repeat: int = 3) -> tuple[list[float], list[float]]:
    """Wall times of one closed loop of the truth at :data:`RATE` integrated by the compiled driver
    and by the Python steps alone (``repeat`` times each)."""
    reg = setup.regressor
    ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0], bandwidth_hz=BANDWIDTH_HZ)
    t = np.arange(check_length(duration, RATE, reg.dof)) / RATE
    times: tuple[list[float], list[float]] = ([], [])
    for compiled, out in ((True, times[0]), (False, times[1])):
        for _ in range(repeat):
            start = time.perf_counter()
            integrate(ClosedLoop(reg, reg.nominal, t, traj.evaluate, ctl), compiled=compiled)
            out.append(time.perf_counter() - start)
    return times


def other_sigma_cost(setup: ModelSetup, fit: tuple[LogData, Controller, dict[str, LogData]], traj: Multisine,
                     aux_rate: float | None, robot: str, level: float, sigma: str, repeat: int = 3) -> list[str]:
    """Ratio lines of IV's and DIDIM's wall time against WLS's with the σ ``sigma`` for all three, min of
    ``repeat`` fits each (the table's times are those of its own σ)."""
    data, ctl, _ = fit
    walls = {}
    for name in ("wls", "iv", "didim"):
        options = FitOptions(name, uncertainty=UncertaintySettings(sigma),
                             controller=spec(setup, ctl, traj, aux_rate) if name != "wls" else None)
        times = []
        for _ in range(repeat):
            start = time.perf_counter()
            fit_logs(setup, [data], options)
            times.append(time.perf_counter() - start)
        walls[name] = (min(times), float(np.median(times)))
    return [f"{robot}, sensed noise, {level:g} rad, σ {sigma}, {name} against wls: {walls[name][0]:.3f} / "
            f"{walls[name][1]:.3f} s against {walls['wls'][0]:.3f} / {walls['wls'][1]:.3f} s (min / median of {repeat}): "
            f"wall time wls / {name}: ratio {walls['wls'][0] / walls[name][0]:.3f} ({name} costs "
            f"{walls[name][0] / walls['wls'][0]:.2g} WLS fits)" for name in ("iv", "didim")]


def main() -> None:
    """Print the table and the ratio lines."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 s logs, 3 seeds (a few minutes)")
    parser.add_argument("--seeds", type=int, default=None, help="fit logs per noise level (default 3 quick, 5 full)")
    parser.add_argument("--robot", choices=("all", *ROBOTS), default="all", help="one robot only")
    parser.add_argument("--scenario", choices=("all", *SCENARIOS), default="all", help="where the position noise is")
    parser.add_argument("--uncertainty", choices=covariances.names(), default=UncertaintySettings().method,
                        help="σ of every estimator in the table (default: the fit's)")
    args = parser.parse_args()
    other = "classical" if args.uncertainty != "classical" else UncertaintySettings().method
    scenarios = SCENARIOS if args.scenario == "all" else (args.scenario,)
    mode = "quick" if args.quick else "full"
    seeds = args.seeds or (3 if args.quick else 5)
    print(f"closed loop, {BANDWIDTH_HZ:g} Hz PD bandwidth + full feedforward; sensed position noise band-limited to "
          f"{NOISE_BAND_HZ:g} Hz; 2^20 encoders, 50 µs jitter, 1 % torque noise; logs at {RATE:g} Hz; σ {args.uncertainty}; "
          f"{seeds} fit logs per level; {mode} mode: "
          + "; ".join(f"{robot} {modes[mode][0]:g} s logs, auxiliary loop at {modes[mode][1] or RATE:g} Hz"
                      for robot, (_, modes) in ROBOTS.items()))
    print(f"bias: RMS over the parameters of the seed-mean of (β̂ − β)/σ; without bias about 1/√{seeds} = "
          f"{1 / np.sqrt(seeds):.2f}; cost: median wall time over WLS's")
    print("| robot | noise | pos. noise (rad) | estimator | median |err|/σ | worst |err|/σ | bias | median err % | worst err % "
          "| held-out err % | ±3σ coverage | iterations | wall s (min, median) | cost |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    ratios: list[str] = []
    for robot, (path, modes) in ROBOTS.items():
        if args.robot not in ("all", robot):
            continue
        duration, aux_rate = modes[mode]
        setup = setup_model(path, None, None)
        truth = setup.base.nominal_beta(setup.regressor.nominal)
        nonzero = np.abs(truth) > 1e-9 * np.abs(truth).max()
        fit_traj, test_traj = trajectory(setup, 11), trajectory(setup, 12)
        for scenario, (k, level) in itertools.product(scenarios, enumerate(LEVELS)):
            test, _, _ = log(setup, test_traj, duration, level, 200 + k, "held-out", scenario)
            fits = [log(setup, fit_traj, duration, level, 1000 * (k + 1) + s, "fit", scenario) for s in range(seeds)]
            summary: dict[str, dict[str, float]] = {}
            lines: list[tuple[str, str]] = []  # (estimator, row without its cost), printed once WLS's time is known
            for name, estimator, floor in [(e, e, None) for e in ESTIMATORS] + [(f, "wls", key) for f, key in FLOORS.items()]:
                closed = estimator in ("iv", "didim")
                z, pct, held, iterations, walls, failures = [], [], [], [], [], []
                for measured, ctl, floors in fits:
                    data = measured if floor is None else floors[floor]
                    start = time.perf_counter()
                    try:  # a σ method the estimator refuses (tls with hac) is a failed row
                        options = FitOptions(estimator, uncertainty=UncertaintySettings(args.uncertainty),
                                             controller=spec(setup, ctl, fit_traj, aux_rate) if closed else None)
                        result = fit_logs(setup, [data], options)
                    except ValueError as exc:
                        failures.append(str(exc).split(";")[0])
                        continue
                    walls.append(time.perf_counter() - start)
                    err = np.asarray(result.values) - truth
                    z.append(err / np.array([p.std for p in result.parameters]))
                    pct.append(100 * np.abs(err[nonzero]) / np.abs(truth[nonzero]))
                    held.append(held_out_error(setup, test, np.asarray(result.values)))
                    if result.robust and "iterations" in result.robust:
                        iterations.append(result.robust["iterations"])
                if not z:
                    lines.append((name, f"| {robot} | {scenario} | {level:g} | {name} | failed {len(failures)}/{seeds}: {failures[0]} "
                                        "| | | | | | | | |"))
                    continue
                zs, pcts = np.array(z), np.concatenate(pct)
                bias = float(np.sqrt(np.mean(zs.mean(axis=0) ** 2)))
                summary[name] = {"worst": float(np.abs(zs).max()), "bias": bias, "wall": float(np.median(walls)),
                                 "complete": float(not failures)}
                failed = f" (failed {len(failures)}/{seeds}: {failures[0]})" if failures else ""
                lines.append((name, f"| {robot} | {scenario} | {level:g} | {name} | {np.median(np.abs(zs)):.3g} | {np.abs(zs).max():.3g} | "
                                    f"{bias:.3g}{failed} | {np.median(pcts):.3g} | {pcts.max():.3g} | {np.median(held):.3g} | "
                                    f"{100 * np.mean(np.abs(zs) <= 3):.0f} % | {np.median(iterations) if iterations else ''} | "
                                    f"{min(walls):.3f}, {np.median(walls):.3f} |"))
            wls_wall = summary.get("wls", {}).get("wall", float("nan"))
            for name, line in lines:
                cost = summary[name]["wall"] / wls_wall if name in summary else float("nan")
                print(line + ("" if name not in summary else " |" if name in FLOORS else f" {cost:.3g} |"), flush=True)
            for name in ("iv", "didim", "tls"):
                if "wls" in summary and name in summary:
                    w, e = summary["wls"], summary[name]
                    partial = "" if e["complete"] else " (not every seed's fit ran: see the table)"
                    ratios.append(f"{robot}, {scenario} noise, {level:g} rad, {name} against wls{partial}: bias wls / {name}: ratio "
                                  f"{w['bias'] / e['bias']:.2f}; worst |err|/σ wls / {name}: ratio {w['worst'] / e['worst']:.2f}; "
                                  f"wall time wls / {name}: ratio {w['wall'] / e['wall']:.3f} ({name} costs "
                                  f"{e['wall'] / w['wall']:.2g} WLS fits)"
                                  + (f"; bias (wls, reference q) / {name}: ratio {summary['wls, reference q']['bias'] / e['bias']:.2f}"
                                     if name != "tls" and "wls, reference q" in summary else ""))
            if level == LEVELS[1] and scenario == scenarios[0]:
                ratios.extend(other_sigma_cost(setup, fits[0], fit_traj, aux_rate, robot, level, other))
        compiled, python = loop_speed(setup, fit_traj, duration)
        ratios.append(f"{robot}, one {duration:g} s closed loop at {RATE:g} Hz, compiled driver against Python steps: "
                      f"{min(compiled):.3f} / {np.median(compiled):.3f} s against {min(python):.3f} / {np.median(python):.3f} s "
                      f"(min / median of 3): ratio {min(python) / min(compiled):.1f}")
    print()
    print("\n".join(ratios))


if __name__ == "__main__":
    main()
