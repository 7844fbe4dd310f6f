"""σ methods dispatch through one table (:data:`ident.estimation.covariances.METHODS`), for the
serial and the Dask fit alike; the registries' names load without numpy (``ident --help``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ident
from cli_checks import simulated_logs
from ident.estimation import covariances
from ident.estimation.covariances import Method
from ident.estimation.uncertainty import Uncertainty, UncertaintySettings

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"


def doubled(settings, fitted, passes) -> Uncertainty:
    """A toy method: twice the classical σ (four times its covariance)."""
    return Uncertainty(4.0 * fitted.estimate.covariance, {"method": "doubled"})


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> list[Path]:
    return simulated_logs(tmp_path_factory.mktemp("dispatch"), MODEL, (8, 9), 12)


def test_a_method_is_one_table_entry_for_both_paths(logs, monkeypatch) -> None:
    monkeypatch.setitem(covariances.METHODS, "doubled", Method("doubled", "toy", False, doubled))
    classical = ident.fit(MODEL, logs, uncertainty="classical")
    for result in (ident.fit(MODEL, logs, uncertainty="doubled"), ident.fit(MODEL, logs, uncertainty="doubled", workers=2)):
        np.testing.assert_allclose(result.std, 2.0 * classical.std, rtol=1e-10, atol=0)
        assert result.uncertainty["method"] == "doubled"


def test_every_method_resolves_and_unknown_ones_are_refused() -> None:
    assert covariances.names() == ("classical", "hac", "bootstrap")
    for method in covariances.METHODS.values():
        assert callable(method.implementation())
        assert method.name in covariances.help_text()
    with pytest.raises(ValueError, match=r"^uncertainty method 'jackknife': choose one of classical, hac, bootstrap$"):
        UncertaintySettings("jackknife")
    with pytest.raises(ValueError, match=r"^--uncertainty 'jackknife': choose one of"):
        covariances.get("jackknife")


def test_the_registries_load_without_numpy() -> None:
    code = ("import sys, ident.estimation.estimators as e, ident.estimation.covariances as c; "
            "e.help_text(), c.help_text(); print(sorted(m for m in ('numpy', 'scipy', 'casadi') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
