"""Real data: the Franka Panda log of Gaz et al. 2019 (``../shared/realdata/panda_gaz2019``).

Model ``datasets/panda_gaz2019/model.yaml`` with viscous + Coulomb + offset friction: 64 base
parameters, 43 rigid-body (the paper's count) + 21 friction. The log is converted by
``datasets/panda_gaz2019/to_csv.py``. Skips when ``../shared`` is absent.

* The command line with its default processing: fit on the first 60 % (relative error ≤ 2 %,
  condition number of the paper's order, 121.88), validate on the last 40 % (≤ 3 %).
* Against the paper's classical least-squares (CLS) coefficients of Table III, fitted on this
  very log (realdata ``published/gaz2019_table3_base_coefficients.csv``), with our fit of the
  whole log and explicit processing (10 Hz fourth-order low-pass, velocities and accelerations
  differentiated from the positions, decimation by 40 to 2.5 samples per cut-off period, OLS):

  - **Definitions.** Table III lists each coefficient's regrouping and its value computed from
    the paper's feasible parameters p̂ (``pi_from_phat``); our model file holds p̂, so our
    regrouping of it must give that column wherever both define a coefficient identically. It
    does for 37 of the 43 rigid-body coefficients to the table's 4 decimals; two have no value
    in the table (``J3xy + 0.0825 c4z m4`` = our ``XY3R``, ``J6xz`` = ``XZ6``; their regrouping
    is checked term by term instead); the other four, all on links 5 and 6, disagree:
    ``J5xx−J5yy+J6yy+0.0077m7`` (``XX5R``: ours 0.0242, table −0.0075), ``J6yy+J5zz+0.0077m7``
    (``ZZ5R``: 0.0271 vs 0.0276), ``J6yz`` (``YZ6``: 0.00009 vs −0.0001) and
    ``c5y m5 − c6z m6`` (``MY5R``: 0.0679 vs 0.0824). The table is then inconsistent with its
    own p̂, and what those four published CLS values mean is in doubt, so they are **excluded**
    from the per-coefficient comparison (the test asserts that they still disagree, so that a
    change to the model file that resolves it is noticed).
  - **Predicted torques** (all 64 coefficients, parameterisation-independent): the CLS vector put
    into our regressor predicts our processed log with a relative error ≤ 2 %, the bound we
    require of our own fit, and no better than our own fit (measured 1.70 % against our 1.35 %,
    which is the least-squares optimum on the decimated rows; the paper reports 1.41 % on its
    own processing; p̂ gives 2.77 %).
    Plausible mistakes exceed it: products of inertia of the opposite sign 4.89 %, no friction
    3.68 %, every coefficient 5 % too large 4.97 %, ``MX6R``/``MY6R`` swapped 14.9 %. The four
    link-5/6 coefficients barely matter here (ours instead of CLS: 1.68 %).
  - **Coefficients** (the 39 rigid-body ones defined identically): ``z = (ours − CLS) / σ``,
    ``σ² = σ_ours² + σ_CLS² + (0.5e-4)²/3`` (the table's 4-decimal rounding). Both σ are purely
    statistical: ours classical, from 505 decimated rows (and too small after this decimation,
    see ``test_calibration.py``), the paper's from ~20 000 correlated rows (about 10 times
    smaller than ours). Neither includes the processing differences the realdata README warns
    about (PC receive times instead of the robot's 1 ms ticks, a 5 ms lag of the logged
    velocity, the filter choice) nor whatever the paper's processing did differently; with our
    own log and model, changing only the cut-off from 5 to 20 Hz moves ``ZZ2R`` by 19σ. So
    the test does not expect 99.7 % within ±3σ; it asserts that at least half of the 39 lie
    within ±3σ (measured 24 of 39) and all within ±15σ (measured largest 12.1σ, ``YZ3``;
    beyond 5σ: ``YZ3``, ``XZ4``, ``MY3R``, ``MX3R``, ``MX6R``, ``XY7``, ``XY4R``, ``YZ4``,
    ``MX7``, ``MY7``, ``MX2``). A torque scaled by 1.05 (45σ on ``MY2R``, 46 % within 3σ),
    products of inertia of the opposite sign (103σ on ``XY4R``) or torques 10 ms late (38 %
    within 3σ) fail it.
  - **Friction** coefficients are compared only through the torques, not one by one: the
    paper's own friction model is a sigmoid (realdata ``published/gaz2019_friction_sigmoid.csv``),
    so least-squares values of the linear ``Fv·dq + Fc·sign(dq) + Fo`` depend on which speeds the
    samples cover (our ``Fv4`` and ``Fc4`` move by 5.8σ and 6.3σ when rows slower than
    0.05 rad/s are excluded), and the published ``fv,6 = −0.0132`` is a negative, non-physical
    viscous coefficient (ours is negative too, −0.049 ± 0.017: the linear model does not fit
    joint 6's friction).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli import app
from ident.estimation.fit import fit
from ident.estimation.result import FitResult
from ident.estimation.inputs import ModelSetup, effort_gains, load_logs, setup_model
from ident.logs.processing import Processing
from ident.estimation.uncertainty import UncertaintySettings
from ident.use.validate import validate

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "realdata" / "panda_gaz2019"
TABLE3 = DATA / "published" / "gaz2019_table3_base_coefficients.csv"
MODEL = ROOT / "datasets" / "panda_gaz2019" / "model.yaml"
FRICTION = frozenset({"viscous", "coulomb", "offset"})
#: Processing of the comparison with the paper (explicit: independent of the library's defaults).
PROCESSING = Processing(cutoff_hz=10.0, order=4, decimate=40, use_logged_velocity=False, trim_rest=True, min_speed=0.0)

pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="../shared/realdata/panda_gaz2019 not present")

#: Table III's rigid-body coefficients (verbatim, with the paper's J for inertia about the link
#: frame origin and c·m for first moments) and our base parameter of the same definition.
RIGID = {
    "J2yy + J1zz": "ZZ1R",
    "J2xx−J2yy +J3yy +0.0998m3+0.632c3zm3+0.1067(m3+m4+m5+m6+m7)": "XX2R",  # m3 twice: the paper's typo
    "J2xy": "XY2",
    "J2xz": "XZ2",
    "J2yz": "YZ2",
    "J3yy + J2zz + 0.09985 m3 + 0.632 c3z m3 + 0.1067 (m4 + m5 + m6 + m7)": "ZZ2R",
    "J3xx −J3yy + J4yy − 0.0068 m4": "XX3R",
    "J3xy + 0.0825 c4z m4": "XY3R",
    "J3xz": "XZ3",
    "J3yz": "YZ3",
    "J4yy + J3zz + 0.0068 m4 + 0.0136 m5 + 0.0136 m6 + 0.0136 m7": "ZZ3R",
    "J4xx −J4yy + J5yy + 0.768 c5z m5 + 0.1406 (m5 + m6 + m7)": "XX4R",
    "J4xy + 0.0317 m5 + 0.0317 m6 + 0.0317 m7 + 0.0825 c5z m5": "XY4R",
    "Jxz4": "XZ4",
    "J4yz": "YZ4",
    "J5yy + J4zz + 0.1543 m5 + 0.1543 m6 + 0.1543 m7 + 0.768 c5z m5": "ZZ4R",
    "J5xx −J5yy + J6yy + 0.0077 m7": "XX5R",
    "J5xy": "XY5",
    "J5xz": "XZ5",
    "J5yz": "YZ5",
    "J6yy + J5zz + 0.0077 m7": "ZZ5R",
    "J6xx −J6yy + J7yy − 0.0077 m7": "XX6R",
    "J6xy + 0.088 c7z m7": "XY6R",
    "J6xz": "XZ6",
    "J6yz": "YZ6",
    "J7yy + J6zz + 0.0077 m7": "ZZ6R",
    "J7xx −J7yy": "XX7R",
    "J7xy": "XY7",
    "J7xz": "XZ7",
    "J7yz": "YZ7",
    "J7zz": "ZZ7",
    "c2x m2": "MX2",
    "c2y m2 − 0.316 m4 − 0.316 m5 − 0.316 m6 − 0.316 m7 − 0.316 m3 −c3z m3": "MY2R",
    "0.0825 m4 + 0.0825 m5 + 0.0825 m6 + 0.0825 m7 + c3x m3": "MX3R",
    "c3y m3 −c4z m4": "MY3R",
    "c4x m4 − 0.0825 m6 − 0.0825 m7 − 0.0825 m5": "MX4R",
    "0.384 m5 + 0.384 m6 + 0.384 m7 + c4y m4 + c5z m5": "MY4R",
    "c5x m5": "MX5",
    "c5y m5 −c6z m6": "MY5R",
    "0.088 m7 + c6x m6": "MX6R",
    "c6y m6 −c7z m7": "MY6R",
    "c7x m7": "MX7",
    "c7y m7": "MY7",
}
#: Where Table III's ``pi_from_phat`` disagrees with our regrouping of p̂ (links 5 and 6).
INCONSISTENT = ("XX5R", "ZZ5R", "YZ6", "MY5R")
#: No ``pi_from_phat`` in the table: our regrouping, term by term, of the printed expression.
NO_TABLE_VALUE = {"XY3R": "XY3 + 0.0825*MZ4", "XZ6": "XZ6"}


@dataclasses.dataclass(frozen=True)
class Published:
    """One Table III row mapped to our base parameter."""

    name: str
    cls: float
    cls_std: float
    from_phat: float | None


def read_table3() -> dict[str, Published]:
    """Table III keyed by our base parameter names (friction ``fv,j`` -> ``Fvj`` etc.)."""
    out = {}
    with TABLE3.open(newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            text = row["coefficient"]
            friction = re.fullmatch(r"f([vco]),([1-7])", text)
            name = f"F{friction[1]}{friction[2]}" if friction else RIGID[text]
            value = float(row["pi_CLS"])
            out[name] = Published(name, value, abs(value) * float(row["rsd_CLS_percent"]) / 100,
                                  float(row["pi_from_phat"]) if row["pi_from_phat"] else None)
    return out


@pytest.fixture(scope="module")
def panda_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The log converted to ident's CSV format."""
    csv_path = tmp_path_factory.mktemp("panda") / "panda.csv"
    subprocess.run([sys.executable, str(ROOT / "datasets" / "panda_gaz2019" / "to_csv.py"), str(DATA), str(csv_path)],
                   check=True, capture_output=True)
    return csv_path


