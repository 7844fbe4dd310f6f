"""Glue between files and the library for the commands: model settings, logs, time windows.

A fit records how its model was built (path, hash, drive terms, base-parameter settings) so
that ``ident validate`` and ``ident report`` can rebuild exactly the same base parameters
from the ``ident.fit/1`` file alone.
"""

from __future__ import annotations

import functools
import os
import threading
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ident.dynamics.base import RTOL, BaseParameters, base_parameters
from ident.dynamics.describe import file_sha256
from ident.errors import IdentWarning, ModelError
from ident import defaults
from ident.logs import LogBlocks
from ident.logs.clock import ClockRule, check_clock
from ident.models.robot import Robot
from ident.models.model_file import is_file, load_model, model_inputs
from ident.dynamics.regressor import Regressor, build_regressor
from ident.logs.processing import Block, Processing


class ModelChangedWarning(IdentWarning):
    """The model file changed since the fit was made."""


@dataclass(frozen=True)
class ModelSetup:
    """A loaded model with its regressor and base parameters, and how they were made."""

    robot: Robot
    regressor: Regressor
    base: BaseParameters
    info: dict[str, Any]


def setup_model(path: str | Path, friction: frozenset[str] | None, rotor_inertia: bool | None,
                samples: int | None = None, seed: int = 0, rtol: float = RTOL,
                stribeck: dict[str, float] | None = None) -> ModelSetup:
    """Load a model, build its regressor and base parameters, and record the settings
    (``stribeck``: speeds for joints whose Stribeck speed is ``auto``, e.g. those a fit chose)."""
    robot = load_model(path, friction, rotor_inertia)
    if stribeck:
        robot = robot.with_stribeck_speeds({k: v for k, v in stribeck.items() if k in robot.stribeck_joints})
    return setup_robot(robot, samples, seed, rtol, {"path": str(path), "sha256": file_sha256(path),
                                                    "friction": None if friction is None else sorted(friction),
                                                    "rotor_inertia": rotor_inertia})


def setup_robot(robot: Robot, samples: int | None = None, seed: int = 0, rtol: float = RTOL,
                source: dict[str, Any] | None = None) -> ModelSetup:
    """Build a loaded robot's regressor and base parameters (:func:`setup_model` of a model in
    memory, e.g. :func:`ident.load_model`'s); ``source`` records where it came from (model file
    ``path`` and ``sha256``, drive-term choices; ``None`` for a robot without a file)."""
    regressor = build_regressor(robot)
    base = base_parameters(regressor, robot.sampling_bounds(), samples, np.random.default_rng(seed), rtol)
    terms = sorted({t for j in robot.actuated_joints for t in j.friction.terms})
    given = source or {}
    info = {
        "path": given.get("path"), "sha256": given.get("sha256"), "name": robot.name,
        "friction": given.get("friction"), "rotor_inertia": given.get("rotor_inertia"), "friction_modelled": terms,
        "base": {"samples": samples, "seed": seed, "rtol": rtol, "count": base.count},
    }
    stribeck = {j.name: {"speed": j.friction.stribeck_speed, "exponent": j.friction.stribeck_exponent}
                for j in robot.joints if "stribeck" in j.friction.terms}
    if stribeck:  # speed None: 'auto' not chosen (ident fit records the speeds it chose)
        info["stribeck"] = stribeck
    return ModelSetup(robot, regressor, base, info)


#: Per process: the models :func:`built_model` built, by (file, content of its files, friction, rotor inertia).
_BUILT: dict[tuple[Any, ...], ModelSetup] = {}
_BUILDING = threading.Lock()


def built_model(path: str, friction: frozenset[str] | None, rotor_inertia: bool | None,
                content: tuple[str, ...] | None = None) -> ModelSetup:
    """:func:`setup_model` of ``path`` (default base settings), built once per process per content
    of the model's files (:func:`model_content`, or ``content`` if the caller hashed them already).

    The tasks of ``ident fit --workers`` and ``ident fleet`` look their models up here (a worker
    fits many logs and robots of a type), and local workers forked after a build start with it.
    """
    key = (path, model_content(path) if content is None else content, friction, rotor_inertia)
    with _BUILDING:  # a worker's threads (a --scheduler cluster's may have several) build a model once
        if key not in _BUILT:
            _BUILT[key] = setup_model(path, friction, rotor_inertia)
        return _BUILT[key]


def model_content(path: str | Path) -> tuple[str, ...]:
    """The sha256 of a model file and of the files it makes the loader read (e.g. its URDF):
    what a model built from it depends on (keys of per-process model caches, looked up by every
    task of ``ident fit --workers``: which files a model file names is found once per content
    of it, not by parsing it again each time)."""
    own = file_sha256(path)
    return (own, *(file_sha256(f) for f in _named_files(str(path), own)))


@functools.lru_cache(maxsize=64)
def _named_files(path: str, sha256: str) -> tuple[Path, ...]:
    """The files besides itself that the model file at ``path``, of content ``sha256``, names."""
    return model_inputs(path)[1:]


