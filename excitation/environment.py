"""Obstacle and limit files of ``ident design``.

Obstacles (YAML)::

    boxes:
      - name: table
        center: [0.6, 0.0, 0.0]   # m, robot base frame
        size: [0.5, 0.8, 0.5]     # m, full edge lengths
        rpy: [0.0, 0.0, 0.0]      # rad, optional orientation
    floor: 0.0                    # optional: z of a floor plane in the base frame
    margin: 0.05                  # m, minimum clearance to the boxes and the floor
    self_margin: 0.0              # m, minimum clearance between the robot's own links
    self_collision: true          # optional; default: only if every link has collision shapes

Limits (YAML), overriding the model's per joint or for all joints::

    default: {velocity: 2.0, acceleration: 8.0}
    joints:
      shoulder_pan_joint: {position: [-2.8, 2.8], torque: 150.0}
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ident.errors import IdentWarning, ModelError
from ident.files.typed_yaml import Fields, read_yaml
from ident.models.robot import Robot
from ident.models.model_file import is_file
from ident.models.spatial import rpy_matrix


@dataclass(frozen=True)
class Box:
    """An obstacle box: centre and full edge lengths (m), orientation in the base frame."""

    name: str
    center: NDArray[np.float64]
    size: NDArray[np.float64]
    rotation: NDArray[np.float64]


@dataclass(frozen=True)
class Environment:
    """Obstacles around the robot."""

    boxes: tuple[Box, ...] = ()
    floor: float | None = None
    margin: float = 0.05
    self_margin: float = 0.0
    #: Constrain the clearance between links; ``None``: only when every link declares its
    #: collision shapes (the default capsules are a guess that can make a request infeasible).
    self_collision: bool | None = None


def load_yaml(path: str | Path, what: str) -> Fields:
    """The top level of a YAML ``what`` file (an empty one reads as no fields, with an
    :class:`ident.errors.IdentWarning`: a file given on purpose is rarely empty)."""
    file = str(path)
    if not is_file(file):
        raise ModelError(f"{file}: no such {what} file")
    data = read_yaml(file)
    if data is None:
        warnings.warn(f"{file}: the {what} file is empty, so it changes nothing; check that it is the file meant",
                      IdentWarning, stacklevel=2)
    return Fields({} if data is None else data, file)


def read_boxes(top: Fields, key: str) -> tuple[Box, ...]:
    """The list of boxes ``{name, center, size, rpy}`` under ``key`` (none if absent)."""
    raw = top.data.get(key) or []
    if not isinstance(raw, list):
        top.fail(key, "expected a list of boxes {name, center, size, rpy}")
    boxes = []
    for k, item in enumerate(raw):
        f = Fields(item, top.file, f"{key}[{k}]")
        f.unknown({"name", "center", "size", "rpy"})
        size = np.array(f.vector("size", 3, "m"))
        if np.any(size <= 0):
            f.fail(f.path("size"), f"edge lengths must be > 0 m, got {size.tolist()}")
        boxes.append(Box(f.string("name", default=f"box{k + 1}"), np.array(f.vector("center", 3, "m")), size,
                         rpy_matrix(f.vector("rpy", 3, "rad", default=[0.0, 0.0, 0.0]))))
    return tuple(boxes)


def load_environment(path: str | Path) -> Environment:
    """Read an obstacle file (schema in the module docstring).

    Raises
    ------
    ident.errors.ModelError
        One-line message naming the file and the field.
    """
    top = load_yaml(path, "obstacle")
    top.unknown({"boxes", "floor", "margin", "self_margin", "self_collision"})
    boxes = read_boxes(top, "boxes")
    floor = top.number("floor", "m") if top.has("floor") else None
    own = top.data.get("self_collision")
    if own is not None and not isinstance(own, bool):
        top.fail("self_collision", f"expected true or false, got {own!r}")
    return Environment(boxes, floor, top.number("margin", "m", 0.05, minimum=0.0),
                       top.number("self_margin", "m", 0.0, minimum=0.0), own)


def apply_limits(robot: Robot, path: str | Path) -> Robot:
    """A copy of ``robot`` with the limits of a limit file (schema in the module docstring)."""
    top = load_yaml(path, "limits")
    top.unknown({"default", "joints"})
    default = top.sub("default")
    joints_f = top.sub("joints")
    names = set(robot.actuated_names)
    if joints_f is not None:
        for name in joints_f.data:
            if str(name) not in names:
                joints_f.fail(joints_f.path(str(name)), f"no actuated joint of that name; joints are {sorted(names)}")
    out = []
    for joint in robot.joints:
        lim = joint.limits
        for f in (default, joints_f.sub(joint.name) if joints_f is not None and joint.actuated else None):
            if f is None or not joint.actuated:
                continue
            f.unknown({"position", "velocity", "acceleration", "torque"})
            changes = {}
            if f.has("position"):
                lo, hi = f.vector("position", 2, "rad or m")
                if not lo < hi:
                    f.fail(f.path("position"), f"expected [lower, upper] with lower < upper, got [{lo:g}, {hi:g}]")
                changes["position"] = (lo, hi)
            for key in ("velocity", "acceleration", "torque"):
                if f.has(key):
                    changes[key] = f.number(key, "SI units", positive=True)
            lim = dataclasses.replace(lim, **changes)
        out.append(dataclasses.replace(joint, limits=lim))
    return dataclasses.replace(robot, joints=tuple(out))
