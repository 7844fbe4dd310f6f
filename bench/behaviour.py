#!/usr/bin/env python3
"""Behaviour check: every shell command of the README and of the docs site, run as a user would,
with its outputs recorded so that two checkouts (before and after a restructuring) can be compared.

``record CHECKOUT OUTDIR`` takes the ``sh`` code blocks of ``CHECKOUT/README.md`` and then, when
``CHECKOUT/mkdocs.yml`` exists, of every page of its ``nav`` (in nav order, under its
``docs_dir``, ``docs/`` by default), and runs each command line in order with ``bash -c`` from a
fresh scratch copy of the checkout (its tracked and untracked-but-not-ignored files: no
``build/``, no ``.venv``). In the copy ``ident`` is the checkout's own code: a shim directory is
put first on ``PATH`` whose ``ident`` runs the ``[project.scripts]`` entry point of the copy's
``pyproject.toml`` and whose ``python`` is the given interpreter, both with ``PYTHONPATH`` set to
the copy. ``.venv`` in the copy links to that interpreter's environment (the README reads URDFs
from ``.venv/lib/...``) and ``../shared`` beside it to the checkout's ``../shared`` (the real robot
logs; ``--shared DIR`` for a checkout elsewhere, e.g. a clone in ``/tmp``). BLAS runs single-threaded (``OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=MKL_NUM_THREADS=1``) so
that round-off is reproducible, compiled models go to a fresh cache (``IDENT_CACHE_DIR``), and
rich renders to a fixed width without colour. ``make ...`` lines (the test suite and the long demos;
running them would also build another venv) and ``. .venv/bin/activate`` are not run: they are
listed as skipped in the output and in the index; ``--skip-make`` acknowledges that (without it,
docs with ``make`` lines are refused rather than silently covered in part). Each line runs in its
own ``bash -c`` from the copy's root, as the README asks.

Per command the record holds the exit code, stdout and stderr (as lines) and every file under the
copy that the command created or changed (size or modification time), normalised:

* text (stdout, stderr, CSV, Markdown, HTML, LaTeX, URDF, YAML, TXT): the copy's absolute path
  becomes ``<checkout>``, the scratch directory ``<scratch>``, the interpreter's environment
  ``<venv>``; the wall times that the commands print become ``<t>`` (:data:`TIME_PATTERNS`, each
  found in the code that prints it: the fleet's progress lines, the design summary and its
  per-start lines) and the version ``ident --version`` prints becomes ``<version>``
  (:data:`VERSION_PATTERNS`). Durations of logs ("30001 samples, 30 s") are results and stay;
* JSON: parsed, strings normalised as text, and the fields that record times removed
  (:data:`VOLATILE_FIELDS`, found by reading the writers: ``excitation/files.py``
  ``design_document`` (``solve_time_s``, per start ``time_s``), ``ident/fleet_report.py``
  ``fleet_document`` (per row ``seconds``) and ``ident/fleet.py`` ``inputs_record`` (a fleet
  fit's ``extra.fleet.inputs.files[].mtime_ns``, the inputs' modification times; its ``sha256``
  stays: it covers the files' hashes and the options only). The other writers (the rest of
  ``ident.fit/1``, ``ident.validation/1``, ``ident.model/1``, ``ident.sizing/1``,
  ``ident.frame/1``, ``ident.frame_design/1``, the fleet folder's marker) record no version, time,
  host name or duration of the run (the ``duration_s`` of a log is the log's length, a result):
  nothing else is removed. JSON files without a ``.json`` suffix (the fleet's ``.ident-fleet``
  marker) are recognised by their content;
* MCAP: the header (profile, library) and, per channel, its topic, schema and message count, the
  SHA-256 of its log and publish times and of each decoded field over all messages (ROS 2 CDR
  decoded by ``mcap-ros2-support``), with the values of :data:`SAMPLES` evenly spaced messages,
  minimum and maximum of numeric fields;
* images (PNG, PDF, SVG, JPEG): only that the file exists and is not empty (their bytes embed the
  renderer's version, and for PDF the date);
* any other file: size and SHA-256.

Text files over :data:`TEXT_BYTES_KEPT` are kept as digests: a CSV file per column (SHA-256 of its
text, and the values of :data:`SAMPLES` evenly spaced rows, minimum and maximum), another text as
line count, SHA-256, first and last lines.

``compare OLD_DIR NEW_DIR`` matches commands by their text (comments and spacing removed) and
occurrence number, and prints ``same`` or the first differences (the path in the record, old and
new value) per command, then a summary line; the exit code is 1 when anything differs, is missing
or is new. Numbers compare exactly by default. A restructuring that only moves code, run on the
same machine with the same interpreter and BLAS thread count, is expected to give bit-identical
results: the same floating-point operations in the same order. Where it may not: a sum whose
order changes (partial results of a Dask fit combined in the order workers finish, a reordered
accumulation over logs or segments), a different BLAS call for the same product (``A @ B`` versus
``np.dot`` of a transposed copy, a block size), or a change of library version. ``--rtol`` and
``--atol`` then allow ``|a - b| <= atol + rtol * max(|a|, |b|)`` for numbers in JSON and for the
numbers inside text lines whose words are otherwise equal; SHA-256 digests (MCAP fields, large
text files) are then not compared, the values sampled beside them are. A text holding a
normalised time also compares equal when only its line wrapping differs (the same words).

Usage::

    python bench/behaviour.py record CHECKOUT OUTDIR [--skip-make] [--python PY] [--keep]
    python bench/behaviour.py compare OLD_DIR NEW_DIR [--rtol R] [--atol A]

Errors (a missing checkout or record directory, an existing record) end with a one-line
``error:`` message on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

#: The interpreter ``ident`` and ``python`` run with (the main checkout's venv).
DEFAULT_PYTHON = "/work/main/.venv/bin/python"
#: Environment every command runs with, on top of the caller's (minus ``PYTHONPATH``/``VIRTUAL_ENV``).
FIXED_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
             "COLUMNS": "120", "LINES": "50", "NO_COLOR": "1", "TERM": "dumb", "LC_ALL": "C.UTF-8",
             "MPLBACKEND": "Agg"}
#: Longest a single command may run (s) before it is recorded as timed out.
COMMAND_TIMEOUT = 1800.0
#: Files and folders of a checkout that are not copied when it is not a git work tree.
NOT_COPIED = (".git", ".venv", "build", "site", "__pycache__", ".pytest_cache", ".hypothesis", "*.egg-info", "*.so")
#: Folders of the copy never recorded as outputs (interpreter byte code).
NOT_RECORDED = {"__pycache__"}
#: Fields that record times of the run, per ``schema`` of a JSON document: paths of keys, ``[]``
#: standing for every element of a list.
VOLATILE_FIELDS: dict[str, tuple[tuple[str, ...], ...]] = {
    "ident.design/1": (("solve_time_s",), ("starts", "[]", "time_s")),
    "ident.fleet/1": (("rows", "[]", "seconds"),),
    "ident.fit/1": (("extra", "fleet", "inputs", "files", "[]", "mtime_ns"),),
}
_NUMBER = r"[0-9]+(?:\.[0-9]+)?"
#: Wall times of the run in text, each where it is written; spaces match any white space (rich
#: may wrap a line inside one); the numbers of a match become ``<t>``.
TIME_PATTERNS: tuple[re.Pattern[str], ...] = tuple(re.compile(p.replace(" ", r"\s+")) for p in (
    rf"\bfitted in {_NUMBER} s\b",  # cli.py, fleet progress line
    rf"· {_NUMBER} s, ETA {_NUMBER} s\b",  # cli.py, fleet progress line
    rf"\btorque noise, {_NUMBER} s;",  # cli.py, design summary
    rf"\biterations, {_NUMBER} s\b",  # excitation/design.py, per start
))
#: Version strings in text (``ident --version``, cli.py).
VERSION_PATTERNS: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(r"^ident [0-9]+\.[0-9]+(?:\.[0-9]+)?\S*$", re.M), "ident <version>"),
)
TEXT_SUFFIXES = {".csv", ".md", ".txt", ".html", ".htm", ".tex", ".urdf", ".xml", ".yaml", ".yml", ".log", ".py"}
IMAGE_SUFFIXES = {".png", ".pdf", ".svg", ".jpg", ".jpeg"}
#: Larger text files are kept as digests: per column for a CSV, else with first and last lines.
TEXT_BYTES_KEPT = 1_000_000
#: Rows of a large CSV file (or messages of an MCAP channel) whose values are kept besides the digests.
SAMPLES = 11
#: Keys of a record whose lists of strings are text lines (compared modulo line wrapping).
TEXT_KEYS = {"stdout", "stderr", "lines", "head", "tail"}
#: Differences printed per command by ``compare``.
SHOWN = 5


class BehaviourError(RuntimeError):
    """A checkout or record directory that cannot be used (the message says which and why)."""


@dataclass(frozen=True)
class Command:
    """One shell line of the docs: where it is, its text as written and its comparison key."""

    source: str
    line: str

    @property
    def key(self) -> str:
        """The line without comments and with spacing and quoting normalised (shlex)."""
        try:
            return shlex.join(shlex.split(self.line, comments=True))
        except ValueError:  # unbalanced quotes: keep the text, only spacing normalised
            return " ".join(self.line.split())

    @property
    def skipped(self) -> str | None:
        """Why the line is not run, or ``None``."""
        words = self.key.split()
        if words[:1] == ["make"]:
            return "make target (test suite or long demo; would build another venv): not run"
        if words[:1] in (["."], ["source"]) and words[1:2] and words[1].endswith("activate"):
            return "venv activation: ident is the checkout's own code here"
        return None


# -- the commands --------------------------------------------------------------------------------

def shell_lines(markdown: str) -> Iterator[str]:
    """Command lines of the ``sh`` code blocks of a Markdown text, in reading order (backslash
    continuations joined; blank and comment-only lines left out)."""
    for block in re.findall(r"^[ \t]*```sh[ \t]*\n(.*?)^[ \t]*```", markdown, flags=re.S | re.M):
        pending = ""
        for raw in block.splitlines():
            line = pending + raw.strip()
            if line.endswith("\\"):
                pending = line[:-1] + " "
                continue
            pending = ""
            if line and not line.startswith("#"):
                yield line
        if pending.strip():
            yield pending.strip()


class _TolerantLoader(yaml.SafeLoader):
    """Reads ``mkdocs.yml`` with its ``!!python/name:`` and ``!ENV`` tags as plain ``None``."""


_TolerantLoader.add_multi_constructor("", lambda loader, suffix, node: None)


def _nav_pages(nav: Any) -> Iterator[str]:
    """Markdown pages of an mkdocs ``nav`` (strings, ``{title: page}``, nested sections), in order."""
    if isinstance(nav, str):
        if nav.endswith(".md") and "://" not in nav:
            yield nav
    elif isinstance(nav, list):
        for item in nav:
            yield from _nav_pages(item)
    elif isinstance(nav, dict):
        for item in nav.values():
            yield from _nav_pages(item)


def doc_pages(checkout: Path) -> list[Path]:
    """``README.md`` then the pages of ``mkdocs.yml``'s nav (all pages of ``docs_dir``, sorted, if
    it has no nav, as mkdocs does)."""
    pages = [checkout / "README.md"]
    config = checkout / "mkdocs.yml"
    if config.is_file():
        doc = yaml.load(config.read_text(encoding="utf-8"), Loader=_TolerantLoader) or {}  # noqa: S506 - safe subclass
        docs = checkout / str(doc.get("docs_dir") or "docs")
        names = list(_nav_pages(doc["nav"])) if doc.get("nav") else sorted(
            str(p.relative_to(docs)) for p in docs.rglob("*.md"))
        pages += [docs / name for name in names]
    return pages


def commands(checkout: Path) -> list[Command]:
    """Every command line of the README and the docs site, in reading order.

    Raises
    ------
    BehaviourError
        A page named by the nav does not exist.
    """
    out = []
    for page in doc_pages(checkout):
        if not page.is_file():
            raise BehaviourError(f"{page}: named by {checkout / 'mkdocs.yml'}'s nav but missing")
        rel = str(page.relative_to(checkout))
        out += [Command(rel, line) for line in shell_lines(page.read_text(encoding="utf-8"))]
    return out


# -- normalisation -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Normaliser:
    """Replaces the run's absolute paths, timing figures and versions in text."""

    replacements: tuple[tuple[str, str], ...]

    def text(self, value: str) -> str:
        """``value`` with paths, times and versions replaced."""
        for old, new in self.replacements:
            value = value.replace(old, new)
        for pattern in TIME_PATTERNS:
            value = pattern.sub(lambda m: re.sub(_NUMBER, "<t>", m.group(0)), value)
        for pattern, new in VERSION_PATTERNS:
            value = pattern.sub(new, value)
        return value

    def lines(self, value: str) -> list[str]:
        """Normalised text as a list of lines."""
        return self.text(value).splitlines()

    def json(self, value: Any) -> Any:
        """A parsed JSON document with its strings normalised and its volatile fields removed."""
        if isinstance(value, dict):
            drop = VOLATILE_FIELDS.get(str(value.get("schema")), ())
            out = {k: self.json(v) for k, v in value.items()}
            for path in drop:
                _remove(out, path)
            return out
        if isinstance(value, list):
            return [self.json(v) for v in value]
        if isinstance(value, str):
            return self.text(value)
        return value


