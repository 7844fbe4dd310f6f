"""``ident fleet``: one fit per robot and date from a manifest, resumable.

A manifest (CSV or YAML, :func:`read_manifest`) lists per row a robot id, its model file, its
logs (globs allowed) and optionally a date and a label. Each row is fitted as ``ident fit``
would (:func:`ident.estimation.options.fit_logs`) into ``OUT/<robot>/<date>/fit.json`` (``undated``
without a date), a valid ``ident.fit/1`` document whose ``extra.fleet`` records the row and the
sha256 of its inputs: the model file(s), each log's bytes and the fit options. A later run with
the same inputs keeps the fit (:func:`plan`); a changed, added or removed input, or other fit
options, redo it. A file whose size and modification time are those recorded is not read again
(as ``git`` and ``make`` judge files); ``rehash`` reads every file.

:func:`run_task` is the per-row job (picklable arguments; it never raises: a failure comes back
as a one-line message), run here one after the other (:func:`run`) or one task per row on Dask
(:mod:`ident.fleet.dask`). Each fit is written atomically as soon as it is done, so an
interrupted run loses only the fits still running.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import functools
import glob
import hashlib
import json
import re
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ident.dynamics.describe import file_sha256
from ident.errors import IdentifiabilityError, IdentWarning, ModelError
from ident.files.typed_yaml import read_yaml
from ident.estimation.options import FitOptions, fit_logs, open_logs
from ident.models.model_file import is_file, load_model, model_inputs
from ident.files.outputs import json_text, write_atomic
from ident.estimation.inputs import built_model, model_record


#: Directory of the fits of a row without a date.
UNDATED = "undated"
#: Hidden file that marks a directory as an ``ident fleet`` output (so a rerun may write there).
MARKER = ".ident-fleet"
#: Robot ids that would clash with the report's files.
RESERVED = ("plots",)
#: Columns of a manifest; the first three are required.
COLUMNS = ("robot", "model", "logs", "date", "label")
_ROBOT = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
_DATE = re.compile(r"\d{4}-\d{2}-\d{2}")
#: Errors that mean bad input for one robot (reported as their message alone).
_INPUT_ERRORS = (ValueError, OSError, ModelError, IdentifiabilityError)


class ManifestError(ValueError):
    """A manifest cannot be read or a row is wrong (the message names file, row and column)."""


@dataclass(frozen=True)
class Entry:
    """One row of a manifest: a robot's logs of one date, to be fitted together.

    Attributes
    ----------
    robot
        Robot id (a safe directory name).
    date
        ISO date ``YYYY-MM-DD`` or ``None``.
    label
        Free text (e.g. ``after gearbox change``).
    model
        The model file, absolute.
    logs
        The log files (globs expanded, sorted), absolute.
    where
        The row, for messages (``fleet.csv line 3``).
    """

    robot: str
    date: str | None
    label: str
    model: str
    logs: tuple[str, ...]
    where: str

    @property
    def folder(self) -> str:
        """``<robot>/<date>`` relative to the output directory."""
        return f"{self.robot}/{self.date or UNDATED}"


def read_manifest(path: str | Path) -> tuple[Entry, ...]:
    """The rows of a CSV (``.csv``) or YAML (``.yaml``/``.yml``) manifest, checked.

    Paths are relative to the manifest's folder. CSV: a header row with the columns
    :data:`COLUMNS` (``date`` and ``label`` optional), logs separated by ``;``, blank rows and
    rows whose first cell starts with ``#`` skipped. YAML: ``robots:`` a list of mappings with
    the same keys (``logs`` a list or one string), and an optional top-level ``model:`` for the
    rows that give none.

    Raises
    ------
    ManifestError
        An unreadable file, an unknown or missing column, a bad robot id or date, a model or log
        that does not exist or a glob that matches nothing, a robot and date given twice, a log
        listed in two rows.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".yaml", ".yml"):
        raise ManifestError(f"{path}: a manifest is a .csv or .yaml file")
    if not is_file(path):
        raise ManifestError(f"{path}: no such manifest file")
    rows = _csv_rows(path) if suffix == ".csv" else _yaml_rows(path)
    entries = tuple(_entry(where, fields, path.parent) for where, fields in rows)
    if not entries:
        raise ManifestError(f"{path}: lists no robot")
    _check_rows(entries)
    return entries


