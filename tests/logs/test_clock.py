"""``ident fit --clock``: a log's time stamps rebuilt from its controller's ticks when the log
itself shows receive-time stamps (:mod:`ident.logs.clock`).

* The Panda log as converted without ``--tick-clock`` (PC receive times; skips when
  ``../shared`` is absent): ``--clock auto`` (the default) rebuilds its clock, the rows kept and
  their tick intervals are those of ``to_csv.py --tick-clock`` once the robot moves (but for rows
  counted by a PC interval within the two tick lengths' difference of a half tick), and the
  README's fit validates on the last 40 % below 1.50 % (measured 1.35 %, as on the
  ``--tick-clock`` CSV; 1.54 % with ``--clock logged``).
* Logs whose stamps are their samples' times are kept: ``ident simulate`` logs (same fit as
  ``--clock logged``, bit for bit), samples taken at irregular times and stamped with them
  (ratios spread between whole ticks), and logs without velocities (``--clock ticks`` then
  ends with a one-line error).
* ``ident simulate --jitter`` stamps samples taken on a uniform grid with jittered times: the
  stamps are not the samples' times, and the rebuild returns the grid exactly.
* The rebuild is streamed: the same result whatever the blocks the log comes in.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli import app
from ident.logs import Samples, write_joint_csv
from ident.logs.clock import CLEAR, EVIDENCE, ClockError, ClockRule, TickCounter, detect

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "datasets" / "panda_gaz2019" / "to_csv.py"
DATA = ROOT.parent / "shared" / "realdata" / "panda_gaz2019"
PANDA = ROOT / "datasets" / "panda_gaz2019" / "model.yaml"
TWO_DOF = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
PERIOD = 1e-3


def motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of two joints moving smoothly (0.3–0.6 rad/s and more)."""
    q = np.column_stack([0.5 * np.sin(1.3 * t) + 0.6 * t, 0.3 * np.cos(0.7 * t)])
    dq = np.column_stack([0.65 * np.cos(1.3 * t) + 0.6, -0.21 * np.sin(0.7 * t)])
    return q, dq


def samples(t: np.ndarray, sample_times: np.ndarray | None = None) -> Samples:
    """Samples taken at ``sample_times`` (default ``t``) and stamped ``t``."""
    q, dq = motion(t if sample_times is None else sample_times)
    return Samples(t, q, dq, np.zeros_like(q))


def rebuilt(clock: str, s: Samples, sizes: int | None = None) -> tuple[ClockRule, Samples]:
    """The samples through :class:`ClockRule`, given in blocks of ``sizes`` rows."""
    step = sizes or len(s.t)
    parts = [Samples(s.t[i:i + step], s.q[i:i + step], s.dq[i:i + step], s.effort[i:i + step])
             for i in range(0, len(s.t), step)]
    rule = ClockRule(clock, "log")
    out = list(rule.blocks(parts))
    return rule, Samples(*(np.concatenate([getattr(b, a) for b in out]) for a in ("t", "q", "dq", "effort")))


