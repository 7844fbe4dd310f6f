"""Inputs of ``ident frame``: point files, camera files, the marker on the robot, a joint log.

* A **points file** (CSV with a header) pairs a marker's positions: ``x0, y0, z0`` in the robot
  base frame, or ``q_<joint>`` per actuated joint (the robot frame position then comes from the
  model's forward kinematics, :func:`marker_positions`), and ``xc, yc, zc`` in the camera frame;
  m (rad for revolute joints). Other columns are ignored.
* A **camera file** (CSV) holds ``t, xc, yc, zc``: the camera's samples of the marker, time
  stamps in seconds on the same clock as the joint log they are matched with
  (:func:`match_log`).
* The **marker** is a point fixed to a link, ``JOINT:x,y,z`` (m, in the link frame of that
  joint) or ``JOINT`` (its origin); by default the model's tool point.

Every problem is a one-line :class:`ident.frame.solve.FrameError` naming the file, the column and the
row (file line) where it was found.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as cs
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ident.dynamics.closure import loop_system, tree_frames
from ident.frame.solve import FrameError
from ident.logs.cleaning import listing
from ident.models.robot import Robot

#: Camera-frame columns of points and camera files.
CAMERA_COLUMNS = ("xc", "yc", "zc")
#: Robot-frame columns of a points file.
ROBOT_COLUMNS = ("x0", "y0", "z0")


@dataclass(frozen=True)
class Marker:
    """A point ``xyz`` (m) in the link frame of joint ``joint`` (index into ``robot.joints``)."""

    joint: int
    name: str
    xyz: tuple[float, float, float]

    def to_dict(self) -> dict:
        """``{"joint": name, "xyz": [x, y, z]}``."""
        return {"joint": self.name, "xyz": list(self.xyz)}


def parse_marker(text: str | None, robot: Robot, option: str = "--marker") -> Marker:
    """``JOINT:x,y,z`` or ``JOINT`` to a :class:`Marker`; ``None``: the model's tool point.

    Raises
    ------
    FrameError
        Unknown joint, or not three finite numbers.
    """
    names = robot.joint_names
    if text is None:
        from ident.dynamics.kinematics import tool_point  # the tool point as ident design defines it

        tool = tool_point(robot)
        return Marker(tool.joint, names[tool.joint], tuple(float(v) for v in tool.point))  # type: ignore[arg-type]
    joint, _, point = text.partition(":")
    joint = joint.strip()
    if joint not in names:
        raise FrameError(f"{option} {text!r}: {joint!r} is not a joint of the model; joints are {listing(names)}")
    xyz = (0.0, 0.0, 0.0)
    if point.strip():
        try:
            values = [float(v) for v in point.split(",")]
        except ValueError:
            values = []
        if len(values) != 3 or not np.all(np.isfinite(values)):
            raise FrameError(f"{option} {text!r}: expected JOINT:x,y,z with three numbers in m (the point in the "
                             "joint's link frame)")
        xyz = (values[0], values[1], values[2])
    return Marker(names.index(joint), joint, xyz)


def marker_function(robot: Robot, marker: Marker) -> cs.Function:
    """``Function(q_free) -> p0 (3,)``: the marker in the base frame from the free coordinates
    (:attr:`ident.models.robot.Robot.free_names`; linear couplings resolved)."""
    q = cs.SX.sym("q", len(robot.free_names))
    g, c = robot.coupling_matrix
    rot, pos = tree_frames(robot, cs.mtimes(cs.SX(g), q) + cs.SX(c))[marker.joint]
    return cs.Function("marker", [q], [pos + cs.mtimes(rot, cs.SX(np.asarray(marker.xyz)))])


def marker_positions(robot: Robot, marker: Marker, q: NDArray[np.float64], motion: bool = False
                     ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The marker in the base frame at actuated positions ``q`` ``(N, dof)``, and which of them
    the mechanism reaches (all of them without loops).

    For a mechanism with loops the passive joints are solved first: along a ``motion`` (a log)
    each sample from the one before, otherwise each configuration from the reference one; the
    rows it cannot reach come back as NaN (``motion`` raises instead).

    Raises
    ------
    ident.dynamics.closure.LoopError
        ``motion`` and a sample where the loops do not close.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    ok = np.ones(len(q), bool)
    q_free = q
    if robot.loops:
        loops = loop_system(robot)
        if motion:
            q_free = loops.positions(q)
        else:
            q_free, ok = loops.feasible(q)
    if not len(q):
        return np.zeros((0, 3)), ok
    p0 = np.array(marker_function(robot, marker).map(len(q))(q_free.T)).T
    p0[~ok] = np.nan
    return p0, ok


def _read_table(path: Path, columns: list[str], what: str, hint: str) -> NDArray[np.float64]:
    """The named columns of a CSV file as floats, ``(N, len(columns))``."""
    try:
        table = pd.read_csv(path, skipinitialspace=True, dtype=str, keep_default_na=False)
    except FileNotFoundError:
        raise FrameError(f"{path}: no such {what}") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, ValueError) as exc:
        raise FrameError(f"{path}: not a readable CSV {what}: {str(exc).splitlines()[0]}") from None
    present = [str(c).strip() for c in table.columns]
    table.columns = present
    missing = [c for c in columns if c not in present]
    if missing:
        raise FrameError(f"{path}: {what} lacks column(s) {listing(missing)} ({hint}); columns present: {listing(present)}")
    values = np.empty((len(table), len(columns)))
    for k, column in enumerate(columns):
        text = table[column].str.strip()
        numbers = pd.to_numeric(text, errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(numbers))
        if len(bad):
            row = int(bad[0])
            raise FrameError(f"{path}: column {column!r}, line {row + 2}: {text.iloc[row]!r} is not a finite number "
                             f"({len(bad)} such entries in the column); every entry of {listing(columns)} must be one")
        values[:, k] = numbers
    return values


def read_points(path: str | Path, joints: tuple[str, ...] | None = None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A points file: ``(robot side, pc)``. The robot side is ``x0, y0, z0`` ``(N, 3)``, or with
    ``joints`` the columns ``q_<joint>`` ``(N, len(joints))``.

    Raises
    ------
    FrameError
        Missing columns, or an entry that is not a finite number (named with its line).
    """
    robot_cols = list(ROBOT_COLUMNS) if joints is None else [f"q_{j}" for j in joints]
    hint = ("robot-frame positions x0,y0,z0 and camera-frame positions xc,yc,zc, m" if joints is None else
            "joint positions q_<joint> of every actuated joint and camera-frame positions xc,yc,zc")
    values = _read_table(Path(path), robot_cols + list(CAMERA_COLUMNS), "points file", hint)
    return values[:, : len(robot_cols)], values[:, len(robot_cols):]


