"""``ident frame`` as a function (``ident.camera_frame``): which inputs go together, then the frame or the pose design.

The frame ``H_c0`` is fitted from point pairs (a CSV of robot-frame and camera positions, or of
joint positions through a model's forward kinematics), or from a joint log matched by time with
camera samples; with ``design`` the poses to measure are chosen instead (:mod:`ident.frame.poses`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ident.dynamics.describe import file_sha256
from ident.files.command_outputs import check_command_outputs, write_output
from ident.files.outputs import json_text
from ident.frame.inputs import marker_positions, match_log, parse_marker, read_camera, read_points
from ident.frame.poses import PoseDesign, design_document, design_poses, load_view, poses_csv
from ident.frame.solve import FrameError, fit_frame
from ident.logs import read_log
from ident.models.model_file import load_model, model_inputs
from ident.runtime.progress import Status, quiet


@dataclass(frozen=True)
class FrameRun:
    """The frame fitted from point pairs (``ident frame``): its ``ident.frame/1`` document."""

    document: dict[str, Any]
    notes: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """The ``ident.frame/1`` document: both solutions with their σ, residuals and inputs."""
        return self.document


@dataclass(frozen=True)
class FrameDesignRun:
    """Poses chosen for measuring the frame (``ident frame --design N``)."""

    design: PoseDesign
    count: int
    document: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The ``ident.frame_design/1`` document (``--out poses.json``)."""
        return self.document

    def to_csv(self) -> str:
        """The poses as ``--out poses.csv`` writes them."""
        return poses_csv(self.design)


def check_inputs(points: Path | None, out: Path | None, model: Path | None, marker: str | None, log: Path | None,
                 camera: Path | None, design: int | None, view: Path | None) -> None:
    """Refuse, before any work, inputs of ``ident frame`` that do not go together.

    Raises
    ------
    FrameError
        Measurements with ``design``, ``design`` without a model and a view or with an output that
        is neither CSV nor JSON, no point pairs or two sources of them, a log without camera
        samples or a model, a view without ``design``, a marker without a model.
    """
    sources = {"POINTS.csv": points, "--log": log}
    given = [k for k, v in sources.items() if v is not None]
    if design is not None:
        given = [k for k, v in {**sources, "--camera": camera}.items() if v is not None]
        if given:
            raise FrameError(f"--design chooses poses and reads no measurements; drop {', '.join(given)}")
        if model is None or view is None:
            raise FrameError("--design needs --model MODEL and --view VIEW.yaml (the camera's approximate pose)")
        if out is not None and out.suffix.lower() not in (".csv", ".json"):
            raise FrameError(f"--out {out}: with --design use a .csv or .json file name")
    elif len(given) != 1:
        raise FrameError("give the point pairs: POINTS.csv, or --log LOG with --camera CAMERA.csv" if not given
                         else "give POINTS.csv or --log, not both")
    elif (log is None) != (camera is None):
        raise FrameError("--log and --camera go together: the camera's samples are matched with the log by time stamp")
    elif log is not None and model is None:
        raise FrameError("--log needs --model MODEL: the marker's robot-frame positions come from its forward kinematics")
    if view is not None and design is None:
        raise FrameError("--view is for --design")
    if marker is not None and model is None:
        raise FrameError("--marker needs --model MODEL")


def _path(value: str | Path | None) -> Path | None:
    return None if value is None else Path(value)


def camera_frame(points: str | Path | None = None, *, out: str | Path | None = None, model: str | Path | None = None,
                 marker: str | None = None, log: str | Path | None = None, camera: str | Path | None = None,
                 topic: str = "/joint_states", design: int | None = None, view: str | Path | None = None,
                 candidates: int = 2000, seed: int = 0, force: bool = False,
                 status: Status = quiet) -> FrameRun | FrameDesignRun:
    """Identify the camera-to-robot frame ``H_c0`` (``P0 = H_c0 Pc``), or design the poses (``ident frame``).

    Parameters
    ----------
    points
        Point pairs: ``x0,y0,z0`` (or ``q_<joint>`` per actuated joint, with ``model``) and ``xc,yc,zc``.
    out, force
        Write the ``ident.frame/1`` result; with ``design`` the poses (``.csv``, or ``.json``).
    model, marker
        Model whose forward kinematics gives the marker's robot-frame positions; the marker,
        ``JOINT:x,y,z`` or ``JOINT`` (default: the model's tool point).
    log, camera, topic
        A joint log with camera samples ``t,xc,yc,zc`` matched to it by time stamp.
    design, view, candidates, seed
        Choose ``design`` poses within the joint limits that the camera (``view`` file) sees,
        among ``candidates`` random configurations; seed of the random draws.
    status
        Shown while the poses are chosen.

    Raises
    ------
    FrameError, ValueError, ModelError, OSError
        Inputs that do not go together or cannot be used, in one line.
    """
    points, out, model, log, camera, view = map(_path, (points, out, model, log, camera, view))
    check_inputs(points, out, model, marker, log, camera, design, view)
    check_command_outputs([out], [points, log, camera, view, *(model_inputs(model) if model else ())], force)
    if design is not None:
        return _design(model, view, marker, design, candidates, seed, out, force, status)  # type: ignore[arg-type]
    inputs: dict[str, Any] = {"points": None if points is None else str(points), "log": None if log is None else str(log),
                              "camera": None if camera is None else str(camera), "model": None, "marker": None}
    notes: tuple[str, ...] = ()
    if model is None:
        p0, pc = read_points(points)  # type: ignore[arg-type]
    else:
        robot = load_model(model)
        spot = parse_marker(marker, robot)
        inputs.update(model={"path": str(model), "sha256": file_sha256(model)}, marker=spot.to_dict())
        if log is None:
            q, pc = read_points(points, robot.actuated_names)  # type: ignore[arg-type]
            p0, ok = marker_positions(robot, spot, q)
            if not ok.all():
                raise FrameError(f"{points}: the mechanism's loops do not close at the joint positions of line(s) "
                                 f"{', '.join(str(k + 2) for k in np.flatnonzero(~ok)[:10])}; check the q_ columns")
        else:
            joints = read_log(log, robot.actuated_names, topic)
            t, pc = read_camera(camera)  # type: ignore[arg-type]
            q = match_log(joints.t, joints.q, t, str(camera), str(log))
            p0, _ = marker_positions(robot, spot, q, motion=True)
            notes = tuple(joints.notes)
            inputs.update(topic=topic, log_notes=list(notes))
    doc = fit_frame(p0, pc, np.random.default_rng(seed)).to_dict(inputs)
    if out is not None:
        write_output(out, json_text(doc), force)
    return FrameRun(doc, notes)


def _design(model: Path, view_file: Path, marker: str | None, count: int, candidates: int, seed: int,
            out: Path | None, force: bool, status: Status) -> FrameDesignRun:
    """``ident frame --design N``: choose the poses, write them as CSV or JSON."""
    robot = load_model(model)
    spot = parse_marker(marker, robot)
    view = load_view(view_file)
    with status(f"choosing {count} poses among {candidates} candidates"):
        result = design_poses(robot, spot, view, count, np.random.default_rng(seed), candidates)
    doc = design_document(result, {
        "model": {"path": str(model), "sha256": file_sha256(model)}, "marker": spot.to_dict(),
        "view": {"path": str(view_file), **view.to_dict()}, "seed": seed})
    run = FrameDesignRun(result, count, doc)
    if out is not None:
        write_output(out, run.to_csv() if out.suffix.lower() == ".csv" else json_text(doc), force)
    return run
