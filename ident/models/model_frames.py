"""Frames that model files name on the robot's bodies: the tool point and the two frames of each
loop closure (with a ball joint's cone), given on the base, a moving joint's link or a fixed
joint's frame and expressed on the moving link that carries them (:mod:`ident.models.model_file`
reads the rest of the file).
"""

from __future__ import annotations

import numpy as np

from ident.files.typed_yaml import Fields
from ident.models.robot import LOOP_EQUATIONS, Cone, Loop, LoopFrame, Tool
from ident.models.spatial import rpy_matrix, snap


def frame_on(body: str, rot: np.ndarray, xyz: np.ndarray, index: dict[str, int],
              fixed: dict[str, tuple[int, np.ndarray, np.ndarray]]) -> LoopFrame | None:
    """A frame ``(rot, xyz)`` given in the frame of ``body`` (``base``, a moving joint's link or a
    fixed joint's frame) as a frame of the moving link (or base) that carries it; ``None`` if
    ``body`` is none of these."""
    if body == "base":
        return LoopFrame(-1, rot, xyz)
    if body in index:
        return LoopFrame(index[body], rot, xyz)
    if body in fixed:
        parent, r0, p0 = fixed[body]
        return LoopFrame(parent, snap(r0 @ rot), r0 @ xyz + p0)
    return None


def read_tool(top: Fields, index: dict[str, int], fixed: dict[str, tuple[int, np.ndarray, np.ndarray]]) -> Tool | None:
    """``tool: {joint: NAME, xyz: [x, y, z]}``: a point in the frame of a moving or fixed joint."""
    sub = top.sub("tool")
    if sub is None:
        return None
    sub.unknown({"joint", "xyz"})
    name = sub.string("joint")
    xyz = np.array(sub.vector("xyz", 3, "m", default=[0.0, 0.0, 0.0]))
    frame = None if name == "base" else frame_on(name, np.eye(3), xyz, index, fixed)
    if frame is None or frame.joint < 0:
        sub.fail(sub.path("joint"), f"{name!r} is not a joint that moves with the robot; expected one of {list(index)}")
    return Tool(frame.joint, tuple(float(v) for v in frame.translation))  # type: ignore[arg-type]


def read_loops(top: Fields, index: dict[str, int], fixed: dict[str, tuple[int, np.ndarray, np.ndarray]]) -> tuple[Loop, ...]:
    """``loops:`` list of ``{name, type, a: {joint, xyz, rpy}, b: {...}}`` (loop closures)."""
    raw = top.data.get("loops")
    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw:
        top.fail("loops", "expected a non-empty list of loop closures {name, type, a, b}")
    loops = []
    for k, item in enumerate(raw):
        f = Fields(item, top.file, f"loops[{k}]")
        f.unknown({"name", "type", "a", "b", "cone"})
        name = f.string("name", default=f"loop{k + 1}")
        kind = f.string("type", choices=tuple(LOOP_EQUATIONS))
        frames = []
        for side in ("a", "b"):
            sub = f.sub(side)
            if sub is None:
                f.fail(f.path(side), "missing; expected {joint: NAME or base, xyz: [x, y, z], rpy: [r, p, y]}")
            assert sub is not None
            sub.unknown({"joint", "xyz", "rpy"})
            body = sub.string("joint")
            xyz = np.array(sub.vector("xyz", 3, "m", default=[0.0, 0.0, 0.0]))
            rot = rpy_matrix(sub.vector("rpy", 3, "rad", default=[0.0, 0.0, 0.0]))
            frame = frame_on(body, rot, xyz, index, fixed)
            if frame is None:
                sub.fail(sub.path("joint"), f"{body!r} is not a joint; expected 'base' or one of {list(index)}")
            frames.append(frame)
        loops.append(Loop(name, kind, frames[0], frames[1], read_cone(f, kind)))
    return tuple(loops)


def read_cone(f: Fields, kind: str) -> Cone | None:
    """``cone: {angle, a: [x, y, z], b: [x, y, z]}`` of a point loop (directions in frames a and
    b, default their z axes), or ``None``."""
    sub = f.sub("cone")
    if sub is None:
        return None
    if kind != "point":
        f.fail(f.path("cone"), f"a cone limits a ball joint: only 'point' loops have one, this one is {kind!r}")
    sub.unknown({"angle", "a", "b"})
    angle = sub.number("angle", "rad", positive=True)
    if angle >= np.pi:
        sub.fail(sub.path("angle"), f"must be < pi rad, got {angle:g}")
    axes = []
    for side in ("a", "b"):
        axis = np.array(sub.vector(side, 3, "", default=[0.0, 0.0, 1.0]))
        if not np.linalg.norm(axis) > 0:
            sub.fail(sub.path(side), "the direction must not be zero")
        axes.append(axis / np.linalg.norm(axis))
    return Cone(angle, axes[0], axes[1])
