"""The README and the documentation site as a new user reads them: their commands run as written
from the repository root.

One reading order: ``README.md``, then every page of ``mkdocs.yml``'s navigation in its order
(the site's home page, ``docs/index.md``, is the README itself). Checked without running the
long jobs (``make demo`` and the clean-clone check run them):

* every ``ident ...`` line of their shell blocks parses against the real command line
  (options exist, values convert, required arguments are there);
* no file is written twice without ``--force`` (the second command would refuse it);
* every file it reads is bundled in the repository (or in ``../shared``, or in the virtual
  environment ``make`` creates, ``.venv``) or written by an earlier line, in reading order: no
  ``robot.urdf`` or ``other.mcap`` that nobody made;
* every default they state for an option (``[--rate 1000]``, ``--cutoff HZ (10)``, a
  ``default`` column of a command page's option table) is the default ``--help`` shows.
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import sys
import types
from pathlib import Path

import pytest
import typer
import yaml
from typer.core import TyperOption

from cli import app

ROOT = Path(__file__).resolve().parents[2]
#: The site's home page: the README's text, put there when the site is built (docs/_hooks/readme.py).
HOME = "index.md"
GROUP = typer.main.get_command(app)
#: Options whose value is a file the command writes, per command (every other path is read).
OUTPUT_OPTIONS = {"--out", "--plot"}
OUTPUT_OPTIONS_OF = {"design": {"--trajectory"}, "export": {"--mjcf"}}
FILE_SUFFIXES = (".urdf", ".xml", ".yaml", ".yml", ".mcap", ".csv", ".json", ".png")


def _nav_pages(nav: list) -> list[str]:  # type: ignore[type-arg] - mkdocs' nav: lists of {title: page or list}
    pages = []
    for entry in nav:
        for item in entry.values() if isinstance(entry, dict) else [entry]:
            pages.extend(_nav_pages(item) if isinstance(item, list) else [item])
    return pages


def pages() -> list[Path]:
    """The README, then the site's pages in the order of ``mkdocs.yml``'s navigation."""
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    docs = ROOT / config.get("docs_dir", "docs")
    nav = _nav_pages(config["nav"])
    assert nav[0] == HOME, f"mkdocs.yml: the first page is {nav[0]}, not the README's {HOME}"
    return [ROOT / "README.md"] + [docs / page for page in nav[1:]]


TEXTS = {path: path.read_text(encoding="utf-8") for path in pages()}
TEXT = "\n\n".join(TEXTS.values())


def test_every_page_is_read_and_the_home_page_is_the_readme() -> None:
    docs = ROOT / "docs"
    on_disk = {p for p in docs.rglob("*.md") if "_hooks" not in p.parts} - {docs / HOME}
    assert on_disk == set(TEXTS) - {ROOT / "README.md"}, "pages missing from mkdocs.yml's nav, or nav pages missing"
    assert "```" not in (docs / HOME).read_text(encoding="utf-8"), f"{HOME} is the README's; its commands would run twice"


def test_links_resolve() -> None:
    """Every relative link of the README and the pages names a file that exists (as on GitHub;
    ``make docs`` checks the site's links and anchors too), and the home page gets the README's
    text with its ``docs/`` links made relative to the site (``docs/_hooks/readme.py``)."""
    for path, text in TEXTS.items():
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            file = (path.parent / target.split("#")[0]).resolve()
            assert file.exists(), f"{path.relative_to(ROOT)}: link to {target}, which does not exist"
    spec = importlib.util.spec_from_file_location("readme_hook", ROOT / "docs" / "_hooks" / "readme.py")
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    home = hook.on_page_markdown("", types.SimpleNamespace(file=types.SimpleNamespace(src_uri=HOME)))
    assert home == TEXTS[ROOT / "README.md"].replace("](docs/", "](")
    assert hook.on_page_markdown("text", types.SimpleNamespace(file=types.SimpleNamespace(src_uri="python.md"))) == "text"


def shell_lines() -> list[str]:
    """Command lines of the ``sh`` blocks of the README and the site, in reading order, comments
    removed, each as ``PAGE: LINE`` (the page relative to the repository)."""
    lines = []
    for path, text in TEXTS.items():
        for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
            for line in block.splitlines():
                words = shlex.split(line, comments=True)
                if words:
                    lines.append(f"{path.relative_to(ROOT)}: {shlex.join(words)}")
    return lines


def command(words: list[str]):  # noqa: ANN201 - typer's vendored click Command
    cmd = GROUP.commands.get(words[1])
    assert cmd is not None, f"the docs run unknown command {words[1]!r}"
    return cmd


def exists(path: Path) -> bool:
    """A bundled file: in the repository, ``../shared``, or (``.venv/...``) the environment running the tests."""
    if path.parts[:1] == (".venv",):
        return Path(sys.prefix, *path.parts[1:]).exists()
    return (ROOT / path).exists()


def test_readme_commands_parse_and_read_only_existing_files() -> None:
    produced: set[Path] = set()
    checked = 0
    for line in shell_lines():
        words = shlex.split(line.split(": ", 1)[1])
        if words[:1] == ["make"] or words[:1] == ["."]:
            continue
        redirect = None
        if ">" in words:
            at = words.index(">")
            redirect, words = Path(words[at + 1]), words[:at]
        if words[0] == "python":  # the converter script: its arguments are input dir, output file
            script, source, target = words[1], words[2], words[3]
            assert (ROOT / script).is_file() and exists(Path(source)), line
            produced.add(Path(target))
            continue
        assert words[0] == "ident", f"a shell line of the docs does not start with ident: {line}"
        cmd = command(words)
        cmd.make_context(words[1], words[2:])  # raises on unknown options or bad values
        outputs = OUTPUT_OPTIONS | OUTPUT_OPTIONS_OF.get(words[1], set())
        for k, word in enumerate(words[2:], start=2):
            if word.startswith("-") or not ("/" in word or word.lower().endswith(FILE_SUFFIXES)):
                continue
            path = Path(word)
            if words[k - 1] in outputs:  # run top to bottom, a second write of a file needs --force
                assert path not in produced or "--force" in words, f"{line}: writes {word} again without --force"
                produced.add(path)
            else:
                assert path in produced or exists(path), f"{line}: reads {word}, which nothing made"
        if redirect is not None:
            produced.add(redirect)
        checked += 1
    assert checked >= 10


def _defaults() -> dict[str, dict[str, object]]:
    out = {}
    for name, cmd in GROUP.commands.items():
        out[name] = {opt: p.default for p in cmd.params if isinstance(p, TyperOption) for opt in p.opts}
    return out


def _table_defaults() -> list[tuple[str, str, str]]:
    """``(command, option, value)`` from the option tables of the command pages
    (``docs/commands/COMMAND.md``): a table with a ``default`` column, a row per option whose
    first cell names one option and whose default is a number."""
    found = []
    for path, text in TEXTS.items():
        if path.parent.name != "commands":
            continue
        for table in re.findall(r"(?m)^(\|.*\|\n\|[-| :]+\|\n(?:\|.*\|\n?)+)", text):
            rows = [[cell.strip() for cell in re.split(r"(?<!\\)\|", row)[1:-1]] for row in table.strip().split("\n")]
            if "default" not in rows[0]:
                continue
            column = rows[0].index("default")
            for row in rows[2:]:
                options = set(re.findall(r"`(--[a-z-]+)", row[0]))
                value = row[column].strip("`")
                if len(options) == 1 and re.fullmatch(r"-?[0-9][0-9.e+-]*", value):
                    found.append((path.stem, options.pop(), value))
    return found


def documented_defaults() -> list[tuple[str, str, str]]:
    """``(command, option, value)`` for every default the README or a page states next to an
    option of a command synopsis (a paragraph starting with `` `ident COMMAND ``) or in a command
    page's option table."""
    found = _table_defaults()
    for paragraph in TEXT.split("\n\n"):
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
        assert option in defaults[cmd], f"the docs document {option} for ident {cmd}, which has no such option"
        default = defaults[cmd][option]
        assert default is not None and float(default) == pytest.approx(float(value)), \
            f"the docs: ident {cmd} {option} defaults to {value}; --help says {default}"
