"""Writing outputs safely: atomically, never over an input, never over an existing file unless asked.

One rule for every command's outputs:

* an output that is the same file as an input (the same path, a hard link or a symbolic link to
  it) is refused whatever ``--force`` says, and so is one path given for two outputs;
* an existing output is replaced only with ``--force``;
* missing parent directories of an output are created;
* the data go to a hidden temporary file beside the output (``.NAME.XXXX.tmp``) that is renamed
  over it when complete, so readers never see a half-written file; on any error, Ctrl-C or
  SIGTERM (which ``cli.py`` turns into an exception) the temporary file is removed.

JSON documents are written through :func:`json_text`, which never emits ``NaN`` or
``Infinity`` (they are not JSON): non-finite numbers become ``null``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

#: Longest part of an output's name kept in its temporary file's name (file systems allow 255 bytes).
_TEMP_STEM = 100


class OutputExistsError(FileExistsError):
    """An output file exists and overwriting was not requested."""


class OutputError(ValueError):
    """An output path cannot be used: it is an input, a directory, or not a valid file name."""


def _stat(path: Path) -> os.stat_result | None:
    """``os.stat`` of ``path`` (following links), ``None`` if it does not exist."""
    try:
        return path.stat()
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        raise OutputError(f"{path}: {_existing_parent(path)} is a file, not a directory") from None
    except OSError as exc:
        raise OutputError(f"{path}: cannot be used as an output ({exc.strerror})") from None


def _with_contents(inputs: Iterable[str | Path | None]) -> list[Path]:
    """The inputs, and the files directly inside those that are directories (a rosbag2
    directory's ``.mcap``)."""
    out = []
    for p in inputs:
        if p is None:
            continue
        out.append(Path(p))
        with contextlib.suppress(OSError):
            if Path(p).is_dir():
                out += [child for child in Path(p).iterdir() if child.is_file()]
    return out


def _input_stat(path: Path) -> os.stat_result | None:
    """``os.stat`` of an input, ``None`` if it cannot be read (its reader reports that)."""
    try:
        return path.stat()
    except (OSError, ValueError):
        return None


def _same(a: os.stat_result, b: os.stat_result) -> bool:
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def check_outputs(outputs: Iterable[str | Path | None], inputs: Iterable[str | Path | None] = (),
                  force: bool = False) -> None:
    """Refuse, before any work is done, outputs that would replace an input or break a rule.

    Parameters
    ----------
    outputs
        The files a command will write (``None`` entries are ignored).
    inputs
        The files (or directories) it reads; none of them may be an output, even with ``force``.
    force
        Whether existing outputs may be replaced.

    Raises
    ------
    OutputError
        An output is an input (same file, through links too, or a file inside an input
        directory), two outputs are the same path, an
        output is a directory, its parent is not a directory, its name is too long, or its
        directory cannot take a new file (:func:`_check_writable`).
    OutputExistsError
        An output exists and ``force`` is false.
    """
    inputs_stat = [(Path(p), s) for p in _with_contents(inputs) if (s := _input_stat(Path(p))) is not None]
    seen: list[tuple[Path, Path]] = []
    for out in (Path(p) for p in outputs if p is not None):
        _check_name(out)
        real = Path(os.path.realpath(out))
        for other, other_real in seen:
            if real == other_real:
                raise OutputError(f"{out}: given for two outputs (also {other}); give each output its own path")
        seen.append((out, real))
        st = _stat(out)
        if st is None:
            continue
        for path, ist in inputs_stat:
            if _same(st, ist):
                what = "is" if out == path else f"is the same file as the input {path}:"
                raise OutputError(f"{out}: {what} an input of this command; choose another output path "
                                  "(inputs are never overwritten, --force or not)")
        if out.is_dir():
            raise OutputError(f"{out}: is a directory; give a file name")
        if not force:
            raise OutputExistsError(f"{out}: already exists; choose another path or pass --force to overwrite")
    probed: set[Path] = set()
    for out, _ in seen:  # after the rules above, whose messages say more; each directory once
        parent = _existing_parent(out)
        if parent not in probed:
            _check_writable(out, parent)
            probed.add(parent)


def _check_name(path: Path) -> None:
    """A one-line error for names the file system will reject, before any work."""
    if not path.name or path.name in (".", ".."):
        raise OutputError(f"{path}: not a file name")
    if "\x00" in str(path):
        raise OutputError(f"{path!r}: a file name cannot contain a NUL character")
    limit = 255
    parent = _existing_parent(path)
    with contextlib.suppress(OSError, ValueError):
        limit = os.pathconf(parent, "PC_NAME_MAX")
    size = len(os.fsencode(path.name))
    if size > limit:
        raise OutputError(f"{path.name[:40]}...: file name is {size} bytes long, the file system allows {limit}; "
                          "choose a shorter name")
    for part in path.parent.parts:
        if len(os.fsencode(part)) > limit:
            raise OutputError(f"{part[:40]}...: directory name is too long for the file system ({limit} bytes)")
    if parent != path.parent and parent.exists() and not parent.is_dir():
        raise OutputError(f"{path}: {parent} is a file, not a directory")


def _check_writable(path: Path, parent: Path) -> None:
    """A one-line error, before any work, for an output whose directory (or, if that is still to
    be created, its nearest existing ancestor ``parent``) cannot take a new file: a file is
    created there and removed at once, since permission bits do not tell (for root, on read-only
    mounts or on ``/proc`` and ``/sys``), and the output is written through a new file beside it
    anyway."""
    try:
        handle, name = tempfile.mkstemp(prefix=".ident-probe.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write in {parent} ({exc.strerror or exc}); choose another path") from None
    try:
        os.close(handle)
    finally:  # also on a signal in between: no probe file is left behind
        os.unlink(name)


def _existing_parent(path: Path) -> Path:
    """The nearest ancestor of ``path`` that exists (``.`` at worst)."""
    for parent in [path.parent, *path.parent.parents]:
        with contextlib.suppress(OSError):
            os.stat(parent)
            return parent
    return Path(".")


def _make_parent(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"{path}: a part of {path.parent} is a file, not a directory") from None


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[BinaryIO]:
    """Open a temporary file beside ``path`` for writing; on success replace ``path`` with it.

    Readers never see a half-written file, and a failed or interrupted write leaves ``path`` as
    it was and no temporary file behind. Missing parent directories are created.
    """
    path = Path(path)
    _check_name(path)
    _make_parent(path)
    st = _stat(path)
    mode = st.st_mode & 0o777 if st is not None else 0o644
    # One try block from before the temporary file exists to the rename: an interruption
    # (SIGTERM raised as an exception) at any point leaves nothing behind.
    temporary = _temporary_name(path)
    try:
        while True:
            try:
                handle = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
                break
            except FileExistsError:
                temporary = _temporary_name(path)
        with os.fdopen(handle, "wb") as stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(temporary, mode)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def _temporary_name(path: Path) -> str:
    """A hidden, random name beside ``path`` for its temporary file."""
    return str(path.parent / f".{path.name[:_TEMP_STEM]}.{secrets.token_hex(8)}.tmp")


def write_atomic(path: str | Path, data: str | bytes, force: bool = False) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    Parameters
    ----------
    path
        Destination file.
    data
        Text (UTF-8) or bytes.
    force
        Overwrite an existing file.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``force`` is false.
    """
    target = Path(path)
    if _stat(target) is not None and not force:
        raise OutputExistsError(f"{target}: already exists; choose another path or pass --force to overwrite")
    with atomic_output(target) as stream:
        stream.write(data.encode() if isinstance(data, str) else data)
    return target


def finite_or_none(value: Any) -> Any:
    """``value`` with every non-finite float, at any depth of lists and mappings, replaced by ``None``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(v) for v in value]
    return value


def json_text(doc: Any) -> str:
    """Indented JSON text of ``doc`` with ``null`` for non-finite numbers (valid JSON, always)."""
    return json.dumps(finite_or_none(doc), indent=2, ensure_ascii=False, allow_nan=False) + "\n"
