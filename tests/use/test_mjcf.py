"""``ident export --mjcf``: the fit as MuJoCo MJCF, checked with MuJoCo's own dynamics.

What is checked against what
----------------------------
Fit documents come from :mod:`fit_builders` (known, physically consistent standard parameters
with positive friction and rotor inertia, as ``ident fit --estimator physical`` writes them).
Every exported file is loaded by ``mujoco.MjModel.from_xml_path``; the reference torques are
``ident torque`` (the command) on a CSV trajectory.

(a) Serial arms (KR15 from its MDH YAML, UR5 from its bare URDF): ``mj_inverse`` with MuJoCo's
    frictionloss disabled, plus the exported ``frictionloss·sign(q̇)``, equals ``ident torque``
    to 1e-8 of the largest torque (round-off of two Newton–Euler implementations in double
    precision, ~1e-13, leaves a wide margin; a wrong armature, damping, inertia or frame is
    off by far more). MuJoCo's parsed ``dof_armature``/``dof_damping``/``dof_frictionloss``
    are the fit's ``Ia``/``Fv``/``Fc``.
(b) ``frictionloss`` by its definition: the force MuJoCo's inverse dynamics adds with
    frictionloss on is ``−frictionloss·sign(q̇)`` exactly (1e-12 relative) at every sample
    whose friction constraint MuJoCo reports saturated (``efc_state``), and every sample with
    ``|q̇| ≥ 1e-3`` is saturated (MuJoCo's regularisation band lies far below that).
(c) Closed chains (five-bar: a planar closure written as ``<connect>``; Delta and hexapod:
    three and six ball closures, massless links merged into their child bodies): on a trajectory of the
    actuated joints, the passive positions of ident's closure solver close MuJoCo's
    equality constraints (``efc_pos`` ≤ 1e-10 m); velocities and accelerations of the passive
    joints follow from MuJoCo's constraint Jacobian (``efc_J``) and ``mj_jacDot`` at the
    closure sites; MuJoCo's tree inverse dynamics (equality off) are split into actuator
    torques and constraint forces, ``τ_tree = Sᵀτ_a + Jᵀλ``, by least squares. ``τ_a`` equals
    ``ident torque`` to 1e-8 relative. The tolerance: ident closes its loops to
    ``CLOSURE_TOL`` = 1e-12 (m, rad), which moves the solved state by at most
    cond([Sᵀ Jᵀ])·1e-12; the test asserts that this bound is below 1e-9 on the trajectory,
    so 1e-8 is a margin of ten above the constraint solver's tolerance.
    Linear couplings (``<equality><joint>``: the pick-and-place arm's parallelogram, a URDF
    ``<mimic>`` with an offset) are checked the same way.
    Forward, MuJoCo's constraint solver with the motors driven by ``ident torque`` reproduces
    the trajectory's actuated accelerations up to the softness of its constraints: the error
    shrinks in proportion to ``(1 − d)/d`` as the impedance ``d`` (``solimp``) goes to 1, to the
    exported default. The ``home`` key closes every loop to ident's closure tolerance, and a
    simulation from it with the file's own softness and step tracks the trajectory with an
    error that is the integrator's (first order in the step).
(d) Names: every joint, body (URDF link or joint name), actuator and closure is in the model
    under its name; passive joints have no actuator.
(e) Refusals, one line and exit code 2, no file written: a non-physical fit, a fit without
    standard parameters, a coupling to two joints, a planar closure whose points
    lie apart across the plane, nothing to export, ``--out`` without ``--urdf``. ``--urdf``/``--out``
    work as before beside ``--mjcf``; outputs follow the rules (``--force``, atomic write).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from bundled_models import MIMIC
from cli_checks import one_line_error, run
from fit_builders import consistent_parameters, ols_fit, physical_fit
from mjcf_simulation import CASES, Case

from ident.dynamics.closure import CLOSURE_TOL
from ident.estimation.inputs import setup_model
from ident.logs.csv_reader import write_columns_csv
from ident.models.spatial import INERTIAL_NAMES, from_com
from ident.use.mjcf import EQUALITY_SOLIMP, EQUALITY_SOLREF, TIMESTEP

mujoco = pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[2]
DATASETS = ROOT / "datasets"
TOL = 1e-8
RIGID_OFF = mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS | mujoco.mjtDisableBit.mjDSBL_LIMIT


def relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def export(fit: Path, out: Path, *extra: object) -> "mujoco.MjModel":
    res = run("export", fit, "--mjcf", out, *extra)
    assert res.exit_code == 0, res.output
    assert f"wrote {out}" in res.stderr
    return mujoco.MjModel.from_xml_path(str(out))


def ident_torque(fit: Path, names, q, dq, ddq, directory: Path) -> np.ndarray:
    """``ident torque`` of the fit on a CSV trajectory of the actuated joints (its exact derivatives)."""
    columns = {"t": np.arange(len(q)) * 1e-3}
    for prefix, values in (("q", q), ("dq", dq), ("ddq", ddq)):
        columns |= {f"{prefix}_{n}": values[:, j] for j, n in enumerate(names)}
    write_columns_csv(directory / "traj.csv", columns)
    res = run("torque", fit, "--trajectory", directory / "traj.csv", "--out", directory / "tau.csv", "--force")
    assert res.exit_code == 0 and "from the file" in res.output, res.output
    return pd.read_csv(directory / "tau.csv")[[f"tau_{n}" for n in names]].to_numpy()


def dofs(model, names) -> np.ndarray:
    """MuJoCo dof address of each named joint (all hinge or slide: one coordinate each)."""
    return np.array([model.jnt_dofadr[model.joint(n).id] for n in names])


def inverse(model, data, idx, q, dq, ddq, disable: int) -> np.ndarray:
    """``qfrc_inverse`` (every dof) per sample, joints ``idx`` set to ``q, dq, ddq``, with ``disable`` flags."""
    saved = model.opt.disableflags
    model.opt.disableflags = saved | disable
    out = np.empty((len(q), model.nv))
    for k in range(len(q)):
        data.qpos[:], data.qvel[:], data.qacc[:] = 0.0, 0.0, 0.0
        data.qpos[idx], data.qvel[idx], data.qacc[idx] = q[k], dq[k], ddq[k]
        mujoco.mj_inverse(model, data)
        out[k] = data.qfrc_inverse
    model.opt.disableflags = saved
    return out


def states(robot, n: int, seed: int):
    rng = np.random.default_rng(seed)
    lo, hi = np.array(robot.sampling_bounds()[0]).T
    return rng.uniform(lo, hi, (n, robot.dof)), rng.uniform(-2, 2, (n, robot.dof)), rng.uniform(-8, 8, (n, robot.dof))


def serial_case(model_file, tmp_path, seed, rotor_inertia=True):
    setup = setup_model(model_file, None, rotor_inertia)
    p = consistent_parameters(setup, np.random.default_rng(seed))
    fit = physical_fit(setup, p, tmp_path / "fit.json")
    return setup, p, fit, export(fit, tmp_path / "model.xml")


#: An MDH arm whose middle link is massless (a wrist's intermediate frame): its joint is merged into
#: the next body, at an offset and a rotation that the check would catch if they were wrong.
MASSLESS = """name: massless-link arm
gravity: [0.0, 0.0, -9.81]
joints:
  - {name: j1, antecedent: base, type: revolute, alpha: 0.0, d: 0.0, theta: 0.0, r: 0.3,
     inertia: {mass: 2.0, com: [0.05, 0.0, -0.1], inertia_com: [0.02, 0.0, 0.0, 0.02, 0.0, 0.01]},
     friction: {viscous: 0.5, coulomb: 1.0}}
  - {name: j2, antecedent: j1, type: revolute, alpha: 1.5707963267948966, d: 0.1, theta: 0.4, r: 0.05, massless: true,
     friction: {viscous: 0.2}}
  - {name: j3, antecedent: j2, type: revolute, alpha: -1.2, d: 0.25, theta: 0.3, r: 0.07,
     inertia: {mass: 1.5, com: [0.1, 0.02, 0.0], inertia_com: [0.004, 0.0, 0.0, 0.01, 0.0, 0.01]},
     friction: {viscous: 0.3, coulomb: 0.5}}