def _remove(doc: Any, path: tuple[str, ...]) -> None:
    """Replace the field at ``path`` (``[]``: every element of a list) by a marker, where present
    (the key stays, so that a field that disappears still shows)."""
    head, rest = path[0], path[1:]
    if head == "[]" and isinstance(doc, list):
        for item in doc:
            _remove(item, rest)
    elif isinstance(doc, dict) and head in doc:
        if rest:
            _remove(doc[head], rest)
        else:
            doc[head] = "<removed: records a time>"


# -- file contents -------------------------------------------------------------------------------

def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _text_record(text: str, norm: Normaliser, csv_file: bool) -> dict[str, Any]:
    """Lines of a text file; over :data:`TEXT_BYTES_KEPT`, per-column digests of a CSV file or a
    digest with the first and last lines of another text."""
    text = norm.text(text)
    if len(text) <= TEXT_BYTES_KEPT:
        return {"kind": "text", "lines": text.splitlines()}
    lines = text.splitlines()
    rows = list(csv.reader(lines))
    if csv_file and rows and len({len(r) for r in rows}) == 1:
        header, body = rows[0], rows[1:]
        return {"kind": "csv-digest", "rows": len(body),
                "columns": {name: _field_summary([r[j] for r in body], numbers=True) for j, name in enumerate(header)}}
    return {"kind": "text-digest", "line_count": len(lines), "sha256": _sha(text.encode()),
            "head": lines[:20], "tail": lines[-20:]}