def _csv_rows(path: Path) -> list[tuple[str, dict[str, Any]]]:
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            lines = [(reader.line_num, row) for reader in [csv.reader(fh)] for row in reader]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ManifestError(f"{path}: cannot be read as CSV ({exc})") from None
    lines = [(n, [c.strip() for c in row]) for n, row in lines if any(c.strip() for c in row)]
    lines = [(n, row) for n, row in lines if not row[0].startswith("#")]
    if not lines:
        raise ManifestError(f"{path}: empty; the first row names the columns {', '.join(COLUMNS)}")
    line, header = lines[0]
    header = [h.lower() for h in header]
    if len(header) == 1 and ";" in header[0]:
        raise ManifestError(f"{path}: line {line}: the header is one column {header[0]!r}; separate the columns by commas "
                            "(';' separates the logs within the logs column)")
    _check_columns(header, f"{path}: line {line} (header)", ("robot", "model", "logs"))
    rows = []
    for n, row in lines[1:]:
        if len(row) != len(header):
            raise ManifestError(f"{path}: line {n}: {len(row)} cells where the header has {len(header)} columns "
                                f"({', '.join(header)}); separate the logs by ';', not ','")
        fields: dict[str, Any] = dict(zip(header, row))
        fields["logs"] = [p.strip() for p in fields["logs"].split(";") if p.strip()]
        rows.append((f"{path}: line {n}", fields))
    return rows


def _yaml_rows(path: Path) -> list[tuple[str, dict[str, Any]]]:
    try:
        data = read_yaml(str(path))
    except ModelError as exc:
        raise ManifestError(str(exc)) from None
    default_model = None
    if isinstance(data, dict):
        unknown = sorted(set(data) - {"robots", "model"})
        if unknown:
            raise ManifestError(f"{path}: unknown top-level key {unknown[0]!r}; a manifest has 'robots' and optionally 'model'")
        default_model, data = data.get("model"), data.get("robots")
    if not isinstance(data, list):
        raise ManifestError(f"{path}: expected 'robots:' with a list of robots (robot, model, logs, date, label)")
    rows = []
    for i, item in enumerate(data):
        where = f"{path}: robots[{i}]"
        if not isinstance(item, dict):
            raise ManifestError(f"{where}: expected a mapping with robot, model, logs, date, label")
        _check_columns([str(k) for k in item], where, ("robot", "logs"))
        fields = {"model": default_model, **item}
        logs = fields.get("logs")
        fields["logs"] = [logs] if isinstance(logs, str) else logs
        rows.append((where, fields))
    return rows


def _check_columns(names: Sequence[str], where: str, required: Sequence[str]) -> None:
    unknown = [n for n in names if n not in COLUMNS]
    if unknown:
        raise ManifestError(f"{where}: unknown column {unknown[0]!r}; the columns are {', '.join(COLUMNS)}")
    repeated = sorted({n for n in names if list(names).count(n) > 1})
    if repeated:
        raise ManifestError(f"{where}: column {repeated[0]!r} given twice")
    missing = [c for c in required if c not in names]
    if missing:
        raise ManifestError(f"{where}: missing column {missing[0]!r}; the columns are {', '.join(COLUMNS)} (date, label optional)")


def _entry(where: str, fields: dict[str, Any], folder: Path) -> Entry:
    def fail(column: str, problem: str) -> ManifestError:
        return ManifestError(f"{where}, column {column}: {problem}")

    robot = fields.get("robot")
    if not isinstance(robot, str) or not _ROBOT.fullmatch(robot):
        raise fail("robot", f"{robot!r} is not a robot id: use letters, digits, '.', '_', '-' (not first), at most 100")
    if robot.lower() in RESERVED:
        raise fail("robot", f"{robot!r} is reserved for the fleet report's files; choose another id")
    model = fields.get("model")
    if not isinstance(model, str) or not model:
        raise fail("model", "no model file given")
    model_path = folder / Path(model).expanduser()
    if not is_file(model_path):
        raise fail("model", f"{model}: no such file (paths are relative to {folder})")
    logs = fields.get("logs")
    if not isinstance(logs, list) or not logs or not all(isinstance(p, str) and p for p in logs):
        raise fail("logs", "expected one or more log files or globs")
    return Entry(robot, _date(fields.get("date"), fail), str(fields.get("label") or ""), str(model_path.resolve()),
                 _expand(logs, folder, fail), where)


def _date(value: Any, fail: Callable[[str, str], ManifestError]) -> str | None:
    if value is None or value == "":
        return None
    if isinstance(value, datetime.datetime) or not isinstance(value, (str, datetime.date)):
        raise fail("date", f"{value!r}: expected a date YYYY-MM-DD")
    text = value if isinstance(value, str) else value.isoformat()
    try:
        if not _DATE.fullmatch(text):
            raise ValueError
        datetime.date.fromisoformat(text)
    except ValueError:
        raise fail("date", f"{text!r}: expected a date YYYY-MM-DD (e.g. 2024-05-01)") from None
    return text


