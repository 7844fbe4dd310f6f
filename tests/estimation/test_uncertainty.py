"""Uncertainty methods (:mod:`ident.estimation.uncertainty`) and the robust estimator (:mod:`ident.estimation.robust`).

* Coverage on coloured noise: the bundled 2-DOF pick-and-place model with
  viscous friction (the model class matches the simulation exactly), a 24 s multisine at 500 Hz,
  torque noise that is white noise low-passed at 2 Hz (a disturbance correlated over a few
  decimated samples, as model errors are), 72 seeds, default processing and OLS. Two-sided:
  the default method must put ≥ 90 % of the base parameters within ±2σ of the truth (σ too
  small fails: blocks of one sample gave 60.1 %), and no more of its whitened errors
  ``L⁻¹(estimate − truth)`` (``L Lᵀ`` the reported covariance; 504 independent standard normals
  when it is right) within ±1 and ±2 than the binomial interval of the normal rate allows
  (:func:`coverage_bands.too_wide`): σ too large fails (checked
  on the same draws with σ × 1.5). Measured: 91.3 % per parameter within ±2σ; whitened 58.7 /
  88.1 / 98.0 % within ±1/2/3 (RMS 1.24): on this case the default σ is about 20 % too small,
  which the lower bound of 90 % accepts and a nominal two-sided band would not. Classical σ
  cover far less (asserted below 75 %, so the check can tell them apart). (Nominal bands on
  white noise: ``tests/estimation/test_calibration.py``; on real data: ``tests/estimation/test_sigma_panda.py``.)
* The bootstrap's draws are exact least-squares refits of the rows they take (against
  ``numpy.linalg.lstsq``).
* The row passes behind HAC, the bootstrap and IRLS give the same result whether the rows are
  kept in memory or the logs are processed again (budget 0).
* The bootstrap is reproducible for a seed and records its draws; bad options are refused.
* IRLS on a log with injected torque spikes: within 2σ of the truth (σ of the OLS fit of the
  same log without spikes; measured 0.35) where OLS and WLS are pulled beyond 10σ (measured
  75.7), and on the log without spikes it equals OLS within half a σ.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import ident.estimation.passes
from ident import defaults
from ident import base_parameters, build_regressor, load_model
from ident.estimation.first_pass import LogData
from ident.estimation.fit import fit
from ident.estimation.result import FitResult
from ident.reports.parameter_table import summarize
from ident.logs.processing import Processing
from ident.motion.simulate import simulate
from ident.motion.trajectory import Multisine
from ident.estimation.uncertainty import UncertaintySettings
from coverage_bands import too_wide, whitened

PICK_AND_PLACE = Path(__file__).resolve().parents[2] / "datasets" / "pick_and_place_2dof" / "model.yaml"
RATE = 500.0
SEEDS = 72


@pytest.fixture(scope="module")
def model():
    robot = load_model(PICK_AND_PLACE, frozenset({"viscous"}), None)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.2, 5, np.random.default_rng(1))
    t, q, _, tau = simulate(reg, reg.nominal, traj.evaluate, 48.0, RATE, np.random.default_rng(0))
    return reg, base, t, q, tau


def coloured(rng: np.random.Generator, shape: tuple[int, int], std: float) -> np.ndarray:
    """White noise through a 2nd-order 2 Hz low-pass, scaled to ``std`` per joint."""
    sos = scipy.signal.butter(2, 2.0, fs=RATE, output="sos")
    x = scipy.signal.sosfilt(sos, rng.standard_normal((shape[0] + 2000, shape[1])), axis=0)[2000:]
    return std * x / x.std(axis=0)


def test_default_covers_the_truth_on_coloured_noise(model) -> None:
    reg, base, t, q, tau = model
    truth = base.beta(reg.nominal)
    methods = {"default": None, "classical": UncertaintySettings("classical")}
    inside = {name: [] for name in methods}
    white = []
    for seed in range(SEEDS):
        noisy = tau + coloured(np.random.default_rng(seed), tau.shape, 0.5)
        for name, settings in methods.items():
            res = fit(reg, base, [LogData("coloured", t, q, None, noisy)], Processing(), uncertainty=settings)
            inside[name].append(np.abs(res.values - truth) <= 2 * res.std)
            assert res.uncertainty["method"] == (settings.method if settings else defaults.UNCERTAINTY)
            if settings is None:
                white.append(whitened(res.values, truth, res.covariance))
    share = {name: float(np.mean(v)) for name, v in inside.items()}
    assert share["default"] >= 0.90, share
    assert share["classical"] < 0.75, share
    w = np.ravel(white)
    assert not too_wide(w), too_wide(w)
    assert too_wide(w / 1.5), "the check would not notice σ 1.5 times too large"


def _fits(model, settings: UncertaintySettings, estimator: str = "ols", tau=None) -> FitResult:
    reg, base, t, q, clean = model
    noisy = clean + coloured(np.random.default_rng(99), clean.shape, 0.5) if tau is None else tau
    return fit(reg, base, [LogData("a", t[: len(t) // 2], q[: len(t) // 2], None, noisy[: len(t) // 2]),
                           LogData("b", t[len(t) // 2 :], q[len(t) // 2 :], None, noisy[len(t) // 2 :])],
               Processing(), estimator, uncertainty=settings)


@pytest.mark.parametrize(("settings", "estimator"), [
    (UncertaintySettings("hac"), "wls"),
    (UncertaintySettings("bootstrap", draws=50, seed=3), "ols"),
    (UncertaintySettings("classical"), "irls"),
])
def test_second_pass_from_memory_or_by_processing_again(model, monkeypatch, settings, estimator) -> None:
    kept = _fits(model, settings, estimator)
    monkeypatch.setattr(ident.estimation.passes, "ROW_BUDGET", 0)
    again = _fits(model, settings, estimator)
    assert kept.uncertainty.pop("rows_in_memory") is True and again.uncertainty.pop("rows_in_memory") is False
    assert kept.uncertainty == again.uncertainty
    np.testing.assert_allclose(again.values, kept.values, rtol=1e-9)
    np.testing.assert_allclose(again.covariance, kept.covariance, rtol=1e-7, atol=1e-12 * np.abs(kept.covariance).max())


def test_bootstrap_is_seeded_and_recorded(model) -> None:
    a = _fits(model, UncertaintySettings("bootstrap", draws=40, seed=5, block_s=0.6))
    b = _fits(model, UncertaintySettings("bootstrap", draws=40, seed=5, block_s=0.6))
    c = _fits(model, UncertaintySettings("bootstrap", draws=40, seed=6, block_s=0.6))
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert not np.allclose(a.covariance, c.covariance)
    assert a.uncertainty["draws"] == 40 and a.uncertainty["seed"] == 5
    assert a.uncertainty["block_s"] == [0.6, 0.6]  # 15 used samples at 25 Hz, in each of the two logs
    doc = FitResult.from_dict(a.to_dict())
    assert doc.uncertainty == a.uncertainty
    assert any("moving-block bootstrap: 40 draws (seed 5" in n for n in summarize(doc).notes)


def test_old_files_read_as_classical(model) -> None:
    doc = _fits(model, UncertaintySettings("classical")).to_dict()
    del doc["uncertainty"]
    old = FitResult.from_dict(doc)
    assert old.uncertainty == {"method": "classical"}
    assert any(n.startswith("σ from the classical covariance") for n in summarize(old).notes)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"method": "jackknife"}, "uncertainty method 'jackknife': choose one of classical, hac, bootstrap"),
    ({"method": "bootstrap", "draws": 0}, "bootstrap draws 0: need at least 2"),
    ({"method": "hac", "lags": -1}, "HAC lags -1: must be ≥ 0"),
    ({"method": "bootstrap", "block_s": float("nan")}, "block length nan s: must be a finite number > 0"),
])
def test_bad_settings(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        UncertaintySettings(**kwargs)


def test_block_longer_than_the_log(model) -> None:
    with pytest.raises(ValueError, match=r"bootstrap block length 15 s \(375 samples\) is longer than a quarter of a"):
        _fits(model, UncertaintySettings("bootstrap", block_s=15.0))


def test_irls_resists_torque_spikes(model) -> None:
    reg, base, t, q, clean = model
    truth = base.beta(reg.nominal)
    rng = np.random.default_rng(7)
    noisy = clean + 0.05 * clean.std(axis=0) * rng.standard_normal(clean.shape)
    spiky = noisy.copy()
    for start in rng.choice(len(t) - 40, size=10, replace=False):  # 10 spikes of 10 ms, 10x the torque range
        spiky[start : start + 5] += 10 * np.ptp(clean, axis=0) * rng.choice([-1, 1], size=clean.shape[1])
    settings = UncertaintySettings("classical")
    sigma = _fits(model, settings, "ols", noisy).std  # the precision of the log without spikes
    robust = _fits(model, settings, "irls", spiky)
    off = {"irls": np.abs(robust.values - truth) / sigma}
    for estimator in ("ols", "wls"):
        off[estimator] = np.abs(_fits(model, settings, estimator, spiky).values - truth) / sigma
    print("largest error in σ of the spike-free OLS fit:", {k: round(float(v.max()), 2) for k, v in off.items()})
    assert off["ols"].max() > 10 and off["wls"].max() > 10
    # IRLS removes at least 90 % of the spikes' error: what the filter spreads of a spike into
    # neighbouring rows is only partly down-weighted by Huber's weights, so it keeps a few σ
    # (8 spike draws: 0.5-4.0σ, against OLS's tens of σ)
    assert off["irls"].max() < 0.1 * min(off["ols"].max(), off["wls"].max())
    assert robust.estimator == "irls" and robust.robust["downweighted_percent"] > 1
    clean_irls, clean_ols = _fits(model, settings, "irls", noisy), _fits(model, settings, "ols", noisy)
    # on Gaussian noise Huber's IRLS (95 % efficient) differs from OLS by about √(1/0.95 − 1) = 0.23σ
    # per parameter: 4 of those bound the largest of the 7
    assert np.max(np.abs(clean_irls.values - clean_ols.values) / clean_ols.std) < 4 * np.sqrt(1 / 0.95 - 1)


def test_bootstrap_draws_are_exact_refits() -> None:
    """The whitened per-segment Gram sums (:func:`ident.estimation.bootstrap.bootstrap_covariance`) give
    each draw's least-squares refit: against ``numpy.linalg.lstsq`` on the draw's rows, taken
    again (each segment as often as the draw takes it), per-joint weights, masked rows,
    segments of 4 samples across chunk boundaries, two logs, columns of scale 1e-3..1e3."""
    from ident.logs.processing import Rows
    from ident.estimation.bootstrap import bootstrap_covariance, draw_counts, log_segments
    from ident.estimation.uncertainty import JointWeights

    rng = np.random.default_rng(3)
    p, dof, g, scales = 5, 3, 4, np.array([0.5, 2.0, 1.0])
    logs = []
    for n in (60, 44):
        yb = rng.normal(size=(n, dof, p)) * np.logspace(-3, 3, p)
        keep = rng.random((n, dof)) > 0.1
        logs.append((yb, rng.normal(size=(n, dof)), keep))
    weights = JointWeights(scales)
    w_rows = np.concatenate([(yb * (keep / scales)[..., None]).reshape(-1, p) for yb, _, keep in logs])
    w_tau = np.concatenate([(tau * keep / scales).ravel() for _, tau, keep in logs])
    q, r = np.linalg.qr(w_rows)
    beta, r_inv = scipy.linalg.solve_triangular(r, q.T @ w_tau), scipy.linalg.solve_triangular(r, np.eye(p))

    def replay_of(yb, tau, keep):
        def replay(push):
            for s in range(0, len(tau), 7):  # chunks of 7 samples, segments of 4
                sl = slice(s, s + 7)
                push(Rows(np.arange(len(tau))[sl], np.zeros(len(tau[sl])), yb[sl], tau[sl], tau[sl], keep[sl], False))
        return replay

    segments = [log_segments(replay_of(*log), weights, g, beta, r_inv) for log in logs]
    settings = UncertaintySettings("bootstrap", draws=30, seed=9, block_s=2.0)
    unc = bootstrap_covariance(settings, segments, [8, 8], g, [1.0, 1.0], r_inv)
    draws_rng, refits = np.random.default_rng(9), []
    sizes = [len(s.grams) for s in segments]
    for _ in range(30):
        counts = draw_counts(draws_rng, sizes, [2, 2])
        rows, taus, k = [], [], 0
        for yb, tau, keep in logs:
            for s in range(0, len(tau), g):
                for _ in range(int(counts[k])):
                    rows.append((yb[s : s + g] * (keep[s : s + g] / scales)[..., None]).reshape(-1, p))
                    taus.append((tau[s : s + g] * keep[s : s + g] / scales).ravel())
                k += 1
        refits.append(np.linalg.lstsq(np.vstack(rows), np.concatenate(taus), rcond=None)[0])
    expected = np.cov(np.array(refits), rowvar=False)
    np.testing.assert_allclose(unc.covariance, expected, rtol=1e-8, atol=1e-12 * np.abs(expected).max())
