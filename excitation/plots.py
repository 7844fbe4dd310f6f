"""Figure of a design: joint trajectories and the 3-D tool path coloured by speed with the
obstacle boxes (in the style of Fig. 4 of Teodorescu et al., "A fast pick-and-place prototype robot:
design and control", CCA 2016)."""

from __future__ import annotations

from itertools import product
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection  # noqa: E402

from ident.files.figures import save_figure  # noqa: E402

from excitation.design import Design, Designer  # noqa: E402


def plot_design(designer: Designer, design: Design, path: str | Path, force: bool = False) -> Path:
    """Write the design figure in the format of ``path``'s extension (PNG, PDF, SVG, ...)."""
    traj = design.trajectory
    t = np.linspace(0, design.duration, 2000)
    q, dq, _ = designer.samples(traj, t)  # the actuated joints (--space platform: by inverse kinematics)
    kin = designer.kin.map(len(t), "serial")
    _, tool, speed = kin(*(a.T for a in designer.free_motion(q, dq)))
    tool, speed = np.asarray(tool).T, np.asarray(speed).ravel()
    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1)
    for j, name in enumerate(designer.robot.actuated_names):
        ax.plot(t, q[:, j], label=name, lw=1.2)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint position (rad or m)")
    ax.set_title(f"Designed excitation: cond {design.cond:.4g}, L = {traj.harmonics}, f = {traj.base_frequency:.3g} Hz")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    segments = np.stack([tool[:-1], tool[1:]], axis=1)
    lines = Line3DCollection(segments, cmap="viridis", linewidths=2)
    lines.set_array(speed[:-1])
    ax3.add_collection(lines)
    fig.colorbar(lines, ax=ax3, shrink=0.6, label="tool speed (m/s)")
    pts = [tool]
    for box in designer.env.boxes:
        corners = np.array(list(product(*[(-s / 2, s / 2) for s in box.size]))) @ box.rotation.T + box.center
        for i, j in [(0, 1), (0, 2), (0, 4), (1, 3), (1, 5), (2, 3), (2, 6), (3, 7), (4, 5), (4, 6), (5, 7), (6, 7)]:
            ax3.plot(*corners[[i, j]].T, color="tab:red", lw=1)
        ax3.text(*box.center, box.name, color="tab:red", fontsize=8)
        pts.append(corners)
    allp = np.vstack(pts)
    lo, hi = allp.min(0), allp.max(0)
    if designer.env.floor is not None:
        lo[2] = min(lo[2], designer.env.floor)
        xx, yy = np.meshgrid([lo[0], hi[0]], [lo[1], hi[1]])
        ax3.plot_surface(xx, yy, np.full_like(xx, designer.env.floor), alpha=0.15, color="gray")
    centre, radius = (lo + hi) / 2, (hi - lo).max() / 2
    ax3.set_xlim(centre[0] - radius, centre[0] + radius)
    ax3.set_ylim(centre[1] - radius, centre[1] + radius)
    ax3.set_zlim(centre[2] - radius, centre[2] + radius)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.set_title("tool path, coloured by speed")
    fig.tight_layout()
    return save_figure(fig, path, force, 100)
