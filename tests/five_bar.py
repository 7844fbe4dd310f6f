"""The five-bar of ``datasets/five_bar``: its dimensions and closed-form geometry, shared by the closed-chain and loop-design tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

#: The bundled model file.
MODEL = Path(__file__).resolve().parents[1] / "datasets" / "five_bar" / "model.yaml"

L1, L2, BASE2 = 0.2, 0.3, 0.15        # crank and distal lengths, x of the second base joint (m)
M_C, LC, I_C = 0.6, 0.1, 0.0021       # crank mass, COM distance, inertia about the COM
M_D, LD, I_D = 0.4, 0.15, 0.003       # distal link
IA, FV_C, FC_C, FV_D, G0 = 0.002, 0.02, 0.05, 0.005, 9.81


def points(theta: np.ndarray) -> dict[str, np.ndarray]:
    """Elbows, tip and centres of mass of the five-bar (complex-safe, for complex steps)."""
    b = [np.array([0.0, 0.0]), np.array([BASE2, 0.0])]
    e = [b[i] + L1 * np.array([np.cos(theta[i]), np.sin(theta[i])]) for i in range(2)]
    d = e[1] - e[0]
    dist = np.sqrt(d[0] ** 2 + d[1] ** 2)
    h = np.sqrt(L2**2 - (dist / 2) ** 2)
    tip = (e[0] + e[1]) / 2 + h * np.array([-d[1], d[0]]) / dist  # the upper assembly mode
    return {"e0": e[0], "e1": e[1], "tip": tip,
            "c0": b[0] + LC / L1 * (e[0] - b[0]), "c1": b[1] + LC / L1 * (e[1] - b[1]),
            "d0": e[0] + LD / L2 * (tip - e[0]), "d1": e[1] + LD / L2 * (tip - e[1])}


def home_angles(base2: float, tip: np.ndarray) -> list[float]:
    """Crank and elbow angles that put the five-bar's tip at ``tip`` (elbows outwards)."""
    angles = []
    for base, side in ((np.zeros(2), 1.0), (np.array([base2, 0.0]), -1.0)):
        d = np.linalg.norm(tip - base)
        a = (L1**2 - L2**2 + d**2) / (2 * d)
        elbow = base + a * (tip - base) / d + side * np.sqrt(L1**2 - a**2) * np.array([-(tip - base)[1], (tip - base)[0]]) / d
        crank = np.arctan2(*(elbow - base)[::-1])
        angles += [float(crank), float(np.arctan2(*(tip - elbow)[::-1]) - crank)]
    return angles


def with_limits(folder: Path, limits: dict[str, list[float]], name: str = "five_bar.yaml") -> Path:
    """The bundled model written to ``folder/name`` with position limits on the joints ``limits`` names."""
    doc = yaml.safe_load(MODEL.read_text())
    for joint in doc["joints"]:
        if joint["name"] in limits:
            joint["limits"] = {"position": limits[joint["name"]]}
    path = folder / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
