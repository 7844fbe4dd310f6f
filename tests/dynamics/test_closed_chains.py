"""Closed kinematic chains: loop closures, passive joints, the projected regressor.

Independent routes, none of which goes through ident's Jourdain projection:

* a planar five-bar against a closed-form Lagrangian: positions from circle intersection,
  Jacobians by complex-step differentiation, the mass matrix's derivatives by central
  differences, friction in the passive elbows through the power balance;
* the 4-DOF pick-and-place parallelogram (Teodorescu et al., CCA 2016) written with a loop closure against the same
  robot with linearly coupled joints (today's route): torques and base parameters;
* energy balance for every bundled model with loops: along a motion, actuated power equals the
  rate of kinetic + potential energy (from link poses differentiated in time) plus friction losses;
* velocities and accelerations of all joints against time derivatives of the solved positions;
* one-line errors for loops that do not close, wrong degrees of freedom, unconstrained passive
  joints, unreachable and singular samples.
"""

from __future__ import annotations

import copy
from pathlib import Path

import casadi as cs
import numpy as np
import pytest
import yaml

from ident.dynamics.closure import LoopError, tree_frames
from ident.errors import ModelError
from ident.models.model_file import load_model
from ident.estimation.inputs import setup_model
from ident.dynamics.regressor import build_regressor
from ident.models.spatial import inertia_matrix, skew

from five_bar import BASE2, FC_C, FV_C, FV_D, G0, I_C, I_D, IA, L1, L2, M_C, M_D, home_angles, points

ROOT = Path(__file__).resolve().parents[2]
FIVE_BAR = ROOT / "datasets" / "five_bar" / "model.yaml"
PICK_AND_PLACE = ROOT / "datasets" / "pick_and_place_4dof" / "model.yaml"
#: Every bundled model with loop closures.
PARALLEL_MODELS = [ROOT / "datasets" / name / "model.yaml" for name in ("five_bar", "delta", "hexapod", "isoglide4_t3r1")]


# -- five-bar against a closed-form Lagrangian ------------------------------------------------




def _jacobians(theta: np.ndarray) -> dict[str, np.ndarray]:
    """d point / d theta (2 x 2) of every point, by complex steps (exact to round-off)."""
    out: dict[str, list[np.ndarray]] = {}
    for k in range(2):
        step = np.zeros(2, complex)
        step[k] = 1e-30j
        for name, value in points(theta + step).items():
            out.setdefault(name, []).append(value.imag / 1e-30)
    return {name: np.column_stack(cols) for name, cols in out.items()}


def _distal_rates(theta: np.ndarray) -> list[np.ndarray]:
    """Rows ``d omega_distal_i / d theta_dot`` (absolute angular rate of each distal link)."""
    p, j = points(theta), _jacobians(theta)
    rows = []
    for i in range(2):
        u, ju = p["tip"] - p[f"e{i}"], j["tip"] - j[f"e{i}"]
        rows.append((u[0] * ju[1] - u[1] * ju[0]) / L2**2)
    return rows


def _mass(theta: np.ndarray) -> np.ndarray:
    j = _jacobians(theta)
    w = _distal_rates(theta)
    m = np.diag([IA + I_C, IA + I_C]) + M_C * (j["c0"].T @ j["c0"] + j["c1"].T @ j["c1"])
    for i in range(2):
        m = m + M_D * j[f"d{i}"].T @ j[f"d{i}"] + I_D * np.outer(w[i], w[i])
    return m


def lagrange_torques(theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray) -> np.ndarray:
    """Actuated torques of the five-bar by Lagrange's equations, with joint friction."""
    h = 1e-6
    dm = [(_mass(theta + h * e) - _mass(theta - h * e)) / (2 * h) for e in np.eye(2)]
    coriolis = sum(dtheta[k] * dm[k] for k in range(2)) @ dtheta - 0.5 * np.array([dtheta @ d @ dtheta for d in dm])
    j = _jacobians(theta)
    gravity = G0 * (M_C * (j["c0"][1] + j["c1"][1]) + M_D * (j["d0"][1] + j["d1"][1]))
    friction = FV_C * dtheta + FC_C * np.sign(dtheta)
    for i, w in enumerate(_distal_rates(theta)):
        rate = w - np.eye(2)[i]  # elbow joint rate = distal absolute rate - crank rate
        friction = friction + FV_D * (rate @ dtheta) * rate
    return _mass(theta) @ ddtheta + coriolis + gravity + friction


