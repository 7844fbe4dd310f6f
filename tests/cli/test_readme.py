"""The README as a new user reads it: its commands run as written from the repository root.

Checked without running the long jobs (``make demo`` and the clean-clone check run them):

* every ``ident ...`` line of the README's shell blocks parses against the real command line
  (options exist, values convert, required arguments are there);
* every file it reads is bundled in the repository (or in ``../shared``) or written by an earlier
  line of the README, in reading order: no ``robot.urdf`` or ``other.mcap`` that nobody made;
* every default the README states for an option (``[--rate 1000]``, ``--cutoff HZ (10)``) is the
  default ``--help`` shows.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import typer
from typer.core import TyperOption

from cli import app

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text(encoding="utf-8")
GROUP = typer.main.get_command(app)
#: Options whose value is a file the command writes, per command (every other path is read).
OUTPUT_OPTIONS = {"--out", "--plot"}
OUTPUT_OPTIONS_OF = {"design": {"--trajectory"}}
FILE_SUFFIXES = (".urdf", ".xml", ".yaml", ".yml", ".mcap", ".csv", ".json", ".png")


def shell_lines() -> list[str]:
    """Command lines of the README's ``sh`` blocks, in reading order, comments removed."""
    lines = []
    for block in re.findall(r"```sh\n(.*?)```", README, flags=re.S):
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if words:
                lines.append(shlex.join(words))
    return lines


def command(words: list[str]):  # noqa: ANN201 - typer's vendored click Command
    cmd = GROUP.commands.get(words[1])
    assert cmd is not None, f"README runs unknown command {words[1]!r}"
    return cmd


def test_readme_commands_parse_and_read_only_existing_files() -> None:
    produced: set[Path] = set()
    checked = 0
    for line in shell_lines():
        words = shlex.split(line)
        if words[:1] == ["make"] or words[:1] == ["."]:
            continue
        redirect = None
        if ">" in words:
            at = words.index(">")
            redirect, words = Path(words[at + 1]), words[:at]
        if words[0] == "python":  # the converter script: its arguments are input dir, output file
            script, source, target = words[1], words[2], words[3]
            assert (ROOT / script).is_file() and (ROOT / source).exists(), line
            produced.add(Path(target))
            continue
        assert words[0] == "ident", f"README line does not start with ident: {line}"
        cmd = command(words)
        cmd.make_context(words[1], words[2:])  # raises on unknown options or bad values
        outputs = OUTPUT_OPTIONS | OUTPUT_OPTIONS_OF.get(words[1], set())
        for k, word in enumerate(words[2:], start=2):
            if word.startswith("-") or not ("/" in word or word.lower().endswith(FILE_SUFFIXES)):
                continue
            path = Path(word)
            if words[k - 1] in outputs:
                produced.add(path)
            else:
                assert path in produced or (ROOT / path).exists(), f"{line}: reads {word}, which nothing made"
        if redirect is not None:
            produced.add(redirect)
        checked += 1
    assert checked >= 10


def _defaults() -> dict[str, dict[str, object]]:
    out = {}
    for name, cmd in GROUP.commands.items():
        out[name] = {opt: p.default for p in cmd.params if isinstance(p, TyperOption) for opt in p.opts}
    return out


def documented_defaults() -> list[tuple[str, str, str]]:
    """``(command, option, value)`` for every default the README states next to an option of a
    command synopsis (a paragraph starting with `` `ident COMMAND ``)."""
    found = []
    for paragraph in README.split("\n\n"):
        m = re.match(r"`ident (\w+)", paragraph.strip())
        if not m:
            continue
        text = " ".join(paragraph.split())
        for option, value in re.findall(r"\[(--[a-z-]+) (-?[0-9][0-9.e+-]*)\]", text):
            found.append((m.group(1), option, value))
        for option, value in re.findall(r"`(--[a-z-]+)(?: [A-Z]+)?` \((?:default )?(-?[0-9][0-9.e+-]*)[):,; ]", text):
            found.append((m.group(1), option, value))
    return found


def test_readme_defaults_match_help() -> None:
    defaults = _defaults()
    stated = documented_defaults()
    assert len(stated) >= 7, stated
    for cmd, option, value in stated:
        assert option in defaults[cmd], f"README documents {option} for ident {cmd}, which has no such option"
        default = defaults[cmd][option]
        assert default is not None and float(default) == pytest.approx(float(value)), \
            f"README: ident {cmd} {option} defaults to {value}; --help says {default}"
