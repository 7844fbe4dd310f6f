"""Motor sizing along a motion: ``ident size``.

After Teodorescu et al. 2016, "A fast pick-and-place prototype robot: design and control"
(§II-C, Fig. 3).

From the joint motion and the joint torques of the model (nominal or identified), per axis with
gear ratio ``R`` (the model's ``drive.gear_ratio``, ibid. eq. 2: ``Y theta = R tau_m``):

* motor speed ``w_m = R dq``, motor torque ``tau_m = tau / R`` (``tau`` includes friction,
  rotor inertia and springs when the model has them), mechanical power ``P = tau_m w_m =
  tau dq``;
* their peak (largest magnitude), RMS (thermal) and mean values over the motion.

With a motor datasheet file (:func:`load_motors`), each axis is checked against the constraints
the seed lists:

* ``peak torque``: ``max |tau_m| <= peak_torque`` (otherwise the motion cannot be executed);
* ``speed``: ``max |w_m| <= max_speed``;
* ``torque-speed envelope``: above the nominal speed the available torque falls below the
  nominal torque; modelled as the straight line from ``nominal_torque`` at ``nominal_speed``
  to 0 at ``max_speed``, and every sample faster than ``nominal_speed`` must lie under it; the
  value is the largest share of the available torque used, infinite (``null`` in JSON, with a
  ``note``) when torque is asked at or above ``max_speed``, where the motor has none;
* ``RMS torque``: ``rms(tau_m) <= nominal_torque`` (heating; the motion repeated);
* ``peak power``: ``max |P| <= rated_power`` (the seed's selection from Fig. 3's peak power).

Each check gives its value, its limit and the margin ``1 - value / limit`` (negative: fails).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from ident.errors import ModelError
from ident.files.typed_yaml import Fields
from ident.models.robot import Robot
from ident.dynamics.regressor import Regressor
from ident.models.spatial import INERTIAL_NAMES, from_com

SCHEMA = "ident.sizing/1"
#: Datasheet fields of one axis and their units (motor side).
MOTOR_FIELDS = {"nominal_torque": "N·m", "peak_torque": "N·m", "nominal_speed": "rad/s", "max_speed": "rad/s",
                "rated_power": "W"}


@dataclass(frozen=True)
class Motor:
    """Datasheet values of one axis's motor (SI units, motor side)."""

    nominal_torque: float
    peak_torque: float
    nominal_speed: float
    max_speed: float
    rated_power: float

    def available_torque(self, speed: NDArray[np.float64]) -> NDArray[np.float64]:
        """Torque the motor gives at ``|speed|`` above its nominal speed (module docstring);
        ``peak_torque`` up to the nominal speed."""
        speed = np.abs(speed)
        falling = self.nominal_torque * (self.max_speed - speed) / (self.max_speed - self.nominal_speed)
        return np.where(speed <= self.nominal_speed, self.peak_torque, np.maximum(falling, 0.0))


def load_motors(path: str | Path, joints: Sequence[str]) -> dict[str, Motor]:
    """A motors file: ``motors: {<joint>: {nominal_torque, peak_torque, nominal_speed, max_speed,
    rated_power}}`` (N·m, rad/s, W, motor side), one entry per actuated joint.

    Raises
    ------
    ModelError
        Unreadable file, a missing axis or field, a value that is not a positive number, a
        peak torque below the nominal one or a maximum speed not above the nominal one.
    """
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ModelError(f"{path}: cannot read the motors file ({str(exc).splitlines()[0]})") from None
    top = Fields(data, str(path))
    top.unknown({"motors"})
    raw = top.sub("motors")
    if raw is None:
        top.fail("motors", "missing; expected a mapping {joint: {" + ", ".join(MOTOR_FIELDS) + "}}")
    raw.unknown(set(joints))
    motors = {}
    for joint in joints:
        f = raw.sub(joint)
        if f is None:
            raw.fail(raw.path(joint), f"missing: every actuated joint needs a motor ({list(joints)})")
        f.unknown(set(MOTOR_FIELDS))
        values = {key: f.number(key, unit, positive=True) for key, unit in MOTOR_FIELDS.items()}
        if values["peak_torque"] < values["nominal_torque"]:
            f.fail(f.path("peak_torque"), f"{values['peak_torque']:g} N·m is below the nominal torque "
                                          f"{values['nominal_torque']:g} N·m")
        if values["max_speed"] <= values["nominal_speed"]:
            f.fail(f.path("max_speed"), f"{values['max_speed']:g} rad/s must exceed the nominal speed "
                                        f"{values['nominal_speed']:g} rad/s")
        motors[joint] = Motor(**values)
    return motors


