"""Figures (matplotlib, rendered off-screen, written atomically in the format their name says)."""

from __future__ import annotations

import datetime
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np
from numpy.typing import NDArray

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ident.files.figures import save_figure  # noqa: E402

if TYPE_CHECKING:  # the renderers take the results as data: no import of the stages that make them
    from ident.use.sizing import AxisSizing, Motor
    from ident.use.validate import Validation


def _save(fig: Figure, path: str | Path, force: bool, dpi: int) -> Path:
    """Lay out ``fig`` and write it in the format of ``path``'s extension (:mod:`ident.files.figures`)."""
    fig.tight_layout()
    return save_figure(fig, path, force, dpi)


def plot_validation(val: Validation, path: str | Path, force: bool = False) -> Path:
    """Measured and predicted torque per joint, with the error (as the validation figures of the
    papers cited in :mod:`ident.use.feedforward`)."""
    dof = len(val.joints)
    fig, axes = plt.subplots(dof, 1, figsize=(10, 1.9 * dof + 0.8), sharex=True, squeeze=False)
    metrics = val.per_joint()
    t = val.t - val.t[0]
    for j, (ax, name) in enumerate(zip(axes[:, 0], val.joints)):
        ax.plot(t, val.measured[:, j], color="black", lw=1.0, label="measured (filtered)")
        ax.plot(t, val.predicted[:, j], color="tab:red", lw=1.0, ls="--", label="predicted")
        ax.plot(t, val.measured[:, j] - val.predicted[:, j], color="tab:blue", lw=0.6, alpha=0.7, label="error")
        ax.set_ylabel(f"{name}\nN·m", fontsize=8)
        ax.text(0.995, 0.95, f"rel. err {metrics[name]['relative_error_percent']:.2f} %", transform=ax.transAxes,
                ha="right", va="top", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper left", fontsize=8, ncol=3)
    axes[0, 0].set_title(f"Validation on {Path(val.log).name}: relative error {val.relative_error_percent:.2f} %", fontsize=10)
    axes[-1, 0].set_xlabel("time (s)")
    return _save(fig, path, force, 110)


def plot_sizing(t: NDArray[np.float64], axes: Sequence[AxisSizing], motors: dict[str, Motor] | None, path: str | Path,
                force: bool = False) -> Path:
    """Per axis, motor speed, torque and power over normalised time, and torque against speed,
    with the datasheet limits (Teodorescu et al. 2016, "A fast pick-and-place prototype robot", Fig. 3, plus the torque-speed plane)."""
    n = len(axes)
    fig, grid = plt.subplots(n, 4, figsize=(15, 2.6 * n + 0.6), squeeze=False)
    u = (t - t[0]) / max(t[-1] - t[0], 1e-300)
    for row, axis in zip(grid, axes):
        m = motors.get(axis.joint) if motors else None
        curves = (("speed", axis.speed, "rad/s", ("max_speed", "nominal_speed")),
                  ("torque", axis.torque, "N·m", ("peak_torque", "nominal_torque")),
                  ("power", axis.power, "W", ("rated_power",)))
        for ax, (label, y, unit, limits) in zip(row, curves):
            ax.plot(u, y, color="tab:blue", lw=1.0)
            for key, style in zip(limits, ("-", "--")):
                if m is not None:
                    value = getattr(m, key)
                    ax.axhline(value, color="tab:red", ls=style, lw=0.8, label=key.replace("_", " "))
                    ax.axhline(-value, color="tab:red", ls=style, lw=0.8)
            ax.set_ylabel(f"{axis.joint} {label}\n{unit} (motor)", fontsize=8)
            ax.grid(alpha=0.3)
            if m is not None:
                ax.legend(fontsize=7, loc="upper right")
        ax = row[3]
        ax.plot(np.abs(axis.speed), np.abs(axis.torque), color="tab:blue", lw=1.0)
        if m is not None:
            w = np.linspace(0, m.max_speed, 200)
            ax.plot(w, m.available_torque(w), color="tab:red", lw=0.8, label="available (peak, then envelope)")
            ax.axhline(m.nominal_torque, color="tab:red", ls="--", lw=0.8, label="nominal torque")
            ax.plot([0, m.max_speed], [np.sqrt(np.mean(axis.torque**2))] * 2, color="tab:green", lw=0.8, label="RMS torque")
            ax.legend(fontsize=7, loc="upper right")
        ax.set_xlabel("|speed| rad/s", fontsize=8)
        ax.set_ylabel("|torque| N·m", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in grid[-1, :3]:
        ax.set_xlabel("normalised time", fontsize=8)
    fig.suptitle("Motor sizing along the motion" + (": " + ", ".join(
        f"{a.joint} {'pass' if a.passed else 'FAIL'}" for a in axes) if motors else ""), fontsize=10)
    return _save(fig, path, force, 100)


def plot_fleet_parameter(parameter: dict[str, Any], k: float, path: str | Path, force: bool = False) -> Path:
    """One base parameter across a fleet (a parameter of an ``ident.fleet/1`` group,
    :mod:`ident.fleet.report`): each robot's latest value with ±σ error bars against the fleet
    median and the band median ± k·s (outliers in red); below, the values over dates of the
    robots fitted on several dates."""
    values = parameter["values"]
    latest = [v for v in values if v["latest"]]
    dated: dict[str, list[dict[str, Any]]] = {}
    for v in values:
        if v["date"] is not None:
            dated.setdefault(v["robot"], []).append(v)
    dated = {robot: vs for robot, vs in dated.items() if len(vs) > 1}
    n = len(latest)
    fig, axes = plt.subplots(2 if dated else 1, 1, figsize=(min(max(7.0, 0.22 * n + 2), 30), 6.4 if dated else 3.6),
                             squeeze=False)
    unit = parameter["unit"]
    median, spread = parameter["median"], parameter["spread"]
    for ax in axes[:, 0]:
        ax.axhline(median, color="black", lw=1.0, label="fleet median")
        if np.isfinite(spread) and spread > 0:
            ax.axhspan(median - k * spread, median + k * spread, color="tab:blue", alpha=0.12, label=f"median ± {k:g}·s")
        ax.set_ylabel(f"{parameter['name']} ({unit})", fontsize=9)
        ax.grid(alpha=0.3)
    ax = axes[0, 0]
    x = np.arange(n)
    for flag, color, label in ((False, "tab:blue", "robot (latest fit) ± σ"), (True, "tab:red", f"outlier (|z| > {k:g})")):
        sel = [i for i, v in enumerate(latest) if v["outlier"] == flag]
        if sel:
            ax.errorbar(x[sel], [latest[i]["value"] for i in sel], yerr=[latest[i]["std"] for i in sel], fmt="o", ms=4,
                        color=color, capsize=2, lw=1.0, label=label)
    if n <= 60:
        ax.set_xticks(x, [v["robot"] for v in latest], rotation=90, fontsize=7)
    else:
        ax.set_xlabel("robots (manifest order)", fontsize=8)
    ax.set_title(f"{parameter['name']} across {n} robots: median {median:.4g}, spread s {spread:.3g} {unit}", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    if dated:
        ax = axes[1, 0]
        for robot, vs in sorted(dated.items()):
            days = [datetime.date.fromisoformat(v["date"]) for v in vs]
            order = np.argsort(days)
            ax.errorbar([days[i] for i in order], [vs[i]["value"] for i in order], yerr=[vs[i]["std"] for i in order],
                        marker="o", ms=3, capsize=2, lw=1.0, label=robot)
        ax.set_title("over dates (robots fitted on several dates)", fontsize=9)
        if len(dated) <= 12:
            ax.legend(fontsize=7, loc="best", ncol=2)
        ax.tick_params(axis="x", labelrotation=30, labelsize=8)
    return _save(fig, path, force, 100)
