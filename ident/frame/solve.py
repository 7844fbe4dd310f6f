"""The camera-to-robot frame ``H_c0`` from pairs of a marker's positions
(Teodorescu et al. 2016, "A fast pick-and-place prototype robot", §III-B, eq. 3).

A camera reports a point as ``Pc = (xc, yc, zc, 1)`` in its own frame; the robot needs it as
``P0 = (x0, y0, z0, 1)`` in its base frame: ``P0 = H_c0 Pc``. Moving a marker (an LED on the
gripper) to ``N`` poses gives ``N`` pairs (``P0`` from the robot's forward kinematics, ``Pc``
from the camera). Two solutions are computed from the same pairs:

* **Linear least squares** (the seed's): the 12 unknown elements ``h_ij`` of the top three rows
  of ``H_c0`` enter linearly, ``x0_i = h_i1 xc + h_i2 yc + h_i3 zc + h_i4``: three regressions on
  one ``N × 4`` design matrix ``A = [xc yc zc 1]``, solved by QR (never the normal equations).
  Their covariance is ``S ⊗ (AᵀA)⁻¹`` with ``S`` the ``3 × 3`` covariance of the residuals
  (``EᵀE / (N − 4)``) and ``(AᵀA)⁻¹ = R⁻¹R⁻ᵀ`` from the QR factor; ``cond(A)`` is the condition
  number of the problem (SI units, m). Four points determine the 12 elements exactly; the seed
  (Fig. 9) shows how widely the solutions of the ``C(10, 4) = 210`` four-point subsets of ten
  points scatter, which :func:`four_point_spread` reproduces next to the all-points σ.
* **Rigid motion**: ``P0 = R Pc + t`` with ``R`` a rotation, the least-squares fit of Arun, Huang
  and Blostein ("Least-squares fitting of two 3-D point sets", IEEE TPAMI 9(5), 1987) from the
  SVD of the centred cross-covariance, with Umeyama's determinant correction ("Least-squares
  estimation of transformation parameters between two point patterns", IEEE TPAMI 13(4), 1991)
  so that ``det R = +1`` also for noisy or nearly planar points.

Both frames must use the same length unit (m); the linear solution's ``3 × 3`` block then has
singular values near 1, and a :class:`FrameWarning` says when they are not.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_triangular

from ident.errors import IdentWarning

#: Names of the 12 unknown elements, row-major: ``h11 h12 h13 h14 h21 ... h34``.
ELEMENT_NAMES: tuple[str, ...] = tuple(f"h{i}{j}" for i in range(1, 4) for j in range(1, 5))
#: Fewest point pairs: 4 determine the 12 elements exactly.
MIN_POINTS = 4
#: Camera points whose spread along their weakest direction, relative to the strongest, is
#: below this are collinear or coplanar: the 12 elements are not determined.
DEGENERATE = 1e-9
#: Most four-point subsets solved for :func:`four_point_spread`; above, a seeded random sample.
MAX_COMBINATIONS = 20_000
#: The linear solution's 3×3 block singular values farther than this from 1 get a warning.
SCALE_TOLERANCE = 0.05


class FrameError(ValueError):
    """The point pairs cannot determine ``H_c0`` (too few, collinear, coplanar, not finite)."""


class FrameWarning(IdentWarning):
    """The point pairs give a doubtful ``H_c0`` (e.g. frames in different length units)."""


@dataclass(frozen=True)
class LinearFrame:
    """The seed's linear least-squares solution for the 12 elements of ``H_c0``.

    Attributes
    ----------
    matrix
        ``(4, 4)`` ``H_c0`` with last row ``0 0 0 1``.
    std
        ``(12,)`` standard deviations of the elements (:data:`ELEMENT_NAMES` order); NaN with
        4 points (no residual degrees of freedom).
    covariance
        ``(12, 12)`` covariance of the elements, ``S ⊗ (AᵀA)⁻¹``.
    cond
        Condition number of ``A = [xc yc zc 1]`` (2-norm).
    residuals
        ``(N, 3)`` ``P0 − H_c0 Pc`` per point, m.
    """

    matrix: NDArray[np.float64]
    std: NDArray[np.float64]
    covariance: NDArray[np.float64]
    cond: float
    residuals: NDArray[np.float64]

    @property
    def elements(self) -> NDArray[np.float64]:
        """The 12 elements, row-major (:data:`ELEMENT_NAMES`)."""
        return self.matrix[:3].ravel()

    @property
    def rsd_percent(self) -> NDArray[np.float64]:
        """Relative standard deviations ``100 σ / |h|`` (inf for an element that is 0)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return 100 * self.std / np.abs(self.elements)

    @property
    def block_singular_values(self) -> NDArray[np.float64]:
        """Singular values of the ``3 × 3`` block: all 1 for a rotation."""
        return np.linalg.svd(self.matrix[:3, :3], compute_uv=False)


