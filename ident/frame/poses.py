"""Poses of the robot for identifying the camera frame ``H_c0`` (``ident frame --design N``).

The precision of the linear solution of :mod:`ident.frame.solve` depends on where the marker is shown
to the camera: its covariance is ``S ⊗ (AᵀA)⁻¹`` with ``A = [xc yc zc 1]`` the camera-frame
positions. Teodorescu et al. (2016, §III-B) found random poses a poor choice and proposed pre-defined points
whose condition number is as small as possible. Here ``N`` poses are chosen from candidate
configurations sampled uniformly within the joint position limits, keeping those whose marker
the camera sees (outside every blind box, inside the field of view), by Fedorov-style exchange
on ``cond(A)`` (each pass replaces each chosen pose by the candidate that lowers ``cond`` most,
until a pass changes nothing), from several random starts. ``cond`` needs the camera's pose,
since ``A`` is in camera coordinates: an approximate one (to a few cm and degrees) is enough.

View file (YAML)::

    camera:                  # approximate pose of the camera frame in the robot base frame
      xyz: [-0.6, 0.0, 1.8]  # m
      rpy: [3.1416, 0, 0]    # rad, URDF roll-pitch-yaw; the camera looks along its +z axis
    field_of_view:           # optional: a cone about the camera's +z axis
      half_angle: 0.6        # rad
      near: 0.3              # m, optional (default 0)
      far: 4.0               # m, optional (default: no limit)
    blind:                   # optional: boxes where the camera does not see the marker (base frame)
      - {name: mast, center: [-0.6, 0.0, 1.0], size: [0.1, 0.1, 1.6], rpy: [0, 0, 0]}
    margin: 0.02             # m, keep the marker this far outside every blind box (default 0)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from excitation.environment import Box, load_yaml, read_boxes
from ident.frame.solve import FrameError, design_matrix, frame_cond
from ident.frame.inputs import Marker, marker_positions
from ident.runtime.limits import require_memory
from ident.models.robot import Robot
from ident.models.spatial import rpy_matrix

#: Random starts of the exchange; the best result is kept.
STARTS = 4
#: Most exchange passes per start.
MAX_PASSES = 100
#: Random sets of visible poses whose best ``cond`` the design is compared with.
RANDOM_SETS = 200


@dataclass(frozen=True)
class View:
    """What the camera sees: its approximate pose, field of view (cone) and blind boxes."""

    rotation: NDArray[np.float64]
    position: NDArray[np.float64]
    half_angle: float | None = None
    near: float = 0.0
    far: float | None = None
    blind: tuple[Box, ...] = ()
    margin: float = 0.0

    def camera_points(self, p0: NDArray[np.float64]) -> NDArray[np.float64]:
        """Base-frame points ``(N, 3)`` in the camera frame: ``Pc = H_c0⁻¹ P0``."""
        return (np.asarray(p0) - self.position) @ self.rotation

    def sees(self, p0: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which base-frame points ``(N, 3)`` are in the field of view and outside the blind boxes."""
        p0 = np.asarray(p0, dtype=float)
        pc = self.camera_points(p0)
        distance = np.linalg.norm(pc, axis=1)
        ok = np.all(np.isfinite(p0), axis=1) & (distance >= self.near)
        if self.far is not None:
            ok &= distance <= self.far
        if self.half_angle is not None:
            with np.errstate(invalid="ignore", divide="ignore"):
                ok &= pc[:, 2] >= distance * np.cos(self.half_angle)
        for box in self.blind:
            local = (p0 - box.center) @ box.rotation
            ok &= ~np.all(np.abs(local) <= box.size / 2 + self.margin, axis=1)
        return ok

    def to_dict(self) -> dict:
        """The view as recorded in ``ident.frame_design/1``."""
        return {"camera": {"rotation": self.rotation.tolist(), "xyz": self.position.tolist()},
                "field_of_view": {"half_angle": self.half_angle, "near": self.near, "far": self.far},
                "blind": [{"name": b.name, "center": b.center.tolist(), "size": b.size.tolist(),
                           "rotation": b.rotation.tolist()} for b in self.blind],
                "margin": self.margin}