"""


@pytest.mark.parametrize("which", ["kr15_mdh_yaml", "ur5_urdf", "pick_and_place_2dof", "massless_link"])
def test_serial_mj_inverse_reproduces_ident_torque(which, ur5_urdf, tmp_path) -> None:
    """(a); the pick-and-place axis adds a prismatic joint (``slide``) and a spring (``stiffness``,
    ``springref``); the last arm a massless link merged into its child body."""
    (tmp_path / "massless.yaml").write_text(MASSLESS)
    model_file = {"kr15_mdh_yaml": DATASETS / "kuka_kr15" / "model.yaml", "ur5_urdf": ur5_urdf,
                  "pick_and_place_2dof": DATASETS / "pick_and_place_2dof" / "model.yaml",
                  "massless_link": tmp_path / "massless.yaml"}[which]
    setup, p, fit, model = serial_case(model_file, tmp_path, 3)
    robot, reg = setup.robot, setup.regressor
    names = robot.actuated_names
    value = dict(zip(reg.names, p))
    for attribute, kind in (("dof_armature", "Ia"), ("dof_damping", "Fv"), ("dof_frictionloss", "Fc")):
        parsed = getattr(model, attribute)[dofs(model, robot.joint_names)]
        assert np.array_equal(parsed, [value.get(f"{kind}{k}", 0.0) for k in range(1, len(robot.joints) + 1)]), attribute
    springs = [(k, j.spring.rest) for k, j in enumerate(robot.joints, start=1) if j.spring is not None]
    for k, rest in springs:
        joint = model.joint(robot.joints[k - 1].name)
        assert model.jnt_stiffness[joint.id] == value[f"K{k}"] and model.qpos_spring[joint.qposadr[0]] == rest
    q, dq, ddq = states(robot, 300, 1)
    ours = ident_torque(fit, names, q, dq, ddq, tmp_path)
    data = mujoco.MjData(model)
    idx = dofs(model, names)
    theirs = inverse(model, data, idx, q, dq, ddq, RIGID_OFF)[:, idx] + model.dof_frictionloss[idx] * np.sign(dq)
    error = relative(theirs, ours)
    print(f"{which}: mj_inverse (no frictionloss) + frictionloss*sign(dq) vs ident torque: {error:.2e}")
    assert error <= TOL
    # without the armature the check fails: it tests the armature mapping, not only the bodies
    model.dof_armature[:] = 0.0
    assert relative(inverse(model, data, idx, q, dq, ddq, RIGID_OFF)[:, idx]
                    + model.dof_frictionloss[idx] * np.sign(dq), ours) > 1e3 * TOL


def test_frictionloss_by_its_definition(tmp_path) -> None:
    """MuJoCo's frictionloss is a dry-friction constraint: with ``b`` its reference damping and
    ``R`` its regulariser (``efc_KBIP[:, 1]``, ``efc_R``), inverse dynamics add
    ``clip((q̈ + b·q̇)/R, ±frictionloss)`` at the joint; that is ``Fc·sign(q̇)`` wherever
    ``b·|q̇| ≥ |q̈| + R·Fc`` (the sign of ``q̈ + b·q̇`` is then that of ``q̇`` and the clip saturates)."""
    setup, _, _, model = serial_case(DATASETS / "kuka_kr15" / "model.yaml", tmp_path, 4)
    robot = setup.robot
    idx = dofs(model, robot.actuated_names)
    q, dq, ddq = states(robot, 200, 2)
    dq[:40] *= 1e-3  # slow samples: within the band where the acceleration sets the friction's sign
    data = mujoco.MjData(model)
    without = inverse(model, data, idx, q, dq, ddq, RIGID_OFF)[:, idx]
    fc = model.dof_frictionloss[idx]
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
    added, law, coulomb_region = (np.empty(dq.shape) for _ in range(3))
    for k in range(len(q)):
        data.qpos[idx], data.qvel[idx], data.qacc[idx] = q[k], dq[k], ddq[k]
        mujoco.mj_inverse(model, data)
        added[k] = data.qfrc_inverse[idx] - without[k]
        rows = np.flatnonzero(data.efc_type[:data.nefc] == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF)
        jac = data.efc_J[:data.nefc * model.nv].reshape(data.nefc, model.nv)[rows][:, idx]
        assert np.array_equal(np.abs(jac), np.eye(len(idx)))  # one row per joint, in joint order
        b, r = data.efc_KBIP[rows, 1], data.efc_R[rows]
        law[k] = np.clip((ddq[k] + b * dq[k]) / r, -fc, fc)
        coulomb_region[k] = b * np.abs(dq[k]) >= np.abs(ddq[k]) + r * fc
    region = coulomb_region.astype(bool)
    law_error = float(np.abs(added - law).max() / fc.max())
    coulomb_error = float(np.abs(added - fc * np.sign(dq))[region].max() / fc.max())
    print(f"frictionloss: vs its law {law_error:.1e}; vs Fc*sign(dq) in the Coulomb region {coulomb_error:.1e} "
          f"({region.sum()} of {region.size} joint samples; b = {b.min():.4g} 1/s)")
    assert law_error <= 1e-12 and coulomb_error <= 1e-12
    assert region[40:].mean() > 0.8 and not region[:40].all()  # both regimes were visited




def site_jacobians(model, data, site: int, function) -> tuple[np.ndarray, np.ndarray]:
    """Translational and rotational ``mj_jac`` or ``mj_jacDot`` of a site."""
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    function(model, data, jacp, jacr, data.site_xpos[site], model.site_bodyid[site])
    return jacp, jacr


#: A planar four-bar (crank, rocker) whose coupler is cut in the middle: its two halves, on the
#: crank and on the rocker, are welded by a frame closure (a rigid cut, 6 equations, 3 of them
#: implied in the plane). Passive homes are approximate (Newton closes the loop when loading).
FOUR_BAR = """name: four-bar with a frame closure
gravity: [0.0, -9.81, 0.0]
joints:
  - {name: crank, antecedent: base, type: revolute, alpha: 0.0, d: 0.0, theta: 0.0, r: 0.0, home: 1.2,
     limits: {position: [0.5, 2.0], velocity: 4.0, torque: 20.0},
     inertia: {mass: 0.6, com: [0.1, 0.0, 0.0], inertia_com: [0.0001, 0.0, 0.0, 0.0021, 0.0, 0.0021]},
     friction: {viscous: 0.02, coulomb: 0.05}, drive: {rotor_inertia: 0.002}}
  - {name: coupler, antecedent: crank, type: revolute, alpha: 0.0, d: 0.2, theta: 0.0, r: 0.0, passive: true,
     home: -1.0, inertia: {mass: 0.3, com: [0.08, 0.0, 0.0], inertia_com: [0.00003, 0.0, 0.0, 0.0007, 0.0, 0.0007]},
     friction: {viscous: 0.005}}
  - {name: rocker, antecedent: base, type: revolute, alpha: 0.0, d: 0.4, theta: 0.0, r: 0.0, passive: true,
     home: 1.6, inertia: {mass: 0.5, com: [0.12, 0.0, 0.0], inertia_com: [0.00005, 0.0, 0.0, 0.0026, 0.0, 0.0026]},
     friction: {viscous: 0.005}}
  - {name: half, antecedent: rocker, type: revolute, alpha: 0.0, d: 0.25, theta: 0.0, r: 0.0, passive: true,
     home: 1.74, inertia: {mass: 0.3, com: [0.08, 0.0, 0.0], inertia_com: [0.00003, 0.0, 0.0, 0.0007, 0.0, 0.0007]},
     friction: {viscous: 0.005}}
