"""Answers that looked trustworthy and were wrong end in a one-line error or say so.

Each case as the command line gives it, with its exit code and message:

* ``--lags`` above a quarter of the used samples per log, and a bootstrap block that long, are
  refused (exit 2): the scores at the estimate sum to zero, so such lags shrink σ towards 0;
  the automatic rules stay within the same bound.
* ``--effort-gain model`` on a model whose joints have a gear ratio but no torque constant is
  refused (exit 2), naming the joints and the two fixes.
* A fit.json with a ``null`` identified or nominal value, or a processing setting of the wrong
  type, is refused by every reader (validate, torque, report, size --fit: exit 2), naming the
  field and the file.
* A multisine whose highest harmonic is not below the Nyquist frequency of ``--rate`` is
  refused (simulate, torque: exit 2).
* A motion beyond the model's joint limits (a ``ptp:`` move of 5 m on a ±0.6 m rail) gives one
  warning per kind of limit in simulate, torque and size (exit 0), with joint, value, excess and
  time.
* ``ident size``: the torque-speed envelope beyond the maximum speed is infinite (``null`` in
  JSON, with a note), not 3.2e300, and no margin prints as hundreds of digits.
* After WLS the condition-number note judges the unweighted rows (what ``ident design``
  reports) and the footer names both matrices.
* Nominal base values that cancel to round-off are exact zeros.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from cli_checks import one_line_error, run
from ident.dynamics.base import BaseParameters
from ident.estimation.result import FitResult
from ident.reports.parameter_table import summarize
from ident.estimation.bootstrap import bootstrap_blocks
from ident.estimation.uncertainty import UncertaintySettings, choose_lags, lag_bound

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
MODEL4 = ROOT / "datasets" / "pick_and_place_4dof" / "model.yaml"
MOTORS4 = ROOT / "datasets" / "pick_and_place_4dof" / "motors.yaml"
#: z0b to 5 m on its ±0.6 m rail in 1.5 s (minimum jerk); alpha within its range.
FAR = "ptp:-0.6,0.3;5,-0.3;1.5"






def warnings_of(res) -> list[str]:
    return [line for line in res.stderr.splitlines() if line.startswith("warning:")]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A 20 s simulated log of the 2-DOF robot, its OLS and WLS fits (classical σ, fast)."""
    d = tmp_path_factory.mktemp("trust")
    res = run("simulate", MODEL, "--trajectory", "multisine", "--duration", 20, "--torque-noise", 0.01, "--seed", 1,
              "--out", d / "log.csv")
    assert res.exit_code == 0, res.output
    for est in ("ols", "wls"):
        res = run("fit", d / "log.csv", "--model", MODEL, "--estimator", est, "--uncertainty", "classical",
                  "--out", d / f"{est}.json")
        assert res.exit_code == 0, res.output
    return d


def _used_samples(d: Path) -> int:
    return json.loads((d / "ols.json").read_text())["samples"]


# -- σ: lags and blocks bounded by the used samples -----------------------------------------------
def test_lags_beyond_a_quarter_of_the_used_samples_are_refused(made) -> None:
    n = _used_samples(made)
    bound = n // 4
    msg = one_line_error(run("fit", made / "log.csv", "--model", MODEL, "--uncertainty", "hac", "--lags", 100000),
                         "--lags 100000", f"at most {bound} lags", f"{n} used samples of", "towards 0")
    assert "log.csv" in msg
    one_line_error(run("fit", made / "log.csv", "--model", MODEL, "--uncertainty", "hac", "--lags", bound + 1),
                   f"--lags {bound + 1}")
    res = run("fit", made / "log.csv", "--model", MODEL, "--uncertainty", "hac", "--lags", bound)
    assert res.exit_code == 0, res.output
    assert f"over {bound} lags" in res.stdout