def test_five_bar_matches_closed_form_lagrangian() -> None:
    reg = build_regressor(load_model(FIVE_BAR))
    rng = np.random.default_rng(0)
    home = np.array([2.3533, 0.7883])
    q = home + rng.uniform(-0.3, 0.3, (40, 2))
    dq, ddq = rng.uniform(-3, 3, (40, 2)), rng.uniform(-20, 20, (40, 2))
    y, ok = reg.independent(q, dq, ddq)
    assert ok.all()
    ours = y @ reg.nominal
    theirs = np.array([lagrange_torques(*state) for state in zip(q, dq, ddq)])
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-8 * np.abs(theirs).max())
    # the passive joints matter: without the distal links' dynamics the torques differ a lot
    no_distal = reg.nominal.copy()
    no_distal[[reg.names.index(f"{n}{k}") for k in (2, 4) for n in ("ZZ", "MX", "M", "XX", "YY")]] = 0.0
    assert np.abs(y @ no_distal - theirs).max() > 0.05 * np.abs(theirs).max()


# -- the parallelogram with a loop closure equals the coupled joints ----------------------------
def _parallelogram_with_loop(tmp_path: Path) -> Path:
    doc = yaml.safe_load(PICK_AND_PLACE.read_text())
    for joint in doc["joints"]:
        if joint["name"] in ("coupler", "bar_b"):
            del joint["coupled"]
            joint["passive"] = True
    # the upper bar's tip (0.45 m along its x axis) is the coupler's upper pivot, 0.15 m along the
    # coupler's y axis (the bars are 0.15 m apart; datasets/pick_and_place_4dof/README.md)
    doc["loops"] = [{"name": "parallelogram", "type": "planar",
                     "a": {"joint": "coupler", "xyz": [0.0, 0.15, 0.0]}, "b": {"joint": "bar_b", "xyz": [0.45, 0.0, 0.0]}}]
    path = tmp_path / "pick_and_place_loop.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_loop_closure_reproduces_coupled_joints(tmp_path) -> None:
    coupled = setup_model(PICK_AND_PLACE, None, None)
    looped = setup_model(_parallelogram_with_loop(tmp_path), None, None)
    assert looped.regressor.names == coupled.regressor.names
    rng = np.random.default_rng(1)
    lo, hi = np.array(coupled.robot.sampling_bounds()[0]).T
    t = np.linspace(0, 4, 800)
    q = lo + (hi - lo) * (0.5 + 0.4 * np.sin(np.outer(t, rng.uniform(0.5, 2, 4)) + rng.uniform(0, 6, 4)))
    dq, ddq = rng.uniform(-2, 2, q.shape), rng.uniform(-10, 10, q.shape)
    y_loop, y_coupled = looped.regressor(q, dq, ddq), coupled.regressor(q, dq, ddq)
    np.testing.assert_allclose(y_loop, y_coupled, rtol=0, atol=1e-9 * np.abs(y_coupled).max())
    assert looped.base.names == coupled.base.names
    np.testing.assert_allclose(looped.base.kb, coupled.base.kb, rtol=0, atol=1e-9)