loops:
  - name: cut
    type: frame
    a: {joint: coupler, xyz: [0.1632, 0.0, 0.0]}
    b: {joint: half, xyz: [0.1632, 0.0, 0.0], rpy: [0.0, 0.0, 3.141592653589793]}
"""


def constrained_check(model_file: Path, tmp_path: Path, amplitude: float, seed: int) -> float:
    """(c) for a mechanism with equality constraints: the largest relative error of the actuated torques."""
    setup = setup_model(model_file, None, True)
    robot, reg = setup.robot, setup.regressor
    p = consistent_parameters(setup, np.random.default_rng(seed))
    fit = physical_fit(setup, p, tmp_path / "fit.json")
    model = export(fit, tmp_path / "model.xml")
    t = np.linspace(0.0, 2.0, 201)[:, None]
    home = reg.loops.home[list(reg.loops.actuated)] if reg.loops is not None else np.zeros(robot.dof)
    w = 2 * np.pi * (0.5 + np.arange(robot.dof) * 0.25)
    q, dq, ddq = home + amplitude * np.sin(w * t), amplitude * w * np.cos(w * t), -amplitude * w**2 * np.sin(w * t)
    ours = ident_torque(fit, robot.actuated_names, q, dq, ddq, tmp_path)
    gc, c = robot.coupling_matrix
    positions = reg.coordinates(q) @ gc.T + c  # ident's positions of every joint (passive ones solved)
    idx = dofs(model, robot.joint_names)
    ia = dofs(model, robot.actuated_names)
    passive = np.setdiff1d(np.arange(model.nv), ia)
    data = mujoco.MjData(model)
    sites = {model.eq(loop.name).id: (model.site(f"{loop.name}_a").id, model.site(f"{loop.name}_b").id)
             for loop in robot.loops}
    worst, worst_bound = 0.0, 0.0
    for k in range(len(q)):
        data.qpos[idx] = positions[k]
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        rows = np.flatnonzero(data.efc_type[:data.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
        assert len(rows) == sum(6 if loop.kind == "frame" else 3 for loop in robot.loops) + sum(
            j.coupling is not None for j in robot.joints)
        assert np.abs(data.efc_pos[rows]).max() <= 1e-10
        jac = data.efc_J[:data.nefc * model.nv].reshape(data.nefc, model.nv)[rows]
        v = np.zeros(model.nv)
        v[ia] = dq[k]
        v[passive] = np.linalg.lstsq(jac[:, passive], -jac[:, ia] @ dq[k], rcond=None)[0]
        data.qvel[:] = v
        mujoco.mj_forward(model, data)
        bias = np.zeros(len(rows))  # (d/dt J)·v: zero for a linear joint coupling, from mj_jacDot at the sites
        for eq, (s1, s2) in sites.items():
            first = int(np.flatnonzero(data.efc_id[rows] == eq)[0])
            (dp1, dr1), (dp2, dr2) = (site_jacobians(model, data, s, mujoco.mj_jacDot) for s in (s1, s2))
            bias[first:first + 3] = (dp1 - dp2) @ v
            if model.eq_type[eq] == mujoco.mjtEq.mjEQ_WELD:
                # rotation rows: J_rot = F·(J_r1 − J_r2), F a function of the sites' relative rotation,
                # whose rate (J_r1 − J_r2)·v is zero on the constrained motion: the bias is F·(d/dt(J_r1 − J_r2))·v
                (_, r1), (_, r2) = (site_jacobians(model, data, s, mujoco.mj_jac) for s in (s1, s2))
                factor = np.linalg.lstsq((r1 - r2).T, jac[first + 3:first + 6].T, rcond=None)[0].T
                assert np.allclose(factor @ (r1 - r2), jac[first + 3:first + 6], rtol=0, atol=1e-12)
                bias[first + 3:first + 6] = factor @ (dr1 - dr2) @ v
        a = np.zeros(model.nv)
        a[ia] = ddq[k]
        a[passive] = np.linalg.lstsq(jac[:, passive], -jac[:, ia] @ ddq[k] - bias, rcond=None)[0]
        tree = inverse(model, data, np.arange(model.nv), data.qpos[None, :].copy(), v[None], a[None],
                       mujoco.mjtDisableBit.mjDSBL_EQUALITY | RIGID_OFF)[0] + model.dof_frictionloss * np.sign(v)
        select = np.zeros((model.nv, len(ia)))
        select[ia, np.arange(len(ia))] = 1.0
        system = np.hstack([select, jac.T])
        tau = np.linalg.lstsq(system, tree, rcond=1e-10)[0][:len(ia)]
        worst = max(worst, float(np.abs(tau - ours[k]).max() / np.abs(ours).max()))
        singular = np.linalg.svd(system, compute_uv=False)
        kept = singular[singular > 1e-10 * singular[0]]
        worst_bound = max(worst_bound, float(kept[0] / kept[-1]) * CLOSURE_TOL)
    print(f"{model_file.parent.name}/{model_file.name}: actuated torques from MuJoCo (tree inverse + efc_J projection) vs ident torque: "
          f"{worst:.2e}; cond·CLOSURE_TOL ≤ {worst_bound:.1e}")
    assert worst_bound <= 1e-9
    return worst


@pytest.mark.parametrize(("name", "amplitude"), [("five_bar", 0.25), ("delta", 0.2), ("hexapod", 0.01),
                                                  ("pick_and_place_4dof", 0.2), ("mimic", 0.5),
                                                  ("four_bar_weld", 0.2)])
def test_constrained_torques_match_ident_torque(name, amplitude, tmp_path) -> None:
    """(c); the four-bar's frame closure is MuJoCo's ``<weld>`` of two sites."""
    if name == "mimic":
        (tmp_path / "coupled.urdf").write_text(MIMIC)
        model_file = tmp_path / "coupled.urdf"
    elif name == "four_bar_weld":
        (tmp_path / "four_bar.yaml").write_text(FOUR_BAR)
        model_file = tmp_path / "four_bar.yaml"
    else:
        model_file = DATASETS / name / "model.yaml"
    assert constrained_check(model_file, tmp_path, amplitude, 5) <= TOL


def forward_errors(model, reg, positions, velocities, ddq, ours, impedance: float) -> float:
    """Largest ``|q̈_a − q̈|`` over the largest ``|q̈|`` of MuJoCo's forward dynamics with the motors
    driven by ``ours`` (Coulomb friction applied as ``qfrc_applied = −Fc·sign(q̇)``, frictionloss
    off) and the equality constraints' impedance ``solimp[:2]`` set to ``impedance``."""
    robot = reg.loops.robot
    idx, ia = dofs(model, robot.joint_names), dofs(model, robot.actuated_names)
    model.eq_solimp[:, :2] = impedance
    model.opt.disableflags |= RIGID_OFF
    data = mujoco.MjData(model)
    worst = 0.0
    for k in range(len(ddq)):
        data.qpos[idx], data.qvel[idx], data.ctrl[:] = positions[k], velocities[k], ours[k]
        data.qfrc_applied[:] = -model.dof_frictionloss * np.sign(data.qvel)
        mujoco.mj_forward(model, data)
        worst = max(worst, float(np.abs(data.qacc[ia] - ddq[k]).max() / np.abs(ddq).max()))
    return worst


