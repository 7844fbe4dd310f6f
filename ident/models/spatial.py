"""Numeric rotations and rigid-body transformations of inertial parameters.

Standard inertial parameters of one body follow Khalil's order (see DESIGN.md)::

    XX XY XZ YY YZ ZZ MX MY MZ M

with the inertia tensor ``J = [[XX, XY, XZ], [XY, YY, YZ], [XZ, YZ, ZZ]]`` about the frame
origin (``XY = -∫xy dm``), the first moments ``MS = M * c`` and the mass ``M``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

INERTIAL_NAMES: tuple[str, ...] = ("XX", "XY", "XZ", "YY", "YZ", "ZZ", "MX", "MY", "MZ", "M")
INERTIAL_UNITS: tuple[str, ...] = ("kg·m²",) * 6 + ("kg·m",) * 3 + ("kg",)

#: Entries of a rotation smaller than this are exact zeros written with round-off
#: (``cos(pi/2) = 6.1e-17``); snapping them keeps the symbolic model sparse.
_SNAP = 1e-14


#: Fixed angles of a model file within this of a multiple of pi/2 are taken as exact: files
#: write pi/2 as 1.5708 or 1.570796, and the 3.7e-6 rad error of ``1.5708`` would otherwise make
#: parameters that are not identifiable look identifiable (tilted axes that should be parallel).
ANGLE_SNAP = 1e-4


def snap_angle(angle: float) -> float:
    """``angle`` rounded to the nearest multiple of pi/2 if within :data:`ANGLE_SNAP`."""
    nearest = round(angle / (np.pi / 2)) * (np.pi / 2)
    return float(nearest) if abs(angle - nearest) < ANGLE_SNAP else float(angle)


def snap(matrix: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return a copy with entries within 1e-14 of 0 or ±1 replaced by the exact value."""
    out = np.array(matrix, dtype=float)
    for exact in (0.0, 1.0, -1.0):
        out[np.abs(out - exact) < _SNAP] = exact
    return out


def rot_x(angle: float) -> NDArray[np.float64]:
    """Rotation about x by ``angle`` (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    return snap(np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]))


def rot_y(angle: float) -> NDArray[np.float64]:
    """Rotation about y by ``angle`` (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    return snap(np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]))


def rot_z(angle: float) -> NDArray[np.float64]:
    """Rotation about z by ``angle`` (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    return snap(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))


def rpy_matrix(rpy: ArrayLike) -> NDArray[np.float64]:
    """URDF roll-pitch-yaw to a rotation matrix, ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    Angles near multiples of pi/2 are snapped (:func:`snap_angle`).
    """
    roll, pitch, yaw = (snap_angle(a) for a in np.asarray(rpy, dtype=float))
    return snap(rot_z(yaw) @ rot_y(pitch) @ rot_x(roll))


def matrix_rpy(rotation: NDArray[np.float64]) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw of a rotation matrix: the inverse of :func:`rpy_matrix` (pitch in
    ``[-π/2, π/2]``)."""
    pitch = np.arctan2(-rotation[2, 0], np.hypot(rotation[2, 1], rotation[2, 2]))
    return float(np.arctan2(rotation[2, 1], rotation[2, 2])), float(pitch), float(np.arctan2(rotation[1, 0], rotation[0, 0]))


def skew(v: ArrayLike) -> NDArray[np.float64]:
    """Cross-product matrix ``[v]x`` such that ``skew(v) @ w == cross(v, w)``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def inertia_matrix(params: ArrayLike) -> NDArray[np.float64]:
    """3x3 inertia tensor from the first six standard parameters."""
    xx, xy, xz, yy, yz, zz = np.asarray(params, dtype=float)[:6]
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def pack(inertia: NDArray[np.float64], first_moment: ArrayLike, mass: float) -> NDArray[np.float64]:
    """Standard 10-vector from the tensor about the origin, first moments and mass."""
    j = inertia
    ms = np.asarray(first_moment, dtype=float)
    return np.array([j[0, 0], j[0, 1], j[0, 2], j[1, 1], j[1, 2], j[2, 2], ms[0], ms[1], ms[2], mass])


def from_com(mass: float, com: ArrayLike, inertia_com: NDArray[np.float64]) -> NDArray[np.float64]:
    """Standard parameters from mass, centre of mass and inertia tensor about the COM.

    The COM tensor must be expressed in axes parallel to the link frame.
    """
    c = np.asarray(com, dtype=float)
    inertia_origin = inertia_com - mass * skew(c) @ skew(c)
    return pack(inertia_origin, mass * c, mass)


def transform(params: ArrayLike, rotation: NDArray[np.float64], translation: ArrayLike) -> NDArray[np.float64]:
    """Express a body's standard parameters in another frame.

    Parameters
    ----------
    params
        Standard 10-vector about the origin of frame B, in frame B.
    rotation, translation
        Pose of frame B in frame A (``x_A = rotation @ x_B + translation``).

    Returns
    -------
    numpy.ndarray
        Standard 10-vector of the same body about the origin of A, in frame A.
    """
    p = np.asarray(params, dtype=float)
    mass = p[9]
    ms_a = rotation @ p[6:9]
    t = skew(translation)
    j_a = rotation @ inertia_matrix(p) @ rotation.T - t @ skew(ms_a) - skew(ms_a) @ t - mass * t @ t
    return pack(j_a, ms_a + mass * np.asarray(translation, dtype=float), mass)


def axis_rotation(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    """Rotation by ``angle`` about the unit vector ``axis`` (Rodrigues)."""
    k = skew(axis)
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * k @ k


def pseudo_inertia(params: ArrayLike) -> NDArray[np.float64]:
    """4x4 pseudo-inertia ``[[Σ, h], [hᵀ, m]]`` of a body's standard parameters.

    ``Σ = ½ tr(I) 1 − I`` (``I`` about the frame origin), ``h = m c``. The parameters are those of
    a physical body (a non-negative mass distribution) iff this matrix is positive semidefinite,
    which implies ``m ≥ 0`` and the triangle inequalities of the principal moments (Wensing, Kim,
    Slotine, "Linear matrix inequalities for physically consistent inertial parameter
    identification", IEEE RA-L 2017).
    """
    p = np.asarray(params, dtype=float)
    inertia = inertia_matrix(p)
    sigma = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    h = p[6:9]
    return np.block([[sigma, h[:, None]], [h[None, :], np.array([[p[9]]])]])


def physical_margin(params: ArrayLike) -> float:
    """Smallest eigenvalue of :func:`pseudo_inertia`, relative to its largest magnitude (≥ 0 for
    physically realisable parameters, up to round-off; 0 for a massless body)."""
    eig = np.linalg.eigvalsh(pseudo_inertia(params))
    scale = float(np.max(np.abs(eig)))
    return float(eig[0] / scale) if scale > 0 else 0.0
