"""Machine-readable description of a model: joints, standard and base parameters.

:func:`describe_model` builds the ``ident.model/1`` document that ``ident model --json``
writes and that the command's tables are rendered from.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from ident.dynamics.base import BaseParameters
from ident.models.robot import Robot
from ident.dynamics.regressor import Regressor

SCHEMA = "ident.model/1"


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes, read in blocks (identifies a model or a log)."""
    with open(path, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def describe_model(robot: Robot, regressor: Regressor, base: BaseParameters, settings: dict[str, Any]) -> dict[str, Any]:
    """The ``ident.model/1`` document.

    Parameters
    ----------
    robot, regressor, base
        The model, its regressor and its base parameters.
    settings
        How the base parameters were computed (samples, seed, rtol, drive terms).
    """
    g, c = robot.coupling_matrix
    joints = []
    for k, joint in enumerate(robot.joints):
        lim = joint.limits
        entry: dict[str, Any] = {
            "index": k + 1,
            "name": joint.name,
            "type": joint.type,
            "antecedent": robot.joints[joint.parent].name if joint.parent >= 0 else "base",
            "actuated": joint.actuated,
            "limits": {
                "position": list(lim.position) if lim.position else None,
                "velocity": lim.velocity,
                "acceleration": lim.acceleration,
                "torque": lim.torque,
            },
            "gear_ratio": joint.drive.gear_ratio,
            "torque_constant": joint.drive.torque_constant,
            "rotor_inertia": joint.drive.model_rotor_inertia,
            "friction": sorted(joint.friction.terms),
            "spring": None if joint.spring is None else {"stiffness": joint.spring.stiffness, "rest": joint.spring.rest},
            "passive": not joint.actuated,
        }
        if "stribeck" in joint.friction.terms:  # speed None: 'auto', chosen by ident fit
            entry["stribeck"] = {"speed": joint.friction.stribeck_speed, "exponent": joint.friction.stribeck_exponent}
        if joint.compensator is not None:
            entry["compensator"] = {"mass": joint.compensator}
        if joint.coupling is not None:
            entry["coupled"] = {
                "to": {name: float(g[k, i]) for i, name in enumerate(robot.free_names) if g[k, i] != 0},
                "offset": float(c[k]),
            }
        if robot.loops:
            entry["home"] = joint.home
        joints.append(entry)
    name_of = {-1: "base", **{k: j.name for k, j in enumerate(robot.joints)}}
    loops = [
        {"name": loop.name, "type": loop.kind, "equations": loop.equations,
         **{side: {"joint": name_of[f.joint], "xyz": [float(x) for x in f.translation],
                   "rotation": np.asarray(f.rotation, dtype=float).tolist()} for side, f in (("a", loop.a), ("b", loop.b))},
         **({} if loop.cone is None else {"cone": {"angle": loop.cone.angle, "a": loop.cone.axis_a.tolist(),
                                                   "b": loop.cone.axis_b.tolist()}})}
        for loop in robot.loops
    ]
    nominal_beta = base.nominal_beta(regressor.nominal)
    source = robot.source
    return {
        "schema": SCHEMA,
        "model": {
            "name": robot.name,
            "path": source,
            "sha256": file_sha256(source) if source and Path(source).is_file() else None,
            "gravity": [float(x) for x in robot.gravity],
        },
        "joints": joints,
        "loops": loops,
        "degrees_of_freedom": robot.dof,
        "standard": [{"name": c.name, "nominal": c.nominal, "unit": c.unit, **({"shared_with": list(c.also)} if c.also else {})}
                     for c in regressor.columns],
        "base": [
            {"name": name, "expression": base.expression(i), "nominal": float(nominal_beta[i]), "unit": base.units[i]}
            for i, name in enumerate(base.names)
        ],
        "unidentifiable": list(base.unidentifiable),
        "settings": settings,
    }
