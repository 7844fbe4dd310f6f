"""Study: ``ident fit``'s processing defaults, measured on a real log and on closed-loop simulations.

For each candidate processing setting (``--min-speed``, ``--min-speed-guard``, ``--cutoff``,
decimation), one row of:

- **Panda** (the real log of ``../shared/realdata/panda_gaz2019``, converted by
  ``datasets/panda_gaz2019/to_csv.py``; model ``datasets/panda_gaz2019/model.yaml`` with viscous,
  Coulomb and offset friction, as in the README): fit on the first 60 %, relative error of the
  prediction of the last 40 % **against one fixed yardstick**, the validation torque low-passed
  with :data:`YARDSTICK` (10 Hz) whatever the candidate, so that a lower cut-off cannot win by
  smoothing the reference (``ho``); the same against the candidate's own filtered torque
  (``own``, what ``ident validate`` prints); the share of the fitted part's joint rows used.
- **KR15 closed loop** (``ident simulate --closed-loop``: 5 Hz PD servo with the full-model
  feedforward, friction included, or with ``--feedforward rigid`` the rigid-body terms only;
  Karnopp stick–slip friction; along the designed excitation
  ``tests/data/kr15_cell_design.json``, 30 s at 1 kHz; 2^20-count encoders, 1e-5 rad position
  noise, 1 % torque noise, one noise draw per seed): share of base parameters whose truth lies
  within ±3σ over the seeds, with the library's default σ method (or ``--uncertainty``), with
  classical and with HAC σ; held-out error (fit on the first 60 % of seed 0, yardstick as above).
- **five-bar closed loop** (``datasets/five_bar``, a closed chain; a reachable random multisine,
  0.2 Hz, 5 harmonics, 30 s at 1 kHz, same noise): the same four figures.
- **slow arm** (the KR15 along a random multisine whose reference has an RMS joint speed of
  0.16 rad/s, 60 s closed loop logged at 100 Hz, same noise; the log's RMS speed is
  printed): share of joint rows used, condition number, held-out error (first 60 % / last
  40 %, yardstick).

Before the table, the reversals (:func:`reversal_ms`, median per joint): how long the
noise-free KR15 and five-bar runs rest at exactly zero velocity, and how long their passes below
0.02 rad/s last, measured and in the reference, against the Panda log's passes below 0.02 rad/s
(its logged velocity; it never reads exactly zero).

The Panda's time column holds the logging PC's receive times (realdata README); the table's Panda
columns read it as logged (``--clock logged``), and ``ticks`` repeats the held-out error
(yardstick) with its time rebuilt from the robot's 1 ms ticks (``--clock auto``, the default:
:mod:`ident.logs.clock`).

**Clock** (``ident fit --clock``, :mod:`ident.logs.clock`): after the table, one row per clock rule
(``logged``, ``ticks``, ``auto``) with the library's processing defaults: the Panda held-out error
(yardstick) from the CSV converted *without* ``--tick-clock`` (the PC times) and whether the
rule rebuilt its clock; and the KR15 closed-loop logs above with their velocities logged,
as ``ident simulate`` writes them, once as simulated and once with ``ident simulate --jitter``'s
stamp noise (std 0.2 ms on the 1 ms grid; the samples stay on the grid): how many of the seeds'
clocks the rule rebuilt, and the RMS over parameters and seeds of the error against the truth
in units of the σ of the fit with the stamps as simulated (1.0: as good as the true times).

Targets: Panda held-out ≤ 1.50 %, KR15 closed-loop coverage ≥ 97 % with the default σ,
and no setting that drops more than 15 % of the rows of the real log or of the slow arm without
the fit's note saying why (it does whenever ``--min-speed`` excludes more than 15 %: listed as
"noted"); the last column lists the targets a candidate misses, and the last lines which
candidates meet them all, on the Panda log as logged and with its tick clock rebuilt.
Everything goes through the library
(``ident.estimation.options.FitOptions`` and ``ident.logs.processing.Processing``, the objects ``ident fit``
builds from its options). Seeded; ``--quick`` uses 3 seeds instead of 12.

Run: ``.venv/bin/python bench/defaults.py [--quick] [--seeds N] [--uncertainty hac|bootstrap|classical]
[--feedforward full|rigid]`` (measured on the shared 2-core machine, full feedforward, bootstrap
default σ plus classical and HAC: 232 s with 12 seeds, of which 57 s for the three simulations;
with the clock table 252 s, and 568 s when other jobs loaded the machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from excitation.files import read_design  # noqa: E402
from ident import defaults  # noqa: E402
from ident.estimation import covariances  # noqa: E402
from ident.estimation.first_pass import LogData, base_rows  # noqa: E402
from ident.estimation.fit import fit  # noqa: E402
from ident.estimation.result import FitResult  # noqa: E402
from ident.estimation.options import FitOptions, fit_logs, open_logs  # noqa: E402
from ident.estimation.inputs import ModelSetup, setup_model  # noqa: E402
from ident.logs import Samples  # noqa: E402
from ident.logs.clock import ClockRule  # noqa: E402
from ident.logs.processing import LogProcessor, Processing  # noqa: E402
from ident.motion.simulate import Noise, default_controller, measure, reachable_multisine, simulate  # noqa: E402
from ident.motion.trajectory import Multisine  # noqa: E402
from ident.estimation.uncertainty import UncertaintySettings  # noqa: E402
from ident.use.validate import validate  # noqa: E402

PANDA_DATA = ROOT.parent / "shared" / "realdata" / "panda_gaz2019"
PANDA = ROOT / "datasets" / "panda_gaz2019"
PANDA_FRICTION = frozenset({"viscous", "coulomb", "offset"})
KR15 = ROOT / "datasets" / "kuka_kr15" / "model.yaml"
FIVE_BAR = ROOT / "datasets" / "five_bar" / "model.yaml"
DESIGN = ROOT / "tests" / "data" / "kr15_cell_design.json"
NOISE = Noise(encoder_counts=2**20, position_std=1e-5, torque_relative=0.01)
#: The validation torque of every candidate is filtered like this for the held-out errors.
YARDSTICK = Processing(cutoff_hz=10.0, order=4, min_speed=0.0)
FIT_PART, HELD_OUT = (0.0, 0.6), (0.6, 1.0)
#: Targets of the defaults (module docstring).
PANDA_TARGET, COVERAGE_TARGET, DROP_TARGET = 1.50, 0.97, 0.15
SLOW_RMS_SPEED = 0.16  # rad/s
#: ``ident simulate --jitter`` of the clock study (s, std of the stamps' noise).
JITTER = 2e-4
#: The clock rules compared (``ident fit --clock``).
CLOCKS = ("logged", "ticks", "auto")
#: Speed (rad/s) below which a reversing joint's pass is timed (:func:`reversal_ms`).
SLOW_PASS = 0.02


@dataclass(frozen=True)
class Candidate:
    """A processing setting: :class:`Processing` keywords, and optionally the decimation as
    samples per cut-off period (the factor then depends on the log's rate)."""

    label: str
    settings: dict[str, Any] = field(default_factory=dict)
    per_period: float | None = None

    def processing(self, rate_hz: float) -> Processing:
        """The settings for a log sampled at ``rate_hz``."""
        p = Processing(**self.settings)
        if self.per_period is None or p.cutoff_hz is None:
            return p
        return dataclasses.replace(p, decimate=max(1, int(rate_hz // (self.per_period * p.cutoff_hz))))


CANDIDATES = (
    Candidate("library defaults"),
    Candidate("0.05 rad/s, guard 2 (old)", {"min_speed": 0.05, "min_speed_guard": 2.0}),
    Candidate("0.05 rad/s, guard 1", {"min_speed": 0.05, "min_speed_guard": 1.0}),
    Candidate("0.02 rad/s, guard 2", {"min_speed": 0.02, "min_speed_guard": 2.0}),
    Candidate("0.02 rad/s, guard 1", {"min_speed": 0.02, "min_speed_guard": 1.0}),
    Candidate("0.02 rad/s, guard 0.5", {"min_speed": 0.02, "min_speed_guard": 0.5}),
    Candidate("0.02 rad/s, guard 0.25", {"min_speed": 0.02, "min_speed_guard": 0.25}),
    Candidate("0.02 rad/s, guard 0", {"min_speed": 0.02, "min_speed_guard": 0.0}),
    Candidate("0.01 rad/s, guard 1", {"min_speed": 0.01, "min_speed_guard": 1.0}),
    Candidate("every row", {"min_speed": 0.0}),
    Candidate("every row, 5 Hz", {"min_speed": 0.0, "cutoff_hz": 5.0}),
    Candidate("every row, 15 Hz", {"min_speed": 0.0, "cutoff_hz": 15.0}),
    Candidate("every row, 20 Hz", {"min_speed": 0.0, "cutoff_hz": 20.0}),
    Candidate("every row, 5 samples/period", {"min_speed": 0.0}, per_period=5.0),
    Candidate("0.02, guard 1, 15 Hz", {"min_speed": 0.02, "min_speed_guard": 1.0, "cutoff_hz": 15.0}),
    Candidate("0.02, guard 1, 5 samples/period", {"min_speed": 0.02, "min_speed_guard": 1.0}, per_period=5.0),
)


# -- data ------------------------------------------------------------------------------------
def panda_csv(directory: Path) -> Path:
    """The Panda log converted by the dataset's own script, in ``directory`` (PC times, as logged)."""
    spec = importlib.util.spec_from_file_location("panda_to_csv", PANDA / "to_csv.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = directory / "panda.csv"
    module.convert(PANDA_DATA, out, force=True)
    return out


@dataclass(frozen=True)
class Simulated:
    """A noise-free closed-loop log, its model and truth, and the noisy copies (one per seed)."""

    setup: ModelSetup
    exact: tuple[NDArray[np.float64], ...]
    noisy: tuple[LogData, ...]
    reference: Callable
    #: The noisy copies with their logged velocities, and with ``ident simulate --jitter``'s stamps.
    with_velocity: tuple[LogData, ...] = ()
    jittered: tuple[LogData, ...] = ()

    @property
    def truth(self) -> NDArray[np.float64]:
        return self.setup.base.beta(self.setup.regressor.nominal)


def closed_loop(setup: ModelSetup, reference: Callable, duration: float, rate: float, seeds: int, label: str,
                full: bool) -> Simulated:
    """A closed-loop run (``ident simulate --closed-loop``: 5 Hz PD, ``full``: the full-model
    feedforward with friction, else rigid body only) and ``seeds`` noisy logs of it."""
    reg = setup.regressor
    ctl = default_controller(reg, reg.nominal, reference(np.zeros(1))[0][0], friction_feedforward=full)
    t, q, dq, tau = simulate(reg, reg.nominal, reference, duration, rate, np.random.default_rng(1), controller=ctl)
    noisy, with_velocity, jittered = [], [], []
    for seed in range(seeds):
        t_n, q_n, dq_n, tau_n = measure(t, q, dq, tau, NOISE, np.random.default_rng(100 + seed))
        noisy.append(LogData(label, t_n, q_n, None, tau_n))
        with_velocity.append(LogData(label, t_n, q_n, dq_n, tau_n))
        t_j = measure(t, q, dq, tau, dataclasses.replace(NOISE, jitter_std=JITTER), np.random.default_rng(100 + seed))[0]
        jittered.append(LogData(label, t_j, q_n, dq_n, tau_n))
    return Simulated(setup, (t, q, dq, tau), tuple(noisy), reference, tuple(with_velocity), tuple(jittered))


def kr15_run(seeds: int, full: bool) -> Simulated:
    setup = setup_model(KR15, None, None)
    traj, _ = read_design(DESIGN)
    return closed_loop(setup, traj.evaluate, 30.0, 1000.0, seeds, "kr15", full)


def five_bar_run(seeds: int, full: bool) -> Simulated:
    setup = setup_model(FIVE_BAR, None, None)
    robot = setup.robot
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.2, 5, np.random.default_rng(3))
    assert setup.regressor.loops is not None
    return closed_loop(setup, reachable_multisine(traj, setup.regressor.loops).evaluate, 30.0, 1000.0, seeds, "five-bar", full)


def slow_run(full: bool) -> Simulated:
    """The KR15 moving slowly (RMS joint speed :data:`SLOW_RMS_SPEED`), logged at 100 Hz."""
    setup = setup_model(KR15, None, None)
    robot = setup.robot
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, np.random.default_rng(2))
    rms = np.sqrt(np.mean(traj.evaluate(np.linspace(0.0, 10.0, 2001, endpoint=False))[1] ** 2))
    scale = SLOW_RMS_SPEED / rms
    slow = dataclasses.replace(traj, a=scale * traj.a, b=scale * traj.b)
    return closed_loop(setup, slow.evaluate, 60.0, 100.0, 1, "slow arm", full)


def part(log: LogData, fraction: tuple[float, float]) -> LogData:
    """The samples of ``fraction`` of the log's duration (as ``ident fit --fraction``)."""
    t0, t1 = log.t[0], log.t[-1]
    sel = (log.t >= t0 + fraction[0] * (t1 - t0)) & (log.t <= t0 + fraction[1] * (t1 - t0))
    return LogData(log.path, log.t[sel], log.q[sel], None, log.tau[sel])


def clocked(log: LogData, clock: str) -> tuple[LogData, bool]:
    """``log`` dated by the clock rule ``clock`` (as ``ident fit --clock`` reads a file), and whether it was rebuilt."""
    rule = ClockRule(clock, log.path)
    out = list(rule.blocks([Samples(log.t, log.q, log.dq, log.tau)]))
    t, q, dq, tau = (np.concatenate([getattr(b, a) for b in out]) for a in ("t", "q", "dq", "effort"))
    return LogData(log.path, t, q, dq, tau), rule.rebuilt


# -- measurements ----------------------------------------------------------------------------
def reversal_ms(t: NDArray[np.float64], dq: NDArray[np.float64], speed: float) -> NDArray[np.float64]:
    """Median time (ms) per joint of its reversals' slow passes: runs of samples with
    ``|dq| <= speed`` between a sample moving one way and one moving the other (``speed`` 0:
    the runs at exactly zero velocity, a joint held stuck by its friction). NaN for a joint
    without such a reversal."""
    out = np.full(dq.shape[1], np.nan)
    for j in range(dq.shape[1]):
        slow = np.abs(dq[:, j]) <= speed
        edges = np.flatnonzero(np.diff(np.concatenate([[0], slow.astype(np.int8), [0]])))
        starts, ends = edges[::2], edges[1::2]  # a run is samples starts..ends-1
        inner = (starts > 0) & (ends < len(t))
        starts, ends = starts[inner], ends[inner]
        reverses = np.sign(dq[starts - 1, j]) != np.sign(dq[ends, j])
        if reverses.any():
            out[j] = 1e3 * np.median(t[ends[reverses]] - t[starts[reverses] - 1])
    return out


def held_out(setup: ModelSetup, result: FitResult, log: Any) -> tuple[float, float]:
    """Relative error % of predicting ``log``: against the yardstick, against the fit's own filter."""
    own = validate(setup.regressor, setup.base, result, log).relative_error_percent
    fixed = dataclasses.replace(result, processing=YARDSTICK.to_dict())
    return validate(setup.regressor, setup.base, fixed, log).relative_error_percent, own


def used_share(setup: ModelSetup, log: Any, settings: Processing) -> float:
    """Share of the joint rows ``settings`` keep (:attr:`ident.logs.processing.LogProcessor.excluded_share`)."""
    processor = LogProcessor(settings.for_model(setup.regressor.loops is not None), base_rows(setup.regressor, setup.base),
                             log.path)
    for _ in processor.rows(log.blocks()):
        pass
    return 1.0 - processor.excluded_share


def coverage(sim: Simulated, settings: Processing, method: str) -> float:
    """Share of the base parameters whose truth is within ±3σ, over the noisy logs."""
    inside = []
    for log in sim.noisy:
        res = fit(sim.setup.regressor, sim.setup.base, [log], settings, uncertainty=UncertaintySettings(method))
        inside.append(np.abs(res.values - sim.truth) <= 3 * res.std)
    return float(np.mean(inside))


def simulated_held_out(sim: Simulated, settings: Processing, method: str) -> tuple[float, FitResult, LogData]:
    """Yardstick error % of a fit of the first 60 % of seed 0's log on its last 40 %."""
    log = sim.noisy[0]
    fitted = fit(sim.setup.regressor, sim.setup.base, [part(log, FIT_PART)], settings,
                 uncertainty=UncertaintySettings(method))
    return held_out(sim.setup, fitted, part(log, HELD_OUT))[0], fitted, part(log, FIT_PART)


def panda_fit(setup: ModelSetup, csv: Path, candidate: Candidate, method: str, clock: str) -> tuple[float, float, FitOptions]:
    """Held-out errors (yardstick, own filter) of a fit of the first 60 % of the log read with the
    clock rule ``clock``, and its options."""
    options = FitOptions(uncertainty=UncertaintySettings(method), friction=PANDA_FRICTION, fraction=FIT_PART,
                         processing=candidate.processing(1000.0), clock=clock)
    result = fit_logs(setup, open_logs(setup, [csv], options), options)
    validation = open_logs(setup, [csv], dataclasses.replace(options, fraction=HELD_OUT))[0]
    return (*held_out(setup, result, validation), options)


def panda_row(setup: ModelSetup, csv: Path, candidate: Candidate, method: str) -> dict[str, float]:
    """The Panda figures of a candidate: as logged (PC times), and ``ticks`` with ``--clock auto`` (rebuilt)."""
    fixed, own, options = panda_fit(setup, csv, candidate, method, "logged")
    used = used_share(setup, open_logs(setup, [csv], options)[0], options.processing)
    return {"panda": fixed, "panda_own": own, "panda_used": used, "panda_ticks": panda_fit(setup, csv, candidate, method, "auto")[0]}


def simulated_rows(sims: dict[str, Simulated], slow: Simulated, candidate: Candidate, method: str) -> dict[str, float]:
    row: dict[str, float] = {}
    for name, sim in sims.items():
        settings = candidate.processing(1000.0)
        row[f"{name}_cov"] = coverage(sim, settings, method)
        for other in ("classical", "hac"):
            row[f"{name}_cov_{other}"] = row[f"{name}_cov"] if method == other else coverage(sim, settings, other)
        row[f"{name}_ho"] = simulated_held_out(sim, settings, method)[0]
    settings = candidate.processing(100.0)
    error, fitted, fitted_log = simulated_held_out(slow, settings, method)
    row.update(slow_used=used_share(slow.setup, fitted_log, settings), slow_cond=fitted.cond, slow_ho=error)
    return row


def clock_rows(setup: ModelSetup, csv: Path | None, sim: Simulated, method: str) -> dict[str, dict[str, float]]:
    """Per clock rule: the Panda held-out error from the PC-time CSV and whether it was rebuilt;
    for the KR15 closed-loop logs with velocities, as simulated and with stamp jitter, the seeds
    rebuilt and the RMS error/σ against the truth (σ of the fits of the logs as simulated)."""
    settings = Processing()
    fits = [fit(sim.setup.regressor, sim.setup.base, [log], settings, uncertainty=UncertaintySettings(method))
            for log in sim.with_velocity]
    sigma = np.array([f.std for f in fits])
    rows = {}
    for clock in CLOCKS:
        row: dict[str, float] = {"panda": np.nan, "panda_rebuilt": np.nan}
        if csv is not None:
            options = FitOptions(uncertainty=UncertaintySettings(method), friction=PANDA_FRICTION, fraction=FIT_PART, clock=clock)
            result = fit_logs(setup, open_logs(setup, [csv], options), options)
            validation = open_logs(setup, [csv], dataclasses.replace(options, fraction=HELD_OUT))[0]
            row["panda"] = held_out(setup, result, validation)[0]
            row["panda_rebuilt"] = float(any(n.startswith("time rebuilt") for n in validation.notes))
        for name, logs in (("sim", sim.with_velocity), ("jitter", sim.jittered)):
            errors, rebuilt = [], 0
            for log in logs:
                dated, was = clocked(log, clock)
                rebuilt += was
                res = fit(sim.setup.regressor, sim.setup.base, [dated], settings, uncertainty=UncertaintySettings(method))
                errors.append(res.values - sim.truth)
            row[f"{name}_rebuilt"] = rebuilt
            row[f"{name}_error"] = float(np.sqrt(np.mean((np.array(errors) / sigma) ** 2)))
        rows[clock] = row
    return rows


def print_clock(rows: dict[str, dict[str, float]], seeds: int) -> None:
    """The clock table (module docstring)."""
    print(f"clock rule (--clock) | Panda ho (PC-time CSV) | KR15 closed loop, velocities logged: rebuilt, RMS error/σ | "
          f"same, simulate --jitter {1e3 * JITTER:g} ms: rebuilt, RMS error/σ")
    for clock, row in rows.items():
        rebuilt = "" if np.isnan(row["panda_rebuilt"]) else (" (rebuilt)" if row["panda_rebuilt"] else " (kept)")
        print(f"  {clock:8s}: {row['panda']:.3f} %{rebuilt} | {row['sim_rebuilt']:.0f}/{seeds}, {row['sim_error']:.3f} | "
              f"{row['jitter_rebuilt']:.0f}/{seeds}, {row['jitter_error']:.3f}")


def print_reversals(sims: dict[str, Simulated], csv: Path | None) -> None:
    """The median time per joint (ms) a reversing joint stays stuck (velocity exactly zero) and
    passes below :data:`SLOW_PASS`, in the noise-free closed-loop runs and in the Panda log."""
    def ms(values: NDArray[np.float64]) -> str:
        return " ".join("–" if np.isnan(v) else f"{v:.0f}" for v in values)

    print(f"reversals, median per joint (ms): stuck (dq = 0) | pass below {SLOW_PASS:g} rad/s, measured | same, reference")
    for name, sim in sims.items():
        t, _, dq, _ = sim.exact
        reference = sim.reference(t)[1]
        print(f"  {name:8s}: {ms(reversal_ms(t, dq, 0.0))} | {ms(reversal_ms(t, dq, SLOW_PASS))} | "
              f"{ms(reversal_ms(t, reference, SLOW_PASS))}")
    if csv is not None:
        data = np.loadtxt(csv, delimiter=",", skiprows=1)
        dof = (data.shape[1] - 1) // 3
        print(f"  Panda   : {ms(reversal_ms(data[:, 0], data[:, 1 + dof : 1 + 2 * dof], 0.0))} | "
              f"{ms(reversal_ms(data[:, 0], data[:, 1 + dof : 1 + 2 * dof], SLOW_PASS))} | (logged velocity, PC times)")


def misses(row: dict[str, float], panda: str = "panda") -> list[str]:
    """The targets a row misses (``panda``: the Panda figure checked); a drop above 15 % that
    the fit's note explains (``min_speed`` > 0) is listed as noted, not missed."""
    out = []
    if np.isnan(row[panda]):
        out.append("no Panda log")
    elif row[panda] > PANDA_TARGET:
        out.append(f"Panda > {PANDA_TARGET:g} %")
    if row["kr15_cov"] < COVERAGE_TARGET:
        out.append(f"KR15 ±3σ < {100 * COVERAGE_TARGET:g} %")
    if 1 - row["panda_used"] > DROP_TARGET or 1 - row["slow_used"] > DROP_TARGET:
        out.append(f"(drops > {100 * DROP_TARGET:g} %, noted)")
    return out


HEADER = (f"{'candidate':34s} | {'Panda ho':>8s} {'own':>6s} {'used':>6s} {'ticks':>6s} | {'KR15 ±3σ':>8s} {'class.':>6s} "
          f"{'HAC':>6s} {'ho':>6s} | {'5bar ±3σ':>8s} {'class.':>6s} {'HAC':>6s} {'ho':>6s} | {'slow used':>9s} {'cond':>8s} "
          f"{'ho':>6s} | misses")


def line(label: str, row: dict[str, float]) -> str:
    """One table row."""
    return (f"{label:34s} | {row['panda']:7.3f}% {row['panda_own']:5.3f}% {100 * row['panda_used']:5.1f}% "
            f"{row['panda_ticks']:5.3f}% | {100 * row['kr15_cov']:7.1f}% {100 * row['kr15_cov_classical']:5.1f}% "
            f"{100 * row['kr15_cov_hac']:5.1f}% {row['kr15_ho']:5.3f}% | {100 * row['five_bar_cov']:7.1f}% "
            f"{100 * row['five_bar_cov_classical']:5.1f}% {100 * row['five_bar_cov_hac']:5.1f}% {row['five_bar_ho']:5.3f}% | {100 * row['slow_used']:8.1f}% {row['slow_cond']:8.3g} {row['slow_ho']:5.3f}% | "
            + (", ".join(misses(row)) or "all targets met"))


def met(row: dict[str, float], panda: str = "panda") -> bool:
    """Every target met (a drop the fit's note explains counts as met)."""
    return all(m.endswith("noted)") for m in misses(row, panda))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 seeds instead of 12")
    parser.add_argument("--seeds", type=int, default=None, help="noise seeds of the coverage (default 12, --quick 3)")
    parser.add_argument("--uncertainty", default=defaults.UNCERTAINTY, choices=covariances.names(),
                        help="σ method of the coverage and fits (default: the library's, %(default)s)")
    parser.add_argument("--feedforward", default="full", choices=("full", "rigid"),
                        help="closed-loop feedforward: the full model with friction (ident simulate's default) or rigid body only")
    args = parser.parse_args()
    full = args.feedforward == "full"
    seeds = args.seeds or (3 if args.quick else 12)
    start = time.perf_counter()
    with threadpool_limits(1, user_api="blas"), tempfile.TemporaryDirectory() as tmp:
        print(f"simulating (Karnopp stick–slip closed loop, {args.feedforward} feedforward): KR15 30 s, five-bar 30 s, "
              f"slow arm 60 s at 100 Hz; {seeds} noise seeds; σ: {args.uncertainty} (and classical, HAC)", flush=True)
        sims = {"kr15": kr15_run(seeds, full), "five_bar": five_bar_run(seeds, full)}
        slow = slow_run(full)
        speed = np.sqrt(np.mean(slow.exact[2] ** 2))
        print(f"slow arm: RMS joint speed {speed:.3g} rad/s; simulated in {time.perf_counter() - start:.0f} s", flush=True)
        csv = panda_csv(Path(tmp)) if PANDA_DATA.is_dir() else None
        print_reversals(sims, csv)
        panda = setup_model(PANDA / "model.yaml", PANDA_FRICTION, None)
        default = Processing()
        print(f"library defaults: --min-speed {default.min_speed:g} --min-speed-guard {defaults.MIN_SPEED_GUARD:g} "
              f"(closed chains {defaults.MIN_SPEED_GUARD_CLOSED:g}) "
              f"--cutoff {default.cutoff_hz:g} --order {default.order} (decimation: 2.5 samples per cut-off period)")
        print(HEADER)
        print("-" * len(HEADER))
        rows = {}
        for candidate in CANDIDATES:
            row = panda_row(panda, csv, candidate, args.uncertainty) if csv is not None else \
                {"panda": np.nan, "panda_own": np.nan, "panda_used": np.nan, "panda_ticks": np.nan}
            row.update(simulated_rows(sims, slow, candidate, args.uncertainty))
            rows[candidate.label] = row
            print(line(candidate.label, row), flush=True)
        print_clock(clock_rows(panda, csv, sims["kr15"], args.uncertainty), seeds)
    print(f"Panda: fit {FIT_PART[0]:g}..{FIT_PART[1]:g}, held-out (ho) error on {HELD_OUT[0]:g}..{HELD_OUT[1]:g} against the "
          f"torque filtered at {YARDSTICK.cutoff_hz:g} Hz (own: against the candidate's own filter); used: joint rows kept; "
          "ticks: held-out error with the log's time rebuilt from its 1 ms ticks (ident fit --clock auto, the default)")
    for panda_figure, what in (("panda", "the Panda log as logged"), ("panda_ticks", "the Panda's tick clock rebuilt")):
        passing = [label for label, row in rows.items() if met(row, panda_figure)]
        print(f"meets all targets ({what}): " + ("; ".join(passing) if passing else "none"))
    print(f"total {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
