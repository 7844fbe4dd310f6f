"""Study: estimators for closed-loop logs (OLS, WLS, IDIM-IV, DIDIM, TLS) where least squares is biased.

A robot identified under its own controller: the controller acts on the *measured* positions,
so their noise reaches the torque (``kp·n``) while it also enters the regressor built from
them, an errors-in-variables bias that grows with the gains. The noise is white noise through a
2nd-order low-pass at 5 Hz, inside the fit's 10 Hz cut-off (white noise is filtered out: at
2e-5 to 3e-4 rad it biased nothing measurable here). ``ident simulate --closed-loop``
adds its measurement defects after the loop (the controller sees the true state); this study
therefore drives the same closed loop (:class:`ident.motion.stick_slip.ClosedLoop`, in C where it can: PD +
full-model feedforward, RK4, stick–slip Coulomb friction) with a controller that sees the
position noise ``n`` it logs: its reference positions are offset by ``-n`` held over each
sample (``kp (q_ref − n − q)`` is ``kp (q_ref − (q + n))``), the feedforward unchanged. The logged
positions are ``q + n`` quantised by 2^20-count encoders, time stamps get 50 µs jitter, torques
1 % white noise. Gains: a 20 Hz bandwidth per joint (``default_controller``), four times
``ident simulate``'s 5 Hz.

Robots: the KUKA KR15 (6R, ``datasets/kuka_kr15``, viscous and Coulomb friction, rotor inertia)
and the five-bar closed chain (``datasets/five_bar``). Per robot and position-noise level (three
levels), one fit log and one held-out log (different random multisines, same controller), and
per estimator: the median and worst |β̂ − β| in reported σ and in % of |β| (parameters whose
truth is not 0), the held-out relative torque error ‖τ − Yβ̂‖/‖τ‖ (processed rows), the share of
base parameters within ±3σ, and the wall time of the fit (min of the runs made). σ: the classical
covariance of each estimator (the closed-loop estimators support only it).

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/closed_loop.py --quick [--robot NAME]`` (10 s
logs, the KR15's auxiliary closed loop integrated at 500 Hz, the five-bar's at 1 kHz) or without ``--quick`` (30 s logs, the auxiliary loop
at the log's 1 kHz: the closed-loop simulations cost most of the time). The times measured are in
``docs/concepts/closed-loop.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import scipy.signal

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ident.estimation.controller import ControllerSpec  # noqa: E402
from ident.estimation.first_pass import LogData, base_rows, partial_fit  # noqa: E402
from ident.estimation.inputs import setup_model  # noqa: E402
from ident.estimation.least_squares import residual_statistics  # noqa: E402
from ident.estimation.options import FitOptions, fit_logs  # noqa: E402
from ident.estimation.uncertainty import UncertaintySettings  # noqa: E402
from ident.motion.compiled_loop import integrate  # noqa: E402
from ident.motion.simulate import Noise, check_length, default_controller, measure, reachable_multisine  # noqa: E402
from ident.motion.stick_slip import ClosedLoop  # noqa: E402
from ident.motion.trajectory import Multisine  # noqa: E402

#: Per robot: its model, and per mode the log length (s) and the auxiliary loop's rate (Hz; ``None``:
#: the log's). Integrated at 200 Hz, the auxiliary loop diverged (RK4's step too long for the 20 Hz
#: loop with a WLS estimate of the inertias) on the KR15 at 3e-3 rad, and at 500 Hz on the
#: five-bar at 3e-3 rad; at the log's 1 kHz both ran. The quick mode integrates the KR15 at 500 Hz.
ROBOTS = {"KR15 (6R)": (ROOT / "datasets" / "kuka_kr15" / "model.yaml", {"quick": (10.0, 500.0), "full": (30.0, None)}),
          "five-bar (closed chain)": (ROOT / "datasets" / "five_bar" / "model.yaml",
                                      {"quick": (10.0, None), "full": (30.0, None)})}
ESTIMATORS = ("ols", "wls", "iv", "didim", "tls")
#: Position noise the controller sees and logs (rad std), beside the 2^20-count quantisation.
LEVELS = (1e-3, 3e-3, 6e-3)
#: Band of that noise (Hz): white noise through a 2nd-order Butterworth low-pass, inside the fit's
#: 10 Hz cut-off (encoder eccentricity, elastic deflection): white noise is mostly filtered out.
NOISE_BAND_HZ = 5.0
RATE = 1000.0
BANDWIDTH_HZ = 20.0


def sensed_loop(reg, params, traj: Multisine, duration: float, ctl, noise_std: float, rng: np.random.Generator):
    """The closed loop whose controller sees positions with band-limited noise (held over each sample);
    returns the exact time stamps, the positions the controller saw, velocities and torques."""
    t = np.arange(check_length(duration, RATE, reg.dof)) / RATE
    loop = ClosedLoop(reg, params, t, traj.evaluate, ctl)
    white = rng.standard_normal((len(t) + int(RATE), reg.dof))  # a second more, for the filter to settle
    n = scipy.signal.sosfilt(scipy.signal.butter(2, NOISE_BAND_HZ, fs=RATE, output="sos"), white, axis=0)[int(RATE):]
    n *= noise_std / n.std(axis=0)
    loop.r_q[: len(t)] -= n
    loop.r_q[len(t):] -= n[:-1]  # the step midpoints hold the sample's measurement
    q, dq, tau = integrate(loop, start=loop.r_q[0] + n[0])  # the loop starts on the reference
    return t, q + n, dq, tau


def trajectory(setup, seed: int) -> Multisine:
    """A random multisine of the robot's actuated joints (closed chains: within reach)."""
    robot, reg = setup.robot, setup.regressor
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, np.random.default_rng(seed))
    return traj if reg.loops is None else reachable_multisine(traj, reg.loops)


