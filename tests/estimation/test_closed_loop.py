"""The closed-loop estimators ``--estimator iv`` (IDIM-IV) and ``--estimator didim`` (DIDIM).

* **IV is least squares when the instruments are the regressors**: the two-stage solve of the
  stacked ``[Z | Y | τ]`` factors with ``Z = Y`` is the weighted least-squares solution and its
  covariance ``s² (ZᵀY)^{-1} ZᵀZ (YᵀZ)^{-1}`` is ``s² (YᵀY)^{-1}`` (to round-off, a few hundred
  ulps times the condition number). End to end, a closed-loop log with exact positions: the
  closed loop simulated with the true parameters reproduces the measured regressor rows (the
  same integrator, reference and controller: to round-off), so the instruments are the
  regressors there.
* **DIDIM's fixed point is the truth** on a noise-free closed-loop log: the simulated rows at
  the truth are the measured rows, so one DIDIM step from the truth is the least squares of the
  noise-free rows, i.e. the truth up to the processing's own error (the WLS error on the same
  rows); the iteration converges there.
* A fit with ``--estimator iv``/``didim`` and no controller, or a controller for another
  estimator, are one-line errors (their σ by every method: ``test_closed_loop_sigma.py``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

import ident
from cli_checks import one_line_error, run
from ident.api.closed_loop import load_controller
from ident.estimation.closed_loop import settings as closed_settings
from ident.estimation.closed_loop import solve
from ident.estimation.controller import simulated_rows
from ident.estimation.first_pass import base_rows, partial_fit, replay_log
from ident.estimation.inputs import setup_model
from ident.estimation.options import FitOptions, open_logs

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
EPS = np.finfo(float).eps


def test_iv_with_the_regressors_as_instruments_is_least_squares() -> None:
    rng = np.random.default_rng(4)
    p, scales = 5, [0.3, 2.0]
    ys = [rng.standard_normal((200, p)) for _ in scales]
    taus = [y @ rng.standard_normal(p) + 0.1 * rng.standard_normal(200) for y in ys]
    factors = [np.linalg.qr(np.column_stack([y, y, tau]), mode="r") for y, tau in zip(ys, taus)]
    beta, r_inv, _, cond = solve("iv", factors, scales, p)
    w_y = np.vstack([y / s for y, s in zip(ys, scales)])
    w_tau = np.concatenate([tau / s for tau, s in zip(taus, scales)])
    r = np.linalg.qr(w_y, mode="r")
    r_ls = scipy.linalg.solve_triangular(r, np.eye(p))
    tol = 500 * EPS * cond
    np.testing.assert_allclose(beta, np.linalg.lstsq(w_y, w_tau, rcond=None)[0], rtol=tol, atol=tol * np.abs(beta).max())
    np.testing.assert_allclose(r_inv @ r_inv.T, r_ls @ r_ls.T, rtol=0, atol=tol * np.abs(r_ls @ r_ls.T).max())


def closed_loop_log(directory: Path, noise: tuple[str, ...] = ()) -> tuple[Path, Path]:
    """An ``ident simulate --closed-loop`` log (10 s multisine) and the controller file written beside it."""
    log = directory / "run.csv"
    res = run("simulate", MODEL, "--trajectory", "multisine", "--duration", 10, "--closed-loop", "--seed", 5, "--out", log,
              *noise)
    assert res.exit_code == 0, res.output
    return log, directory / "run.controller.yaml"


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> tuple[Path, Path]:
    return closed_loop_log(tmp_path_factory.mktemp("clean"))


@pytest.mark.parametrize("fraction", [(0.0, 1.0), (0.3, 1.0)])
def test_the_loop_simulated_with_the_truth_reproduces_the_measured_rows(clean, fraction) -> None:
    """Also for a ``--fraction`` window: the loop is simulated from the reference's start and
    sampled from the window's first sample on (a whole number of samples in, so to round-off)."""
    log, controller = clean
    setup = setup_model(MODEL, None, None)
    options = FitOptions(fraction=fraction)
    rows = base_rows(setup.regressor, setup.base)
    data = open_logs(setup, [log], options)[0]
    partial = partial_fit(data, rows, setup.base, options.processing)
    measured = []
    replay_log(data, rows, options.processing, partial, measured.append)
    index = np.concatenate([r.index for r in measured])
    yb = np.concatenate([r.yb for r in measured])
    closed = closed_settings(setup, load_controller(controller))
    params = np.zeros(len(setup.regressor.columns))
    params[list(setup.base.independent)] = setup.base.nominal_beta(setup.regressor.nominal)
    assert partial.info["start_s"] == pytest.approx(10.0 * fraction[0], abs=1.5 / partial.info["rate_hz"])
    sim = simulated_rows(closed.model, closed.evaluate, options.processing, params, partial.info["duration_s"],
                         partial.info["rate_hz"], index, start=partial.info["start_s"])
    # the same integration of the same loop, processed alike: equal to round-off of the rows' size
    np.testing.assert_allclose(sim, yb, rtol=0, atol=1e-9 * np.abs(yb).max())