def _expand(patterns: Sequence[str], folder: Path, fail: Callable[[str, str], ManifestError]) -> tuple[str, ...]:
    """Each pattern's files (globs sorted, ``**`` recursive), relative to ``folder``, each file once."""
    files: dict[str, None] = {}
    for pattern in patterns:
        full = folder / Path(pattern).expanduser()
        if glob.has_magic(pattern):
            matches = sorted(glob.glob(str(full), recursive=True))
            if not matches:
                raise fail("logs", f"{pattern!r} matches no file (relative to {folder})")
        elif full.exists():
            matches = [str(full)]
        else:
            raise fail("logs", f"{pattern}: no such file (paths are relative to {folder})")
        files.update(dict.fromkeys(str(Path(m).resolve()) for m in matches))
    return tuple(files)


def _check_rows(entries: Sequence[Entry]) -> None:
    """Refuse rows that would share an output folder or a log."""
    def row(e: Entry) -> str:
        return e.where.rsplit(": ", 1)[-1]

    robots: dict[str, list[Entry]] = {}
    owner: dict[str, Entry] = {}
    for e in entries:
        same = robots.setdefault(e.robot.lower(), [])  # r1 and R1 share a folder on case-insensitive file systems
        if same and same[0].robot != e.robot:
            raise ManifestError(f"{e.where}: robot ids {same[0].robot} ({row(same[0])}) and {e.robot} differ only by case; "
                                "use one id per robot")
        for other in same:
            if other.date == e.date:
                raise ManifestError(f"{e.where}: robot {e.robot} on {e.date or 'no date'} is already given at {row(other)}; "
                                    "give a robot's logs of one date in one row")
            if None in (other.date, e.date):
                raise ManifestError(f"{e.where}: robot {e.robot} has several rows ({row(other)}), so each needs a date")
        same.append(e)
        for log in e.logs:
            if log in owner:
                raise ManifestError(f"{e.where}, column logs: {log} is also listed at {row(owner[log])} "
                                    f"(robot {owner[log].robot}); a log belongs to one row")
            owner[log] = e


# -- inputs and resume --------------------------------------------------------------------------


def _files(path: str) -> list[Path]:
    """A log file, or the files directly inside a log directory (a rosbag2 directory)."""
    p = Path(path)
    return sorted(c for c in p.iterdir() if c.is_file()) if p.is_dir() else [p]


@functools.lru_cache(maxsize=256)
def _closed(model: str) -> bool:
    """Whether the model file at ``model`` has kinematic loops (its default ``--min-speed-guard``)."""
    with warnings.catch_warnings():  # the fit itself warns about the model
        warnings.simplefilter("ignore")
        return bool(load_model(model).loops)


def inputs_record(entry: Entry, options: FitOptions, known: dict[str, Any] | None = None,
                  rehash: bool = False) -> dict[str, Any]:
    """What a fit of ``entry`` depends on: per input file its path, size, modification time and
    sha256, the fit options, and one ``sha256`` over the files' hashes and the options.

    Parameters
    ----------
    entry, options
        The row and the fit options.
    known
        An earlier record: a file whose size and modification time it gives is not read again.
    rehash
        Read every file.

    Raises
    ------
    OSError
        A file cannot be read.
    """
    before = {f["path"]: f for f in (known or {}).get("files", ())}
    files = []
    for role, paths in (("model", model_inputs(entry.model)), ("log", [f for log in entry.logs for f in _files(log)])):
        for path in paths:
            stat = Path(path).stat()
            record = {"role": role, "path": str(Path(path).resolve()), "size": stat.st_size, "mtime_ns": stat.st_mtime_ns}
            old = before.get(record["path"])
            same = old is not None and (old.get("size"), old.get("mtime_ns")) == (record["size"], record["mtime_ns"])
            record["sha256"] = old["sha256"] if same and not rehash else file_sha256(path)
            files.append(record)
    settings = options.to_dict()
    if options.processing.min_speed_guard is None:  # the model's default guard, as the number the fit uses
        settings["processing"]["min_speed_guard"] = options.processing.for_model(_closed(entry.model)).min_speed_guard
    digest = hashlib.sha256(json.dumps({"files": [(f["role"], f["sha256"]) for f in files], "options": settings},
                                       sort_keys=True).encode()).hexdigest()
    return {"files": files, "options": settings, "sha256": digest}


