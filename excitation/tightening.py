"""Limits tightened by the violations the fine grid found, before a start is solved again
(:meth:`excitation.design.Designer._run_start`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from excitation.problem import Bounds
from excitation.results import Margins
from excitation.solver import FEASIBILITY_TOL


def tighten(bounds: Bounds, scales: Bounds, margins: Margins, obstacles: list[str]) -> None:
    """Shrink the limits whose fine-grid margin is negative by 1.5 times the violation plus
    :data:`~excitation.solver.FEASIBILITY_TOL` in the row's unit (what a kept iterate may violate
    its rows by: a share of the limit, or metres of clearance); ``obstacles``: the names in the
    order of ``bounds.clearance``."""
    unit = {"position": float(np.min(scales.qhi - scales.qlo) / 2), "velocity": float(np.min(scales.velocity)),
            "acceleration": float(np.min(scales.acceleration)), "tool speed": scales.tool_speed or 1.0}
    finite = scales.torque[np.isfinite(scales.torque)]
    unit["torque"] = float(finite.min()) if len(finite) else 1.0
    unit["passive position"] = float(np.min(scales.passive_hi - scales.passive_lo, initial=2.0) / 2)
    unit["cone"] = float(np.min(np.arccos(1 - scales.cone), initial=1.0))
    for name, value in margins.values.items():
        if value >= 0:
            continue
        v = 1.5 * -value + FEASIBILITY_TOL * unit.get(name, 1.0)
        if name == "position":
            bounds.qlo, bounds.qhi = _shrink(bounds.qlo, bounds.qhi, v, scales.qhi - scales.qlo)
        elif name == "passive position":
            bounds.passive_lo, bounds.passive_hi = _shrink(bounds.passive_lo, bounds.passive_hi, v,
                                                           scales.passive_hi - scales.passive_lo)
        elif name == "cone":  # v in rad: narrow every cone's angle by it
            largest = np.arccos(1 - bounds.cone)
            bounds.cone = 1 - np.cos(np.maximum(largest - v, 1e-3 * np.arccos(1 - scales.cone)))
        elif name == "singularity":
            bounds.singularity = min(bounds.singularity + v, 0.99)
        elif name == "velocity":
            bounds.velocity = np.maximum(bounds.velocity - v, 1e-3 * bounds.velocity)
        elif name == "acceleration":
            bounds.acceleration = np.maximum(bounds.acceleration - v, 1e-3 * bounds.acceleration)
        elif name == "torque":
            bounds.torque = np.maximum(bounds.torque - v, 1e-3 * bounds.torque)
        elif name == "tool speed" and bounds.tool_speed is not None:
            bounds.tool_speed = max(bounds.tool_speed - v, 1e-3)
        elif name == "self-collision":
            bounds.self_clearance += v
        elif name.startswith("clearance "):
            bounds.clearance[obstacles.index(name[len("clearance ") :])] += v


def _shrink(lo: NDArray[np.float64], hi: NDArray[np.float64], by: float,
            span: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A position range ``[lo, hi]`` narrowed by ``by`` on each side, keeping at least 1e-3 of ``span``."""
    mid, half = (hi + lo) / 2, (hi - lo) / 2
    half = np.maximum(half - by, 1e-3 * span / 2)
    return mid - half, mid + half
