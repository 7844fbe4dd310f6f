"""Forward simulation of an exported MJCF model under ``ident torque`` (``tests/use/test_mjcf.py``,
``bench/mjcf_softness.py``).

A fit of known consistent parameters (:mod:`fit_builders`) is exported with ``ident.export(mjcf=)``;
MuJoCo starts from the file's ``home`` key and ``mj_step`` runs with the motors driven by
``ident torque`` along a smooth trajectory of the actuated joints from home, at rest at t = 0:
``q_j(t) = home_j + A·(2 − cos(ω_j t) − cos(1.7·ω_j t))/2``, ``ω_j = 2π(0.5 + 0.25 j)`` rad/s, plus
a PD loop of bandwidth :data:`BANDWIDTH` (open loop the vertical five-bar falls over: an error
of any source grows by e in about 0.27 s). The terms MJCF has no field for (:data:`UNEXPORTED`:
asymmetric Coulomb, offsets, gravity compensators) are zero in the fits. Coulomb friction is
applied as ``qfrc_applied = −Fc·sign(q̇)`` with frictionloss and joint limits off, so that only
the equality constraints' softness and the integrator separate the simulation from the
identified rigid mechanism.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from fit_builders import consistent_parameters, physical_fit

import ident
from ident.estimation.inputs import setup_model
from ident.logs.csv_reader import write_columns_csv

ROOT = Path(__file__).resolve().parents[1]

#: Dataset (``datasets/<name>/model.yaml``) and trajectory amplitude (rad or m) of each actuated joint.
CASES = {"five_bar": 0.25, "delta": 0.2, "hexapod": 0.01, "isoglide4_t3r1": 0.02, "pick_and_place_4dof": 0.2}
#: Terms the MJCF file has no field for (comments in it): zero in the simulated fits.
UNEXPORTED = ("Fcp", "Fcn", "Fo", "Mcomp")
#: Bandwidth (rad/s) of the PD loop around ``ident torque``.
BANDWIDTH = 2 * np.pi * 2.0
OFF = mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS | mujoco.mjtDisableBit.mjDSBL_LIMIT


def trajectory(home: np.ndarray, amplitude: float, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """The study's trajectory of the actuated joints and its exact derivatives at times ``t``."""
    w = 2 * np.pi * (0.5 + 0.25 * np.arange(len(home)))
    t = t[:, None]
    q = home + amplitude * (2 - np.cos(w * t) - np.cos(1.7 * w * t)) / 2
    dq = amplitude * (w * np.sin(w * t) + 1.7 * w * np.sin(1.7 * w * t)) / 2
    ddq = amplitude * (w**2 * np.cos(w * t) + 1.7**2 * w**2 * np.cos(1.7 * w * t)) / 2
    return q, dq, ddq