def load_view(path: str | Path) -> View:
    """Read a view file (schema in the module docstring).

    Raises
    ------
    ident.errors.ModelError
        One-line message naming the file and the field.
    """
    top = load_yaml(path, "view")
    top.unknown({"camera", "field_of_view", "blind", "margin"})
    if not top.has("camera"):
        top.fail("camera", "missing; expected the camera's approximate pose {xyz: [x, y, z], rpy: [r, p, y]} in the "
                           "robot base frame")
    cam = top.sub("camera")
    assert cam is not None
    cam.unknown({"xyz", "rpy"})
    rotation = rpy_matrix(cam.vector("rpy", 3, "rad", default=[0.0, 0.0, 0.0]))
    position = np.array(cam.vector("xyz", 3, "m"))
    fov = top.sub("field_of_view")
    half_angle, near, far = None, 0.0, None
    if fov is not None:
        fov.unknown({"half_angle", "near", "far"})
        half_angle = fov.number("half_angle", "rad", positive=True)
        if half_angle > np.pi:
            fov.fail(fov.path("half_angle"), f"must be at most pi rad, got {half_angle:g}")
        near = fov.number("near", "m", 0.0, minimum=0.0)
        far = fov.optional_number("far", "m", positive=True)
        if far is not None and far <= near:
            fov.fail(fov.path("far"), f"must be greater than near ({near:g} m), got {far:g}")
    return View(rotation, position, half_angle, near, far, read_boxes(top, "blind"),
                top.number("margin", "m", 0.0, minimum=0.0))


@dataclass(frozen=True)
class PoseDesign:
    """Designed poses: joint positions ``q`` ``(N, dof)``, marker positions ``p0`` (base frame)
    and ``pc`` (camera frame, predicted with the view's camera pose), ``cond`` of the linear
    problem; ``random_cond`` and ``random_median_cond`` the best and the median of
    :data:`RANDOM_SETS` random sets of as many visible poses, ``random_p0`` the best set's marker
    positions; ``candidates`` sampled, ``visible`` of them seen by the camera."""

    joints: tuple[str, ...]
    q: NDArray[np.float64]
    p0: NDArray[np.float64]
    pc: NDArray[np.float64]
    cond: float
    random_cond: float
    random_median_cond: float
    random_p0: NDArray[np.float64]
    candidates: int
    visible: int


def _exchange(a: NDArray[np.float64], chosen: NDArray[np.intp]) -> tuple[NDArray[np.intp], float]:
    """Exchange passes on rows ``chosen`` of the candidates' design matrix ``a`` ``(M, 4)``.

    Replacing one chosen row by candidate ``c`` gives the singular values of ``[R; c]``, with
    ``R`` the triangular factor of the other chosen rows: one small SVD per candidate.
    """
    chosen = chosen.copy()
    best = frame_cond(a[chosen][:, :3])
    for _ in range(MAX_PASSES):
        changed = False
        for i in range(len(chosen)):
            others = np.delete(chosen, i)
            r = np.linalg.qr(a[others], mode="r")
            stacked = np.concatenate([np.broadcast_to(r, (len(a), *r.shape)), a[:, None, :]], axis=1)
            sv = np.linalg.svd(stacked, compute_uv=False)
            with np.errstate(divide="ignore"):
                cond = sv[:, 0] / sv[:, -1]
            cond[chosen] = np.inf  # no pose twice
            j = int(np.argmin(cond))
            if cond[j] < best * (1 - 1e-12):
                chosen[i], best, changed = j, float(cond[j]), True
        if not changed:
            break
    return chosen, best