def read_camera(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A camera file: time stamps ``(N,)`` s and positions ``(N, 3)`` m in the camera frame.

    Raises
    ------
    FrameError
        Missing columns, entries that are not numbers, or time stamps that repeat or go back.
    """
    values = _read_table(Path(path), ["t", *CAMERA_COLUMNS], "camera file",
                         "time stamps t in s, on the joint log's clock, and positions xc,yc,zc in m")
    t = values[:, 0]
    back = np.flatnonzero(np.diff(t) <= 0)
    if len(back):
        raise FrameError(f"{path}: column 't', line {int(back[0]) + 3}: time stamps must increase "
                         f"({t[back[0] + 1]!r} after {t[back[0]]!r})")
    return t, values[:, 1:]


def match_log(log_t: NDArray[np.float64], log_q: NDArray[np.float64], camera_t: NDArray[np.float64],
              camera: str = "the camera file", log: str = "the log") -> NDArray[np.float64]:
    """Joint positions at the camera's time stamps, linearly interpolated in the log.

    Raises
    ------
    FrameError
        A camera time stamp lies outside the log's time span (no extrapolation).
    """
    t0, t1 = float(log_t[0]), float(log_t[-1])
    outside = np.flatnonzero((camera_t < t0) | (camera_t > t1))
    if len(outside):
        k = int(outside[0])
        raise FrameError(f"{camera}: {len(outside)} of {len(camera_t)} camera samples lie outside the time span of "
                         f"{log} ({t0:.6f} to {t1:.6f} s), the first at t = {camera_t[k]:.6f} s (line {k + 2}); "
                         "both must be stamped on one clock: trim the camera file or give the log that covers it")
    return np.column_stack([np.interp(camera_t, log_t, log_q[:, j]) for j in range(log_q.shape[1])])
