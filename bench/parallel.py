"""Benchmark: the Delta's actuated-joint regressor, and ``ident fit`` on a parallel robot.

1. Regressor over N samples of a Delta motion (``datasets/delta``, a platform multisine turned
   into arm angles by inverse kinematics), passive-joint solve included.
   - Ours: ``Regressor.coordinates`` (Newton continued along the motion) and ``Regressor.at``
     (the Jacobians, the two linear solves for ``G`` and the acceleration term, and the projected
     regressor, compiled).
   - Peer, pinocchio in a Python loop, as a script would do it: the same tree built as a
     ``pinocchio.Model`` (joint placements and axes, bodies), per sample: Newton on the three
     ball-joint closures with ``getFrameJacobian`` (warm-started at the previous sample),
     ``G = [1; -J_p^-1 J_a]``, the acceleration term from ``getFrameClassicalAcceleration`` with
     zero joint accelerations, ``computeJointTorqueRegressor`` of the tree, and ``G^T Y_tree``.
   The two are also compared: rigid-body torques with the nominal parameters (relative
   difference printed), an independent check of the closed-chain regressor.
2. ``ident fit`` of a log of the Delta against the same fit of a serial 6-DOF robot (UR5,
   example-robot-data) of the same length, both simulated at 1 kHz (cached in ``build/bench``),
   in child processes with single-threaded BLAS; the target is the Delta within 2x of the UR5.
3. Shared legs (``share:``, seed 001 Table I): per parallel robot, the model with each leg's own
   parameters against the same model with its legs sharing their inertial parameters
   (``datasets/isoglide4_t3r1/model_shared.yaml``; the Delta's and the hexapod's model files
   with ``share: [{legs: [...], terms: [inertia]}]`` appended, their legs being written alike
   already): base parameters (default drive terms, and rigid only), the condition number and
   wall time of ``ident design`` with the same modest settings (``--starts 1 --max-iter 100
   --seed 0``, a first run to compile left out), the condition number of the unshared model's
   design under each model (the same trajectory: what sharing alone changes), and the wall
   time of ``ident fit`` of one simulated log (the unshared model's multisine) with each model.

Run: ``.venv/bin/python bench/parallel.py [--samples N] [--minutes M] [--repeat K] [--part 1 2 3]``. Prints min and
median wall times and ``ratio`` lines (> 1: ident faster, or the Delta fit faster than twice the
serial one's time).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from excitation.files import read_design  # noqa: E402
from ident.dynamics.base import base_parameters  # noqa: E402
from ident.models.model_file import load_model  # noqa: E402
from ident.dynamics.regressor import build_regressor  # noqa: E402
from ident.motion.simulate import platform_multisine, platform_reference  # noqa: E402
from ident.models.spatial import inertia_matrix, skew  # noqa: E402

DELTA = ROOT / "datasets" / "delta" / "model.yaml"
HEXAPOD = ROOT / "datasets" / "hexapod" / "model.yaml"
ISOGLIDE = ROOT / "datasets" / "isoglide4_t3r1"
URDF = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
CACHE = ROOT / "build" / "bench"
BIN = Path(sys.executable).parent
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def pinocchio_tree(robot) -> tuple[pin.Model, list[tuple[int, int]]]:  # noqa: ANN001
    """The robot's tree as a pinocchio model, and per loop the two frame ids to bring together."""
    model = pin.Model()
    ids = []
    for joint in robot.joints:
        parent = 0 if joint.parent < 0 else ids[joint.parent]
        kind = pin.JointModelRevoluteUnaligned if joint.type == "revolute" else pin.JointModelPrismaticUnaligned
        jid = model.addJoint(parent, kind(*joint.axis), pin.SE3(joint.rotation, joint.translation), joint.name)
        p = joint.inertia
        mass = p[9]
        com = p[6:9] / mass if mass > 0 else np.zeros(3)
        i_com = inertia_matrix(p) + mass * skew(com) @ skew(com)
        model.appendBodyToJoint(jid, pin.Inertia(mass, com, i_com), pin.SE3.Identity())
        ids.append(jid)
    frames = []
    for loop in robot.loops:
        pair = []
        for side, frame in (("a", loop.a), ("b", loop.b)):
            parent = 0 if frame.joint < 0 else ids[frame.joint]
            pair.append(model.addFrame(pin.Frame(f"{loop.name}_{side}", parent, 0,
                                                 pin.SE3(frame.rotation, frame.translation), pin.FrameType.OP_FRAME)))
        frames.append((pair[0], pair[1]))
    return model, frames