@dataclass(frozen=True)
class RigidFrame:
    """The rigid-motion solution ``P0 = R Pc + t`` (rotation constrained orthonormal).

    ``residuals`` are ``P0 − (R Pc + t)`` per point, ``(N, 3)``, m. ``std`` are the standard
    deviations of the 12 elements of ``H_c0`` (:data:`ELEMENT_NAMES` order) to first order, from
    the covariance of the 6 pose coordinates (a small rotation ``δ``, ``R → exp([δ]×) R``, and
    ``t``), ``s² (JᵀJ)⁻¹`` by QR, with ``s²`` the residual variance pooled over the three axes
    (``3N − 6`` degrees of freedom): isotropic noise is assumed.
    """

    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]
    residuals: NDArray[np.float64]
    std: NDArray[np.float64]

    @property
    def matrix(self) -> NDArray[np.float64]:
        """``(4, 4)`` homogeneous ``H_c0``."""
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.rotation, self.translation
        return out


@dataclass(frozen=True)
class Spread:
    """Solutions of four-point subsets: how far single exact solutions scatter (ibid. Fig. 9).

    ``mean``, ``std`` (ddof 1) per element over the ``solved`` subsets; ``total`` subsets
    exist, ``count`` were drawn (all of them, or a seeded random sample when ``sampled``), and
    ``degenerate`` of those were coplanar and skipped.
    """

    total: int
    count: int
    sampled: bool
    degenerate: int
    mean: NDArray[np.float64]
    std: NDArray[np.float64]

    @property
    def solved(self) -> int:
        """Subsets solved (drawn minus degenerate)."""
        return self.count - self.degenerate


@dataclass(frozen=True)
class FrameFit:
    """Both solutions from one set of point pairs, and the four-point spread (``None`` below 5 points)."""

    points: int
    linear: LinearFrame
    rigid: RigidFrame
    spread: Spread | None

    def to_dict(self, inputs: dict | None = None) -> dict:
        """The ``ident.frame/1`` document; ``inputs`` records where the points came from."""
        lin, rig = self.linear, self.rigid
        rot_err = float(np.linalg.norm(rig.rotation.T @ rig.rotation - np.eye(3), 2))
        doc = {
            "schema": "ident.frame/1",
            "inputs": inputs or {},
            "points": self.points,
            "elements": [
                {"name": name, "linear": float(v), "std": float(s), "rsd_percent": float(r), "rigid": float(g),
                 "rigid_std": float(gs)}
                for name, v, s, r, g, gs in zip(ELEMENT_NAMES, lin.elements, lin.std, lin.rsd_percent,
                                                rig.matrix[:3].ravel(), rig.std)
            ],
            "linear": {
                "H_c0": lin.matrix.tolist(), "cond": lin.cond, "covariance": lin.covariance.tolist(),
                "residual_rms": _rms(lin.residuals).tolist(), "residual_max": _max_norm(lin.residuals),
                "block_singular_values": lin.block_singular_values.tolist(),
            },
            "rigid": {
                "H_c0": rig.matrix.tolist(), "rotation": rig.rotation.tolist(), "translation": rig.translation.tolist(),
                "det": float(np.linalg.det(rig.rotation)), "orthonormality_error": rot_err,
                "residual_rms": _rms(rig.residuals).tolist(), "residual_max": _max_norm(rig.residuals),
            },
            "residuals": [{"linear": a.tolist(), "rigid": b.tolist()} for a, b in zip(lin.residuals, rig.residuals)],
            "four_point_subsets": None,
        }
        if self.spread is not None:
            s = self.spread
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = s.std / lin.std
            doc["four_point_subsets"] = {
                "total": s.total, "drawn": s.count, "sampled": s.sampled, "degenerate": s.degenerate,
                "mean": s.mean.tolist(), "std": s.std.tolist(), "std_over_sigma": ratio.tolist(),
            }
        return doc