# -- energy balance for every model with loops ----------------------------------------------------
def _energy_terms(robot, q_all: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Kinetic + potential energy and its time derivative along ``q_all`` (every joint), from
    link poses differentiated in time (no dynamics code involved)."""
    n = len(robot.joints)
    qs = cs.SX.sym("q", n)
    frames = tree_frames(robot, qs)
    fk = cs.Function("fk", [qs], [cs.vertcat(*[cs.vertcat(cs.vec(r), p) for r, p in frames])]).map(len(q_all))
    poses = np.asarray(fk(q_all.T)).T.reshape(len(q_all), n, 12)
    rot = poses[..., :9].reshape(len(q_all), n, 3, 3, order="F")
    pos = poses[..., 9:]
    h = 1.0 / rate
    drot, dpos = np.gradient(rot, h, axis=0, edge_order=2), np.gradient(pos, h, axis=0, edge_order=2)
    energy = np.zeros(len(q_all))
    for k, joint in enumerate(robot.joints):
        p = joint.inertia
        mass = p[9]
        if mass <= 0:
            continue
        com = p[6:9] / mass
        i_com = inertia_matrix(p) + mass * skew(com) @ skew(com)
        wx = np.einsum("nij,nkj->nik", drot[:, k], rot[:, k])  # skew(omega) in the base frame
        omega = np.stack([wx[:, 2, 1], wx[:, 0, 2], wx[:, 1, 0]], axis=1)
        c_base = np.einsum("nij,j->ni", rot[:, k], com)
        v = dpos[:, k] + np.cross(omega, c_base)
        i_base = np.einsum("nij,jk,nlk->nil", rot[:, k], i_com, rot[:, k])
        energy += 0.5 * mass * np.sum(v * v, axis=1) + 0.5 * np.einsum("ni,nij,nj->n", omega, i_base, omega)
        energy -= mass * (pos[:, k] + c_base) @ robot.gravity
    return energy, np.gradient(energy, h, edge_order=2)


@pytest.mark.parametrize("path", PARALLEL_MODELS, ids=lambda p: p.parent.name)
def test_energy_balance(path) -> None:
    robot = load_model(path)
    reg = build_regressor(robot)
    system = reg.loops
    rate = 2000.0
    t = np.arange(int(2.0 * rate)) / rate
    home = system.home[list(system.actuated)]
    lo, hi = np.array(robot.sampling_bounds()[0]).T
    amp = 0.15 * (hi - lo) / 2  # within the workspace around the reference configuration
    w = 2 * np.pi * np.array([0.7, 1.1, 0.9, 1.3, 0.6, 1.7])[: robot.dof]
    q = home + amp * np.sin(np.outer(t, w))
    dq = amp * w * np.cos(np.outer(t, w))
    ddq = -amp * w**2 * np.sin(np.outer(t, w))
    tau = reg.torques(q, dq, ddq, reg.nominal)
    q_free = system.positions(q)
    g, c = robot.coupling_matrix
    q_all = q_free @ g.T + c
    dq_all = np.gradient(q_all, 1 / rate, axis=0, edge_order=2)
    energy, power_stored = _energy_terms(robot, q_all, rate)
    # friction losses and rotor energy, joint by joint, from the model's nominal terms
    losses = np.zeros(len(t))
    rotor = np.zeros(len(t))
    actuated = [j.name for j in robot.joints if j.actuated]
    for k, joint in enumerate(robot.joints):
        terms = joint.friction.terms
        rate_k = dq_all[:, k]
        losses += terms.get("viscous", 0.0) * rate_k**2 + terms.get("coulomb", 0.0) * np.abs(rate_k)
        if joint.drive.model_rotor_inertia:
            a = actuated.index(joint.name)
            rotor += joint.drive.rotor_inertia * dq[:, a] * ddq[:, a]
        if joint.compensator is not None:  # a constant force along an axis fixed to the base
            assert joint.parent < 0
            losses += joint.compensator * (robot.gravity @ joint.rotation @ joint.axis) * rate_k
    power = np.sum(tau * dq, axis=1)
    inner = slice(10, -10)  # away from the one-sided differences at the ends
    balance = power - power_stored - losses - rotor
    assert np.abs(power).max() > 0.1
    assert np.abs(balance[inner]).max() < 1e-4 * np.abs(power).max()


# -- kinematics --------------------------------------------------------------------------------
def test_velocities_and_accelerations_follow_the_positions() -> None:
    robot = load_model(FIVE_BAR)
    system = build_regressor(robot).loops
    rate = 4000.0
    t = np.arange(4000) / rate
    home = system.home[list(system.actuated)]
    w = np.array([3.0, 5.0])
    q = home + 0.2 * np.sin(np.outer(t, w))
    dq, ddq = 0.2 * w * np.cos(np.outer(t, w)), -0.2 * w**2 * np.sin(np.outer(t, w))
    q_free = system.positions(q)
    _, v, a = system.motion(q_free, dq, ddq)
    dv = np.gradient(q_free, 1 / rate, axis=0)
    da = np.gradient(v, 1 / rate, axis=0)
    inner = slice(5, -5)
    np.testing.assert_allclose(v[inner], dv[inner], rtol=0, atol=1e-5 * np.abs(v).max())
    np.testing.assert_allclose(a[inner], da[inner], rtol=0, atol=1e-4 * np.abs(a).max())


# -- errors ---------------------------------------------------------------------------------------
def _variant(tmp_path: Path, change) -> Path:  # noqa: ANN001
    doc = yaml.safe_load(FIVE_BAR.read_text())
    change(doc)
    path = tmp_path / "variant.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _set_loop(**fields):  # noqa: ANN003, ANN202
    def change(doc: dict) -> None:
        doc["loops"][0].update(copy.deepcopy(fields))
    return change


def _joint(name: str, **fields):  # noqa: ANN003, ANN202
    def change(doc: dict) -> None:
        next(j for j in doc["joints"] if j["name"] == name).update(fields)
    return change


@pytest.mark.parametrize("change, fragments", [
    (_set_loop(b={"joint": "distal2", "xyz": [0.9, 0.0, 0.0]}), ["loop 'tip' cannot close", "home"]),
    (_joint("distal2", passive=False), ["degrees of freedom", "3 actuated"]),
    (_set_loop(kind=None), ["loops[0].kind: unknown field"]),
    (_set_loop(b={"joint": "nowhere"}), ["loops[0].b.joint", "'nowhere' is not a joint"]),
    (_set_loop(type="hinge"), ["loops[0].type", "hinge"]),
], ids=["does not close", "dof mismatch", "unknown field", "unknown joint", "unknown type"])
def test_bad_loops_are_one_line_errors(tmp_path, change, fragments) -> None:
    with pytest.raises(ModelError) as info:
        build_regressor(load_model(_variant(tmp_path, change)))
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message


def test_redundant_equations_are_dropped(tmp_path) -> None:
    """A 3-D point closure of a planar loop: its z equation is identically zero and is dropped."""
    planar = build_regressor(load_model(FIVE_BAR))
    point = build_regressor(load_model(_variant(tmp_path, _set_loop(type="point"))))
    assert len(point.loops.rows) == 2
    home = planar.loops.home[list(planar.loops.actuated)]
    q = home + np.linspace(0, 0.3, 50)[:, None]
    np.testing.assert_allclose(point(q, q, q), planar(q, q, q), rtol=0, atol=1e-10)


def test_passive_joint_in_no_loop(tmp_path) -> None:
    def change(doc: dict) -> None:
        extra = {"name": "loose", "antecedent": "crank1", "alpha": 0.0, "d": 0.1, "theta": 0.0, "r": 0.0, "passive": True,
                 "inertia": {"mass": 0.1}}
        doc["joints"].append(extra)
    with pytest.raises(ModelError, match=r"passive joint\(s\) \['loose'\] are in no loop"):
        build_regressor(load_model(_variant(tmp_path, change)))




def test_unreachable_sample_is_named(tmp_path) -> None:
    """Cranks pulled apart until the distal links cannot reach each other: the error names the
    first sample where the loop does not close."""
    wide = 0.45  # base joints 0.45 m apart: elbows up to 0.85 m apart, the distal links reach 0.6 m
    home = home_angles(wide, np.array([wide / 2, 0.3]))

    def change(doc: dict) -> None:
        doc["joints"][2]["d"] = wide
        for joint, value in zip(doc["joints"], home):
            joint["home"] = value
            joint.pop("limits", None)
    reg = build_regressor(load_model(_variant(tmp_path, change)))
    start = np.array(home)[[0, 2]]
    path = start + np.linspace(0, 1, 300)[:, None] * np.array([0.8, -0.8])
    with pytest.raises(LoopError, match=r"^sample (\d+): loop 'tip' does not close for the actuated positions") as info:
        reg(path, np.zeros_like(path), np.zeros_like(path))
    first = int(str(info.value).split(":")[0].split()[1])
    assert 0 < first < 299
    elbows = [np.array([0.0, 0.0]), np.array([wide, 0.0])]
    e = [b + L1 * np.array([np.cos(a), np.sin(a)]) for b, a in zip(elbows, path[first])]
    assert np.linalg.norm(e[1] - e[0]) > 2 * L2 - 1e-3  # unreachable there indeed (up to the anchor spacing)


def test_singular_sample_is_named() -> None:
    """Both elbows at one point (cranks crossed): the distal links turn about the same point and
    the passive joints are not determined."""
    reg = build_regressor(load_model(FIVE_BAR))
    home = reg.loops.home[list(reg.loops.actuated)]
    meet = np.array([0.075, np.sqrt(L1**2 - 0.075**2)])  # the point 0.2 m from both base joints
    target = np.array([np.arctan2(meet[1], meet[0]), np.arctan2(meet[1], meet[0] - BASE2)])
    path = home + np.linspace(0, 1, 400)[:, None] * (target - home)
    with pytest.raises(LoopError, match=r"^sample \d+: (the mechanism is at or near a singularity|loop 'tip' does not close)"):
        reg(path, np.zeros_like(path), np.zeros_like(path))


# -- every command on parallel robots ----------------------------------------------------------
def _cli(*args: object):
    from typer.testing import CliRunner

    from cli import app

    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


@pytest.mark.parametrize("name", ["delta", "hexapod"])
def test_cli_round_trip(name, tmp_path) -> None:
    """simulate a platform multisine (inverse kinematics; noise, encoder quantisation), open
    loop -> fit the first half -> validate on the second half (the same periodic excitation, other noise):
    the truth lies within ±3σ and the validation error is that of the true parameters (the noise
    floor). A designed excitation would also generalise to other motions; with a random one the
    weakly excited combinations do not."""
    import json

    model = ROOT / "datasets" / name / "model.yaml"
    log = tmp_path / "log.mcap"
    _cli("simulate", model, "--trajectory", "multisine", "--duration", 80, "--base-frequency", 0.25, "--seed", 1,
         "--torque-noise", "0.01", "--encoder-counts", 2**20, "--out", log)
    # Open loop the friction model holds at reversals too: every row is kept (--min-speed 0). One
    # sample per 80 (1.25 per cut-off period, not the default 2.5): at the default the σ stay too
    # small on the Delta even with the default HAC covariance (this log, seed 1: RMS of error/σ
    # 2.18 classical, 1.88 HAC, 1.83 bootstrap; at 1 per 80: 1.09, 1.20, 1.21).
    _cli("fit", log, "--model", model, "--estimator", "wls", "--fraction", "0:0.5", "--min-speed", 0,
         "--decimate", 80, "--out", tmp_path / "fit.json")
    doc = json.loads((tmp_path / "fit.json").read_text())
    z = np.array([(p["value"] - p["nominal"]) / p["std"] for p in doc["parameters"]])
    assert np.mean(np.abs(z) <= 3) >= 0.95 and np.abs(z).max() < 5, sorted(np.abs(z))[-5:]
    truth = dict(doc)
    truth["parameters"] = [{**p, "value": p["nominal"]} for p in doc["parameters"]]
    (tmp_path / "truth.json").write_text(json.dumps(truth))
    errors = []
    for fit in ("fit.json", "truth.json"):
        _cli("validate", tmp_path / fit, log, "--fraction", "0.5:1", "--out", tmp_path / f"val_{fit}")
        errors.append(json.loads((tmp_path / f"val_{fit}").read_text())["relative_error_percent"])
    assert errors[0] <= 1.1 * errors[1], errors


def test_model_json_describes_loops() -> None:
    import json

    doc = json.loads(_cli("model", ROOT / "datasets" / "delta" / "model.yaml", "--json").stdout)
    assert doc["degrees_of_freedom"] == 3
    assert [loop["name"] for loop in doc["loops"]] == ["leg1", "leg2", "leg3"]
    assert {loop["type"] for loop in doc["loops"]} == {"point"} and doc["loops"][0]["a"]["joint"] == "platform_z"
    passive = [j["name"] for j in doc["joints"] if j["passive"]]
    assert passive[:3] == ["platform_x", "platform_y", "platform_z"] and len(passive) == 9
    assert not any(s["name"].endswith(("1", "2")) and s["name"][:2] in ("XX", "MX", "M1") for s in doc["standard"][:3])


@pytest.mark.parametrize("change, fragment", [
    (lambda d: d["platform"].update(coordinates=["x", "y", "spin"]), "platform.coordinates"),
    (lambda d: d.pop("platform"), "platform: missing"),
    (lambda d: d["legs"][0].pop("platform"), "legs[0].platform: missing"),
    (lambda d: d["legs"][1]["joints"][0].update(alpha=0.0), "either MDH fields"),
    (lambda d: d["legs"][2]["joints"][1].update(inertia={"mass": 1.0}), "massless link has no inertia"),
], ids=["unknown coordinate", "no platform", "no anchor", "mdh and origin", "massless with inertia"])
def test_bad_platform_and_legs(tmp_path, change, fragment) -> None:
    doc = yaml.safe_load((ROOT / "datasets" / "delta" / "model.yaml").read_text())
    change(doc)
    path = tmp_path / "delta.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ModelError) as info:
        load_model(path)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_delta_regressor_matches_pinocchio_projection(pin) -> None:
    """The Delta's actuated-joint regressor against an independent route: pinocchio's tree
    regressor projected through the loop-constraint Jacobian, passive joints solved and the
    acceleration term taken from pinocchio's frame accelerations (bench/parallel.py's peer)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_parallel", ROOT / "bench" / "parallel.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    robot = load_model(ROOT / "datasets" / "delta" / "model.yaml")
    reg = build_regressor(robot)
    loops = reg.loops
    rng = np.random.default_rng(4)
    t = np.arange(300) / 100.0
    home = loops.home[list(loops.actuated)]
    w = rng.uniform(0.5, 2.0, 3)
    q = home + 0.2 * np.sin(np.outer(t, w))
    dq, ddq = 0.2 * w * np.cos(np.outer(t, w)), -0.2 * w**2 * np.sin(np.outer(t, w))
    model, frames = bench.pinocchio_tree(robot)
    peer = bench.peer(model, frames, list(loops.actuated), list(loops.passive), loops.home, q, dq, ddq)
    rigid = [i for i, c in enumerate(reg.columns) if not c.name.startswith(("Ia", "Fv", "Fc"))]
    p = np.zeros(len(reg.columns))
    p[rigid] = reg.nominal[rigid]
    theirs = peer @ np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)])
    np.testing.assert_allclose(reg(q, dq, ddq) @ p, theirs, rtol=0, atol=1e-9 * np.abs(theirs).max())