@pytest.mark.parametrize(("name", "amplitude"), [("five_bar", 0.25), ("delta", 0.2), ("hexapod", 0.01)])
def test_forward_dynamics_under_ident_torques(name, amplitude, tmp_path) -> None:
    """MuJoCo's constraint solver, forward: at states of a trajectory (passive joints from ident's
    closure solver), motors driven with ``ident torque`` accelerate the actuated joints as the
    trajectory does, up to the softness of MuJoCo's equality constraints. A soft constraint of
    impedance ``d`` (``solimp``) has the regulariser ``R = (1 − d)/d · diag(A)``, so the error is
    proportional to ``(1 − d)/d`` for ``d`` near 1: from d = 0.99 to the exported default
    (EQUALITY_SOLIMP, 0.9999) it must shrink by the ratio of the two, 0.0099 (the test allows
    twice that). A wrong mass, frame or closure would leave an error that does not vanish with
    the softness. MuJoCo's default (0.9) is shown beside it (the docs' before/after)."""
    setup = setup_model(DATASETS / name / "model.yaml", None, True)
    robot, reg = setup.robot, setup.regressor
    fit = physical_fit(setup, consistent_parameters(setup, np.random.default_rng(5)), tmp_path / "fit.json")
    model = export(fit, tmp_path / "model.xml")
    chosen = EQUALITY_SOLIMP[0]
    assert np.array_equal(model.eq_solimp[:, :2], np.full((model.neq, 2), chosen))
    t = np.linspace(0.0, 2.0, 101)[:, None]
    home = reg.loops.home[list(reg.loops.actuated)]
    w = 2 * np.pi * (0.5 + np.arange(robot.dof) * 0.25)
    q, dq, ddq = home + amplitude * np.sin(w * t), amplitude * w * np.cos(w * t), -amplitude * w**2 * np.sin(w * t)
    ours = ident_torque(fit, robot.actuated_names, q, dq, ddq, tmp_path)
    positions = reg.coordinates(q)
    _, velocities, _ = reg.loops.motion(positions, dq, ddq)
    errors = {d: forward_errors(model, reg, positions, velocities, ddq, ours, d) for d in (0.9, 0.99, chosen)}
    print(f"{name}: forward |q̈_a − q̈| / max|q̈| at impedance " + ", ".join(f"{d:g}: {e:.2e}" for d, e in errors.items()))
    ratio = ((1 - chosen) / chosen) / ((1 - 0.99) / 0.99)
    assert errors[chosen] <= 2 * ratio * errors[0.99]