def receive_times(rng: np.random.Generator, n: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """Samples on 1 ms ticks (some ticks missed) stamped on receipt (positive delays up to 0.6 ms)."""
    ticks = np.cumsum(rng.choice([1, 1, 1, 1, 1, 1, 1, 2], n))
    ticks[0] = 0
    return ticks * PERIOD, ticks * PERIOD + rng.uniform(0, 0.6 * PERIOD, n)


def test_receive_times_rebuilt_to_the_ticks() -> None:
    true, stamped = receive_times(np.random.default_rng(0))
    log = samples(stamped, true)
    evidence = detect(log.t, log.q, log.dq)
    assert evidence.receive_times and abs(evidence.period - PERIOD) < CLEAR * PERIOD
    rule, out = rebuilt("auto", log)
    assert rule.rebuilt and len(out.t) == len(true)
    # the samples' ticks; their length is the stamps' span over the window's ticks, off by at most
    # the delays' range over those ticks
    ticks = np.rint((out.t - out.t[0]) / rule.length)
    assert np.array_equal(ticks, np.rint((true - true[0]) / PERIOD))
    assert np.allclose(out.t, out.t[0] + ticks * rule.length, rtol=0, atol=1e-9)
    window = np.rint((true[(1 << 14) - 1] - true[0]) / PERIOD)
    assert abs(rule.length - PERIOD) <= 0.6 * PERIOD / window
    assert "time rebuilt from 1 ms ticks" in rule.notes[0]


def test_a_log_that_skips_ticks_counts_the_shorter_period() -> None:
    """Most rows two ticks apart, some three: the period is the tick, not the median interval."""
    rng = np.random.default_rng(1)
    ticks = np.concatenate([[0], np.cumsum(rng.choice([2, 2, 2, 3], 8000))])
    log = samples(ticks * PERIOD + rng.uniform(0, 0.9 * PERIOD, ticks.size), ticks * PERIOD)
    evidence = detect(log.t, log.q, log.dq)
    assert evidence.receive_times and abs(evidence.period - PERIOD) < CLEAR * PERIOD, evidence.describe()


def test_stamps_that_are_the_sample_times_are_kept() -> None:
    rng = np.random.default_rng(2)
    uniform = np.arange(20000) * PERIOD
    honest = uniform + np.concatenate([[0], rng.uniform(-0.4, 0.4, uniform.size - 1) * PERIOD])
    for t in (uniform, honest):
        rule, out = rebuilt("auto", samples(t))
        assert not rule.rebuilt and not rule.notes and np.array_equal(out.t, t)
    # honest irregular sampling: the ratios spread between whole ticks (about 2·CLEAR of them clear)
    evidence = detect(honest, *motion(honest))
    assert evidence.clear < EVIDENCE and not evidence.on_ticks
    with pytest.raises(ClockError, match="not on a controller's ticks"):
        rebuilt("ticks", samples(honest))
    # the uniform grid is on ticks that its stamps hit: auto keeps it, ticks rebuilds it to itself
    rule, out = rebuilt("ticks", samples(uniform))
    assert rule.rebuilt and np.allclose(out.t, uniform, rtol=0, atol=1e-12 * len(uniform))


def test_no_velocities_kept() -> None:
    t = np.arange(5000) * PERIOD
    q, _ = motion(t)
    log = Samples(t, q, None, np.zeros_like(q))
    rule = ClockRule("auto", "log")
    out = list(rule.blocks([log]))
    assert out[0] is log and not rule.rebuilt and rule.evidence.reason == "no logged velocities"
    with pytest.raises(ClockError, match="no logged velocities"):
        list(ClockRule("ticks", "log").blocks([log]))


def test_streamed_in_any_blocks() -> None:
    true, stamped = receive_times(np.random.default_rng(3), 40000)
    log = samples(stamped, true)
    log.q[100:105] = log.q[99]  # rows on the tick of the row before (their velocity says moving)
    log.q[200:203], log.dq[200:203], log.effort[200:203] = log.q[199], log.dq[199], log.effort[199]  # repeats
    whole = rebuilt("auto", log)
    for size in (1000, 4097, 16384, 30000):
        rule, out = rebuilt("auto", log, size)
        assert rule.notes == whole[0].notes
        assert all(np.array_equal(getattr(out, a), getattr(whole[1], a)) for a in ("t", "q", "dq", "effort"))
    assert "5 rows on the tick of the row before dropped, 3 repeating the row before" in whole[0].notes[0]


def test_counter_from_the_last_row_kept() -> None:
    """A row after a dropped one counts its ticks from the last row kept, as ``to_csv.py`` does."""
    t = np.array([0.0, 0.0011, 0.0019, 0.0031, 0.0046])
    # 0.09 tick: the same tick as row 0; then 1.95 ticks from row 0 (1.86 from row 1, unclear:
    # it would count by its 0.8 ms interval, 1 tick); then 1 tick; then 0.5 tick, unclear: by its
    # logged 1.5 ms interval, 2 ticks (round half to even)
    q = np.array([[0.0], [0.00009], [0.00195], [0.00295], [0.00345]])
    counter = TickCounter(PERIOD, 1e-5)
    assert counter.count(t, q, np.ones((5, 1)), np.zeros((5, 1))).tolist() == [0, -1, 2, 3, 5]


def _cli(args: list[str]) -> tuple[int, str]:
    res = CliRunner().invoke(app, args)
    return res.exit_code, res.output


def test_simulated_log_kept_through_the_cli(tmp_path: Path) -> None:
    log = tmp_path / "sim.csv"
    code, out = _cli(["simulate", str(TWO_DOF), "--trajectory", "multisine", "--out", str(log), "--duration", "20",
                      "--rate", "500", "--torque-noise", "0.01", "--position-noise", "1e-5", "--drop", "0.05"])
    assert code == 0, out
    fits = {}
    for clock in ("auto", "logged"):
        fits[clock] = tmp_path / f"{clock}.json"
        code, out = _cli(["fit", str(log), "--model", str(TWO_DOF), "--uncertainty", "classical", "--clock", clock,
                          "--out", str(fits[clock])])
        assert code == 0, out
        assert "time rebuilt" not in out
    auto, logged = (json.loads(fits[c].read_text()) for c in ("auto", "logged"))
    assert auto["processing"]["clock"] == "auto" and logged["processing"]["clock"] == "logged"
    assert auto["parameters"] == logged["parameters"]


def test_no_velocities_through_the_cli(tmp_path: Path) -> None:
    log = tmp_path / "sim.csv"
    code, out = _cli(["simulate", str(TWO_DOF), "--trajectory", "multisine", "--out", str(log), "--duration", "20",
                      "--rate", "500", "--torque-noise", "0.01"])
    assert code == 0, out
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    header = log.read_text().splitlines()[0].split(",")
    names = [h[2:] for h in header if h.startswith("q_")]
    bare = tmp_path / "no_velocities.csv"
    write_joint_csv(bare, data[:, 0], names, data[:, [header.index(f"q_{n}") for n in names]], None,
                    data[:, [header.index(f"tau_{n}") for n in names]])
    code, out = _cli(["fit", str(bare), "--model", str(TWO_DOF), "--uncertainty", "classical", "--out", str(tmp_path / "f.json")])
    assert code == 0 and "time rebuilt" not in out, out
    code, out = _cli(["fit", str(bare), "--model", str(TWO_DOF), "--clock", "ticks"])
    assert code == 2 and "--clock ticks" in out and "no logged velocities" in out and "Traceback" not in out, out
    code, out = _cli(["fit", str(bare), "--model", str(TWO_DOF), "--clock", "pc"])
    assert code == 2 and "choose one of auto, logged, ticks" in out, out


def test_simulate_jitter_is_stamp_noise_and_rebuilt(tmp_path: Path) -> None:
    """``ident simulate --jitter`` moves the stamps of samples taken on a uniform grid: auto
    restores the grid (the ticks exactly, their length within the jitter's range over the window)."""
    log = tmp_path / "jitter.csv"
    code, out = _cli(["simulate", str(TWO_DOF), "--trajectory", "multisine", "--out", str(log), "--duration", "20",
                      "--rate", "500", "--jitter", "2e-4"])
    assert code == 0, out
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    rule, out_samples = rebuilt("auto", Samples(data[:, 0], data[:, 1:3], data[:, 3:5], data[:, 5:7]))
    assert rule.rebuilt
    assert np.array_equal(np.rint((out_samples.t - out_samples.t[0]) / rule.length), np.arange(len(data)))
    assert abs(rule.length - 2e-3) <= 2 * 0.45 * 2e-3 / ((1 << 14) - 1)  # jitter clipped at ±0.45 period


def _to_csv(out: Path, *flags: str) -> Path:
    subprocess.run([sys.executable, str(SCRIPT), str(DATA), str(out), *flags], check=True, capture_output=True)
    return out


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/realdata/panda_gaz2019 not present")
def test_panda_clock_rebuilt_by_default(tmp_path: Path) -> None:
    pc, ticks = _to_csv(tmp_path / "panda.csv"), _to_csv(tmp_path / "panda_ticks.csv", "--tick-clock")
    from ident.estimation.inputs import load_logs, setup_model

    setup = setup_model(PANDA, frozenset({"viscous", "coulomb", "offset"}), None)
    (log,) = load_logs([pc], setup.robot, "/joint_states", np.ones(7))
    blocks = list(log.blocks())
    t, q = np.concatenate([b.t for b in blocks]), np.concatenate([b.q for b in blocks])
    assert any(n.startswith("time rebuilt from") for n in log.notes), log.notes
    reference = np.loadtxt(ticks, delimiter=",", skiprows=1)
    # once the robot moves (after its first 50 ms at rest, where the reader drops rows whose positions
    # and torques repeat though their velocity changes), the same rows, on the same ticks
    ref = reference[reference[:, 0] >= 0.05]
    start = int(np.flatnonzero((q == ref[0, 1:8]).all(axis=1))[0])
    assert t[start] - t[0] < 0.05
    assert np.array_equal(q[start:], ref[:, 1:8])
    length = float(np.median(np.diff(t[start:]) / np.diff(ref[:, 0]))) * 1e-3
    assert abs(length - 1e-3) < 1e-6  # the logged clock's tick, within 0.1 % of the robot's 1 ms
    mine, theirs = np.rint(np.diff(t[start:]) / length), np.rint(np.diff(ref[:, 0]) / 1e-3)
    # Both count with the same code, the converter with the robot's 1 ms, ident with its estimate:
    # they can differ only on a row counted by its PC interval whose interval in ticks lies within
    # the two periods' difference of a half tick.
    logged = np.loadtxt(pc, delimiter=",", skiprows=1)
    rows, k = [], 0
    for values in ref[:, 1:]:
        while not np.array_equal(logged[k, 1:], values):
            k += 1
        rows.append(k)
    interval = np.diff(logged[rows, 0]) / 1e-3
    half = np.abs(interval - np.floor(interval) - 0.5) <= interval * abs(1 - length / 1e-3)
    assert np.all((mine == theirs) | half), np.flatnonzero((mine != theirs) & ~half)

    errors = {}
    for clock in ("auto", "logged"):
        fit_json, val_json = tmp_path / f"{clock}_fit.json", tmp_path / f"{clock}_val.json"
        code, out = _cli(["fit", str(pc), "--model", str(PANDA), "--friction", "viscous,coulomb,offset", "--fraction", "0:0.6",
                          "--uncertainty", "classical", "--clock", clock, "--out", str(fit_json)])
        assert code == 0, out
        assert json.loads(fit_json.read_text())["processing"]["clock"] == clock
        code, out = _cli(["validate", str(fit_json), str(pc), "--fraction", "0.6:1", "--out", str(val_json)])
        assert code == 0, out
        errors[clock] = json.loads(val_json.read_text())["relative_error_percent"]
    assert errors["auto"] <= 1.50 < errors["logged"], errors


def test_recorded_rule() -> None:
    """A fit records its rule among its processing settings; a fit made before the rule read its logs as logged."""
    from ident.estimation.inputs import recorded_clock, recorded_processing
    from ident.logs.processing import Processing

    doc = {**Processing().to_dict(), "clock": "auto"}
    assert recorded_clock(doc) == "auto" and recorded_processing(doc) == Processing()
    assert recorded_clock(Processing().to_dict()) == "logged"


def test_stamps_in_other_units_are_not_a_clock_question() -> None:
    """Stamps in ms (or velocities in deg/s) disagree with the ratios by a scale, not by jitter:
    kept, so that the processing's unit check names the cause."""
    true, stamped = receive_times(np.random.default_rng(4))
    log = samples(stamped * 1e3, true)
    rule, out = rebuilt("auto", log)
    assert not rule.rebuilt and np.array_equal(out.t, log.t) and "not in SI units" in rule.evidence.reason
