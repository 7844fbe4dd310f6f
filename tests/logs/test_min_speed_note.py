"""The ``min_speed`` exclusion's share and note (``ident.logs.processing.LogProcessor``).

Without a filter, with the logged velocities and no guard, the excluded share is exactly the
share of joint rows slower than ``min_speed`` among the rows used (the stencil's 4 samples at
each end are not used). The note gives the share, and above :data:`ident.logs.processing.NOTE_EXCLUDED`
(15 %) says why rows were dropped and how to keep them; ``min_speed`` 0 excludes nothing and
writes no such note.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ident import base_parameters, build_regressor, load_model
from ident.estimation.first_pass import LogData, base_rows
from ident.logs.processing import NOTE_EXCLUDED, LogProcessor, Processing

KR15 = Path(__file__).resolve().parents[2] / "datasets" / "kuka_kr15" / "model.yaml"


@pytest.fixture(scope="module")
def rows():
    robot = load_model(KR15)
    reg = build_regressor(robot)
    return base_rows(reg, base_parameters(reg, robot.sampling_bounds()))


def _log(speed: float) -> LogData:
    """10 s at 100 Hz, joint ``j`` (from 0) at velocity ``speed (j + 1) sin(t)``."""
    t = np.arange(1001) / 100.0
    amp = speed * np.arange(1, 7)
    q = -amp * np.cos(t)[:, None]
    dq = amp * np.sin(t)[:, None]
    return LogData("sine", t, q, dq, np.zeros_like(q))


@pytest.mark.parametrize("speed, min_speed", [(0.5, 0.02), (0.02, 0.02), (0.5, 0.0)])
def test_excluded_share_and_note(rows, speed: float, min_speed: float) -> None:
    log = _log(speed)
    settings = Processing(cutoff_hz=None, use_logged_velocity=True, trim_rest=False, min_speed=min_speed,
                          min_speed_guard=0.0)
    processor = LogProcessor(settings, rows, log.path)
    used = list(processor.rows(log.blocks()))
    assert sum(len(r.index) for r in used) == len(log.t) - 8
    expected = np.mean(np.abs(log.dq[4:-4]) < min_speed) if min_speed > 0 else 0.0
    assert processor.excluded_share == pytest.approx(expected, rel=1e-12, abs=1e-15)  # two divisions
    assert 1 - np.mean(np.concatenate([r.keep for r in used])) == pytest.approx(expected, abs=1e-12)
    notes = [n for n in processor.notes if n.startswith("excluded")]
    if min_speed == 0:
        assert notes == []
        return
    assert len(notes) == 1 and f"{100 * expected:.1f} %" in notes[0]
    assert ("more than 15 %" in notes[0]) == (expected > NOTE_EXCLUDED), (expected, notes[0])
    if expected > NOTE_EXCLUDED:
        assert "sticks" in notes[0] and "--min-speed 0 keeps every row" in notes[0]