@pytest.fixture(scope="module")
def whole_log_fit(panda_csv: Path) -> tuple[ModelSetup, list, FitResult, dict[str, Published]]:
    """Model, log, our OLS fit of the whole log with :data:`PROCESSING`, and Table III."""
    setup = setup_model(MODEL, FRICTION, None)
    logs = load_logs([panda_csv], setup.robot, "/joint_states", effort_gains(None, setup.robot))
    result = fit(setup.regressor, setup.base, logs, PROCESSING, "ols", setup.info, uncertainty=UncertaintySettings("classical"))
    table = read_table3()
    assert sorted(table) == sorted(result.names)  # one Table III row for each of our 64 base parameters
    return setup, logs, result, table


def test_fit_and_validate_panda(panda_csv: Path, tmp_path: Path) -> None:
    fit_json, val_json = tmp_path / "fit.json", tmp_path / "val.json"
    runner = CliRunner()
    res = runner.invoke(app, ["fit", str(panda_csv), "--model", str(MODEL), "--friction", "viscous,coulomb,offset",
                              "--fraction", "0:0.6", "--out", str(fit_json)])
    assert res.exit_code == 0, res.output
    doc = json.loads(fit_json.read_text())
    assert len(doc["parameters"]) == 64  # 43 rigid-body (Gaz 2019, Table III) + 21 friction
    assert doc["relative_error_percent"] <= 2.0
    assert 50 < doc["cond"] < 500  # same order as the paper's 121.88
    res = runner.invoke(app, ["validate", str(fit_json), str(panda_csv), "--fraction", "0.6:1", "--out", str(val_json)])
    assert res.exit_code == 0, res.output
    val = json.loads(val_json.read_text())
    assert val["relative_error_percent"] <= 3.0