def test_names_and_structure(ur5_urdf, tmp_path) -> None:
    setup, _, fit, model = serial_case(ur5_urdf, tmp_path, 6, rotor_inertia=False)
    text = (tmp_path / "model.xml").read_text()
    assert "armature" not in text  # no rotor inertia in this model
    for name in setup.robot.joint_names:
        assert model.joint(name).id >= 0 and model.actuator(name).trnid[0] == model.joint(name).id
    for link in ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link"):
        assert model.body(link).id > 0  # URDF link names kept (the fixed ee_link merged into wrist_3_link)
    delta = setup_model(DATASETS / "delta" / "model.yaml", None, None)
    fit = physical_fit(delta, consistent_parameters(delta, np.random.default_rng(8)), tmp_path / "delta.json")
    model = export(fit, tmp_path / "delta.xml")
    assert model.nu == 3 and [model.actuator(k).name for k in range(3)] == ["arm1", "arm2", "arm3"]
    assert model.neq == 3 and [model.eq(k).name for k in range(3)] == ["leg1", "leg2", "leg3"]
    for name in delta.robot.joint_names:
        assert model.joint(name).id >= 0
    # the massless links (platform x, y and each elbow's first axis) are joints of their child's body
    assert model.joint("elbow1a").bodyid[0] == model.body("elbow1b").id
    assert model.joint("platform_x").bodyid[0] == model.body("platform_z").id