def peer(model: pin.Model, frames: list[tuple[int, int]], act: list[int], pas: list[int], start: np.ndarray,
         q_a: np.ndarray, dq_a: np.ndarray, ddq_a: np.ndarray) -> np.ndarray:
    """Actuated-joint regressor ``(N, n_a, 10 n)`` by pinocchio in a Python loop (module doc)."""
    data = model.createData()
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    q = start.copy()
    out = np.empty((len(q_a), len(act), 10 * model.nv))
    zero = np.zeros(model.nv)
    for k in range(len(q_a)):
        q[act] = q_a[k]
        for _ in range(20):  # Newton on the ball-joint closures
            pin.forwardKinematics(model, data, q)
            pin.updateFramePlacements(model, data)
            phi = np.concatenate([data.oMf[a].translation - data.oMf[b].translation for a, b in frames])
            if np.abs(phi).max() < 1e-12:
                break
            pin.computeJointJacobians(model, data, q)
            jac = np.vstack([(pin.getFrameJacobian(model, data, a, world) - pin.getFrameJacobian(model, data, b, world))[:3]
                             for a, b in frames])
            q[pas] -= np.linalg.solve(jac[:, pas], phi)
        pin.computeJointJacobians(model, data, q)
        jac = np.vstack([(pin.getFrameJacobian(model, data, a, world) - pin.getFrameJacobian(model, data, b, world))[:3]
                         for a, b in frames])
        g = np.zeros((model.nv, len(act)))
        g[act] = np.eye(len(act))
        g[pas] = -np.linalg.solve(jac[:, pas], jac[:, act])
        dq = g @ dq_a[k]
        pin.forwardKinematics(model, data, q, dq, zero)
        gamma = np.concatenate([pin.getFrameClassicalAcceleration(model, data, a, world).linear
                                - pin.getFrameClassicalAcceleration(model, data, b, world).linear for a, b in frames])
        ddq = g @ ddq_a[k]  # passive rows: -J_p^-1 J_a ddq_a, then the velocity-product term
        ddq[pas] -= np.linalg.solve(jac[:, pas], gamma)
        out[k] = g.T @ pin.computeJointTorqueRegressor(model, data, q, dq, ddq)
    return out


def best(repeat: int, fn):  # noqa: ANN001, ANN201
    """Wall times of ``repeat`` calls and the last result."""
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return np.array(times), result


def regressor_comparison(samples: int, peer_samples: int, repeat: int) -> None:
    """Part 1 of the module docstring."""
    robot = load_model(DELTA)
    reg = build_regressor(robot)
    loops = reg.loops
    pose = platform_multisine(robot, loops, 0.25, 5, np.random.default_rng(0))
    duration = samples / 1000.0
    t = np.arange(samples) / 1000.0
    q, dq, ddq = platform_reference(robot, loops, lambda s: pose.evaluate(s)[0], duration, 1000.0)(t)
    ours_t, y = best(repeat, lambda: reg.at(reg.coordinates(q), dq, ddq))
    model, frames = pinocchio_tree(robot)
    act, pas = list(loops.actuated), list(loops.passive)
    n = min(peer_samples, samples)
    theirs_t, y_peer = best(repeat, lambda: peer(model, frames, act, pas, loops.home, q[:n], dq[:n], ddq[:n]))
    # rigid-body torques with the nominal parameters, through each one's own parameter layout
    rigid = [i for i, c in enumerate(reg.columns) if c.name.rstrip("0123456789") in
             ("XX", "XY", "XZ", "YY", "YZ", "ZZ", "MX", "MY", "MZ", "M")]
    p_rigid = np.zeros(len(reg.columns))
    p_rigid[rigid] = reg.nominal[rigid]
    tau_ours = y[:n] @ p_rigid
    tau_peer = y_peer @ np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)])
    diff = np.abs(tau_ours - tau_peer).max() / np.abs(tau_peer).max()
    per_ours, per_peer = ours_t / samples * 1e6, theirs_t / n * 1e6
    print(f"Delta regressor, {samples} samples (ours) / {n} (pinocchio loop), passive solve included:")
    print(f"  ident: min {per_ours.min():.2f} us/sample, median {np.median(per_ours):.2f}")
    print(f"  pinocchio + numpy in a Python loop: min {per_peer.min():.2f} us/sample, median {np.median(per_peer):.2f}")
    print(f"  rigid-body torques, ident vs pinocchio: largest relative difference {diff:.2e}")
    print(f"Delta regressor: pinocchio loop / ident (medians): ratio {np.median(per_peer) / np.median(per_ours):.2f} "
          f"(target >= 4)")


def log(model: Path, minutes: float, name: str) -> Path:
    """A simulated 1 kHz log of ``model``, written once."""
    path = CACHE / f"parallel_{name}_{int(minutes * 60)}s.mcap"  # not bench/fit.py's UR5 logs
    if not path.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        subprocess.run([str(BIN / "ident"), "simulate", str(model), "--trajectory", "multisine", "--base-frequency", "0.25",
                        "--seed", "1", "--torque-noise", "0.01", "--encoder-counts", "1048576",
                        "--duration", str(minutes * 60), "--out", str(path)], check=True, stdout=subprocess.DEVNULL, env=ENV)
    return path