def model_record(info: dict[str, Any], document: str | Path) -> dict[str, Any]:
    """``info`` with the model's ``path`` relative to the directory of ``document`` (the file that
    records it, e.g. ``fit.json``) and its ``absolute_path``, so that it resolves from anywhere."""
    model = Path(info.get("absolute_path") or info["path"]).resolve()
    relative = os.path.relpath(model, Path(document).resolve().parent)
    return {**info, "path": Path(relative).as_posix(), "absolute_path": str(model)}


def find_model(model: dict[str, Any], document: str | Path) -> Path:
    """The model file a document records: its ``path`` relative to the document, else its
    ``absolute_path``, else ``path`` relative to the working directory (files written before
    paths were recorded relative to the document).

    Raises
    ------
    ModelError
        None of them is a file; the message says where it looked and how to override.
    """
    recorded = model.get("path")
    if not isinstance(recorded, str):
        raise ModelError(f"{document}: records no model path; pass --model MODEL")
    candidates = [Path(document).parent / recorded]
    if model.get("absolute_path"):
        candidates.append(Path(model["absolute_path"]))
    candidates.append(Path(recorded))
    for candidate in candidates:
        if is_file(candidate):
            return candidate
    tried = ", ".join(dict.fromkeys(str(c) for c in candidates))
    raise ModelError(f"{document}: its model file is not found (tried {tried}); pass --model MODEL")


def setup_from_fit(model: dict[str, Any], document: str | Path, override: str | Path | None = None) -> ModelSetup:
    """Rebuild the model of a fit from its recorded settings (warns if the file changed).

    Parameters
    ----------
    model
        The ``model`` record of an ``ident.fit/1`` document.
    document
        The fit file (its recorded model path is relative to it).
    override
        A model file to use instead of the recorded one.
    """
    path = Path(override) if override is not None else find_model(model, document)
    friction = None if model.get("friction") is None else frozenset(model["friction"])
    b = model.get("base", {})
    chosen = (model.get("stribeck_search") or {}).get("speeds")  # speeds ident fit chose for 'auto'
    setup = setup_model(path, friction, model.get("rotor_inertia"), b.get("samples"), b.get("seed", 0), b.get("rtol", RTOL),
                        chosen)
    if model.get("sha256") and setup.info["sha256"] != model["sha256"]:
        warnings.warn(f"{path} differs from the model file the fit was made with (sha256 differs); "
                      "the model is rebuilt from it", ModelChangedWarning, stacklevel=2)
    return setup


def recorded_clock(processing: dict[str, Any]) -> str:
    """The ``--clock`` rule a fit recorded in its processing settings (``logged`` for a fit made
    before the rule existed: its logs were read as logged)."""
    return str(processing.get("clock", "logged"))


def recorded_processing(processing: dict[str, Any]) -> Processing:
    """The signal processing a fit recorded, without its clock rule (:func:`recorded_clock`,
    checked here too).

    Raises
    ------
    ValueError
        Unknown or bad settings (:class:`ident.logs.processing.SignalError`), or an unknown clock rule.
    """
    check_clock(recorded_clock(processing))
    return Processing.from_dict({k: v for k, v in processing.items() if k != "clock"})


def parse_fraction(text: str) -> tuple[float, float]:
    """``"0:0.6"`` to ``(0.0, 0.6)``, fractions of a log's duration."""
    try:
        lo_text, hi_text = text.split(":")
        lo, hi = float(lo_text or 0), float(hi_text or 1)
    except ValueError:
        raise ValueError(f"--fraction {text!r}: expected START:STOP as fractions of the log, e.g. 0:0.6") from None
    if not 0 <= lo < hi <= 1:
        raise ValueError(f"--fraction {text!r}: need 0 ≤ START < STOP ≤ 1")
    return lo, hi


def joint_values(text: str, robot: Robot, option: str, broadcast: bool = False) -> NDArray[np.float64]:
    """A comma list with one number per actuated joint (or one for all, with ``broadcast``)."""
    dof = robot.dof
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"{option} {text!r}: expected {dof} comma-separated numbers") from None
    if broadcast and len(values) == 1:
        values *= dof
    if len(values) != dof:
        raise ValueError(f"{option} has {len(values)} values; the model has {dof} actuated joints {list(robot.actuated_names)}")
    return np.array(values)


def effort_gains(text: str | None, robot: Robot) -> NDArray[np.float64]:
    """``--effort-gain``: one number, one per actuated joint (comma list), or ``model``
    (``gear_ratio × torque_constant`` of each joint's drive).

    Raises
    ------
    ValueError
        ``model`` for a model in which an actuated joint has no ``drive.torque_constant``: the
        log's effort could then be a motor current, a motor torque or a joint torque, and
        multiplying it by the gear ratio alone (a torque constant of 1) would be a guess.
    """
    if text is None:
        return np.ones(robot.dof)
    if text.strip().lower() == "model":
        missing = [j for j in robot.actuated_joints if not j.drive.torque_constant_given]
        if missing:
            named = ", ".join(j.name + (f" (gear_ratio {j.drive.gear_ratio:g})" if j.drive.gear_ratio != 1 else "")
                              for j in missing)
            raise ValueError(f"--effort-gain model: the model gives no drive.torque_constant for {named}, so what the "
                             "log's effort is (motor current, motor torque or joint torque) is unknown; add "
                             "drive.torque_constant to the model file (N·m per logged unit, 1 if the log holds motor "
                             "torques), or give --effort-gain 1 if the log holds joint torques (or one gain per joint)")
        return robot.effort_scale
    return joint_values(text, robot, "--effort-gain", broadcast=True)