def test_refuses_non_physical_fits(tmp_path) -> None:
    setup = setup_model(DATASETS / "kuka_kr15" / "model.yaml", None, None)
    p = consistent_parameters(setup, np.random.default_rng(9))
    bad = p.copy()
    bad[[setup.regressor.names.index(f"{n}2") for n in INERTIAL_NAMES]] = from_com(
        1.0, [0.1, 0, 0], np.diag([0.01, 0.01, 0.05]))  # triangle inequality broken
    one_line_error(run("export", physical_fit(setup, bad, tmp_path / "bad.json"), "--mjcf", tmp_path / "x.xml"),
                   "not physically consistent: A2", "no mass distribution has them")
    one_line_error(run("export", ols_fit(setup, p, tmp_path / "ols.json"), "--mjcf", tmp_path / "x.xml"),
                   "(ols) has no standard parameters")
    fit = physical_fit(setup, p, tmp_path / "fit.json")
    one_line_error(run("export", fit), "nothing to export")
    one_line_error(run("export", fit, "--out", tmp_path / "x.urdf", "--mjcf", tmp_path / "x.xml"), "give --urdf too")
    one_line_error(run("export", fit, "--urdf", DATASETS / "kuka_kr15" / "model.urdf"), "--out")
    text = (DATASETS / "pick_and_place_4dof" / "model.yaml").read_text()
    (tmp_path / "two.yaml").write_text(text.replace("coupled: {to: {alpha: -1.0}", "coupled: {to: {alpha: -1.0, z0b: 0.5}"))
    coupled = setup_model(tmp_path / "two.yaml", None, None)
    fit = physical_fit(coupled, consistent_parameters(coupled, np.random.default_rng(9)), tmp_path / "coupled.json")
    one_line_error(run("export", fit, "--mjcf", tmp_path / "x.xml"), "joints ['coupler'] follow several joints")
    text = (DATASETS / "five_bar" / "model.yaml").read_text()  # the tips 5 cm apart across the plane
    (tmp_path / "offset.yaml").write_text(text.replace("b: {joint: distal2, xyz: [0.3, 0.0, 0.0]}",
                                                       "b: {joint: distal2, xyz: [0.3, 0.0, 0.05]}"))
    offset = setup_model(tmp_path / "offset.yaml", None, None)
    fit = physical_fit(offset, consistent_parameters(offset, np.random.default_rng(9)), tmp_path / "offset.json")
    one_line_error(run("export", fit, "--mjcf", tmp_path / "x.xml"), "loop 'tip' (planar) has no MuJoCo equality")
    assert not list(tmp_path.glob("x.*"))