class Case:
    """A model's exported MJCF, its trajectory at step ``h`` and the ``ident torque`` along it."""

    def __init__(self, model_file: Path, amplitude: float, directory: Path, duration: float, h: float) -> None:
        setup = setup_model(model_file, None, True)
        name = model_file.stem
        self.robot, reg = setup.robot, setup.regressor
        params = consistent_parameters(setup, np.random.default_rng(5))
        params[[k for k, c in enumerate(reg.columns) if c.name.rstrip("0123456789") in UNEXPORTED]] = 0.0
        fit = physical_fit(setup, params, directory / f"{name}.json")
        xml = directory / f"{name}.xml"
        ident.export(fit, mjcf=xml, force=True)
        self.model = mujoco.MjModel.from_xml_path(str(xml))
        self.amplitude = amplitude
        gc, c = self.robot.coupling_matrix
        free = reg.loops.home if reg.loops is not None else np.array([j.home for j in self.robot.joints if j.free])
        home = (gc @ free + c)[[self.robot.joint_names.index(n) for n in self.robot.actuated_names]]
        self.t = np.arange(round(duration / h) + 1) * h
        self.q, dq, ddq = trajectory(home, amplitude, self.t)
        columns = {"t": self.t} | {f"{p}_{n}": v[:, j] for p, v in (("q", self.q), ("dq", dq), ("ddq", ddq))
                                   for j, n in enumerate(self.robot.actuated_names)}
        write_columns_csv(directory / f"{name}.csv", columns)
        self.tau = ident.torque(fit, directory / f"{name}.csv").feedforward.total
        self.ia = np.array([self.model.jnt_qposadr[self.model.joint(n).id] for n in self.robot.actuated_names])
        self.dofs = np.array([self.model.jnt_dofadr[self.model.joint(n).id] for n in self.robot.actuated_names])
        self.dq = dq
        self.reference_energy = self.kinetic_energy(reg, dq, ddq)
        self.kp, self.kd = self.gains(reg, BANDWIDTH)

    def kinetic_energy(self, reg, dq: np.ndarray, ddq: np.ndarray) -> float:
        """Largest kinetic energy along the trajectory (rigid loops: passive motion from ident's closure)."""
        positions = reg.coordinates(self.q[::10])
        gc, c = self.robot.coupling_matrix
        velocities = (reg.loops.motion(positions, dq[::10], ddq[::10])[1] if reg.loops is not None else dq[::10]) @ gc.T
        positions = positions @ gc.T + c
        model, data = self.model, mujoco.MjData(self.model)
        model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
        idx = np.array([model.jnt_qposadr[model.joint(n).id] for n in self.robot.joint_names])
        energy = 0.0
        for qk, vk in zip(positions, velocities):
            data.qpos[idx], data.qvel[idx] = qk, vk
            mujoco.mj_forward(model, data)
            energy = max(energy, float(data.energy[1]))
        return energy

    def gains(self, reg, bandwidth: float) -> tuple[np.ndarray, np.ndarray]:
        """PD gains ``m·ω²``, ``2·m·ω`` (critical damping), ``m`` the diagonal of the actuated
        joints' inertia ``Gᵀ M G`` of the closed mechanism at home (MuJoCo's ``M``, armature in)."""
        model, data = self.model, mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        mujoco.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        idx = np.array([model.jnt_dofadr[model.joint(n).id] for n in self.robot.joint_names])
        gc, _ = self.robot.coupling_matrix
        g = gc @ (reg.loops.motion(reg.coordinates(self.q[:1]), self.dq[:1], self.dq[:1])[0][0]
                  if reg.loops is not None else np.eye(self.robot.dof))
        inertia = np.diag(g.T @ full[np.ix_(idx, idx)] @ g)
        return inertia * bandwidth**2, 2 * inertia * bandwidth

    def simulate(self, impedance: float | None, timeconst: float | None, h: float, integrator: int,
                 ) -> tuple[float, float, float, bool]:
        """Tracking error / amplitude, largest equality violation (m or rad), largest kinetic energy
        / the trajectory's, finite; at step ``h`` (a multiple of the trajectory's step), with the
        equalities' ``solimp`` d = dmin = dmax (width 0.001) and ``solref`` time constant (damping
        ratio 1); ``None``: the file's own."""
        model = self.model
        model.opt.timestep, model.opt.integrator = h, integrator
        model.opt.disableflags |= OFF
        if impedance is not None:
            model.eq_solimp[:, :3] = impedance, impedance, 0.001
        if timeconst is not None:
            model.eq_solref[:] = timeconst, 1.0
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        every = round(h / (self.t[1] - self.t[0]))
        error = violation = energy = 0.0
        for k in range(0, len(self.t) - 1, every):
            error = max(error, float(np.abs(data.qpos[self.ia] - self.q[k]).max()) / self.amplitude)
            data.ctrl[:] = (self.tau[k] + self.kp * (self.q[k] - data.qpos[self.ia])
                            + self.kd * (self.dq[k] - data.qvel[self.dofs]))
            data.qfrc_applied[:] = -model.dof_frictionloss * np.sign(data.qvel)
            mujoco.mj_step(model, data)
            if not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
                return np.inf, np.inf, np.inf, False
            rows = data.efc_type[:data.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
            pos, ids = data.efc_pos[:data.nefc][rows], data.efc_id[:data.nefc][rows]
            violation = max(violation, max((float(np.linalg.norm(pos[ids == e])) for e in set(ids)), default=0.0))
            energy = max(energy, float(data.energy[1]))
        error = max(error, float(np.abs(data.qpos[self.ia] - self.q[-1]).max()) / self.amplitude)
        return error, violation, energy / self.reference_energy, True