def fitted(log: Path, controller: Path | None, estimator: str, fraction: str = "0:1") -> ident.FitResult:
    spec = load_controller(controller) if estimator in ("iv", "didim") else None
    return ident.fit(MODEL, [log], estimator=estimator, uncertainty="classical", controller=spec, fraction=fraction)


def converged(record: dict) -> bool:
    """The iteration stopped by its rule (the torques' change or the change in σ below tolerance)."""
    return record["changes"][-1] < record["tolerance"] or record["changes_sigma"][-1] < record["sigma_tolerance"]


def test_didim_converges_to_the_truth_on_a_noise_free_log(clean) -> None:
    log, controller = clean
    truth = setup_model(MODEL, None, None)
    truth = truth.base.nominal_beta(truth.regressor.nominal)
    wls, didim = fitted(log, None, "wls"), fitted(log, controller, "didim")
    assert didim.robust["method"] == "didim" and converged(didim.robust)
    assert didim.robust["iterations"] <= 5
    # the fixed point: the least squares of the noise-free rows, whose error is the processing's
    processing = np.abs(np.asarray(wls.values) - truth) + 1e-9 * np.abs(truth).max()
    assert np.all(np.abs(np.asarray(didim.values) - truth) <= 2 * processing), (didim.values, truth)


def test_didim_from_the_cad_start_converges_to_the_truth_and_says_so(clean) -> None:
    log, controller = clean
    truth = setup_model(MODEL, None, None)
    truth = truth.base.nominal_beta(truth.regressor.nominal)
    spec = dataclasses.replace(load_controller(controller), start="cad")
    wls = fitted(log, None, "wls")
    didim = ident.fit(MODEL, [log], estimator="didim", uncertainty="classical", controller=spec)
    assert didim.robust["start"] == "cad" and didim.robust["controller"]["start"] == "cad"
    assert converged(didim.robust) and didim.robust["damped"] == [] and "nominal (CAD)" in didim.robust["note"]
    processing = np.abs(np.asarray(wls.values) - truth) + 1e-9 * np.abs(truth).max()
    assert np.all(np.abs(np.asarray(didim.values) - truth) <= 2 * processing), (didim.values, truth)


@pytest.mark.parametrize("fraction", ["0:1", "0.4:1"])
def test_iv_equals_least_squares_when_the_positions_are_noise_free(tmp_path, fraction) -> None:
    """Also on a window of the log (``--fraction``): its instruments are the loop's rows from the window's start."""
    log, controller = closed_loop_log(tmp_path, ("--torque-noise", "0.02"))
    wls, iv = fitted(log, None, "wls", fraction), fitted(log, controller, "iv", fraction)
    assert iv.robust["method"] == "iv" and converged(iv.robust)
    # the instruments are the regressors up to the loop's response to a 1σ parameter error: far below σ
    assert np.all(np.abs(np.asarray(iv.values) - np.asarray(wls.values)) <= 0.05 * np.asarray(wls.std)), (iv.values, wls.values)
    np.testing.assert_allclose(iv.std, wls.std, rtol=0.05)


def test_closed_loop_estimators_refuse_what_they_cannot_use(clean) -> None:
    log, controller = clean
    one_line_error(run("fit", log, "--model", MODEL, "--estimator", "iv", "--uncertainty", "classical"),
                   "--estimator iv: needs --controller FILE")
    one_line_error(run("fit", log, "--model", MODEL, "--estimator", "wls", "--controller", controller), "--controller")
    one_line_error(run("fit", log, "--model", MODEL, "--estimator", "iv", "--uncertainty", "classical",
                       "--controller", log), "not an ident.controller/1 file")


def test_a_bad_controller_file_is_a_one_line_error(clean, tmp_path) -> None:
    log, controller = clean
    text = controller.read_text().replace("reference: run.reference.csv", f"reference: {log.parent / 'run.reference.csv'}")
    for old, new, message in (("kp:", "kq:", "give exactly kp and kd"), ("law: pd_feedforward", "law: pid", "law 'pid'"),
                              ("feedforward: full", "feedforward: half", "feedforward 'half'"),
                              ("feedforward: full", "feedforward: full\nstart: dad", "start 'dad'")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text.replace(old, new, 1))
        one_line_error(run("fit", log, "--model", MODEL, "--estimator", "iv", "--uncertainty", "classical",
                           "--controller", bad), message)
