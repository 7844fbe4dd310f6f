"""The camera-to-robot frame H_c0 (Teodorescu et al. 2016, §III-B): estimation, inputs, pose design, CLI.

* A simulated camera with a known ``H_c0`` and noise on both sides: over 20 seeds the truth lies
  within ±3σ of the linear estimate as often as the t distribution says (bounds from exact
  binomial tails, see :func:`test_truth_within_three_sigma_over_20_seeds`), and σ is not inflated
  (the share within ±1σ); the rigid solution's rotation is orthonormal to 1e-12 with det +1.
* The linear solution equals numpy's ``lstsq`` per row; noise-free points give the truth exactly.
* The marker's forward kinematics against pinocchio (UR5) and the model's documented positions
  (pick-and-place robot, coupled parallelogram joints).
* ``--design`` poses: a lower condition number than random visible poses of the same run, inside
  the joint limits and the camera's view, and no single exchange lowers it further (checked by
  brute force, independently of the QR/SVD shortcut).
* CLI: points files with ``x0, y0, z0`` or ``q_<joint>`` columns agree; a joint log matched by
  time stamp; one-line errors (exit 2) for bad input.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import binom, t as student

from ident.frame.poses import View, design_poses, load_view
from ident.frame.solve import (
    ELEMENT_NAMES,
    FrameError,
    FrameWarning,
    fit_frame,
    four_point_spread,
    frame_cond,
    linear_frame,
    rigid_motion,
)
from ident.frame.inputs import match_log, marker_positions, parse_marker
from ident.models.model_file import load_model
from ident.models.spatial import rpy_matrix
from cli_checks import one_line_error, run

ROOT = Path(__file__).resolve().parents[2]
PP = ROOT / "datasets" / "pick_and_place_4dof"
MODEL = PP / "model.yaml"
VIEW = PP / "camera_view.yaml"


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def camera_case(rng: np.random.Generator, n: int, noise_c: float = 1e-3, noise_0: float = 2e-4):
    """A true H_c0, base-frame marker positions in a 0.6 m cube 1.5 m from the camera, and
    noisy measurements of both (camera noise ``noise_c``, robot-side noise ``noise_0``, m)."""
    rot, trans = random_rotation(rng), rng.uniform(-1, 1, 3)
    pc_true = rng.uniform(-0.3, 0.3, (n, 3)) + [0.0, 0.0, 1.5]
    p0_true = pc_true @ rot.T + trans
    h = np.eye(4)
    h[:3, :3], h[:3, 3] = rot, trans
    return h, p0_true + rng.normal(0, noise_0, (n, 3)), pc_true + rng.normal(0, noise_c, (n, 3))


# -- estimation ------------------------------------------------------------------------------

def test_truth_within_three_sigma_over_20_seeds() -> None:
    """20 points, 20 seeds: the whitened errors follow Student's t with N - 4 = 16 degrees of
    freedom (σ from the residual variance), so each element misses ±3σ with probability
    1 - P(|t16| ≤ 3) = 0.85 %. A per-element bound that fails by chance with probability below
    0.1 % for all 12 elements together (binomial tail, 20 trials) allows 3 misses of 20 (85 %);
    over all 240 checks, ≥ 95 % (2 misses expected). The share within ±1σ (t16: 66.8 %) must lie
    in [50, 85] %: an inflated σ fails it. The rigid solution's first-order σ (isotropic noise,
    3N - 6 = 54 degrees of freedom: 0.3 % outside ±3σ, so 2 misses of 20 allowed) the same way."""
    n, seeds = 20, 20
    z = {"linear": np.empty((seeds, 12)), "rigid": np.empty((seeds, 12))}
    for seed in range(seeds):
        h, p0, pc = camera_case(np.random.default_rng(seed), n)
        fit = fit_frame(p0, pc)
        z["linear"][seed] = (fit.linear.elements - h[:3].ravel()) / fit.linear.std
        z["rigid"][seed] = (fit.rigid.matrix[:3].ravel() - h[:3].ravel()) / fit.rigid.std
    for kind, dof, expected in (("linear", n - 4, 3), ("rigid", 3 * n - 6, 2)):
        p3 = 2 * student.cdf(3, dof) - 1
        allowed = int(binom.isf(1e-3 / 12, seeds, 1 - p3))
        assert allowed == expected
        within = np.abs(z[kind]) <= 3
        misses = (~within).sum(axis=0)
        assert np.all(misses <= allowed), (kind, dict(zip(ELEMENT_NAMES, misses)))
        assert within.mean() >= 0.95, (kind, within.mean())
        assert 0.5 <= (np.abs(z[kind]) <= 1).mean() <= 0.85, (kind, (np.abs(z[kind]) <= 1).mean())


def test_rigid_rotation_orthonormal_with_det_plus_one() -> None:
    """Noisy, nearly planar and noise-free cases: RᵀR = 1 to 1e-12, det R = +1 (Umeyama's
    correction: for a nearly planar set with large noise the unconstrained orthogonal fit can be a
    reflection). Noise-free points give the truth."""
    rng = np.random.default_rng(7)
    reflections = 0
    for k in range(60):
        h, p0, pc = camera_case(rng, 8, noise_c=0.02 if k % 2 else 1e-3)
        if k % 3 == 0:  # nearly planar: 1 mm thick in one direction
            pc = pc * [1.0, 1.0, 0.0] + [0.0, 0.0, 1.5] + rng.normal(0, 1e-3, pc.shape) * [0, 0, 1]
        rig = rigid_motion(p0, pc)
        assert np.max(np.abs(rig.rotation.T @ rig.rotation - np.eye(3))) <= 1e-12
        assert abs(np.linalg.det(rig.rotation) - 1) <= 1e-12
        u, _, vt = np.linalg.svd((p0 - p0.mean(0)).T @ (pc - pc.mean(0)))
        reflections += np.linalg.det(u @ vt) < 0
    assert reflections > 0  # the correction was exercised
    h, p0, pc = camera_case(rng, 6, noise_c=0.0, noise_0=0.0)
    np.testing.assert_allclose(rigid_motion(p0, pc).matrix, h, atol=1e-12)
    np.testing.assert_allclose(linear_frame(p0, pc).matrix, h, atol=1e-12)


def test_rigid_motion_more_accurate_than_linear_when_the_frame_is_rigid() -> None:
    """The rigid solution has 6 unknowns instead of 12: over 20 seeds its error is smaller."""
    err_lin, err_rig = [], []
    for seed in range(20):
        h, p0, pc = camera_case(np.random.default_rng(100 + seed), 10)
        fit = fit_frame(p0, pc)
        err_lin.append(np.linalg.norm(fit.linear.matrix - h))
        err_rig.append(np.linalg.norm(fit.rigid.matrix - h))
    assert np.mean(err_rig) < np.mean(err_lin)


def test_linear_solution_equals_lstsq_and_reports_cond() -> None:
    h, p0, pc = camera_case(np.random.default_rng(3), 12)
    lin = linear_frame(p0, pc)
    a = np.column_stack([pc, np.ones(12)])
    x, *_ = np.linalg.lstsq(a, p0, rcond=None)
    np.testing.assert_allclose(lin.matrix[:3], x.T, rtol=1e-10, atol=1e-12)
    assert lin.cond == pytest.approx(np.linalg.cond(a), rel=1e-10)
    residual = p0 - a @ x
    for i in range(3):  # σ of row i from its own residual variance: s² diag((AᵀA)⁻¹)
        s2 = residual[:, i] @ residual[:, i] / (12 - 4)
        np.testing.assert_allclose(lin.std[4 * i : 4 * i + 4], np.sqrt(s2 * np.diag(np.linalg.pinv(a.T @ a))), rtol=1e-8)


def test_four_point_spread_counts_and_noise_free_agreement() -> None:
    """C(10, 4) = 210 subsets (the seed's count); without noise each subset gives the truth;
    with noise the single solutions scatter more than the all-points σ; above the limit a
    seeded sample is drawn."""
    rng = np.random.default_rng(5)
    h, p0, pc = camera_case(rng, 10, 0.0, 0.0)
    spread = four_point_spread(p0, pc, rng)
    assert (spread.total, spread.count, spread.sampled, spread.degenerate) == (210, 210, False, 0)
    np.testing.assert_allclose(spread.mean, h[:3].ravel(), atol=1e-10)
    assert np.max(spread.std) < 1e-10
    h, p0, pc = camera_case(rng, 10)
    fit = fit_frame(p0, pc)
    assert np.all(fit.spread.std > fit.linear.std)
    sampled = four_point_spread(p0, pc, np.random.default_rng(0), limit=50)
    assert (sampled.total, sampled.count, sampled.sampled) == (210, 50, True)


@pytest.mark.parametrize("case, fragment", [
    ("three", r"3 point pair\(s\)"),
    ("collinear", "collinear"),
    ("coplanar", "coplanar"),
    ("one point", "all at one point"),
    ("nan", "finite"),
])
def test_degenerate_points_are_refused(case: str, fragment: str) -> None:
    rng = np.random.default_rng(1)
    h, p0, pc = camera_case(rng, 8)
    if case == "three":
        p0, pc = p0[:3], pc[:3]
    elif case == "collinear":
        pc = np.outer(np.linspace(0, 1, 8), [0.2, 0.1, 0.3])
    elif case == "coplanar":
        pc = pc * [1.0, 1.0, 0.0]
    elif case == "one point":
        pc = np.tile(pc[0], (8, 1))
    else:
        pc[2, 1] = np.nan
    with pytest.raises(FrameError, match=fragment) as info:
        fit_frame(p0, pc)
    assert "\n" not in str(info.value)


def test_frames_in_different_units_warn() -> None:
    h, p0, pc = camera_case(np.random.default_rng(2), 8)
    with pytest.warns(FrameWarning, match="metres"):
        fit_frame(p0, pc * 1000)


# -- marker kinematics and log matching ------------------------------------------------------

def test_marker_positions_match_pinocchio_on_the_ur5(pin, ur5_urdf: Path) -> None:
    robot = load_model(ur5_urdf)
    marker = parse_marker("wrist_3_joint:0.01,0.02,0.15", robot)
    model = pin.buildModelFromUrdf(str(ur5_urdf))
    data = model.createData()
    q = np.random.default_rng(0).uniform(-3, 3, (20, 6))
    ours, ok = marker_positions(robot, marker, q)
    assert ok.all()
    jid = model.getJointId("wrist_3_joint")
    for k in range(len(q)):
        pin.forwardKinematics(model, data, q[k])
        np.testing.assert_allclose(ours[k], data.oMi[jid].act(np.array([0.01, 0.02, 0.15])), atol=1e-12)


def test_marker_positions_of_the_coupled_pick_and_place_arm() -> None:
    """Tool-point positions stated in datasets/pick_and_place_4dof/README.md (computed there
    with numpy): (-0.45, -0.40, 0.10) at q = 0 and (-0.85, 0, 0.10) with beta = -pi/2."""
    robot = load_model(MODEL)
    p0, _ = marker_positions(robot, parse_marker(None, robot), np.array([[0, 0, 0, 0], [0, 0, -np.pi / 2, 0]]))
    np.testing.assert_allclose(p0, [[-0.45, -0.40, 0.10], [-0.85, 0.0, 0.10]], atol=1e-12)
    moved = marker_positions(robot, parse_marker("gamma:0.1,0,-0.25", robot), np.array([[0, 0, -np.pi / 2, 0]]))[0]
    # the gamma frame's x axis points along the arm, outwards (the arm's 0.4 m is along it): -x0 here
    np.testing.assert_allclose(moved[0], [-0.95, 0.0, 0.10], atol=1e-12)


def test_marker_positions_of_a_closed_chain() -> None:
    """Five-bar: the tips of both distal links meet (the loop closes) at every configuration,
    solved from the reference configuration or along a motion; at home the tip is at
    (0.075, 0.35) m (datasets/five_bar/model.yaml)."""
    robot = load_model(ROOT / "datasets" / "five_bar" / "model.yaml")
    home = np.array([2.3533, 0.7883])
    q = home + np.array([[0.0, 0.0], [0.1, -0.1], [0.2, 0.1], [-0.15, 0.05]])
    for motion in (False, True):
        tip1, ok = marker_positions(robot, parse_marker("distal1:0.3,0,0", robot), q, motion)
        tip2, _ = marker_positions(robot, parse_marker("distal2:0.3,0,0", robot), q, motion)
        assert ok.all()
        np.testing.assert_allclose(tip1, tip2, atol=1e-10)
        np.testing.assert_allclose(tip1[0], [0.075, 0.35, 0.0], atol=1e-4)


@pytest.mark.parametrize("text, fragment", [("nope:0,0,0", "not a joint"), ("gamma:1,2", "three numbers"),
                                            ("gamma:a,b,c", "three numbers")])
def test_bad_marker(text: str, fragment: str) -> None:
    with pytest.raises(FrameError, match=fragment):
        parse_marker(text, load_model(MODEL))


def test_match_log_interpolates_and_refuses_times_outside_the_log() -> None:
    t = np.linspace(0.0, 10.0, 101)
    q = np.column_stack([2 * t + 1, -t])
    np.testing.assert_allclose(match_log(t, q, np.array([0.0, 0.05, 9.99, 10.0])),
                               [[1, 0], [1.1, -0.05], [20.98, -9.99], [21, -10]], atol=1e-12)
    with pytest.raises(FrameError, match=r"2 of 3 camera samples lie outside .* first at t = -0.100000 s \(line 2\)"):
        match_log(t, q, np.array([-0.1, 5.0, 10.5]))


# -- pose design -------------------------------------------------------------------------------

def test_designed_poses_beat_random_poses_and_respect_limits_and_view() -> None:
    robot = load_model(MODEL)
    marker = parse_marker(None, robot)
    view = load_view(VIEW)
    bounds = np.array(robot.sampling_bounds()[0])
    for seed in range(3):
        design = design_poses(robot, marker, view, 8, np.random.default_rng(seed), candidates=600)
        assert design.cond < design.random_cond
        assert np.all((design.q >= bounds[:, 0]) & (design.q <= bounds[:, 1]))
        assert view.sees(design.p0).all()
        np.testing.assert_allclose(marker_positions(robot, marker, design.q)[0], design.p0, atol=1e-12)
        assert design.cond == pytest.approx(frame_cond(design.pc), rel=1e-12)
        assert len({tuple(q) for q in design.q}) == 8


def test_design_is_a_local_optimum_of_single_exchanges() -> None:
    """No replacement of one chosen pose by another candidate lowers cond (brute force with
    frame_cond, independent of the design's QR/SVD update)."""
    from ident.frame.poses import _exchange
    from ident.frame.solve import design_matrix

    rng = np.random.default_rng(4)
    pc = rng.uniform(-0.4, 0.4, (60, 3)) + [0, 0, 1.6]
    chosen, cond = _exchange(design_matrix(pc), rng.choice(60, 6, replace=False))
    assert cond == pytest.approx(frame_cond(pc[chosen]), rel=1e-12)
    for i in range(6):
        for c in set(range(60)) - set(chosen):
            trial = chosen.copy()
            trial[i] = c
            assert frame_cond(pc[trial]) >= cond * (1 - 1e-9)


def test_view_blind_boxes_and_field_of_view() -> None:
    view = View(rpy_matrix([np.pi, 0, 0]), np.array([0.0, 0.0, 2.0]), half_angle=0.3, near=0.5, far=3.0,
                blind=load_view(VIEW).blind, margin=0.0)
    points = np.array([[0.3, 0.5, 0.0],      # 2 m below, 0.29 rad off axis: seen
                       [0.3, 0.6, 0.0],      # 0.32 rad: outside the cone
                       [0.0, 0.0, 1.8],      # 0.2 m from the camera: nearer than near
                       [0.0, 0.0, -1.5],     # 3.5 m: farther than far
                       [-0.65, 0.05, 0.1]])  # inside the crossbar shadow
    np.testing.assert_array_equal(view.sees(points), [True, False, False, False, False])


# -- command line ------------------------------------------------------------------------------

def measured(points: pd.DataFrame, h: np.ndarray, rng: np.random.Generator, noise: float = 1e-3) -> pd.DataFrame:
    """``points`` with camera columns measured by a camera at ``h`` (base-frame x0, y0, z0 given)."""
    p0 = points[["x0", "y0", "z0"]].to_numpy()
    pc = (p0 - h[:3, 3]) @ h[:3, :3] + rng.normal(0, noise, p0.shape)
    return points.assign(xc=pc[:, 0], yc=pc[:, 1], zc=pc[:, 2])


@pytest.fixture(scope="module")
def designed(tmp_path_factory) -> tuple[Path, Path, np.ndarray]:
    """`ident frame --design 12` poses (CSV and JSON), measured by a simulated camera."""
    d = tmp_path_factory.mktemp("frame")
    res = run("frame", "--design", 12, "--model", MODEL, "--view", VIEW, "--candidates", 800, "--out", d / "poses.csv")
    assert res.exit_code == 0, res.output
    res = run("frame", "--design", 12, "--model", MODEL, "--view", VIEW, "--candidates", 800, "--out", d / "poses.json")
    assert res.exit_code == 0, res.output
    h = np.eye(4)
    h[:3, :3], h[:3, 3] = rpy_matrix([3.12, 0.02, 1.59]), [-0.62, 0.03, 1.83]
    points = measured(pd.read_csv(d / "poses.csv"), h, np.random.default_rng(11))
    points.to_csv(d / "points.csv", index=False)
    return d, d / "points.csv", h


def test_design_outputs(designed) -> None:
    d, _, _ = designed
    table = pd.read_csv(d / "poses.csv")
    assert list(table.columns) == ["pose", "q_z0b", "q_alpha", "q_beta", "q_gamma", "x0", "y0", "z0", "xc_predicted",
                                   "yc_predicted", "zc_predicted"]
    doc = json.loads((d / "poses.json").read_text())
    assert doc["schema"] == "ident.frame_design/1" and len(doc["poses"]) == 12
    assert doc["cond"] < doc["random_cond"]
    np.testing.assert_allclose([p["p0"] for p in doc["poses"]], table[["x0", "y0", "z0"]].to_numpy(), atol=1e-12)


def test_fit_from_joint_positions_equals_fit_from_base_positions(designed, tmp_path: Path) -> None:
    d, points, h = designed
    res = run("frame", points, "--model", MODEL, "--out", tmp_path / "fk.json")
    assert res.exit_code == 0, res.output
    assert "C(12, 4) = 495 four-point subsets" in res.output
    fk = json.loads((tmp_path / "fk.json").read_text())
    res = run("frame", points, "--out", tmp_path / "direct.json")
    assert res.exit_code == 0, res.output
    direct = json.loads((tmp_path / "direct.json").read_text())
    assert fk["schema"] == direct["schema"] == "ident.frame/1"
    assert fk["inputs"]["marker"] == {"joint": "gamma", "xyz": [0.0, 0.0, -0.25]}
    for a, b in zip(fk["elements"], direct["elements"]):
        assert a["linear"] == pytest.approx(b["linear"], abs=1e-9)
        assert a["std"] == pytest.approx(b["std"], rel=1e-6)
    truth = h[:3].ravel()
    z = [(e["linear"] - v) / e["std"] for e, v in zip(fk["elements"], truth)]
    assert max(map(abs, z)) < 5, z
    assert np.max(np.abs(np.array(fk["rigid"]["H_c0"]) - h)) < 0.01


def test_fit_from_a_joint_log(tmp_path: Path) -> None:
    """The README's --log example: the bundled camera samples match the simulated log (the
    camera frame of make_camera_points.py within 5σ); camera samples past the log's end are
    refused."""
    log = tmp_path / "pp.csv"
    res = run("simulate", MODEL, "--trajectory", "multisine", "--duration", 20, "--rate", 100, "--seed", 3, "--out", log)
    assert res.exit_code == 0, res.output
    res = run("frame", "--log", log, "--camera", PP / "camera_samples.csv", "--model", MODEL, "--out", tmp_path / "f.json")
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "f.json").read_text())
    h = np.eye(4)
    h[:3, :3], h[:3, 3] = rpy_matrix([3.12, 0.02, 1.59]), [-0.62, 0.03, 1.83]
    z = [(e["linear"] - v) / e["std"] for e, v in zip(doc["elements"], h[:3].ravel())]
    assert max(map(abs, z)) < 5, z
    assert max(doc["rigid"]["residual_rms"]) < 2e-3
    late = pd.read_csv(PP / "camera_samples.csv")
    late.loc[len(late)] = [25.0, 0.1, 0.1, 1.5]
    late.to_csv(tmp_path / "late.csv", index=False)
    one_line_error(run("frame", "--log", log, "--camera", tmp_path / "late.csv", "--model", MODEL),
                   "1 of 16 camera samples lie outside the time span", "line 17")


