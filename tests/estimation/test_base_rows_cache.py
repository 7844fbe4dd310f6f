"""``base_rows`` makes one :class:`BaseRows` per model (regressor and base parameters) and keeps the
last ``MADE_KEPT``: a fit, its closed-loop settings and the next fit of the same model share it;
another model's base parameters get their own, and the oldest is dropped when more are made."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ident.estimation.first_pass import MADE_KEPT, base_rows
from ident.estimation.inputs import setup_model

MODEL = Path(__file__).resolve().parents[2] / "datasets" / "pick_and_place_2dof" / "model.yaml"


def test_one_base_rows_per_model_the_oldest_dropped() -> None:
    setup = setup_model(MODEL, None, None)
    first = base_rows(setup.regressor, setup.base)
    assert base_rows(setup.regressor, setup.base) is first
    others = [dataclasses.replace(setup.base) for _ in range(MADE_KEPT)]  # equal content, other objects
    made = [base_rows(setup.regressor, b) for b in others]
    assert all(m is not first for m in made) and len({id(m) for m in made}) == MADE_KEPT
    assert base_rows(setup.regressor, others[-1]) is made[-1]  # kept
    assert base_rows(setup.regressor, setup.base) is not first  # dropped: the oldest of MADE_KEPT + 1
    assert (first.columns == made[0].columns).all()
