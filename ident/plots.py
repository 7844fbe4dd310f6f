"""Figures (matplotlib, rendered off-screen, written atomically)."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
from numpy.typing import NDArray

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .outputs import write_atomic  # noqa: E402
from .sizing import AxisSizing, Motor  # noqa: E402
from .validate import Validation  # noqa: E402


def plot_validation(val: Validation, path: str | Path, force: bool = False) -> Path:
    """Measured and predicted torque per joint, with the error (seeds' Figure 3/4 style)."""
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
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return write_atomic(path, buf.getvalue(), force)


def plot_sizing(t: NDArray[np.float64], axes: Sequence[AxisSizing], motors: dict[str, Motor] | None, path: str | Path,
                force: bool = False) -> Path:
    """Per axis, motor speed, torque and power over normalised time, and torque against speed,
    with the datasheet limits (seed 002 Fig. 3, plus the torque-speed plane)."""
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
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return write_atomic(path, buf.getvalue(), force)