def test_four_points_give_no_sigma_and_strict_json(tmp_path: Path) -> None:
    h, p0, pc = camera_case(np.random.default_rng(0), 4)
    pd.DataFrame(np.hstack([p0, pc]), columns=["x0", "y0", "z0", "xc", "yc", "zc"]).to_csv(tmp_path / "p.csv", index=False)
    res = run("frame", tmp_path / "p.csv", "--out", tmp_path / "f.json")
    assert res.exit_code == 0, res.output
    assert "no σ" in res.output
    text = (tmp_path / "f.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    doc = json.loads(text)
    assert all(e["std"] is None for e in doc["elements"]) and doc["four_point_subsets"] is None


def write_points(path: Path, rows: int = 8, **changes: object) -> Path:
    h, p0, pc = camera_case(np.random.default_rng(0), rows)
    table = pd.DataFrame(np.hstack([p0, pc]), columns=["x0", "y0", "z0", "xc", "yc", "zc"]).astype(object)
    for column, value in changes.items():
        if value is None:
            table = table.drop(columns=column)
        else:
            table.loc[2, column] = value
    table.to_csv(path, index=False)
    return path


@pytest.mark.parametrize("args, fragments", [
    (lambda d: [write_points(d / "p.csv", rows=3)], ["3 point pair(s)", "at least 4"]),
    (lambda d: [write_points(d / "p.csv", zc=None)], ["lacks column(s) zc", "columns present: x0, y0, z0, xc, yc"]),
    (lambda d: [write_points(d / "p.csv", yc="abc")], ["column 'yc', line 4: 'abc' is not a finite number"]),
    (lambda d: [write_points(d / "p.csv", yc="")], ["column 'yc', line 4: '' is not a finite number"]),
    (lambda d: [write_points(d / "p.csv"), "--view", VIEW], ["--view is for --design"]),
    (lambda d: [write_points(d / "p.csv"), "--marker", "gamma"], ["--marker needs --model"]),
    (lambda d: [write_points(d / "p.csv"), "--log", d / "p.csv"], ["not both"]),
    (lambda d: [], ["give the point pairs"]),
    (lambda d: ["--log", write_points(d / "p.csv"), "--model", MODEL], ["--log and --camera go together"]),
    (lambda d: [write_points(d / "p.csv"), "--model", MODEL], ["lacks column(s) q_z0b, q_alpha, q_beta, q_gamma"]),
    (lambda d: ["--design", 3, "--model", MODEL, "--view", VIEW], ["--design 3: need at least 4 poses"]),
    (lambda d: ["--design", 8, "--model", MODEL], ["--design needs --model MODEL and --view"]),
    (lambda d: ["--design", 8, "--model", MODEL, "--view", VIEW, "--out", d / "poses.txt"], ["use a .csv or .json"]),
    (lambda d: ["--design", 900, "--model", MODEL, "--view", VIEW, "--candidates", 1000],
     ["fewer than the 900 asked for"]),
    (lambda d: [write_points(d / "p.csv"), "--out", d / "p.csv", "--force"], ["an input of this command"]),
])
def test_bad_input_gives_one_line_errors(tmp_path: Path, args, fragments: list[str]) -> None:
    one_line_error(run("frame", *args(tmp_path)), *fragments)


def test_collinear_points_file_and_existing_output(tmp_path: Path) -> None:
    pc = np.outer(np.linspace(0, 1, 6), [0.2, 0.1, 0.3]) + [0, 0, 1.5]
    pd.DataFrame(np.hstack([pc, pc]), columns=["x0", "y0", "z0", "xc", "yc", "zc"]).to_csv(tmp_path / "c.csv", index=False)
    one_line_error(run("frame", tmp_path / "c.csv"), "camera-frame points are collinear")
    points = write_points(tmp_path / "p.csv")
    (tmp_path / "f.json").write_text("keep")
    one_line_error(run("frame", points, "--out", tmp_path / "f.json"), "already exists")
    assert (tmp_path / "f.json").read_text() == "keep"
    assert run("frame", points, "--out", tmp_path / "f.json", "--force").exit_code == 0
    assert json.loads((tmp_path / "f.json").read_text())["points"] == 8


def test_view_file_errors(tmp_path: Path) -> None:
    (tmp_path / "v.yaml").write_text("field_of_view: {half_angle: 0.5}\n")
    one_line_error(run("frame", "--design", 6, "--model", MODEL, "--view", tmp_path / "v.yaml"), "camera: missing")
    (tmp_path / "v.yaml").write_text("camera: {xyz: [0, 0, 2]}\nfov: 1\n")
    one_line_error(run("frame", "--design", 6, "--model", MODEL, "--view", tmp_path / "v.yaml"), "fov: unknown field")
    assert math.isfinite(load_view(VIEW).half_angle)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cell=st.text(max_size=12), raw=st.binary(max_size=60))
def test_points_reader_fuzz(tmp_path: Path, cell: str, raw: bytes) -> None:
    """Any entry in a points file, or any bytes as a points file: the numbers, or one FrameError line."""
    from ident.frame.inputs import read_points

    path = write_points(tmp_path / "p.csv")
    table = pd.read_csv(path, dtype=str)
    table.loc[1, "xc"] = cell
    table.to_csv(path, index=False)
    for source in (path, tmp_path / "raw.csv"):
        (tmp_path / "raw.csv").write_bytes(raw)
        try:
            p0, pc = read_points(source)
        except FrameError as exc:
            assert "\n" not in str(exc)
        else:
            assert np.all(np.isfinite(pc)) and p0.shape == pc.shape