@dataclass
class LogFile:
    """A log file read block by block for :func:`ident.estimation.fit.fit`: its clock (``clock``, a rule of
    :class:`ident.logs.clock.ClockRule`, applied to the whole log before the window), the
    requested time window, effort converted to joint torque. ``notes`` and ``start_s`` (seconds
    from the log's first sample to the window's) are complete once :meth:`blocks` is exhausted."""

    path: str
    reader: LogBlocks
    gains: NDArray[np.float64]
    fraction: tuple[float, float] = (0.0, 1.0)
    notes: tuple[str, ...] = ()
    clock: str = defaults.CLOCK
    start_s: float = 0.0

    def blocks(self, whole: bool = False) -> Iterator[Block]:
        """Cleaned samples of the window in time order (see :meth:`ident.logs.LogBlocks.blocks`)."""
        lo, hi, note, t0 = -np.inf, np.inf, (), None
        if self.fraction != (0.0, 1.0):  # a first pass finds where the cleaned log starts and ends
            t1 = None
            with warnings.catch_warnings():  # the second pass warns about a damaged file
                warnings.simplefilter("ignore", IdentWarning)
                for samples in ClockRule(self.clock, self.path).blocks(self.reader.blocks(whole)):
                    t0 = samples.t[0] if t0 is None else t0
                    t1 = samples.t[-1]
            lo, hi = t0 + self.fraction[0] * (t1 - t0), t0 + self.fraction[1] * (t1 - t0)
            note = (f"used {self.fraction[0]:g}..{self.fraction[1]:g} of the log ({lo - t0:.3g} s to {hi - t0:.3g} s)",)
        rule = ClockRule(self.clock, self.path)
        self.start_s, first = 0.0, None
        for samples in rule.blocks(self.reader.blocks(whole)):
            sel = (samples.t >= lo) & (samples.t <= hi)
            if not sel.any():
                continue
            if first is None:
                first = float(samples.t[np.argmax(sel)])
                self.start_s = 0.0 if t0 is None else first - float(t0)
            pick = slice(None) if sel.all() else sel  # the whole log, usually: views, no copies
            yield Block(samples.t[pick], samples.q[pick], None if samples.dq is None else samples.dq[pick],
                        samples.effort[pick] * self.gains)
        self.notes = self.reader.notes + rule.notes + note

    def read_fraction(self) -> float:
        """Share of the file read so far (by the current pass)."""
        return self.reader.read_fraction()


def load_logs(paths: Sequence[str | Path], robot: Robot, topic: str, gains: NDArray[np.float64],
              fraction: tuple[float, float] = (0.0, 1.0), clock: str = defaults.CLOCK) -> list[LogFile]:
    """Open logs to be read block by block: the clock (``--clock``), the time window, effort to joint torque.

    The arguments and each file's format are checked here; the samples are read while fitting.

    Raises
    ------
    ValueError
        A gain is zero or not finite, an unknown clock rule, or two logs are the same file or
        have the same content (their samples would count twice and every σ would shrink by √2).
    """
    bad = [f"{name} ({g:g})" for name, g in zip(robot.actuated_names, gains) if not (np.isfinite(g) and g != 0)]
    if bad:
        raise ValueError(f"--effort-gain for {', '.join(bad)}: a gain must be a finite number other than 0")
    check_clock(clock)
    files = [LogFile(str(path), LogBlocks(path, robot.actuated_names, topic), gains, fraction, clock=clock)
             for path in paths]
    _refuse_duplicates([f.reader.file for f in files])
    return files


def _refuse_duplicates(files: Sequence[Path]) -> None:
    """Refuse the same log twice: the same file (by device and inode, through links) or the same bytes."""
    seen: dict[tuple[int, int], Path] = {}
    by_size: dict[int, list[Path]] = {}
    for file in files:
        stat = file.stat()
        key = (stat.st_dev, stat.st_ino)
        if key in seen:
            raise ValueError(f"{file} and {seen[key]} are the same file; give each log once")
        seen[key] = file
        by_size.setdefault(stat.st_size, []).append(file)
    for same_size in by_size.values():
        digests: dict[str, Path] = {}
        for file in same_size if len(same_size) > 1 else ():
            digest = file_sha256(file)
            if digest in digests:
                raise ValueError(f"{file} has the same content as {digests[digest]} (sha256 {digest[:12]}...); "
                                 "give each log once")
            digests[digest] = file