def test_compiled_and_numpy_solvers_agree_across_jumps() -> None:
    """A motion that jumps (two unrelated configurations in a row): the compiled chain continues
    through the gap in small steps like the NumPy path and stays in the same assembly mode; an
    empty motion is empty; build_regressor(compile=False) compiles nothing."""
    from ident.dynamics.closure import loop_system

    robot = load_model(FIVE_BAR)
    compiled, numpy_only = loop_system(robot), loop_system(robot, compile=False)
    assert compiled._compiled_newton.compiled and not numpy_only._compiled_newton.compiled
    home = compiled.home[list(compiled.actuated)]
    path = np.array([home, home + [0.119, -1.134], home, home + [-0.5, 0.4]])
    np.testing.assert_allclose(compiled.positions(path), numpy_only.positions(path), atol=1e-9)
    assert compiled.positions(np.zeros((0, 2))).shape == (0, 4)
    reg = build_regressor(robot, compile=False)
    assert not (reg._batch.compiled or reg.loops._compiled_newton.compiled or reg.loops._compiled_motion.compiled)


def test_rosbag_directory_contents_are_inputs(tmp_path) -> None:
    from typer.testing import CliRunner

    from cli import app

    bag = tmp_path / "bag"
    bag.mkdir()
    runner = CliRunner()
    model = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
    assert runner.invoke(app, ["simulate", str(model), "--trajectory", "multisine", "--duration", "5",
                               "--out", str(bag / "bag_0.mcap")]).exit_code == 0
    before = (bag / "bag_0.mcap").read_bytes()
    res = runner.invoke(app, ["fit", str(bag), "--model", str(model), "--out", str(bag / "bag_0.mcap"), "--force"])
    assert res.exit_code == 2 and "input" in res.stderr and (bag / "bag_0.mcap").read_bytes() == before


def test_platform_on_top_of_a_urdf_is_refused(tmp_path, ur5_urdf) -> None:
    path = tmp_path / "legs.yaml"
    path.write_text(yaml.safe_dump({"urdf": str(ur5_urdf), "platform": {"coordinates": ["x"]}, "legs": []}))
    with pytest.raises(ModelError, match="platform: a platform and legs are written in an MDH"):
        load_model(path)