def payload_parameters(regressor: Regressor, joint: str, mass: float, xyz: Sequence[float]) -> NDArray[np.float64]:
    """Standard parameters (regressor column order) of a point mass ``mass`` (kg) at ``xyz`` (m)
    in the link frame of ``joint``: the object held by the tool, added to the model's.

    Raises
    ------
    ValueError
        ``joint`` names no link with a body (unknown or massless), or a mass that is negative.
    """
    if not (np.isfinite(mass) and mass >= 0):
        raise ValueError(f"--payload {mass!r}: the mass (kg) must be a finite number >= 0")
    names = [c.name.rstrip("0123456789") for c in regressor.columns]
    cols = [i for i, c in enumerate(regressor.columns) if c.joint == joint and names[i] in INERTIAL_NAMES]
    if len(cols) != len(INERTIAL_NAMES):
        bodies = sorted({c.joint for c, n in zip(regressor.columns, names) if n == "M"})
        raise ValueError(f"--payload-at {joint}: not a link with a body; choose one of {bodies}")
    delta = np.zeros(len(regressor.columns))
    delta[cols] = from_com(mass, np.asarray(xyz, dtype=float), np.zeros((3, 3)))
    return delta


@dataclass(frozen=True)
class Check:
    """One constraint of one axis: value, limit, margin ``1 - value / limit``; ``note`` says
    why a value is not finite."""

    name: str
    value: float
    limit: float
    note: str = ""

    @property
    def margin(self) -> float:
        """Share of the limit left (negative: violated)."""
        return 1.0 - self.value / self.limit

    @property
    def passed(self) -> bool:
        """Whether the constraint holds."""
        return self.value <= self.limit


@dataclass(frozen=True)
class AxisSizing:
    """Motor-side curves and their statistics for one axis, and its checks (empty without a
    motors file)."""

    joint: str
    gear_ratio: float
    speed: NDArray[np.float64]
    torque: NDArray[np.float64]
    power: NDArray[np.float64]
    checks: tuple[Check, ...] = ()

    def stats(self) -> dict[str, dict[str, float]]:
        """Peak (largest magnitude), RMS and mean of speed, torque and power."""
        return {name: {"peak": float(np.max(np.abs(x))), "rms": float(np.sqrt(np.mean(x**2))), "mean": float(np.mean(x))}
                for name, x in (("speed", self.speed), ("torque", self.torque), ("power", self.power))}

    @property
    def passed(self) -> bool:
        """Whether every check holds."""
        return all(c.passed for c in self.checks)


def envelope_share(motor: Motor, speed: NDArray[np.float64], torque: NDArray[np.float64]) -> tuple[float, str]:
    """The torque-speed envelope as one number: the largest share of the available torque used
    by the samples faster than the nominal speed (0 if there are none); infinite, with a note,
    when a sample asks for torque at or above the maximum speed (no torque available)."""
    fast = np.abs(speed) > motor.nominal_speed
    asked, available = np.abs(torque[fast]), motor.available_torque(speed[fast])
    none = (available <= 0) & (asked > 0)
    if none.any():
        return float("inf"), (f"torque asked at {np.abs(speed[fast][none]).max():.4g} rad/s, at or above max_speed "
                              f"{motor.max_speed:.4g} rad/s, where the motor has none")
    shares = np.divide(asked, available, out=np.zeros_like(asked), where=available > 0)
    return float(np.max(shares, initial=0.0)), ""


def size_axes(robot: Robot, dq: NDArray[np.float64], tau: NDArray[np.float64],
              motors: dict[str, Motor] | None = None) -> tuple[AxisSizing, ...]:
    """Motor-side speed, torque and power of every actuated joint along a motion (velocities
    ``dq`` and joint torques ``tau``, ``(N, dof)`` in the robot's actuated-joint order), checked
    against ``motors`` if given (module docstring)."""
    out = []
    drives = [j.drive for j in robot.joints if j.actuated]
    for k, (name, drive) in enumerate(zip(robot.actuated_names, drives)):
        ratio = drive.gear_ratio
        speed, torque = ratio * dq[:, k], tau[:, k] / ratio
        power = torque * speed
        checks: tuple[Check, ...] = ()
        if motors is not None:
            m = motors[name]
            used, note = envelope_share(m, speed, torque)
            checks = (Check("peak torque", float(np.max(np.abs(torque))), m.peak_torque),
                      Check("speed", float(np.max(np.abs(speed))), m.max_speed),
                      Check("torque-speed envelope", used, 1.0, note),
                      Check("RMS torque", float(np.sqrt(np.mean(torque**2))), m.nominal_torque),
                      Check("peak power", float(np.max(np.abs(power))), m.rated_power))
        out.append(AxisSizing(name, ratio, speed, torque, power, checks))
    return tuple(out)


def sizing_document(axes: Sequence[AxisSizing], extra: dict[str, Any]) -> dict[str, Any]:
    """The ``ident.sizing/1`` document: per axis its gear ratio, statistics and checks."""
    return {
        "schema": SCHEMA,
        "axes": [{"joint": a.joint, "gear_ratio": a.gear_ratio, **a.stats(),
                  "checks": [{"name": c.name, "value": c.value, "limit": c.limit, "margin": c.margin, "pass": c.passed,
                              **({"note": c.note} if c.note else {})} for c in a.checks],
                  **({"pass": a.passed} if a.checks else {})} for a in axes],
        **({"pass": all(a.passed for a in axes)} if any(a.checks for a in axes) else {}),
        **extra,
    }
