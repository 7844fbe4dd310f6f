"""An estimator is one registry entry (:mod:`ident.estimation.estimators`).

A toy estimator, ridge regression ``β = argmin ||τ − Y β||² + λ ||β||²`` (Hoerl & Kennard,
"Ridge regression: biased estimation for nonorthogonal problems", Technometrics 12, 1970), is
added by one entry whose refine step visits the used rows again through the per-log pass
interface (:class:`ident.estimation.passes.LogPasses`). Fitted serially and on a local Dask
cluster of two worker processes, it must equal the closed form ``(YᵀY + λI)^{-1} Yᵀτ`` of the
rows the fit used; an unknown estimator name is a one-line error.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

import numpy as np
import pytest

import ident
from cli_checks import one_line_error, run, simulated_logs
from ident.estimation import estimators
from ident.estimation.estimators import Estimator, Refined
from ident.estimation.least_squares import Accumulator, stacked_factor
from ident.estimation.options import FitOptions
from ident.estimation.uncertainty import JointWeights

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
#: Ridge penalty: large enough to move the estimate well beyond round-off (checked below).
LAMBDA = 50.0


def log_rows(replay, names, joints) -> Accumulator:
    """One log's used rows as QR factors (a per-log work: runs where the log's rows are)."""
    acc = Accumulator(names, joints)
    replay(lambda rows: acc.add(rows.yb, rows.tau, rows.keep))
    return acc


def ridge(acc: Accumulator, start, passes) -> Refined:
    """The toy's refine step: ridge from the rows visited again, by lstsq of ``[R; √λ I] β ≈ [z; 0]``."""
    merged = Accumulator(acc.names, acc.joints)
    for part in passes.per_log([functools.partial(log_rows, names=acc.names, joints=acc.joints)] * passes.count):
        merged.merge(part)
    r, z = stacked_factor(merged, [1.0] * len(acc.joints))
    p = len(acc.names)
    beta = np.linalg.lstsq(np.vstack([r, np.sqrt(LAMBDA) * np.eye(p)]), np.concatenate([z, np.zeros(p)]), rcond=None)[0]
    return Refined(dataclasses.replace(start, values=beta, estimator="ridge"), JointWeights(np.ones(len(acc.joints))))


@pytest.fixture
def with_ridge(monkeypatch):
    """The registry with the toy added: ONE entry."""
    monkeypatch.setitem(estimators.ESTIMATORS, "ridge", Estimator("ridge", "toy: ridge regression", start="ols",
                                                                  rows_again=True, refine=ridge))


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> list[Path]:
    return simulated_logs(tmp_path_factory.mktemp("registry"), MODEL, (4, 5), 15)


def closed_form(paths: list[Path]) -> tuple[np.ndarray, float]:
    """``(YᵀY + λI)^{-1} Yᵀτ`` of the used rows (as the fit's first pass leaves them), and the
    condition number of ``YᵀY + λI``."""
    from ident.estimation.first_pass import base_rows, partial_fit, replay_log
    from ident.estimation.options import FitOptions, open_logs
    from ident.estimation.inputs import setup_model

    options = FitOptions()
    setup = setup_model(MODEL, None, None)
    rows = base_rows(setup.regressor, setup.base)
    ys, taus = [], []
    for log in open_logs(setup, paths, options):
        partial = partial_fit(log, rows, setup.base, options.processing)

        def push(chunk) -> None:
            for j in range(chunk.yb.shape[1]):
                ys.append(chunk.yb[chunk.keep[:, j], j, :])
                taus.append(chunk.tau[chunk.keep[:, j], j])

        replay_log(log, rows, options.processing, partial, push)
    y, tau = np.vstack(ys), np.concatenate(taus)
    a = y.T @ y + LAMBDA * np.eye(y.shape[1])
    return np.linalg.solve(a, y.T @ tau), float(np.linalg.cond(a))


def test_a_toy_estimator_is_one_registry_entry(with_ridge, logs) -> None:
    expected, cond = closed_form(logs)
    tolerance = 100 * cond * np.finfo(float).eps  # the two solves' round-off, relative to |β|
    ols = ident.fit(MODEL, logs, estimator="ols", uncertainty="classical")
    serial = ident.fit(MODEL, logs, estimator="ridge", uncertainty="classical")
    dask = ident.fit(MODEL, logs, estimator="ridge", uncertainty="classical", workers=2)
    scale = np.abs(expected).max()
    assert np.abs(ols.values - expected).max() > 1e3 * tolerance * scale  # the penalty moves the estimate
    for result in (serial, dask):
        assert result.estimator == "ridge"
        np.testing.assert_allclose(result.values, expected, rtol=0, atol=tolerance * scale)
        np.testing.assert_array_equal(result.std, ols.std)  # the toy keeps its start's (OLS) covariance
    assert serial.compute == {"engine": "serial"} and dask.compute["engine"] == "dask"
    assert serial.uncertainty["rows_in_memory"] is True  # rows_again: the first pass kept the rows
    assert "ridge (toy: ridge regression)" in estimators.help_text()


def test_the_command_line_takes_a_registered_estimator(with_ridge, logs, tmp_path) -> None:
    out = tmp_path / "fit.json"
    res = run("fit", *logs, "--model", MODEL, "--estimator", "ridge", "--uncertainty", "classical", "--out", out)
    assert res.exit_code == 0, res.output
    doc = ident.FitResult.from_dict(json.loads(out.read_text()))
    expected, _ = closed_form(logs)
    np.testing.assert_allclose(doc.values, ident.fit(MODEL, logs, estimator="ridge", uncertainty="classical").values,
                               rtol=0, atol=0)
    assert doc.estimator == "ridge" and np.abs(doc.values - expected).max() < 1e-6 * np.abs(expected).max()


def test_an_unknown_estimator_is_a_one_line_error(logs) -> None:
    with pytest.raises(ValueError, match=r"^--estimator 'ridge': choose one of ols, wls, physical, irls, iv, didim, tls$"):
        ident.fit(MODEL, logs, estimator="ridge")
    with pytest.raises(ValueError, match="choose one of"):
        estimators.get("gls")
    with pytest.raises(ValueError, match=r"^--estimator 'gls': choose one of"):  # refused with the options, before any work
        FitOptions(estimator="gls")
    one_line_error(run("fit", logs[0], "--model", MODEL, "--estimator", "ridge"), "--estimator 'ridge'", "choose one of")
