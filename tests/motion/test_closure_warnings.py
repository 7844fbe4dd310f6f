"""``ident simulate`` warns when a closed chain's motion leaves what ``ident design`` enforces.

Passive-joint position limits, ball-joint cones and the singularity margin (the share
``defaults.SINGULARITY`` of the singularity measure at the reference configuration): one
``warning:`` line per kind left, naming the first sample (index and time) and the limit; none
for a motion that stays inside. Moves are rest-to-rest ``ptp:`` moves at 100 Hz, and the first
sample beyond is found here with separate code: the five-bar's distal angles from its closed-form
geometry (``tests/five_bar.py``), its singularity measure from ``J_p`` by central differences of
the loop residuals (not the compiled Jacobian), the Delta's ball-joint angle from the forearm's
direction (elbow to platform anchor) and the platform's normal.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from cli_checks import run
from five_bar import points, with_limits
from loop_checks import singularity_ratio
from ident import defaults
from ident.api.motion import simulate
from ident.dynamics.regressor import build_regressor
from ident.models.model_file import load_model
from ident.motion.limit_check import ClosureLimitWarning
from ident.motion.ptp import parse_ptp

ROOT = Path(__file__).resolve().parents[2]
FIVE_BAR = ROOT / "datasets" / "five_bar" / "model.yaml"
DELTA = ROOT / "datasets" / "delta" / "model.yaml"
RATE = 100.0
#: From the reference configuration (crank angles 2.3533, 0.7883) towards the cranks' most
#: singular configuration within their limits (measure 0.043, the bound is 0.289).
TOWARDS_SINGULAR = "ptp:2.3533,0.7883;1.25,1.88;2"
#: A small move near the reference configuration (measure above 0.8 of its reference value).
SMALL = "ptp:2.3533,0.7883;2.25,0.85;2"


def _warnings(res) -> list[str]:
    assert res.exit_code == 0, res.output
    return [line for line in res.stderr.splitlines() if line.startswith("warning:")]


def _first_sample(line: str) -> tuple[int, float]:
    match = re.search(r"at sample (\d+) \(t = ([0-9.e+-]+) s", line)
    assert match, line
    return int(match.group(1)), float(match.group(2))


def _ptp_cranks(spec: str) -> np.ndarray:
    t = np.arange(int(round(2 * RATE)) + 1) / RATE
    return parse_ptp(spec, ("crank1", "crank2")).evaluate(t)[0]


def test_singularity_margin_warning_names_the_first_sample(tmp_path) -> None:
    lines = _warnings(run("simulate", FIVE_BAR, "--trajectory", TOWARDS_SINGULAR, "--out", tmp_path / "log.csv",
                          "--rate", RATE))
    singular = [line for line in lines if "singularity" in line]
    assert len(singular) == 1 and len(lines) == 1, lines
    k, t_k = _first_sample(singular[0])
    # the measure from J_p by central differences of the loop residuals
    robot = load_model(FIVE_BAR)
    loops = build_regressor(robot).loops
    q = loops.positions(_ptp_cranks(TOWARDS_SINGULAR))
    ratio = singularity_ratio(loops)

    below = np.flatnonzero(ratio(q) < defaults.SINGULARITY * ratio(loops.home[None])[0])
    assert len(below) and k == below[0] and t_k == pytest.approx(k / RATE)
    assert f"{len(below)} of {len(q)} samples beyond" in singular[0]


def test_passive_limit_warning_names_the_first_sample_and_the_joint(tmp_path) -> None:
    # distal 2 (the angle of the second distal link relative to its crank) from the closed-form
    # geometry along the small move; its limit is put inside that range so the move leaves it
    cranks = _ptp_cranks(SMALL)
    distal2 = []
    for theta in cranks:
        p = points(theta)
        distal2.append(np.arctan2(*(p["tip"] - p["e1"])[::-1]) - theta[1])
    distal2 = np.unwrap(np.array(distal2))
    assert distal2[-1] < distal2[0] - 0.1  # the move folds distal 2 by 0.13 rad
    lower = float(distal2[0] - 0.6 * (distal2[0] - distal2.min()))
    model = with_limits(tmp_path, {"distal2": [lower, 3.0]})
    lines = _warnings(run("simulate", model, "--trajectory", SMALL, "--out", tmp_path / "log.csv", "--rate", RATE))
    assert len(lines) == 1 and "passive joint distal2" in lines[0], lines
    k, t_k = _first_sample(lines[0])
    assert k == np.flatnonzero(distal2 < lower)[0] and t_k == pytest.approx(k / RATE)
    assert f"[{lower:.4g}, 3]" in lines[0]


def test_cone_warning_and_library_returns_the_messages(tmp_path) -> None:
    doc = yaml.safe_load(DELTA.read_text())
    for leg in doc["legs"]:
        leg["cone"] = {"angle": 0.7}  # 0.632 rad at the reference configuration
    model = tmp_path / "delta.yaml"
    model.write_text(yaml.safe_dump(doc, sort_keys=False))
    spec = "ptp:0.5,0.5,0.5;1.2,0.5,0.5;2"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = simulate(model, spec, rate=RATE)
    cone = [str(w.message) for w in caught if issubclass(w.category, ClosureLimitWarning)]
    assert len(cone) == 1 and "cone of loop" in cone[0] and cone == list(result.warnings)
    k, _ = _first_sample(cone[0])
    # the angle between each forearm (elbow to platform anchor) and the platform's normal, from
    # the arm angles, the platform's position (the free coordinates solved) and the geometry
    robot = load_model(model)
    loops = build_regressor(robot).loops
    t = np.arange(int(round(2 * RATE)) + 1) / RATE
    q_arm = parse_ptp(spec, robot.actuated_names).evaluate(t)[0]
    free = list(robot.free_names)
    p = loops.positions(q_arm)[:, [free.index(f"platform_{c}") for c in "xyz"]]
    angles = []
    for i, phi in enumerate((0.0, 2 * np.pi / 3, 4 * np.pi / 3)):
        rz = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
        elbow = rz @ np.array([0.2, 0, 0]) + (rz @ np.array([0.3 * np.cos(q_arm[:, i]), 0 * q_arm[:, i],
                                                             -0.3 * np.sin(q_arm[:, i])])).T
        anchor = p + rz @ np.array([0.05, 0, 0])
        forearm = (anchor - elbow) / np.linalg.norm(anchor - elbow, axis=1)[:, None]
        angles.append(np.arccos(np.clip(-forearm[:, 2], -1, 1)))
    angles = np.array(angles).T
    assert angles[0] == pytest.approx(0.632, abs=1e-3)  # the model file's figure at the reference configuration
    assert k == np.flatnonzero((angles > 0.7).any(axis=1))[0]


def test_no_warning_inside_the_limits(tmp_path) -> None:
    model = with_limits(tmp_path, {"distal1": [-3.0, 0.0], "distal2": [0.0, 3.0]})
    assert _warnings(run("simulate", model, "--trajectory", SMALL, "--out", tmp_path / "log.csv", "--rate", RATE)) == []