def design_poses(robot: Robot, marker: Marker, view: View, count: int, rng: np.random.Generator,
                 candidates: int = 2000) -> PoseDesign:
    """Choose ``count`` poses that minimise the condition number of the camera-frame problem.

    Parameters
    ----------
    robot, marker
        The robot and the marker point on it.
    view
        Camera pose, field of view and blind boxes.
    count
        Poses wanted (≥ 4).
    rng
        Draws the candidate configurations, the starts and the random comparison sets.
    candidates
        Configurations sampled uniformly within the joint position limits (the model's, or
        ±pi rad / ±0.5 m where it has none).

    Raises
    ------
    FrameError
        ``count`` below 4 or above the visible candidates (the message says how many the
        camera sees and what to change).
    ident.runtime.limits.LimitError
        The candidates do not fit in memory.
    """
    if count < 4:
        raise FrameError(f"--design {count}: need at least 4 poses (H_c0 has 12 unknown elements, 3 per pose)")
    if candidates < count:
        raise FrameError(f"--candidates {candidates}: need at least as many candidates as poses ({count})")
    dof = len(robot.actuated_names)
    # per candidate: its joint values, the marker in both frames, two 4x4 transforms of the
    # forward kinematics at a time and its three rows of the design matrix (12 columns each)
    require_memory("--candidates", candidates, 8 * (dof + 2 * 3 + 2 * 16 + 3 * 12), "the candidate poses")
    bounds = np.array(robot.sampling_bounds()[0], dtype=float)
    q = rng.uniform(bounds[:, 0], bounds[:, 1], (candidates, len(bounds)))
    p0, _ = marker_positions(robot, marker, q)
    visible = np.flatnonzero(view.sees(p0))
    if len(visible) < count:
        raise FrameError(f"the camera sees the marker at {len(visible)} of {candidates} random poses within the joint "
                         f"limits, fewer than the {count} asked for: check the camera's pose and field of view in the "
                         "view file, ask for fewer poses or sample more (--candidates)")
    a = design_matrix(view.camera_points(p0[visible]))
    best, best_cond = None, np.inf
    for _ in range(STARTS):
        chosen, cond = _exchange(a, rng.choice(len(visible), count, replace=False))
        if cond < best_cond:
            best, best_cond = chosen, cond
    assert best is not None
    draws = [rng.choice(len(visible), count, replace=False) for _ in range(RANDOM_SETS)]
    conds = [frame_cond(a[rows, :3]) for rows in draws]
    lucky = visible[draws[int(np.argmin(conds))]]
    rows = visible[best]
    return PoseDesign(robot.actuated_names, q[rows], p0[rows], view.camera_points(p0[rows]), best_cond,
                      min(conds), float(np.median(conds)), p0[lucky], candidates, len(visible))


def design_document(design: PoseDesign, info: dict) -> dict:
    """``ident.frame_design/1``: the poses and how they were chosen; ``info`` adds the sources."""
    poses = [{"q": dict(zip(design.joints, map(float, q))), "p0": p0.tolist(), "pc_predicted": pc.tolist()}
             for q, p0, pc in zip(design.q, design.p0, design.pc)]
    return {"schema": "ident.frame_design/1", "poses": poses, "cond": design.cond,
            "random_cond": design.random_cond, "random_median_cond": design.random_median_cond,
            "random_sets": RANDOM_SETS, "candidates": design.candidates,
            "visible": design.visible, **info}


def poses_csv(design: PoseDesign) -> str:
    """The poses as CSV: ``pose, q_<joint>..., x0, y0, z0, xc_predicted, yc_predicted, zc_predicted``.

    Measure the camera's ``xc, yc, zc`` at each pose and add them as columns: the file is then
    a points file of ``ident frame`` (with ``--model``, or from ``x0, y0, z0``).
    """
    header = ["pose", *(f"q_{j}" for j in design.joints), "x0", "y0", "z0", "xc_predicted", "yc_predicted",
              "zc_predicted"]
    lines = [",".join(header)]
    for k, row in enumerate(np.hstack([design.q, design.p0, design.pc])):
        lines.append(",".join([str(k + 1), *(repr(float(v)) for v in row)]))
    return "\n".join(lines) + "\n"
