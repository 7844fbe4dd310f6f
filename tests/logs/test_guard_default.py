"""The default ``--min-speed-guard`` depends on the model: none for a tree, a quarter cut-off period
for a closed chain (``ident.defaults``; chosen by ``bench/defaults.py`` and ``bench/calibration.py``).

The fit resolves it, records the number it used in ``fit.json`` and says it in its note; an
explicit ``--min-speed-guard`` wins for either kind of model.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from cli_checks import run, simulated_logs
from ident import defaults
from ident.logs.processing import Processing
from ident.logs.settings import guard_samples

ROOT = Path(__file__).resolve().parents[2]
FIVE_BAR = ROOT / "datasets" / "five_bar" / "model.yaml"
ARM = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"


def test_for_model_chooses_by_kind_and_keeps_a_given_guard() -> None:
    assert Processing().for_model(closed=True).min_speed_guard == defaults.MIN_SPEED_GUARD_CLOSED
    assert Processing().for_model(closed=False).min_speed_guard == defaults.MIN_SPEED_GUARD
    assert Processing(min_speed_guard=2.0).for_model(closed=True).min_speed_guard == 2.0
    assert Processing(min_speed_guard=0.0).for_model(closed=True).min_speed_guard == 0.0
    with pytest.raises(ValueError, match="for_model"):
        guard_samples(Processing(), 500.0)
    assert guard_samples(Processing(min_speed=0.0), 500.0) == 0  # no slow rows excluded: no guard to choose


def _excluded(note: str) -> float:
    """The share of joint rows the fit's note says were excluded, %."""
    found = re.search(r"excluded ([0-9.]+) % of joint rows", note)
    assert found, note
    return float(found.group(1))


def _fit(log: Path, model: Path, out: Path, *options: str) -> tuple[dict, str]:
    res = run("fit", log, "--model", model, "--uncertainty", "classical", "--out", out, *options)
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text()), res.stderr


@pytest.mark.parametrize(("model", "guard"), [(FIVE_BAR, defaults.MIN_SPEED_GUARD_CLOSED), (ARM, defaults.MIN_SPEED_GUARD)])
def test_fit_records_and_applies_the_models_guard(tmp_path: Path, model: Path, guard: float) -> None:
    (log,) = simulated_logs(tmp_path, model, [1], 20.0)
    chosen, note = _fit(log, model, tmp_path / "default.json")
    none, none_note = _fit(log, model, tmp_path / "none.json", "--min-speed-guard", "0")
    assert chosen["processing"]["min_speed_guard"] == guard
    assert none["processing"]["min_speed_guard"] == 0.0
    if guard > 0:
        assert f"within {guard:g} cut-off periods of such a row" in note
        assert _excluded(note) > _excluded(none_note) > 0  # the guard excluded rows beside the slow ones
    else:
        assert "cut-off period" not in note
        assert _excluded(note) == _excluded(none_note)