def _rms(residuals: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.sqrt(np.mean(residuals**2, axis=0))


def _max_norm(residuals: NDArray[np.float64]) -> float:
    return float(np.max(np.linalg.norm(residuals, axis=1)))


def design_matrix(pc: ArrayLike) -> NDArray[np.float64]:
    """``A = [xc yc zc 1]``, ``(N, 4)``: the regressor of every row of ``H_c0``."""
    pc = np.asarray(pc, dtype=float)
    return np.column_stack([pc, np.ones(len(pc))])


def frame_cond(pc: ArrayLike) -> float:
    """Condition number of the linear problem for camera points ``pc`` ``(N, 3)`` (inf if degenerate)."""
    sv = np.linalg.svd(design_matrix(pc), compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


def check_pairs(p0: ArrayLike, pc: ArrayLike, where: str = "the points") -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate point pairs: ``(N, 3)`` each, finite, ``N ≥ 4``, camera points spanning 3-D.

    Raises
    ------
    FrameError
        Shapes differ, values are not finite, fewer than 4 pairs, or the camera points are
        (numerically) collinear or coplanar; the message says which and what to do.
    """
    p0, pc = np.asarray(p0, dtype=float), np.asarray(pc, dtype=float)
    if p0.ndim != 2 or p0.shape[1:] != (3,) or p0.shape != pc.shape:
        raise FrameError(f"{where}: expected two (N, 3) arrays of robot and camera positions, got {p0.shape} and {pc.shape}")
    if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(pc))):
        raise FrameError(f"{where}: positions must be finite numbers")
    n = len(p0)
    if n < MIN_POINTS:
        raise FrameError(f"{where}: {n} point pair(s); H_c0 has 12 unknown elements and needs at least "
                         f"{MIN_POINTS} pairs (3 equations each): measure more poses")
    for name, points in (("camera", pc), ("robot", p0)):
        shape = _shape(points)
        if shape is not None:
            raise FrameError(f"{where}: the {name}-frame points are {shape}; the 12 elements of H_c0 need points "
                             "that span 3-D: move the marker to poses that are not all on one plane")
    return p0, pc


def _shape(points: NDArray[np.float64]) -> str | None:
    """``"all at one point"``, ``"collinear"``, ``"coplanar"`` or ``None`` (spanning 3-D)."""
    centred = points - points.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    scale = max(sv[0], np.max(np.abs(points)), 1e-300)
    if sv[0] <= DEGENERATE * scale:
        return "all at one point"
    if sv[1] <= DEGENERATE * sv[0]:
        return "collinear"
    if sv[2] <= DEGENERATE * sv[0]:
        return "coplanar"
    return None


def linear_frame(p0: ArrayLike, pc: ArrayLike) -> LinearFrame:
    """The seed's linear least-squares solution (module docstring), after :func:`check_pairs`."""
    p0, pc = check_pairs(p0, pc)
    a = design_matrix(pc)
    q, r = np.linalg.qr(a)
    x = solve_triangular(r, q.T @ p0)  # (4, 3): column i holds row i of H_c0
    residuals = p0 - a @ x
    dof = len(p0) - 4
    r_inv = solve_triangular(r, np.eye(4))
    unscaled = r_inv @ r_inv.T  # (AᵀA)⁻¹ without forming AᵀA
    s = residuals.T @ residuals / dof if dof > 0 else np.full((3, 3), np.nan)
    covariance = np.kron(s, unscaled)
    matrix = np.eye(4)
    matrix[:3] = x.T
    sv = np.linalg.svd(a, compute_uv=False)
    return LinearFrame(matrix, np.sqrt(np.diag(covariance)), covariance, float(sv[0] / sv[-1]), residuals)


def rigid_motion(p0: ArrayLike, pc: ArrayLike) -> RigidFrame:
    """Least-squares rotation and translation with ``P0 ≈ R Pc + t`` (Arun et al. 1987, Umeyama 1991).

    Needs at least 3 points that are not collinear; :func:`fit_frame` checks more (4 points
    spanning 3-D), as the linear solution needs them.
    """
    p0, pc = np.asarray(p0, dtype=float), np.asarray(pc, dtype=float)
    c0, cc = p0.mean(axis=0), pc.mean(axis=0)
    cross = (p0 - c0).T @ (pc - cc)  # Σ (p0 - c0)(pc - cc)ᵀ
    u, _, vt = np.linalg.svd(cross)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rotation = u @ d @ vt
    # re-orthonormalise the product of three matrices to the last bit (polar factor)
    uu, _, vv = np.linalg.svd(rotation)
    rotation = uu @ vv
    translation = c0 - rotation @ cc
    residuals = p0 - pc @ rotation.T - translation
    return RigidFrame(rotation, translation, residuals, _rigid_std(rotation, pc, residuals))


def _skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[v]×`` for every row of ``v`` ``(N, 3)``: ``(N, 3, 3)``."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], z, -v[:, 0]], 1),
                     np.stack([-v[:, 1], v[:, 0], z], 1)], 1)