def log(setup, traj, duration, noise_std, seed, name) -> tuple[LogData, object]:
    """A simulated closed-loop log with the sensed noise and the measurement defects, and its controller."""
    reg = setup.regressor
    ctl = default_controller(reg, reg.nominal, traj.evaluate(np.zeros(1))[0][0], bandwidth_hz=BANDWIDTH_HZ)
    rng = np.random.default_rng(seed)
    t, q, dq, tau = sensed_loop(reg, reg.nominal, traj, duration, ctl, noise_std, rng)
    t, q, dq, tau = measure(t, q, dq, tau, Noise(encoder_counts=2**20, torque_relative=0.01, jitter_std=5e-5), rng)
    return LogData(name, t, q, dq, tau), ctl


def spec(setup, ctl, traj, rate) -> ControllerSpec:
    """The controller file of the loop (in memory: gains, full feedforward, the multisine)."""
    gains = {n: (float(ctl.kp[j]), float(ctl.kd[j])) for j, n in enumerate(setup.robot.actuated_names)}
    return ControllerSpec("bench", "pd_feedforward", gains, "full", "multisine", traj, rate)


def held_out_error(setup, data: LogData, beta) -> float:
    """Relative torque error % of ``beta`` on a held-out log's processed rows."""
    partial = partial_fit(data, base_rows(setup.regressor, setup.base), setup.base, FitOptions().processing)
    return residual_statistics(partial.acc, beta)[1]


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="20 s logs, auxiliary loop at 200 Hz (a few minutes)")
    parser.add_argument("--runs", type=int, default=1, help="fits per estimator for the wall time (min is shown)")
    parser.add_argument("--robot", choices=("all", *ROBOTS), default="all", help="one robot only")
    args = parser.parse_args()
    mode = "quick" if args.quick else "full"
    print(f"closed loop, {BANDWIDTH_HZ:g} Hz PD bandwidth + full feedforward; sensed position noise band-limited to "
          f"{NOISE_BAND_HZ:g} Hz; 2^20 encoders, 50 µs jitter, 1 % torque noise; logs at {RATE:g} Hz; σ classical; "
          f"{mode} mode: " + "; ".join(f"{robot} {modes[mode][0]:g} s logs, auxiliary loop at {modes[mode][1] or RATE:g} Hz"
                                       for robot, (_, modes) in ROBOTS.items()))
    print("| robot | pos. noise (rad) | estimator | median |err|/σ | worst |err|/σ | median err % | worst err % "
          "| held-out err % | ±3σ coverage | iterations | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    ratios: list[str] = []  # after the table: X > 1 where the estimator beats WLS
    for robot, (path, modes) in ROBOTS.items():
        if args.robot not in ("all", robot):
            continue
        duration, aux_rate = modes[mode]
        setup = setup_model(path, None, None)
        truth = setup.base.nominal_beta(setup.regressor.nominal)
        fit_traj, test_traj = trajectory(setup, 11), trajectory(setup, 12)
        for k, level in enumerate(LEVELS):
            data, ctl = log(setup, fit_traj, duration, level, 100 + k, "fit")
            test, _ = log(setup, test_traj, duration, level, 200 + k, "held-out")
            worst: dict[str, tuple[float, float]] = {}  # estimator: (worst |err|/σ, wall s)
            for name in ESTIMATORS:
                closed = name in ("iv", "didim")
                options = FitOptions(name, uncertainty=UncertaintySettings("classical"),
                                     controller=spec(setup, ctl, fit_traj, aux_rate) if closed else None)
                times = []
                for _ in range(args.runs):
                    start = time.perf_counter()
                    try:
                        result = fit_logs(setup, [data], options)
                    except ValueError as exc:
                        print(f"| {robot} | {level:g} | {name} | failed: {str(exc).split(';')[0]} | | | | | | | |")
                        break
                    times.append(time.perf_counter() - start)
                else:
                    err = np.asarray(result.values) - truth
                    std = np.array([p.std for p in result.parameters])
                    z = np.abs(err) / std
                    nonzero = np.abs(truth) > 1e-9 * np.abs(truth).max()
                    pct = 100 * np.abs(err[nonzero]) / np.abs(truth[nonzero])
                    iterations = result.robust.get("iterations", "") if result.robust else ""
                    print(f"| {robot} | {level:g} | {name} | {np.median(z):.3g} | {z.max():.3g} | {np.median(pct):.3g} | "
                          f"{pct.max():.3g} | {held_out_error(setup, test, np.asarray(result.values)):.3g} | "
                          f"{100 * np.mean(z <= 3):.0f} % | {iterations} | {min(times):.2f} |", flush=True)
                    worst[name] = (float(z.max()), min(times))
            for name in ("iv", "didim", "tls"):
                if "wls" in worst and name in worst:
                    ratios.append(f"{robot}, {level:g} rad, {name} against wls: worst |err|/σ wls / {name}: ratio "
                                  f"{worst['wls'][0] / worst[name][0]:.2f}; wall time wls / {name}: ratio "
                                  f"{worst['wls'][1] / worst[name][1]:.3f}")

    print()
    print("\n".join(ratios))


if __name__ == "__main__":
    main()