def fit_comparison(minutes: float, repeat: int) -> None:
    """Part 2 of the module docstring."""
    times = {}
    for name, model in (("delta", DELTA), ("ur5", URDF)):
        path = log(model, minutes, name)
        runs = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            subprocess.run([str(BIN / "ident"), "fit", str(path), "--model", str(model)], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
            runs.append(time.perf_counter() - t0)
        times[name] = np.array(runs)
        print(f"ident fit, {name}, {minutes:g} min at 1 kHz: min {min(runs):.2f} s, median {np.median(runs):.2f} s")
    print(f"ident fit, Delta vs serial 6-DOF (UR5), {minutes:g} min: 2 x UR5 time / Delta time (medians): "
          f"ratio {2 * np.median(times['ur5']) / np.median(times['delta']):.2f} (target >= 1)")


def shared_model(model: Path, name: str) -> Path:
    """``model`` with every leg in one ``share:`` group of inertial parameters (part 3)."""
    path = CACHE / f"{name}_shared.yaml"
    legs = [leg["name"] for leg in yaml.safe_load(model.read_text())["legs"]]
    CACHE.mkdir(parents=True, exist_ok=True)
    path.write_text(model.read_text() + f"\nshare: [{{legs: [{', '.join(legs)}], terms: [inertia]}}]\n")
    return path


def ident(*args: object) -> float:
    """Wall time of one ``ident`` command in a child process (single-threaded BLAS)."""
    t0 = time.perf_counter()
    subprocess.run([str(BIN / "ident"), *map(str, args)], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, env=ENV)
    return time.perf_counter() - t0


def condition(model: Path, design: Path, rate_hz: float = 100.0) -> float:
    """2-norm condition number of ``model``'s base regressor stacked over ``design``'s trajectory
    (``rate_hz`` grid), as ``ident design`` computes it."""
    robot = load_model(model)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    traj, duration = read_design(design)
    y = reg(*traj.evaluate(np.arange(int(duration * rate_hz)) / rate_hz))[..., list(base.independent)]
    sv = np.linalg.svd(y.reshape(-1, base.count), compute_uv=False)
    return float(sv[0] / sv[-1])


def shared_legs(minutes: float, repeat: int) -> None:
    """Part 3 of the module docstring."""
    robots = (("isoglide4", ISOGLIDE / "model.yaml", ISOGLIDE / "model_shared.yaml"),
              ("delta", DELTA, shared_model(DELTA, "delta")), ("hexapod", HEXAPOD, shared_model(HEXAPOD, "hexapod")))
    for name, unshared, shared in robots:
        path = log(unshared, minutes, name)
        figures = {}
        for label, model in (("own legs", unshared), ("shared legs", shared)):
            counts = [base_parameters(build_regressor(load_model(model, *terms)), load_model(model).sampling_bounds()).count
                      for terms in ((), (frozenset(), False))]
            design = CACHE / f"design_{name}_{label.replace(' ', '_')}.json"
            ident("design", model, "--starts", 1, "--max-iter", 100, "--seed", 0, "--out", design, "--force")  # compiles
            design_t = [ident("design", model, "--starts", 1, "--max-iter", 100, "--seed", 0, "--out", design, "--force")
                        for _ in range(repeat)]
            cond = json.loads(design.read_text())["cond"]
            fit_t = [ident("fit", path, "--model", model) for _ in range(repeat)]
            own = CACHE / f"design_{name}_own_legs.json"
            print(f"{name}, {label}: {counts[0]} base parameters ({counts[1]} rigid only); design cond {cond:.1f}, "
                  f"{min(design_t):.1f} s min, {np.median(design_t):.1f} s median; cond of the own-legs design "
                  f"{condition(model, own):.1f}; fit of {minutes:g} min: {min(fit_t):.2f} s min, "
                  f"{np.median(fit_t):.2f} s median")
            figures[label] = (counts[0], cond, float(np.median(fit_t)))
        (n_own, cond_own, fit_own), (n_shared, cond_shared, fit_shared) = figures["own legs"], figures["shared legs"]
        print(f"{name}, shared legs against own legs: base parameters own / shared: ratio {n_own / n_shared:.2f}; "
              f"design cond own / shared: ratio {cond_own / cond_shared:.2f}; "
              f"fit time own / shared (medians): ratio {fit_own / fit_shared:.2f}")


def main() -> None:
    """Run the parts asked for (all by default)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=100_000, help="samples of our regressor run (default 1e5)")
    parser.add_argument("--peer-samples", type=int, default=5_000, help="samples of the pinocchio loop (per-sample cost)")
    parser.add_argument("--minutes", type=float, default=60.0, help="length of the logs fitted (default 60)")
    parser.add_argument("--repeat", type=int, default=3, help="timings of each (min and median printed)")
    parser.add_argument("--shared-minutes", type=float, default=2.0, help="length of part 3's logs (default 2)")
    parser.add_argument("--part", type=int, nargs="+", choices=(1, 2, 3), default=[1, 2, 3], help="parts to run")
    args = parser.parse_args()
    if 1 in args.part:
        regressor_comparison(args.samples, args.peer_samples, args.repeat)
    if 2 in args.part:
        fit_comparison(args.minutes, args.repeat)
    if 3 in args.part:
        shared_legs(args.shared_minutes, args.repeat)


if __name__ == "__main__":
    main()