def _leaves(value: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(path, value)`` of the leaves of a decoded ROS 2 message (slots, lists of messages)."""
    slots = getattr(type(value), "__slots__", None)
    if slots:
        for name in slots:
            yield from _leaves(getattr(value, name), f"{prefix}.{name}" if prefix else name)
    elif isinstance(value, (list, tuple)) and value and getattr(type(value[0]), "__slots__", None):
        for k, item in enumerate(value):
            yield from _leaves(item, f"{prefix}[{k}]")
    else:
        yield prefix, value


def _field_summary(values: list[Any], numbers: bool = False) -> dict[str, Any]:
    """Digest of one field over a channel's messages (or one CSV column), and for numbers the
    values at :data:`SAMPLES` evenly spaced rows, minimum and maximum. ``numbers``: the values
    are text, digested as written and parsed as numbers for the samples."""
    digest = _sha(("\n".join(values) if numbers else json.dumps(values, default=repr)).encode())
    try:
        arr = np.asarray(values, dtype=np.float64) if values else np.empty(0)
    except (TypeError, ValueError):  # strings, ragged lists
        return {"sha256": digest, "first": repr(values[0])[:200], "distinct": len({json.dumps(v, default=repr) for v in values})}
    if not numbers:
        digest = _sha(np.ascontiguousarray(arr).tobytes())
    summary: dict[str, Any] = {"sha256": digest, "shape": list(arr.shape)}
    if arr.size:
        finite = arr[np.isfinite(arr)]
        rows = arr.reshape(len(values), -1)
        pick = np.unique(np.linspace(0, len(values) - 1, SAMPLES).astype(int))
        summary["samples"] = {str(int(i)): [_finite_or_str(x) for x in rows[i]] for i in pick}
        summary["min"] = _finite_or_str(finite.min()) if finite.size else None
        summary["max"] = _finite_or_str(finite.max()) if finite.size else None
        summary["non_finite"] = int(arr.size - finite.size)
    return summary


def _finite_or_str(x: float) -> float | str:
    x = float(x)
    return x if math.isfinite(x) else repr(x)


def _mcap_record(path: Path) -> dict[str, Any]:
    """Header and per-channel decoded content of an MCAP file (module docstring)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        channels: dict[int, dict[str, Any]] = {}
        fields: dict[int, dict[str, list[Any]]] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            ch = channels.setdefault(channel.id, {"topic": channel.topic, "message_encoding": channel.message_encoding,
                                                  "metadata": dict(channel.metadata),
                                                  "schema": schema.name if schema else None,
                                                  "schema_encoding": schema.encoding if schema else None,
                                                  "schema_sha256": _sha(schema.data) if schema else None,
                                                  "_times": []})
            ch["_times"].append((message.log_time, message.publish_time, message.sequence))
            per = fields.setdefault(channel.id, {})
            for name, value in _leaves(decoded):
                per.setdefault(name, []).append(value)
    out = []
    for cid, ch in sorted(channels.items()):
        times = ch.pop("_times")
        ch["messages"] = len(times)
        ch["times_sha256"] = _sha(np.asarray(times, dtype=np.uint64).tobytes())
        ch["first_log_time"], ch["last_log_time"] = int(times[0][0]), int(times[-1][0])
        ch["fields"] = {name: _field_summary(values) for name, values in fields[cid].items()}
        out.append(ch)
    return {"kind": "mcap", "profile": header.profile, "library": header.library, "channels": out}


def file_record(path: Path, norm: Normaliser) -> dict[str, Any]:
    """The normalised content of an output file (module docstring)."""
    suffix = path.suffix.lower()
    size = path.stat().st_size
    if suffix in IMAGE_SUFFIXES:
        return {"kind": "image", "non_empty": size > 0}
    if suffix == ".mcap":
        try:
            return _mcap_record(path)
        except Exception as exc:  # noqa: BLE001 - an unreadable log is a result to record, not a crash
            return {"kind": "mcap-unreadable", "error": f"{type(exc).__name__}: {norm.text(str(exc))}",
                    "size": size, "sha256": _sha(path.read_bytes())}
    data = path.read_bytes()
    if suffix in (".json", ""):
        try:
            return {"kind": "json", "document": norm.json(json.loads(data))}
        except (json.JSONDecodeError, UnicodeDecodeError):
            pass
    if suffix in TEXT_SUFFIXES or suffix == ".json":
        try:
            return _text_record(data.decode("utf-8"), norm, suffix == ".csv")
        except UnicodeDecodeError:
            pass
    return {"kind": "binary", "size": size, "sha256": _sha(data)}


# -- the scratch copy ----------------------------------------------------------------------------

def _source_files(checkout: Path) -> list[str] | None:
    """Tracked plus untracked-but-not-ignored files of a git work tree, or ``None`` outside git."""
    try:
        out = subprocess.run(["git", "-C", str(checkout), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                             capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return [name for name in out.decode().split("\0") if name and (checkout / name).is_file()]


def scratch_copy(checkout: Path, python: Path, shared: Path) -> tuple[Path, Path, dict[str, str]]:
    """A fresh copy of the checkout in a new scratch directory (``shared`` linked as its
    ``../shared``), the shim folder and the environment to run commands with. Returns
    ``(scratch, copy, env)``."""
    scratch = Path(tempfile.mkdtemp(prefix="ident-behaviour-"))
    copy = scratch / "checkout"
    names = _source_files(checkout)
    if names is None:
        shutil.copytree(checkout, copy, symlinks=True, ignore=shutil.ignore_patterns(*NOT_COPIED))
    else:
        for name in names:
            (copy / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(checkout / name, copy / name, follow_symlinks=False)
    venv = python.parent.parent
    (copy / ".venv").symlink_to(venv, target_is_directory=True)
    if shared.is_dir():
        (scratch / "shared").symlink_to(shared.resolve(), target_is_directory=True)
    module, _, func = _entry_point(copy).partition(":")
    shims = scratch / "bin"
    shims.mkdir()
    launcher = f"import sys; sys.argv[0] = 'ident'; from {module} import {func}; sys.exit({func}())"
    for name, body in (("ident", f"exec {shlex.quote(str(python))} -c {shlex.quote(launcher)} \"$@\""),
                       ("python", f"exec {shlex.quote(str(python))} \"$@\"")):
        shim = shims / name
        shim.write_text(f"#!/bin/sh\nPYTHONPATH={shlex.quote(str(copy))} {body}\n", encoding="utf-8")
        shim.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(FIXED_ENV, PATH=f"{shims}{os.pathsep}{os.environ.get('PATH', '')}",
               IDENT_CACHE_DIR=str(scratch / "cache"), MPLCONFIGDIR=str(scratch / "matplotlib"))
    return scratch, copy, env


def _entry_point(copy: Path) -> str:
    """``module:function`` of the ``ident`` script in ``pyproject.toml`` (``cli:main`` without one)."""
    try:
        doc = tomllib.loads((copy / "pyproject.toml").read_text(encoding="utf-8"))
        return str(doc["project"]["scripts"]["ident"])
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "cli:main"


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """``relative path -> (size, mtime_ns)`` of the files under ``root`` (links not followed)."""
    out = {}
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d not in NOT_RECORDED and not os.path.islink(os.path.join(folder, d))]
        for name in files:
            path = os.path.join(folder, name)
            st = os.lstat(path)
            out[os.path.relpath(path, root)] = (st.st_size, st.st_mtime_ns)
    return out


# -- record --------------------------------------------------------------------------------------

def _git_head(checkout: Path) -> str | None:
    try:
        return subprocess.run(["git", "-C", str(checkout), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def run_line(line: str, cwd: Path, env: dict[str, str]) -> tuple[int | str, bytes, bytes]:
    """Exit code (``"timeout"`` after :data:`COMMAND_TIMEOUT`), stdout and stderr of ``bash -c
    line``; on a timeout its whole process group is killed (``ident`` and its workers too)."""
    with subprocess.Popen(["bash", "-c", line], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          start_new_session=True) as proc:
        try:
            stdout, stderr = proc.communicate(timeout=COMMAND_TIMEOUT)
            return proc.returncode, stdout, stderr
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            stdout, stderr = proc.communicate()
            return "timeout", stdout, stderr


def record(checkout: Path, outdir: Path, python: Path, shared: Path, keep: bool, skip_make: bool) -> int:
    """Run every docs command in a scratch copy of ``checkout`` and write the records to ``outdir``.

    Returns the number of commands that failed (non-zero exit code).

    Raises
    ------
    BehaviourError
        ``checkout`` has no ``README.md``, ``python`` or ``shared`` does not exist, ``outdir``
        already holds a record, or the docs have ``make`` lines and ``skip_make`` is false.
    """
    if not (checkout / "README.md").is_file():
        raise BehaviourError(f"{checkout}: not a checkout of ident (no README.md); give the repository's root folder")
    if not python.is_file():
        raise BehaviourError(f"--python {python}: no such interpreter; give the venv's bin/python")
    if (outdir / "index.json").exists():
        raise BehaviourError(f"{outdir}: already holds a record (index.json); remove it or give another folder")
    todo = commands(checkout)
    reads_shared = next((c for c in todo if "../shared" in c.line), None)
    if reads_shared is not None and not shared.is_dir():
        raise BehaviourError(f"--shared {shared}: no such folder, and {reads_shared.source} reads ../shared "
                             f"('{reads_shared.key}'); give the folder that holds the real robot logs")
    make = [c for c in todo if c.key.split()[:1] == ["make"]]
    if make and not skip_make:
        raise BehaviourError(f"{make[0].source} runs '{make[0].key}', which is not run here (make targets run the suite "
                             "or long demos and build a venv): pass --skip-make to record the other commands without it")
    outdir.mkdir(parents=True, exist_ok=True)
    scratch, copy, env = scratch_copy(checkout, python, shared)
    norm = Normaliser(((str(copy), "<checkout>"), (str(scratch), "<scratch>"), (str(python.parent.parent), "<venv>"),
                       (str(checkout.resolve()), "<original-checkout>"), (str(shared.resolve()), "<shared>")))
    index: list[dict[str, Any]] = []
    seen: dict[str, int] = {}
    failed = 0
    start = time.monotonic()
    print(f"recording {len(todo)} command lines of {checkout} in {copy}", flush=True)
    try:
        for n, cmd in enumerate(todo, start=1):
            seen[cmd.key] = seen.get(cmd.key, 0) + 1
            entry: dict[str, Any] = {"n": n, "source": cmd.source, "line": cmd.line, "command": cmd.key,
                                     "occurrence": seen[cmd.key]}
            if cmd.skipped:
                entry["skipped"] = cmd.skipped
                index.append(entry)
                print(f"[{n:2d}] skipped ({cmd.skipped}): {cmd.line}", flush=True)
                continue
            before = snapshot(copy)
            t0 = time.monotonic()
            code, stdout, stderr = run_line(cmd.line, copy, env)
            seconds = time.monotonic() - t0
            after = snapshot(copy)
            changed = sorted(p for p, st in after.items() if before.get(p) != st)
            removed = sorted(p for p in before if p not in after)
            rec = {"command": cmd.key, "occurrence": seen[cmd.key], "source": cmd.source, "exit_code": code,
                   "stdout": norm.lines(stdout.decode("utf-8", "replace")),
                   "stderr": norm.lines(stderr.decode("utf-8", "replace")),
                   "files": {p: file_record(copy / p, norm) for p in changed}, "removed": removed}
            name = f"{n:03d}.json"
            (outdir / name).write_text(json.dumps(rec, indent=1, allow_nan=True) + "\n", encoding="utf-8")
            entry.update(record=name, exit_code=code, seconds=round(seconds, 1), files=changed)
            index.append(entry)
            failed += code != 0
            print(f"[{n:2d}] exit {code}, {seconds:.1f} s, {len(changed)} file(s): {cmd.line}", flush=True)
    finally:
        if not keep:
            shutil.rmtree(scratch, ignore_errors=True)
    total = time.monotonic() - start
    meta = {"checkout": str(checkout.resolve()), "commit": _git_head(checkout), "python": str(python), "shared": str(shared),
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(time.time() - total)),
            "seconds": round(total, 1), "environment": FIXED_ENV, "commands": index}
    (outdir / "index.json").write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
    ran = sum("skipped" not in e for e in index)
    print(f"recorded {ran} commands ({len(index) - ran} skipped, {failed} with a non-zero exit code) "
          f"in {total:.0f} s into {outdir}" + (f"; scratch copy kept in {scratch}" if keep else ""), flush=True)
    return failed


# -- compare -------------------------------------------------------------------------------------

_NUMBER_TOKEN = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")


@dataclass(frozen=True)
class Tolerance:
    """``|a - b| <= atol + rtol * max(|a|, |b|)`` for numbers; 0 and 0: exact."""

    rtol: float = 0.0
    atol: float = 0.0

    @property
    def exact(self) -> bool:
        return self.rtol == 0 and self.atol == 0

    def numbers(self, a: float, b: float) -> bool:
        """Whether two numbers are equal within the tolerance (NaN equals NaN)."""
        if a == b or (math.isnan(a) and math.isnan(b)):
            return True
        return not self.exact and math.isfinite(a) and math.isfinite(b) and \
            abs(a - b) <= self.atol + self.rtol * max(abs(a), abs(b))

    def lines(self, a: str, b: str) -> bool:
        """Whether two text lines are equal: exactly, or (with a tolerance) with the same words
        between their numbers and the numbers within the tolerance."""
        if a == b:
            return True
        if self.exact:
            return False
        na, nb = _NUMBER_TOKEN.findall(a), _NUMBER_TOKEN.findall(b)
        return (len(na) == len(nb) and _NUMBER_TOKEN.split(a) == _NUMBER_TOKEN.split(b)
                and all(self.numbers(float(x), float(y)) for x, y in zip(na, nb)))


def _text_differences(old: list[str], new: list[str], tol: Tolerance, path: str) -> Iterator[tuple[str, Any, Any]]:
    """The first differing line of two texts, unless they are equal line by line or, when they
    hold a normalised time ``<t>``, differ only in where lines wrap (rich wraps a table's title to
    the table's width, so a time printed one digit longer moves a word to the next line)."""
    if len(old) == len(new) and all(tol.lines(a, b) for a, b in zip(old, new)):
        return
    words_old, words_new = " ".join(old).split(), " ".join(new).split()
    if "<t>" in words_old and len(words_old) == len(words_new) and all(
            tol.lines(a, b) for a, b in zip(words_old, words_new)):
        return
    k = next((k for k, (a, b) in enumerate(zip(old, new)) if not tol.lines(a, b)), min(len(old), len(new)))
    yield f"{path}[{k}]", old[k] if k < len(old) else "<end>", new[k] if k < len(new) else "<end>"
    if len(old) != len(new):
        yield f"{path} (lines)", len(old), len(new)


def differences(old: Any, new: Any, tol: Tolerance, path: str = "") -> Iterator[tuple[str, Any, Any]]:
    """``(path, old, new)`` of the differences between two records: text lines (under
    :data:`TEXT_KEYS`) by :func:`_text_differences`, numbers and strings by ``tol``, SHA-256
    digests exactly and only without a tolerance (with one, the sampled values, minimum and
    maximum beside them are compared)."""
    key = path.rsplit(".", 1)[-1]
    if key == "sha256" and not tol.exact:
        return
    if isinstance(old, dict) and isinstance(new, dict):
        for k in list(old) + [k for k in new if k not in old]:
            sub = f"{path}.{k}" if path else str(k)
            if k not in new:
                yield sub, old[k], "<absent>"
            elif k not in old:
                yield sub, "<absent>", new[k]
            else:
                yield from differences(old[k], new[k], tol, sub)
    elif isinstance(old, list) and isinstance(new, list):
        if key in TEXT_KEYS and all(isinstance(x, str) for x in old + new):
            yield from _text_differences(old, new, tol, path)
            return
        for k, (a, b) in enumerate(zip(old, new)):
            yield from differences(a, b, tol, f"{path}[{k}]")
        if len(old) != len(new):
            yield f"{path} (length)", len(old), len(new)
    elif isinstance(old, str) and isinstance(new, str):
        if not tol.lines(old, new):
            yield path, old, new
    elif isinstance(old, bool) or isinstance(new, bool) or old is None or new is None:
        if type(old) is not type(new) or old != new:
            yield path, old, new
    elif isinstance(old, (int, float)) and isinstance(new, (int, float)):
        if type(old) is not type(new) or not tol.numbers(float(old), float(new)):
            yield path, old, new
    elif old != new:
        yield path, old, new


def _load_index(folder: Path) -> dict[str, Any]:
    try:
        return json.loads((folder / "index.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BehaviourError(f"{folder}: no record here (no index.json); write one with 'record CHECKOUT {folder}'") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise BehaviourError(f"{folder}/index.json: unreadable ({exc}); record again") from None


def _short(value: Any, width: int = 160) -> str:
    text = json.dumps(value, allow_nan=True) if not isinstance(value, str) else repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def compare(old_dir: Path, new_dir: Path, tol: Tolerance) -> int:
    """Print per command ``same`` or its first differences and a summary; returns 0 when every
    command is the same, else 1.

    Raises
    ------
    BehaviourError
        A folder holds no record.
    """
    old_index, new_index = _load_index(old_dir), _load_index(new_dir)
    def keyed(index: dict[str, Any]) -> dict[tuple[str, int], dict[str, Any]]:
        return {(e["command"], e["occurrence"]): e for e in index["commands"]}
    olds, news = keyed(old_index), keyed(new_index)
    counts = {"same": 0, "different": 0, "missing": 0, "new": 0, "skipped": 0}
    for key, entry in olds.items():
        label = f"{entry['command']}" + (f" (#{key[1]})" if key[1] > 1 else "")
        other = news.get(key)
        if other is None:
            counts["missing"] += 1
            print(f"missing  {label}")
            continue
        if "skipped" in entry or "skipped" in other:
            both = "skipped" in entry and "skipped" in other
            counts["skipped" if both else "different"] += 1
            print(f"{'skipped ' if both else 'DIFFERS '} {label}" + ("" if both else ": run in one record only"))
            continue
        a = json.loads((old_dir / entry["record"]).read_text(encoding="utf-8"))
        b = json.loads((new_dir / other["record"]).read_text(encoding="utf-8"))
        diffs = list(differences({k: a[k] for k in ("exit_code", "stdout", "stderr", "files", "removed")},
                                 {k: b.get(k) for k in ("exit_code", "stdout", "stderr", "files", "removed")}, tol))
        if not diffs:
            counts["same"] += 1
            print(f"same     {label}")
            continue
        counts["different"] += 1
        print(f"DIFFERS  {label}: {len(diffs)} difference(s)")
        for path, x, y in diffs[:SHOWN]:
            print(f"    {path}: {_short(x)} -> {_short(y)}")
    for key, entry in news.items():
        if key not in olds:
            counts["new"] += 1
            print(f"new      {entry['command']}" + (f" (#{key[1]})" if key[1] > 1 else ""))
    print(f"{counts['same']} same, {counts['different']} different, {counts['missing']} missing, {counts['new']} new, "
          f"{counts['skipped']} skipped in both ({old_dir} at {old_index.get('commit') or '?'} vs {new_dir} at "
          f"{new_index.get('commit') or '?'}; numbers {'exact' if tol.exact else f'rtol {tol.rtol:g}, atol {tol.atol:g}'})")
    return 0 if counts["different"] == counts["missing"] == counts["new"] == 0 else 1


# -- command line --------------------------------------------------------------------------------

def parser() -> argparse.ArgumentParser:
    """The command line (``--help``)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog="See the module docstring for what is "
                                "normalised and why.", formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="action", required=True)
    r = sub.add_parser("record", help="run every README/docs command in a scratch copy of CHECKOUT and record its outputs")
    r.add_argument("checkout", type=Path, help="root of the checkout (README.md, mkdocs.yml, cli.py)")
    r.add_argument("outdir", type=Path, help="new folder for the records (one JSON per command and index.json)")
    r.add_argument("--skip-make", action="store_true",
                   help="record the other commands when the docs have 'make ...' lines (the suite, long demos: "
                        "never run here, they build a venv); without it such lines are an error")
    r.add_argument("--python", type=Path, default=Path(DEFAULT_PYTHON), help=f"interpreter of ident and python "
                   f"(default {DEFAULT_PYTHON})")
    r.add_argument("--shared", type=Path, default=None, help="folder linked as the copy's ../shared "
                   "(default: CHECKOUT/../shared)")
    r.add_argument("--keep", action="store_true", help="keep the scratch copy (for a look at the outputs)")
    c = sub.add_parser("compare", help="compare two records command by command")
    c.add_argument("old", type=Path, help="record folder before")
    c.add_argument("new", type=Path, help="record folder after")
    c.add_argument("--rtol", type=float, default=0.0, help="relative tolerance of numbers (default 0: exact)")
    c.add_argument("--atol", type=float, default=0.0, help="absolute tolerance of numbers (default 0)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``record`` or ``compare``; returns the exit code."""
    args = parser().parse_args(argv)
    try:
        if args.action == "record":
            if not args.checkout.is_dir():
                raise BehaviourError(f"{args.checkout}: no such checkout folder")
            shared = args.shared or args.checkout.resolve().parent / "shared"
            record(args.checkout.resolve(), args.outdir.resolve(), args.python, shared, args.keep, args.skip_make)
            return 0
        if not (math.isfinite(args.rtol) and args.rtol >= 0 and math.isfinite(args.atol) and args.atol >= 0):
            raise BehaviourError(f"--rtol {args.rtol} --atol {args.atol}: tolerances must be finite numbers >= 0")
        for folder in (args.old, args.new):
            if not folder.is_dir():
                raise BehaviourError(f"{folder}: no such record folder; write one with 'record CHECKOUT {folder}'")
        return compare(args.old, args.new, Tolerance(args.rtol, args.atol))
    except BehaviourError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
