"""Which collision pairs a design must constrain, decided before solving.

Every link is covered by spheres (:mod:`ident.dynamics.kinematics`). A *pair* is a sphere and an
obstacle (a box or the floor), or two spheres on different links that are not adjacent in the
kinematic tree (a joint between them: their capsules meet at that joint by construction). As
MoveIt's setup assistant does for its disabled-collisions matrix, configurations are sampled
uniformly within the joint limits and each pair is classified by its clearance over the samples:

* **disabled**: in contact (clearance below the margin) at every sampled configuration. No
  motion within the limits changes that (e.g. the shoulder capsule of a robot standing on the
  floor sits at a fixed height): the pair is neither constrained nor verified, and the design
  says so in a note.
* **skipped**: never within :data:`SKIP_DISTANCE` of the margin. Not constrained in the
  optimisation, but still verified on the fine grid; a violation there makes it active.
* **active**: everything else, constrained on the optimisation grid and verified.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident.models.robot import Robot

from excitation.environment import Box, Environment
from ident.dynamics.kinematics import Spheres

ACTIVE, SKIPPED, DISABLED = 0, 1, 2
#: Configurations sampled within the joint limits to classify the pairs.
SAMPLES = 2000
#: A pair whose sampled clearance always exceeds its margin by this much (m) is skipped.
SKIP_DISTANCE = 0.15


@dataclass(frozen=True)
class Obstacle:
    """A box or the floor (``box`` is ``None``, ``floor`` the height)."""

    name: str
    box: Box | None = None
    floor: float = 0.0

    def distance(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed distance of points ``(..., 3)`` to the obstacle (negative inside)."""
        if self.box is None:
            return points[..., 2] - self.floor
        d = np.abs((points - self.box.center) @ self.box.rotation) - self.box.size / 2
        return np.sqrt(np.sum(np.maximum(d, 0.0) ** 2, axis=-1)) + np.minimum(d.max(axis=-1), 0.0)

    def distance_and_gradient(self, points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Signed distance of points ``(..., 3)`` and its gradient with respect to the points."""
        if self.box is None:
            grad = np.zeros_like(points)
            grad[..., 2] = 1.0
            return points[..., 2] - self.floor, grad
        box = self.box
        local = (points - box.center) @ box.rotation
        d = np.abs(local) - box.size / 2
        out = np.maximum(d, 0.0)
        outside = np.sqrt(np.sum(out**2, axis=-1))
        inside = np.minimum(d.max(axis=-1), 0.0)
        grad_local = np.where(outside[..., None] > 0, out / np.maximum(outside, 1e-300)[..., None], 0.0)
        deepest = np.argmax(d, axis=-1)
        in_box = outside <= 0
        grad_local[in_box] = 0.0
        rows = np.nonzero(in_box)
        grad_local[(*rows, deepest[in_box])] = 1.0
        grad_local *= np.sign(local) + (local == 0)
        return outside + inside, grad_local @ box.rotation.T


def obstacles_of(env: Environment) -> tuple[Obstacle, ...]:
    """The boxes and the floor of an environment as obstacles."""
    out = [Obstacle(box.name, box) for box in env.boxes]
    if env.floor is not None:
        out.append(Obstacle("floor", None, env.floor))
    return tuple(out)


@dataclass(frozen=True)
class CollisionPairs:
    """State of every collision pair (:data:`ACTIVE`, :data:`SKIPPED` or :data:`DISABLED`).

    Attributes
    ----------
    obstacles
        The obstacles, in the order of the rows of ``obstacle_state``.
    obstacle_state
        ``(n_obstacles, n_spheres)``.
    self_pairs
        ``(n_pairs, 2)`` sphere indices on non-adjacent links.
    self_state
        ``(n_pairs,)``.
    """

    obstacles: tuple[Obstacle, ...]
    obstacle_state: NDArray[np.int8]
    self_pairs: NDArray[np.int64]
    self_state: NDArray[np.int8]

    def activate(self, obstacle: NDArray[np.bool_], pairs: NDArray[np.bool_]) -> CollisionPairs:
        """A copy with the given skipped obstacle pairs and self pairs made active."""
        obs = self.obstacle_state.copy()
        obs[obstacle & (obs == SKIPPED)] = ACTIVE
        own = self.self_state.copy()
        own[pairs & (own == SKIPPED)] = ACTIVE
        return dataclasses.replace(self, obstacle_state=obs, self_state=own)

    def margins(self, clearances: tuple[list[NDArray[np.float64]], NDArray[np.float64]],
                states: tuple[int, ...]) -> dict[str, float]:
        """Worst clearance per obstacle and between links over the pairs in ``states``, from the
        clearances of every sphere to every obstacle and of every self pair (N samples each)."""
        obstacles, own = clearances
        out = {}
        for o, obstacle in enumerate(self.obstacles):
            keep = np.isin(self.obstacle_state[o], states)
            if keep.any():
                out[f"clearance {obstacle.name}"] = float(obstacles[o][:, keep].min())
        keep = np.isin(self.self_state, states)
        if keep.any():
            out["self-collision"] = float(own[:, keep].min())
        return out

    def worst(self, obstacles: list[NDArray[np.float64]], own: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per sample, the smallest of the clearances (as for :meth:`margins`) over the pairs not disabled."""
        worst = np.full(len(own), np.inf)
        for o, clearance in enumerate(obstacles):
            keep = self.obstacle_state[o] != DISABLED
            if keep.any():
                worst = np.minimum(worst, clearance[:, keep].min(axis=1))
        keep = self.self_state != DISABLED
        if keep.any():
            worst = np.minimum(worst, own[:, keep].min(axis=1))
        return worst

    def summary(self, robot: Robot, spheres: Spheres) -> dict[str, list[str]]:
        """Link-level pairs by state: ``{"checked": [...], "disabled": [...], "skipped": [...]}``.

        A link pair some of whose sphere pairs are disabled is listed as checked, with the
        disabled share in parentheses under "disabled".
        """
        names = [j.name for j in robot.joints]
        groups: dict[str, list[int]] = {}
        for o, obstacle in enumerate(self.obstacles):
            for s in range(len(spheres.link)):
                groups.setdefault(f"{names[spheres.link[s]]}–{obstacle.name}", []).append(int(self.obstacle_state[o, s]))
        for (a, b), state in zip(self.self_pairs, self.self_state):
            la, lb = sorted((spheres.link[a], spheres.link[b]))
            groups.setdefault(f"{names[la]}–{names[lb]}", []).append(int(state))
        out: dict[str, list[str]] = {"checked": [], "disabled": [], "skipped": []}
        for label, states in groups.items():
            arr = np.array(states)
            n_off = int(np.sum(arr == DISABLED))
            if n_off == len(arr):
                out["disabled"].append(label)
            elif np.all(arr == SKIPPED):
                out["skipped"].append(label)
            else:
                out["checked"].append(label)
                if n_off:
                    out["disabled"].append(f"{label} ({n_off} of {len(arr)} sphere pairs)")
        return out


def candidate_self_pairs(robot: Robot, spheres: Spheres) -> NDArray[np.int64]:
    """Sphere pairs on different links that no joint connects directly."""
    link = np.asarray(spheres.link)
    parent = np.array([j.parent for j in robot.joints])
    a, b = np.triu_indices(len(link), k=1)
    la, lb = link[a], link[b]
    keep = (la != lb) & (parent[la] != lb) & (parent[lb] != la)
    return np.column_stack([a[keep], b[keep]]).astype(np.int64)


def self_clearance(centers: NDArray[np.float64], spheres: Spheres, pairs: NDArray[np.int64]) -> NDArray[np.float64]:
    """Distance between the surfaces of sphere pairs, ``(..., n_pairs)`` for centres ``(..., n_spheres, 3)``."""
    a, b = pairs[:, 0], pairs[:, 1]
    gap = np.linalg.norm(centers[..., a, :] - centers[..., b, :], axis=-1)
    return gap - spheres.radius[a] - spheres.radius[b]


def screen_pairs(robot: Robot, spheres: Spheres, env: Environment,
                 centers_at: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                 rng: np.random.Generator, samples: int = SAMPLES) -> CollisionPairs:
    """Classify every collision pair over configurations sampled within the joint limits.

    Parameters
    ----------
    robot, spheres, env
        The model, its collision spheres and the obstacles (``env.margin`` for obstacles,
        ``env.self_margin`` between links).
    centers_at
        ``q (N, dof) -> sphere centres (N, n_spheres, 3)`` in the base frame.
    rng
        Source of the sampled configurations.

    Self pairs are only formed when ``env.self_collision`` says so (by default, when no link
    uses default capsules).
    samples
        Number of sampled configurations.
    """
    pos, _, _ = robot.sampling_bounds()
    lo, hi = np.array(pos, dtype=float).T
    centers = centers_at(lo + (hi - lo) * rng.random((samples, len(lo))))
    obstacles = obstacles_of(env)
    state = np.full((len(obstacles), len(spheres.link)), ACTIVE, dtype=np.int8)
    for o, obstacle in enumerate(obstacles):
        state[o] = _classify(obstacle.distance(centers) - spheres.radius - env.margin)
    enabled = env.self_collision if env.self_collision is not None else not spheres.defaulted
    pairs = candidate_self_pairs(robot, spheres) if enabled else np.zeros((0, 2), dtype=np.int64)
    own = _classify(self_clearance(centers, spheres, pairs) - env.self_margin) if len(pairs) else np.zeros(0, np.int8)
    return CollisionPairs(obstacles, state, pairs, own)


def _classify(clearance: NDArray[np.float64]) -> NDArray[np.int8]:
    """States of pairs from their clearances over samples ``(samples, n_pairs)``."""
    state = np.full(clearance.shape[1], ACTIVE, dtype=np.int8)
    state[clearance.min(axis=0) > SKIP_DISTANCE] = SKIPPED
    state[np.all(clearance < 0, axis=0)] = DISABLED
    return state
