"""Bad ``ident design`` input ends with one line ``error: ...`` and exit code 2, before any solve.

The checks live in the library (:class:`excitation.settings.DesignSettings` raises
:class:`~excitation.settings.DesignError`, a ``ValueError``); the CLI only reports them. The
cases that once failed (``--duration 0`` was a traceback, ``--base-frequency 0`` was silently ignored,
``--tool-speed -1`` ran four solves) and the other options' ranges are tested one by one, and
the settings are fuzzed: any numbers either give valid settings or a one-line ``DesignError``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from cli import app
from excitation.design import DesignError, DesignSettings

MODEL = Path(__file__).resolve().parents[2] / "datasets" / "pick_and_place_2dof" / "model.yaml"


@pytest.mark.parametrize(("args", "needle"), [
    (["--duration", "0"], "--duration"),
    (["--duration", "-5"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "1e9"], "--duration"),
    (["--base-frequency", "0"], "--base-frequency"),
    (["--base-frequency", "-1"], "--base-frequency"),
    (["--base-frequency", "1000"], "--base-frequency"),
    (["--tool-speed", "-1"], "--tool-speed"),
    (["--tool-speed", "0"], "--tool-speed"),
    (["--harmonics", "0"], "--harmonics"),
    (["--harmonics", "30"], "--grid"),
    (["--grid", "5"], "--grid"),
    (["--starts", "0"], "--starts"),
    (["--periods", "0"], "--periods"),
    (["--seed", "-1"], "--seed"),
    (["--max-iter", "0"], "--max-iter"),
    (["--sigma-weight", "-0.5"], "--sigma-weight"),
    (["--workers", "-2"], "--workers"),
    (["--criterion", "aopt"], "--criterion"),
    (["--rate", "0", "--trajectory", "t.csv"], "--rate"),
    (["--rate", "1e12", "--trajectory", "t.csv"], "--rate"),
])
def test_bad_option_is_one_line_error(tmp_path, monkeypatch, args, needle) -> None:
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["design", str(MODEL), "--out", "d.json", *args])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], res.stderr
    assert "Traceback" not in res.output and not (tmp_path / "d.json").exists()
    assert "start 1" not in res.output  # refused before solving


def test_rest_at_needs_one_value_per_joint(tmp_path) -> None:
    res = CliRunner().invoke(app, ["design", str(MODEL), "--out", str(tmp_path / "d.json"), "--rest-at", "0.1"])
    assert res.exit_code == 2 and res.stderr.startswith("error:") and "--rest-at" in res.stderr


numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10).map(float))


@settings(max_examples=300, deadline=None)
@given(duration=numbers, frequency=st.one_of(st.none(), numbers), tool=st.one_of(st.none(), numbers),
       harmonics=st.integers(-3, 40), grid=st.integers(-5, 200), weight=numbers)
def test_settings_fuzz(duration, frequency, tool, harmonics, grid, weight) -> None:
    try:
        s = DesignSettings(duration=duration, base_frequency=frequency, tool_speed=tool, harmonics=harmonics,
                           grid=grid, sigma_weight=weight)
    except DesignError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("--")
        return
    assert math.isfinite(s.duration) and s.duration > 0 and s.frequency > 0 and np.isfinite(s.frequency)
    assert s.grid >= 4 * s.harmonics >= 4 and (s.tool_speed is None or s.tool_speed > 0)
    assert s.fine_rate >= 4 * s.harmonics * s.frequency and s.duration * s.fine_rate >= 2


@pytest.mark.parametrize("what", ["obstacle", "limits"])
def test_an_empty_obstacle_or_limit_file_is_said(tmp_path, what) -> None:
    """An empty file reads as "no obstacles" / "no changed limits", with a warning naming it."""
    from excitation.environment import Environment, apply_limits, load_environment
    from ident.errors import IdentWarning
    from ident.models.model_file import load_model

    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    robot = load_model(MODEL, None, None)
    with pytest.warns(IdentWarning, match=f"empty.yaml: the {what} file is empty"):
        result = load_environment(empty) if what == "obstacle" else apply_limits(robot, empty)
    assert result == Environment() if what == "obstacle" else result.joints == robot.joints