def test_urdf_and_mjcf_together_and_output_rules(tmp_path) -> None:
    setup = setup_model(DATASETS / "kuka_kr15" / "model.yaml", None, None)
    fit = physical_fit(setup, consistent_parameters(setup, np.random.default_rng(10)), tmp_path / "fit.json")
    res = run("export", fit, "--urdf", DATASETS / "kuka_kr15" / "model.urdf", "--out", tmp_path / "a.urdf",
              "--mjcf", tmp_path / "a.xml")
    assert res.exit_code == 0, res.output
    alone = run("export", fit, "--urdf", DATASETS / "kuka_kr15" / "model.urdf", "--out", tmp_path / "b.urdf")
    assert alone.exit_code == 0 and (tmp_path / "a.urdf").read_bytes() == (tmp_path / "b.urdf").read_bytes()
    assert b"ident export: link inertials" in (tmp_path / "a.urdf").read_bytes()
    assert mujoco.MjModel.from_xml_path(str(tmp_path / "a.xml")).nu == 6
    before = (tmp_path / "a.xml").read_bytes()
    one_line_error(run("export", fit, "--mjcf", tmp_path / "a.xml"), "already exists", "--force")
    one_line_error(run("export", fit, "--mjcf", fit, "--force"), "is an input")
    assert (tmp_path / "a.xml").read_bytes() == before and json.loads(fit.read_text())["standard_parameters"]
    export(fit, tmp_path / "a.xml", "--force")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_bodies_on_the_boundary_are_moved_inside_for_mujoco(tmp_path) -> None:
    """A physical fit may end on the boundary of the consistent set (a rod: no second moment across
    it), which check_physical accepts and MuJoCo refuses (principal moments must be positive and
    satisfy the triangle inequality strictly): the export raises the body's second moments to
    SIGMA_FLOOR of its largest, says so in the file and in ExportRun.inertia_changes, and MuJoCo
    loads the result."""
    import ident
    from ident.use.mjcf import SIGMA_FLOOR

    setup = setup_model(DATASETS / "kuka_kr15" / "model.yaml", None, None)
    p = consistent_parameters(setup, np.random.default_rng(12))
    p[[setup.regressor.names.index(f"{n}6") for n in INERTIAL_NAMES]] = from_com(
        1.0, [0.0, 0.0, 0.05], np.diag([0.0, 0.01, 0.01]))  # a rod along x: Σ = diag(0.01, 0, 0)
    fit = physical_fit(setup, p, tmp_path / "rod.json")
    run_ = ident.export(fit, mjcf=tmp_path / "rod.xml")
    assert list(run_.inertia_changes) == ["A6"] and 0 < run_.inertia_changes["A6"] <= 3 * SIGMA_FLOOR
    assert "second moments about the COM raised" in (tmp_path / "rod.xml").read_text()
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "rod.xml"))
    assert model.body_inertia[model.body("A6").id].min() > 0


def reordered_five_bar(directory: Path) -> Path:
    """The five-bar with its joints listed crank1, crank2, distal1, distal2: MuJoCo's depth-first
    qpos order (crank1, distal1, crank2, distal2) is then not the model's."""
    text = (DATASETS / "five_bar" / "model.yaml").read_text()
    head, rest = text.split("\n  - name: crank1\n", 1)
    joints, loops = rest.split("\nloops:\n", 1)
    blocks = ("  - name: crank1\n" + joints).split("\n  - name: ")
    blocks = [blocks[0]] + ["  - name: " + b for b in blocks[1:]]
    assert [b.split("\n")[0].split()[-1] for b in blocks] == ["crank1", "distal1", "crank2", "distal2"]
    (directory / "reordered.yaml").write_text(head + "\n" + "\n".join(blocks[i] for i in (0, 2, 1, 3))
                                              + "\nloops:\n" + loops)
    return directory / "reordered.yaml"