def test_definitions_match_table3_except_links_5_and_6(whole_log_fit) -> None:
    """Our regrouping of p̂ reproduces Table III's ``pi_from_phat`` where it is given, except on
    the four link-5/6 coefficients (see the module docstring)."""
    setup, _, result, table = whole_log_fit
    nominal = dict(zip(result.names, setup.base.beta(setup.regressor.nominal)))
    given = {n: p for n, p in table.items() if p.from_phat is not None}
    agree = {n for n, p in given.items() if abs(nominal[n] - p.from_phat) <= 0.5e-4 + 1e-9}
    assert sorted(set(given) - agree) == sorted(INCONSISTENT)
    assert len(agree) == 37
    rigid_without_value = {n for n in RIGID.values() if table[n].from_phat is None}
    assert rigid_without_value == set(NO_TABLE_VALUE)
    for name, expression in NO_TABLE_VALUE.items():
        assert setup.base.expression(setup.base.names.index(name)) == expression


def test_published_cls_coefficients_predict_the_log(whole_log_fit) -> None:
    """Table III's CLS vector in our regressor predicts our processed log within 2 %."""
    setup, logs, result, table = whole_log_fit
    cls = dataclasses.replace(result, parameters=tuple(
        dataclasses.replace(p, value=table[p.name].cls) for p in result.parameters))
    ours = validate(setup.regressor, setup.base, result, logs[0]).relative_error_percent
    theirs = validate(setup.regressor, setup.base, cls, logs[0]).relative_error_percent
    assert ours <= theirs <= 2.0, (ours, theirs)