def _rigid_std(rotation: NDArray[np.float64], pc: NDArray[np.float64], residuals: NDArray[np.float64]
               ) -> NDArray[np.float64]:
    """First-order σ of the rigid solution's 12 elements (see :class:`RigidFrame`)."""
    n = len(pc)
    dof = 3 * n - 6
    if dof <= 0:
        return np.full(12, np.nan)
    # residual r = P0 - (exp([δ]×) R Pc + t): ∂r/∂δ = [R Pc]×, ∂r/∂t = -1
    jac = np.concatenate([_skew(pc @ rotation.T), -np.broadcast_to(np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    r = np.linalg.qr(jac, mode="r")
    r_inv = solve_triangular(r, np.eye(6))
    cov = (residuals**2).sum() / dof * (r_inv @ r_inv.T)
    # elements: ∂R/∂δ_m = [e_m]× R (rows i, columns 1-3), ∂h_i4/∂t_m = [i = m]
    gain = np.zeros((3, 4, 6))
    gain[:, :3, :3] = np.moveaxis(_skew(np.eye(3)) @ rotation, 0, -1)
    gain[:, 3, 3:] = np.eye(3)
    g = gain.reshape(12, 6)
    return np.sqrt(np.einsum("ij,jk,ik->i", g, cov, g))


def four_point_spread(p0: ArrayLike, pc: ArrayLike, rng: np.random.Generator,
                      limit: int = MAX_COMBINATIONS) -> Spread:
    """Exact solutions of every four-point subset (or of ``limit`` random ones, drawn with
    ``rng``, when there are more), their mean and standard deviation per element.

    Raises
    ------
    FrameError
        Fewer than 5 points (a single subset has no spread), or every subset is coplanar.
    """
    p0, pc = np.asarray(p0, dtype=float), np.asarray(pc, dtype=float)
    n = len(p0)
    if n < 5:
        raise FrameError(f"{n} points: the four-point spread needs at least 5 points")
    total = math.comb(n, 4)
    if total <= limit:
        subsets = np.array(list(itertools.combinations(range(n), 4)))
    else:
        subsets = np.array([np.sort(rng.choice(n, 4, replace=False)) for _ in range(limit)])
    a = design_matrix(pc)[subsets]  # (K, 4, 4)
    sv = np.linalg.svd(a, compute_uv=False)
    good = sv[:, -1] > DEGENERATE * sv[:, 0]
    if not good.any():
        raise FrameError("every four-point subset is coplanar in the camera frame")
    x = np.linalg.solve(a[good], p0[subsets[good]])  # (K, 4, 3), square systems
    elements = np.swapaxes(x, 1, 2).reshape(len(x), 12)
    std = elements.std(axis=0, ddof=1) if len(x) > 1 else np.full(12, np.nan)
    return Spread(total, len(subsets), total > limit, int((~good).sum()), elements.mean(axis=0), std)


def fit_frame(p0: ArrayLike, pc: ArrayLike, rng: np.random.Generator | None = None) -> FrameFit:
    """Both solutions of ``P0 = H_c0 Pc`` and, from 5 points on, the four-point spread.

    Parameters
    ----------
    p0, pc
        ``(N, 3)`` marker positions in the robot base frame and in the camera frame, m.
    rng
        Draws the four-point subsets when there are more than :data:`MAX_COMBINATIONS`
        (default: seed 0, so that a report is reproducible).

    Raises
    ------
    FrameError
        As :func:`check_pairs`.

    Warns
    -----
    FrameWarning
        The linear solution's ``3 × 3`` block is far from a rotation (singular values off 1 by
        more than :data:`SCALE_TOLERANCE`): frames in different units, or a wrong pairing.
    """
    p0, pc = check_pairs(p0, pc)
    linear = linear_frame(p0, pc)
    rigid = rigid_motion(p0, pc)
    spread = four_point_spread(p0, pc, rng or np.random.default_rng(0)) if len(p0) >= 5 else None
    sv = linear.block_singular_values
    if np.max(np.abs(sv - 1)) > SCALE_TOLERANCE:
        warnings.warn(f"the linear solution's 3x3 block has singular values {', '.join(f'{v:.4g}' for v in sv)}, "
                      "not close to 1 as a rotation's: are both frames in metres, and is every camera "
                      "position paired with the right robot position?", FrameWarning, stacklevel=2)
    return FrameFit(len(p0), linear, rigid, spread)