def equality_violations(model, data) -> dict[int, float]:
    """Norm of ``efc_pos`` (m or rad) per equality constraint."""
    rows = np.flatnonzero(data.efc_type[:data.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
    ids = data.efc_id[rows]
    return {int(e): float(np.linalg.norm(data.efc_pos[rows][ids == e])) for e in np.unique(ids)}


@pytest.mark.parametrize("name", ["five_bar", "delta", "hexapod", "isoglide4_t3r1", "pick_and_place_4dof",
                                  "reordered_five_bar", "four_bar_weld", "kuka_kr15"])
def test_home_key_starts_closed(name, tmp_path) -> None:
    """The ``home`` key holds every joint's reference position (passive joints from ident's closure
    solver, couplings applied; a tree's ``home`` from its model file) at rest, at each joint's
    ``jnt_qposadr``; from ``mj_resetDataKeyframe`` every equality is closed to ident's closure
    tolerance: ident stops at every residual (m, rad) below CLOSURE_TOL = 1e-12, in frame a's axes,
    so the norm of a 3-D gap is below √3·CLOSURE_TOL in any axes (a weld's rotation rows, MuJoCo's
    quaternion error, agree with ident's to first order); 2·CLOSURE_TOL leaves 2.7e-13 for MuJoCo's
    kinematics in double precision (~1e-15 m on metre-sized links). MuJoCo's own start
    (``qpos0`` = 0) is open by far more on the loops."""
    (tmp_path / "four_bar_weld.yaml").write_text(FOUR_BAR)
    model_file = {"reordered_five_bar": reordered_five_bar(tmp_path),
                  "four_bar_weld": tmp_path / "four_bar_weld.yaml"}.get(name, DATASETS / name / "model.yaml")
    setup = setup_model(model_file, None, True)
    robot, reg = setup.robot, setup.regressor
    fit = physical_fit(setup, consistent_parameters(setup, np.random.default_rng(5)), tmp_path / "fit.json")
    model = export(fit, tmp_path / "model.xml")
    gc, c = robot.coupling_matrix
    free = reg.loops.home if reg.loops is not None else np.array([j.home for j in robot.joints if j.free])
    home = gc @ free + c
    key = model.key("home")
    addresses = [model.jnt_qposadr[model.joint(n).id] for n in robot.joint_names]
    assert np.array_equal(key.qpos[addresses], home) and not key.qvel.any()
    if name == "reordered_five_bar":
        assert addresses != sorted(addresses)  # the layout differs from the model's order
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key.id)
    mujoco.mj_forward(model, data)
    violations = equality_violations(model, data)
    assert len(violations) == model.neq
    worst = max(violations.values(), default=0.0)
    mujoco.mj_resetData(model, data)
    mujoco.mj_forward(model, data)
    at_zero = max(equality_violations(model, data).values(), default=0.0)
    print(f"{name}: equality violation at the home key {worst:.1e} (at qpos0: {at_zero:.2g})")
    assert worst <= 2 * CLOSURE_TOL
    if robot.loops:
        assert at_zero > 1e3 * CLOSURE_TOL


@pytest.mark.parametrize("name", [*CASES, "four_bar_weld"])
def test_forward_simulation_tracks_with_the_exported_softness(name, tmp_path) -> None:
    """``mj_step`` from the home key for 3 s with the file's own settings (``solimp``/``solref``
    defaults, time step), motors driven by ``ident torque`` plus a PD loop along a smooth
    trajectory (:mod:`mjcf_simulation`), Euler and implicitfast; the five closed-chain datasets
    and the welded four-bar (amplitude 0.1 rad; its weld's rotation row settles at a violation
    of 2.9e-7 rad that neither the step nor the impedance changes and that grows with the square
    of the ``solref`` time constant, so only its tracking is held to first order). Both
    integrators are first order
    in the step, so if the loops are stiff enough for the simulated mechanism to be the rigid
    identified one, halving the step halves the tracking error of the actuated joints and the
    equality violation: the test asks for at most 0.6 of them (0.5 up to the next order). A
    softness error does not vanish with the step: with MuJoCo's default softness (solimp 0.9,
    solref 0.02 s) the violation stays where the soft loops settle (checked with Euler). The
    kinetic energy stays within 10 % of the trajectory's (a diverging simulation grows without
    bound; tracking errors of 1 % change it by about 2 %)."""
    (tmp_path / "four_bar_weld.yaml").write_text(FOUR_BAR)
    model_file = tmp_path / "four_bar_weld.yaml" if name == "four_bar_weld" else DATASETS / name / "model.yaml"
    case = Case(model_file, CASES.get(name, 0.1), tmp_path, 3.0, TIMESTEP / 2)
    model = case.model
    assert model.opt.timestep == TIMESTEP
    assert np.array_equal(model.eq_solimp[:, :3], np.tile(EQUALITY_SOLIMP, (model.neq, 1)))
    assert np.array_equal(model.eq_solref, np.tile(EQUALITY_SOLREF, (model.neq, 1)))
    for label in ("EULER", "IMPLICITFAST"):
        integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{label}")
        coarse = case.simulate(None, None, TIMESTEP, integrator)
        fine = case.simulate(None, None, TIMESTEP / 2, integrator)
        print(f"{name} {label}: tracking/amplitude {coarse[0]:.3e} at h, {fine[0]:.3e} at h/2; "
              f"violation {coarse[1]:.2e}, {fine[1]:.2e}; KE/KE_ref {coarse[2]:.3f}, {fine[2]:.3f}")
        assert coarse[3] and fine[3]
        assert fine[0] <= 0.6 * coarse[0]
        if name != "four_bar_weld":  # a weld's rotation residual settles at 2.9e-7 rad at any step (docs)
            assert fine[1] <= 0.6 * coarse[1]
        assert max(coarse[2], fine[2]) <= 1.1
    soft = [case.simulate(0.9, 0.02, h, mujoco.mjtIntegrator.mjINT_EULER)[1] for h in (TIMESTEP, TIMESTEP / 2)]
    print(f"{name} MuJoCo's default softness: violation {soft[0]:.2e}, {soft[1]:.2e}")
    assert soft[1] > 0.6 * soft[0]
