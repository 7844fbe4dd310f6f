"""The two paths of a closed chain's motion agree, and agree with finite differences.

A closed chain's passive accelerations are ``q̈_p = −J_p⁻¹ (J_a q̈_a + γ)``, ``γ = (d/dt J) q̇``,
computed twice: by the compiled batch path (:meth:`ident.dynamics.closure.LoopSystem.motion`, behind
``Regressor.__call__`` and every fit) and by CasADi MX nodes (:meth:`ident.dynamics.closure.LoopSystem.motion_mx`,
behind ``Regressor.function``, which the excitation optimiser differentiates). For every bundled
parallel robot, at three states near its reference configuration:

* ``Regressor.function`` equals the batch regressor to 1e-9 of its largest entry (both close the
  loops to 1e-12: CasADi's root finder to ``abstol`` 1e-12, the batch Newton to
  :data:`ident.dynamics.closure.CLOSURE_TOL`; measured ≤ 5e-15);
* the batch path's passive accelerations equal central differences (step ``h = 1e-5`` s) of its
  passive velocities along the motion ``q_a(t) = q_a + q̇_a t + q̈_a t²/2``, which do not use
  ``γ``: to 1e-6 of the largest acceleration (truncation ``h²`` ≈ 1e-10; the positions, closed
  to 1e-12, divided by ``h`` give ≈ 1e-7; measured ≤ 2e-8). A sign error in ``γ`` changes them
  by ``2 J_p⁻¹ γ``, of the order of the accelerations themselves.
"""

from __future__ import annotations

import numpy as np
import pytest

from bundled_models import DATASETS, closed_chain_models
from ident import build_regressor, load_model

H = 1e-5


@pytest.fixture(scope="module", params=closed_chain_models())
def mechanism(request):
    robot = load_model(DATASETS / request.param / "model.yaml")
    reg = build_regressor(robot)
    home = reg.loops.home[list(reg.loops.actuated)]
    rng = np.random.default_rng(3)
    states = [(home + rng.uniform(-0.05, 0.05, len(home)), rng.uniform(-1, 1, len(home)), rng.uniform(-3, 3, len(home)))
              for _ in range(3)]
    return reg, states


def test_function_equals_the_batch_regressor(mechanism) -> None:
    reg, states = mechanism
    for qa, dqa, ddqa in states:
        batch = reg(qa[None], dqa[None], ddqa[None])[0]
        mx = np.array(reg.function(qa, dqa, ddqa))
        err = float(np.abs(mx - batch).max() / np.abs(batch).max())
        assert err <= 1e-9, f"Regressor.function differs from the batch path by {err:.3g} of its largest entry"


def test_passive_accelerations_equal_finite_differences_of_velocities(mechanism) -> None:
    reg, states = mechanism
    loops = reg.loops
    for qa, dqa, ddqa in states:
        here = reg.coordinates(qa[None])
        _, _, ddq = loops.motion(here, dqa[None], ddqa[None])
        velocities = []
        for t in (-H, H):
            q_t = reg.coordinates((qa + dqa * t + 0.5 * ddqa * t * t)[None], start=here[0])
            velocities.append(loops.motion(q_t, (dqa + ddqa * t)[None], ddqa[None])[1][0])
        fd = (velocities[1] - velocities[0]) / (2 * H)
        err = float(np.abs(fd - ddq[0]).max() / np.abs(ddq).max())
        assert err <= 1e-6, f"passive accelerations differ from finite differences by {err:.3g} of the largest"