def test_identified_coefficients_agree_with_published_cls(whole_log_fit) -> None:
    """The 39 rigid-body coefficients defined identically: half within ±3σ, all within ±15σ."""
    _, _, result, table = whole_log_fit
    names = [n for n in RIGID.values() if n not in INCONSISTENT]
    assert len(names) == 39
    ours = dict(zip(result.names, zip(result.values, result.std)))
    z = {}
    for n in names:
        value, std = ours[n]
        z[n] = (value - table[n].cls) / np.sqrt(std**2 + table[n].cls_std**2 + 0.5e-4**2 / 3)
    report = ", ".join(f"{n} {v:+.1f}σ" for n, v in sorted(z.items(), key=lambda kv: -abs(kv[1])))
    within3 = sum(abs(v) <= 3 for v in z.values())
    assert within3 >= len(names) / 2, f"only {within3} of {len(names)} within ±3σ: {report}"
    assert max(abs(v) for v in z.values()) <= 15, report


def test_physical_fit_panda(panda_csv: Path, tmp_path: Path) -> None:
    """``--estimator physical`` on the first 60 %: every body consistent (checked independently,
    :mod:`physical_checks`), friction ≥ 0, a residual increase over WLS of a few hundredths to
    tenths of a point (measured +0.044), validation on the last 40 % within 0.2 points of WLS
    (measured 1.63 % against 1.59 %); the same with a prior of weight 1 (a friction nominal is
    negative here, ``Fv6``: only the bodies' nominal values must be consistent for a prior)."""
    from physical_checks import check_document

    runner = CliRunner()
    errors, docs = {}, {}
    for label, extra in (("wls", ["--estimator", "wls"]), ("physical", ["--estimator", "physical"]),
                         ("prior", ["--estimator", "physical", "--prior-weight", "1"])):
        fit_json, val_json = tmp_path / f"{label}.json", tmp_path / f"{label}_val.json"
        res = runner.invoke(app, ["fit", str(panda_csv), "--model", str(MODEL), "--friction", "viscous,coulomb,offset",
                                  "--fraction", "0:0.6", *extra, "--out", str(fit_json)])
        assert res.exit_code == 0, res.output
        res = runner.invoke(app, ["validate", str(fit_json), str(panda_csv), "--fraction", "0.6:1", "--out", str(val_json)])
        assert res.exit_code == 0, res.output
        docs[label] = json.loads(fit_json.read_text())
        errors[label] = json.loads(val_json.read_text())["relative_error_percent"]
    setup = setup_model(MODEL, FRICTION, None)
    for label in ("physical", "prior"):
        doc = docs[label]
        check_document(doc, setup.base.kb)
        increase = doc["physical"]["residual_increase_percent"]
        assert increase == pytest.approx(doc["relative_error_percent"] - docs["wls"]["relative_error_percent"], abs=1e-12)
        assert 0 < increase <= 0.5, increase
        assert errors[label] <= errors["wls"] + 0.2, errors
        assert doc["physical"]["active_constraints"]  # the WLS fit is not consistent: constraints act
    assert docs["prior"]["physical"]["prior"] == "weighted_euclidean"
    masses = {p["name"]: p["value"] for p in docs["prior"]["standard_parameters"] if re.fullmatch(r"M\d", p["name"])}
    nominal = {p["name"]: p["nominal"] for p in docs["prior"]["standard_parameters"] if re.fullmatch(r"M\d", p["name"])}
    assert all(0.5 * nominal[n] < masses[n] < 2 * nominal[n] for n in masses), masses  # the prior keeps them near CAD