def test_two_logs_bound_the_lags_by_their_mean_length(made) -> None:
    n = _used_samples(made)
    twice = made / "again.csv"
    res = run("simulate", MODEL, "--trajectory", "multisine", "--duration", 20, "--torque-noise", 0.01, "--seed", 2,
              "--out", twice)
    assert res.exit_code == 0, res.output
    one_line_error(run("fit", made / "log.csv", twice, "--model", MODEL, "--uncertainty", "hac", "--lags", n // 2),
                   f"--lags {n // 2}", "2 logs of")


def test_lag_bound_and_the_automatic_rules_keep_to_it() -> None:
    assert lag_bound(481) == 120 and lag_bound([481]) == 120
    assert lag_bound([400, 100]) == 62  # a quarter of the mean log: the bias is about L·K/T
    strong = np.array([1.0]), np.array([0.97])  # lag-1 correlation 0.97: Andrews asks for many lags
    assert choose_lags(*strong, 100, 100) == 25
    assert choose_lags(*strong, 100, [100, 20]) == 15
    # the cube-root block rule on a 6-sample log would take 2 samples, more than a quarter: cut to 1
    assert bootstrap_blocks(UncertaintySettings("bootstrap", block_rule="cube-root"), [None], 1, [6], [25.0], ["a"]) == [1]
    with pytest.raises(ValueError, match=r"longer than a quarter of a \(4 s of used samples, at most 1 s\)"):
        bootstrap_blocks(UncertaintySettings("bootstrap", block_s=1.04), [None], 1, [100], [25.0], ["a"])


def test_bootstrap_blocks_beyond_a_quarter_are_refused(made) -> None:
    n = _used_samples(made)
    seconds = (n // 4 + 2) / 25.0  # 25 Hz after the default decimation
    one_line_error(run("fit", made / "log.csv", "--model", MODEL, "--block-length", seconds),
                   "longer than a quarter of", "--block-length")


# -- effort gain -----------------------------------------------------------------------------------
def test_effort_gain_model_without_torque_constant_is_refused(made) -> None:
    msg = one_line_error(run("fit", made / "log.csv", "--model", MODEL, "--effort-gain", "model"),
                         "--effort-gain model", "no drive.torque_constant", "z0b (gear_ratio 31.4159)",
                         "alpha (gear_ratio 100)", "--effort-gain 1")
    assert "motor current, motor torque or joint torque" in msg
    one_line_error(run("validate", made / "ols.json", made / "log.csv", "--effort-gain", "model"), "torque_constant")


def test_effort_gain_model_with_torque_constants(tmp_path) -> None:
    from ident.models.model_file import load_model
    from ident.estimation.inputs import effort_gains

    text = MODEL.read_text()
    given = text.replace("drive: {gear_ratio: 31.4159,", "drive: {gear_ratio: 31.4159, torque_constant: 0.5,")
    given = given.replace("drive: {gear_ratio: 100.0,", "drive: {gear_ratio: 100.0, torque_constant: 0.2,")
    assert given.count("torque_constant") == 2
    (tmp_path / "m.yaml").write_text(given)
    np.testing.assert_allclose(effort_gains("model", load_model(tmp_path / "m.yaml")), [31.4159 * 0.5, 100.0 * 0.2],
                               rtol=1e-15)
    (tmp_path / "one.yaml").write_text(given.replace(" torque_constant: 0.2,", ""))
    with pytest.raises(ValueError, match=r"no drive.torque_constant for alpha \(gear_ratio 100\), so"):
        effort_gains("model", load_model(tmp_path / "one.yaml"))


# -- fit.json with null values ----------------------------------------------------------------------
def _spoiled(made: Path, name: str, change) -> Path:
    doc = json.loads((made / "ols.json").read_text())
    change(doc)
    path = made / name
    path.write_text(json.dumps(doc))
    return path


def test_every_reader_refuses_a_null_value(made, tmp_path) -> None:
    bad = _spoiled(made, "null_value.json", lambda d: d["parameters"][1].update(value=None))
    field = "parameters[1].value: null where 'ident fit' writes a finite number"
    for args in (("validate", bad, made / "log.csv"),
                 ("torque", bad, "--trajectory", made / "log.csv", "--out", tmp_path / "tau.csv"),
                 ("report", bad),
                 ("size", MODEL, "--fit", bad, "--trajectory", "ptp:0,0;0.3,0.2;1")):
        one_line_error(run(*args), f"{bad}: {field}")
    assert not (tmp_path / "tau.csv").exists()
    nominal = _spoiled(made, "null_nominal.json", lambda d: d["parameters"][0].update(nominal=None))
    one_line_error(run("report", nominal), "parameters[0].nominal: null")
    nan = made / "nan_value.json"  # Python's json writes NaN, which is not JSON but json.loads reads
    nan.write_text((made / "null_value.json").read_text().replace('"value": null', '"value": NaN', 1))
    one_line_error(run("validate", nan, made / "log.csv"), "parameters[1].value: nan where")


def test_processing_settings_of_the_wrong_type_are_refused(made) -> None:
    order = _spoiled(made, "null_order.json", lambda d: d["processing"].update(order=None))
    one_line_error(run("validate", order, made / "log.csv"), f"{order}: processing: order: expected a whole number, got null")
    speed = _spoiled(made, "text_speed.json", lambda d: d["processing"].update(min_speed="fast"))
    one_line_error(run("report", speed), "processing: min_speed: expected a number, got 'fast'")
    whole = _spoiled(made, "float_order.json", lambda d: d["processing"].update(order=4.0))
    assert run("report", whole).exit_code == 0
    unfiltered = _spoiled(made, "no_cutoff.json", lambda d: d["processing"].update(cutoff_hz=None))  # None: no filter
    assert FitResult.from_dict(json.loads(unfiltered.read_text())).processing["cutoff_hz"] is None


# -- Nyquist -----------------------------------------------------------------------------------------
def test_multisine_above_nyquist_is_refused(made, tmp_path) -> None:
    one_line_error(run("simulate", MODEL, "--trajectory", "multisine", "--base-frequency", 1e6, "--duration", 2,
                       "--out", tmp_path / "x.csv"),
                   "--base-frequency 1e+06 with --harmonics 5", "5e+06 Hz", "Nyquist frequency 500 Hz of --rate 1000 Hz",
                   "below 100 Hz")
    one_line_error(run("simulate", MODEL, "--trajectory", "multisine", "--base-frequency", 100, "--duration", 2,
                       "--out", tmp_path / "x.csv"), "500 Hz, is not below")
    assert not (tmp_path / "x.csv").exists()
    res = run("simulate", MODEL, "--trajectory", "multisine", "--base-frequency", 99, "--duration", 2,
              "--out", tmp_path / "x.csv")
    assert res.exit_code == 0, res.output
    design = tmp_path / "design.json"
    design.write_text(json.dumps({"schema": "ident.design/1", "joints": ["z0b", "alpha"], "base_frequency": 0.5,
                                  "duration": 2.0, "coefficients": {
                                      j: {"q0": 0.0, "a": [0.01, 0.01], "b": [0.0, 0.0]} for j in ("z0b", "alpha")}}))
    one_line_error(run("torque", made / "ols.json", "--trajectory", design, "--rate", 2, "--out", tmp_path / "t.csv"),
                   f"{design}: the highest harmonic, 2 × 0.5 Hz = 1 Hz", "use --rate above 2 Hz")
    assert run("torque", made / "ols.json", "--trajectory", design, "--rate", 2.5, "--out", tmp_path / "t.csv").exit_code == 0


# -- joint limits ------------------------------------------------------------------------------------
def test_ptp_beyond_the_limits_warns_in_simulate_torque_and_size(made, tmp_path) -> None:
    res = run("simulate", MODEL, "--trajectory", FAR, "--out", tmp_path / "far.csv")
    assert res.exit_code == 0, res.output
    lines = warnings_of(res)
    kinds = [re.match(r"warning: the motion exceeds the model's (\w+) limits", w).group(1) for w in lines]
    assert kinds == ["position", "velocity", "acceleration"]  # one line per kind; 285 N < 300 N
    assert lines[0].startswith("warning: the motion exceeds the model's position limits: z0b 5 m at t = 1.5 s, "
                               "4.4 m beyond its range [-0.6, 0.6] m")
    # minimum jerk: peak speed 1.875 Δq / T = 1.875 · 5.6 m / 1.5 s = 7 m/s at t = T/2, 4.5 m/s above 2.5 m/s
    assert "z0b 7 m/s at t = 0.75 s, 4.5 m/s beyond its limit ±2.5 m/s" in lines[1]
    assert all("alpha" not in w for w in lines)
    res = run("torque", made / "ols.json", "--trajectory", tmp_path / "far.csv", "--out", tmp_path / "tau.csv")
    assert res.exit_code == 0, res.output
    assert [w.split(":")[1] for w in warnings_of(res)][:1] == [" the motion exceeds the model's position limits"]
    res = run("size", MODEL, "--trajectory", FAR, "--payload", 2)
    assert res.exit_code == 0, res.output
    torque = [w for w in warnings_of(res) if "torque limits" in w]
    assert len(torque) == 1 and re.search(r"z0b -?\d+(\.\d+)? N at t = [\d.]+ s, [\d.]+ N beyond its limit ±300 N", torque[0])
    res = run("size", MODEL, "--trajectory", "ptp:-0.6,0.3;0.6,-0.3;1.5", "--payload", 2)  # the README's z0b stroke
    assert res.exit_code == 0 and not warnings_of(res), res.stderr


def test_size_envelope_beyond_max_speed_is_infinite_not_huge(tmp_path) -> None:
    out = tmp_path / "sizing.json"
    res = run("size", MODEL4, "--trajectory", "ptp:-0.6,0.3,-0.3,0;15,-0.3,-2.8,3;1.5", "--payload", 2,
              "--motors", MOTORS4, "--out", out)
    assert res.exit_code == 0, res.output
    assert not re.search(r"\d{12}", res.stdout), res.stdout  # no number of a dozen digits or more
    assert "torque-speed envelope FAIL (torque asked at 612.6 rad/s, at or above max_speed 524 rad/s" in " ".join(
        line.strip("│ ") for line in res.stdout.splitlines())
    check = {c["name"]: c for c in json.loads(out.read_text())["axes"][0]["checks"]}["torque-speed envelope"]
    assert check["value"] is None and check["margin"] is None and check["pass"] is False and "max_speed" in check["note"]


# -- condition number after WLS ----------------------------------------------------------------------
def test_wls_condition_note_judges_the_unweighted_rows(made) -> None:
    ols = FitResult.from_dict(json.loads((made / "ols.json").read_text()))
    wls = FitResult.from_dict(json.loads((made / "wls.json").read_text()))
    assert wls.cond_unweighted == pytest.approx(ols.cond, rel=1e-12)  # the same rows, unweighted
    assert ols.cond_unweighted == ols.cond
    footer = summarize(wls).footer[0]
    assert f"condition number {wls.cond_unweighted:.5g} of the unweighted rows" in footer
    assert f"{wls.cond:.5g} of the WLS-weighted rows" in footer
    import dataclasses

    weighted_high = dataclasses.replace(wls, cond=912.6, cond_unweighted=26.2)
    assert not any("condition number" in n for n in summarize(weighted_high).notes)
    unweighted_high = dataclasses.replace(wls, cond=912.6, cond_unweighted=300.0)
    assert any(n.startswith("condition number 300 > 200 (unweighted rows, as 'ident design' reports it)")
               for n in summarize(unweighted_high).notes)
    older = dataclasses.replace(wls, cond=912.6, cond_unweighted=None)  # a file written before cond_unweighted
    assert any("912.6 > 200 (WLS-weighted rows; 'ident design' reports the unweighted one)" in n
               for n in summarize(older).notes)
    assert "cond_unweighted" not in json.loads(older.to_json())


# -- nominal zeros -----------------------------------------------------------------------------------
def test_nominal_values_cancelling_to_round_off_are_zero() -> None:
    base = BaseParameters(("XX6R", "A"), ("XX6", "YY6", "Z"), ("kg·m²", "kg·m²"), (0, 2),
                          np.array([[1.0, -1.0, 0.0], [0.0, 1e-3, 1.0]]), (), 1e-6)
    a = 0.1 + 0.2  # 0.30000000000000004
    values = base.nominal_beta(np.array([a, 0.3, 1e-9]))
    assert values[0] == 0.0 and base.beta(np.array([a, 0.3, 1e-9]))[0] != 0.0
    assert values[1] == pytest.approx(0.3e-3 + 1e-9, rel=1e-15)  # a genuine sum is kept
    kept = base.nominal_beta(np.array([1e-3, 0.999e-3, 0.0]))[0]
    assert kept == pytest.approx(1e-6, rel=1e-9)


def test_kr15_xx6r_nominal_is_an_exact_zero() -> None:
    res = run("model", ROOT / "datasets" / "kuka_kr15" / "model.yaml", "--json")
    assert res.exit_code == 0, res.output
    nominal = {b["name"]: b["nominal"] for b in json.loads(res.stdout)["base"]}
    assert nominal["XX6R"] == 0.0


def test_limit_scan_in_pieces_gives_the_whole_motions_messages() -> None:
    from ident.motion.limit_check import LimitScan
    from ident.models.model_file import load_model
    from ident.motion.ptp import parse_ptp

    robot = load_model(MODEL)
    move = parse_ptp(FAR, robot.actuated_names)
    t = np.arange(1501) / 1000.0
    whole = LimitScan(robot)
    whole.add(t, *move.evaluate(t))
    pieces = LimitScan(robot)
    for first in range(0, len(t), 7):
        pieces.add(t[first:first + 7], *move.evaluate(t[first:first + 7]))
    assert pieces.messages() == whole.messages() and len(whole.messages()) == 3
    inside = LimitScan(robot)
    inside.add(t, *parse_ptp("ptp:-0.6,0.3;0.6,-0.3;1.5", robot.actuated_names).evaluate(t))  # on the limits: within
    assert inside.messages() == []


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_base_frequency_that_is_not_a_number_is_named(tmp_path, value) -> None:
    """The Nyquist check leaves a non-finite base frequency to its own one-line check."""
    one_line_error(run("simulate", MODEL, "--trajectory", "multisine", "--base-frequency", value,
                       "--out", tmp_path / "x.csv"), f"--base-frequency {value}: must be a finite number of Hz > 0")