def recorded(path: str | Path) -> dict[str, Any] | None:
    """The ``extra.fleet`` record of a fleet's ``fit.json`` (``None`` if there is none or it is unreadable)."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        record = doc["extra"]["fleet"]
        return record if isinstance(record, dict) and isinstance(record["inputs"]["sha256"], str) else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


@dataclass(frozen=True)
class Task:
    """A row to fit (picklable): where its fit goes and its inputs as last recorded."""

    entry: Entry
    path: str
    known: dict[str, Any] | None = None


def plan(entries: Sequence[Entry], out: str | Path, options: FitOptions, redo: bool = False,
         rehash: bool = False) -> tuple[list[Task], list[Entry]]:
    """The rows to fit and those whose fit is up to date (same inputs' sha256 as recorded).

    Raises
    ------
    OSError
        An input cannot be read.
    """
    todo, done = [], []
    for entry in entries:
        path = Path(out) / entry.folder / "fit.json"
        old = None if redo else recorded(path)
        if old is None:
            todo.append(Task(entry, str(path)))
            continue
        current = inputs_record(entry, options, old["inputs"], rehash)
        if current["sha256"] == old["inputs"]["sha256"]:
            done.append(entry)
        else:
            todo.append(Task(entry, str(path), current))
    return todo, done


# -- the per-row job ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """What a task returns: the ``ident.fit/1`` document to write, or a one-line error."""

    entry: Entry
    path: str
    doc: dict[str, Any] | None
    error: str | None
    seconds: float
    warnings: tuple[str, ...] = ()


def prepare_models(tasks: Sequence[Task], options: FitOptions) -> None:
    """Build the models of ``tasks`` in this process (kept): local Dask workers forked afterwards
    start with them instead of each building them. A model that fails here is left to its rows'
    fits, which report the error."""
    for model in dict.fromkeys(task.entry.model for task in tasks):
        try:
            built_model(model, options.friction, options.rotor_inertia)
        except Exception:  # noqa: BLE001, S112 - the rows of this model fail with the same error, reported there
            continue


def one_line(exc: BaseException) -> str:
    """An exception as one line: its message for bad input, else its type and message."""
    lines = str(exc).strip().splitlines()
    text = lines[0] if lines else ""
    return text if isinstance(exc, _INPUT_ERRORS) and text else f"{type(exc).__name__}: {text}".rstrip(": ")


def run_task(task: Task, options: FitOptions) -> Outcome:
    """Fit one row (on any process: files in, the document out; it writes nothing).

    Never raises for a failed fit: the :class:`Outcome` carries a one-line error instead, and
    the library's warnings as text.
    """
    start = time.perf_counter()
    entry = task.entry
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            inputs = inputs_record(entry, options, task.known)
            setup = built_model(entry.model, options.friction, options.rotor_inertia,
                                tuple(f["sha256"] for f in inputs["files"] if f["role"] == "model"))
            result = fit_logs(setup, open_logs(setup, entry.logs, options), options)
            fleet = {"robot": entry.robot, "date": entry.date, "label": entry.label, "inputs": inputs}
            result = dataclasses.replace(result.with_model(model_record(result.model, task.path)),
                                         extra={**result.extra, "fleet": fleet})
            doc, error = result.to_dict(), None
        except Exception as exc:  # noqa: BLE001 - one robot's failure, whatever it is, must not stop the fleet
            doc, error = None, one_line(exc)
    notes = tuple(dict.fromkeys(str(w.message) for w in caught if issubclass(w.category, IdentWarning)))
    return Outcome(entry, task.path, doc, error, time.perf_counter() - start, notes)


def save(outcome: Outcome) -> Path | None:
    """Write a successful outcome's ``fit.json`` atomically (replacing an earlier fit of the row)."""
    if outcome.doc is None:
        return None
    return write_atomic(outcome.path, json_text(outcome.doc), force=True)


def prepare_output(out: str | Path, manifest: str | Path) -> None:
    """Make ``out`` a fleet output directory: new, empty, or one an earlier run wrote.

    Raises
    ------
    ManifestError
        ``out`` is a file, or a directory with other content.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ManifestError(f"--out {out}: is a file; give a directory for the fleet's fits and report")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise ManifestError(f"--out {out}: a directory that 'ident fleet' did not write (no {MARKER}); "
                            "give a new or empty directory")
    if not (out / MARKER).is_file():
        write_atomic(out / MARKER, json_text({"schema": "ident.fleet/1", "manifest": str(Path(manifest).resolve())}), force=True)
