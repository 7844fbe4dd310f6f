"""A diverged motion of a closed chain is a one-line :class:`ident.dynamics.closure.LoopError`.

The closure solver continues the passive positions from one anchor sample to the next in steps
of at most ``CONTINUATION_STEP``; a motion whose actuated positions jump by 1e8 rad (a closed
loop simulated with a diverging estimate) asked it for a path of 2e9 steps, tens of GiB, and the
process ran out of memory (killed, on this machine). A path that would take more than 1 GiB, or positions that are not
finite, are refused before anything is allocated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ident.dynamics.closure import LoopError
from ident.estimation.inputs import setup_model

FIVE_BAR = Path(__file__).resolve().parents[2] / "datasets" / "five_bar" / "model.yaml"


@pytest.mark.parametrize("jump", [1e8, np.nan])
def test_a_diverged_motion_is_refused_before_it_is_continued(jump: float) -> None:
    setup = setup_model(FIVE_BAR, None, None)
    q = np.zeros((3000, len(setup.robot.actuated_names)))
    q[1500:] = jump
    with pytest.raises(LoopError, match="a diverged motion"):
        setup.regressor.loops.positions(q)
