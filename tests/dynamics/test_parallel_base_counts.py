"""Base-parameter counts of every bundled parallel robot, pinned and recomputed independently.

:func:`ident.base_parameters` decides the rank from the diagonal of a column-pivoted QR factor
at a relative tolerance (:data:`ident.dynamics.base.RTOL` = 1e-6). Here the rank of the same stacked,
column-scaled regressor (the same reachable states) is found from its singular values instead,
by their gap: every singular value kept is ≥ 1e-4 of the largest and every one dropped ≤ 1e-10
(measured: smallest kept 4.6e-3 on the hexapod, largest dropped 2.4e-13 on the five-bar), so any
tolerance in [1e-10, 1e-4] gives the same count, and the library's must equal it. The counts are
also pinned (with the friction and drive terms of each model file), so a change of the rank
decision or of the sampled states that moves a count fails. (The smallest genuine QR pivot is
0.025 on the hexapod, 0.027 on the Isoglide: a tolerance 3e4 times the default drops them to 86
and 33; with the reachable-state sampling a tolerance 1e3 times larger no longer moves a count.)
A parallel robot added to ``datasets/`` must be added to :data:`COUNTS`.
"""

from __future__ import annotations

import numpy as np
import pytest

from bundled_models import DATASETS, closed_chain_models
from ident import base_parameters, build_regressor, load_model
from ident.dynamics.base import sample_reachable

#: Base parameters of each bundled parallel robot's model file (``ident model datasets/<name>/model.yaml``).
COUNTS = {"delta": 43, "five_bar": 17, "hexapod": 88, "isoglide4_t3r1": 34}
KEPT, DROPPED = 1e-4, 1e-10


def test_every_bundled_parallel_robot_is_pinned() -> None:
    assert closed_chain_models() == sorted(COUNTS)


@pytest.mark.parametrize("name", sorted(COUNTS))
def test_base_count_is_pinned_and_equals_the_singular_value_gap(name: str) -> None:
    robot = load_model(DATASETS / name / "model.yaml")
    reg = build_regressor(robot)
    bounds = robot.sampling_bounds()
    base = base_parameters(reg, bounds, rng=np.random.default_rng(0))
    p = len(reg.names)
    q_free, dq, ddq = sample_reachable(reg.loops, bounds, max(100, 4 * p), np.random.default_rng(0))
    w = reg.at(q_free, dq, ddq).reshape(-1, p)
    norms = np.linalg.norm(w, axis=0)
    s = np.linalg.svd(w[:, norms > 0] / norms[norms > 0], compute_uv=False)
    s = s / s[0]
    rank = int(np.sum(s > np.sqrt(KEPT * DROPPED)))
    assert s[rank - 1] >= KEPT and (rank == len(s) or s[rank] <= DROPPED), \
        f"{name}: no clear gap in the singular values: {s[max(rank - 2, 0) : rank + 2]}"
    assert base.count == rank == COUNTS[name], \
        f"{name}: {base.count} base parameters, {rank} singular values above the gap, pinned {COUNTS[name]}"
