"""The package structure, read from the source with :mod:`ast` (nothing of ident is imported).

Checked over the modules of ``ident/``, ``excitation/`` and ``cli.py``:

(a) no import circles, counting module-level and function-level imports alike (a function-level
    import only defers the circle to the first call); imports under ``if TYPE_CHECKING:`` are
    left out: they never run, they only name types for the checker;
(b) no import from a lower layer to a higher one, by :data:`LAYERS` (the layer order of the
    package layout); every module belongs to a layer, so a new package must be placed in it;
(c) at most :data:`TOP_LEVEL_MODULES` modules directly in ``ident/``;
(d) no module over :data:`MAX_LINES` lines unless its docstring says why, starting with
    :data:`REASON` (e.g. ``Longer than 600 lines: one class whose methods ...``);
(e) ``cli.py`` at most :data:`MAX_CLI_LINES` lines.

An import ``from a.b import c`` is an edge to the module ``a.b.c`` when that is a module, else
to ``a.b`` (a name defined there); importing ``a.b.c`` also runs ``a/__init__`` and
``a/b/__init__``, which is not counted as an edge (every module would otherwise import the
package API of ``ident/__init__``, which only imports lazily). Each check also runs on small
synthetic trees (a circle, an upward import, an unplaced package, a long module, too many
top-level modules), so none can pass because it finds nothing to check.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Layers, low to high: a module imports only from its own layer or lower ones. ``ident`` stands
#: for the modules directly in ``ident/`` (``__init__`` and the API entry points it re-exports)
#: other than those listed lower; every subpackage of ``ident/`` must be listed.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("ident.errors", "ident.defaults"),
    ("ident.runtime", "ident.files"),
    ("ident.reports",),  # renderers of results given as data (their types imported for type checking only)
    ("ident.models",),
    ("ident.dynamics",),
    ("ident.motion",),
    ("ident.logs",),
    ("ident.estimation",),
    ("ident.use",),
    ("excitation",),
    ("ident.frame",),
    ("ident.fleet",),
    ("ident.api", "ident"),
    ("cli",),
)
TOP_LEVEL_MODULES = 8
MAX_LINES = 600
MAX_CLI_LINES = 500
REASON = "Longer than 600 lines:"


# -- the checker -----------------------------------------------------------------------------
def modules(root: Path) -> dict[str, Path]:
    """Every module of ``ident/``, ``excitation/`` and ``cli.py`` under ``root``, by dotted name."""
    out: dict[str, Path] = {}
    for package in ("ident", "excitation"):
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    if (root / "cli.py").exists():
        out["cli"] = root / "cli.py"
    return out


def _type_checking_only(tree: ast.Module) -> set[int]:
    """Ids of the import nodes inside ``if TYPE_CHECKING:`` blocks."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else test.attr if isinstance(test, ast.Attribute) else None
            if name == "TYPE_CHECKING":
                skip |= {id(n) for stmt in node.body for n in ast.walk(stmt) if isinstance(n, (ast.Import, ast.ImportFrom))}
    return skip


def _target(name: str, known: dict[str, Path]) -> str | None:
    """The longest prefix of ``name`` that is a known module."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in known:
            return ".".join(parts[:end])
    return None


def imports(known: dict[str, Path]) -> dict[str, set[str]]:
    """Per module, the known modules it imports (at any depth, ``TYPE_CHECKING`` blocks left out)."""
    graph: dict[str, set[str]] = {}
    for name, path in known.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        skip = _type_checking_only(tree)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges: set[str] = set()
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                edges |= {t for a in node.names if (t := _target(a.name, known))}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the package, up level - 1
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, *([base] if base else [])])
                for a in node.names:
                    t = base + "." + a.name if base + "." + a.name in known else _target(base, known)
                    if t:
                        edges.add(t)
        graph[name] = edges - {name}
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles: strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def layer(name: str, known: dict[str, Path]) -> int | None:
    """Index in :data:`LAYERS` of a module; ``None`` if it belongs to no layer (an unplaced package)."""
    best: tuple[int, int] | None = None
    for level, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if prefix == "ident":  # only the modules directly in ident/
                if name == "ident" or (name.count(".") == 1 and name.startswith("ident.")
                                       and known[name].name != "__init__.py"):
                    match = 1
                else:
                    continue
            elif name == prefix or name.startswith(prefix + "."):
                match = len(prefix)
            else:
                continue
            if best is None or match > best[0]:
                best = (match, level)
    return None if best is None else best[1]


def unplaced(known: dict[str, Path]) -> list[str]:
    """Modules that belong to no layer."""
    return [name for name in known if layer(name, known) is None]


def upward(graph: dict[str, set[str]], known: dict[str, Path]) -> list[str]:
    """Imports from a lower layer into a higher one, as ``importer -> imported``."""
    out = []
    for name, targets in sorted(graph.items()):
        own = layer(name, known)
        for target in sorted(targets):
            theirs = layer(target, known)
            if own is not None and theirs is not None and theirs > own:
                out.append(f"{name} ({LAYERS[own][0]}) -> {target} ({LAYERS[theirs][0]})")
    return out


def too_long(known: dict[str, Path], limit: int = MAX_LINES) -> list[str]:
    """Modules over ``limit`` lines whose docstring does not start a reason with :data:`REASON`."""
    out = []
    for name, path in sorted(known.items()):
        text = path.read_text(encoding="utf-8")
        lines = len(text.splitlines())
        if lines > limit and REASON not in (ast.get_docstring(ast.parse(text)) or ""):
            out.append(f"{name}: {lines} lines")
    return out


def top_level(root: Path) -> list[str]:
    """The modules directly in ``ident/``."""
    return sorted(p.name for p in (root / "ident").glob("*.py"))


def cli_too_long(root: Path, limit: int = MAX_CLI_LINES) -> str | None:
    """``cli.py: N lines`` when ``cli.py`` under ``root`` is over ``limit`` lines, else ``None``."""
    count = len((root / "cli.py").read_text(encoding="utf-8").splitlines())
    return f"cli.py: {count} lines (at most {limit})" if count > limit else None


# -- the repository --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def repository() -> tuple[dict[str, Path], dict[str, set[str]]]:
    known = modules(ROOT)
    return known, imports(known)


def test_the_checker_reads_the_repository(repository) -> None:
    """The real tree is found and its imports are read (guards every check below)."""
    known, graph = repository
    assert {"cli", "ident", "ident.errors", "excitation.design"} <= set(known)
    assert "ident.runtime.compiled" in graph["excitation.design"] or "ident.runtime.processes" in graph["excitation.design"]


def test_no_import_circles(repository) -> None:
    _, graph = repository
    found = circles(graph)
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def test_every_module_has_a_layer(repository) -> None:
    known, _ = repository
    found = unplaced(known)
    assert not found, "modules of no layer (place their package in LAYERS): " + "; ".join(found)


def test_no_upward_imports(repository) -> None:
    known, graph = repository
    found = upward(graph, known)
    assert not found, "imports from a lower layer to a higher one: " + "; ".join(found)


def test_few_modules_directly_in_ident() -> None:
    assert len(top_level(ROOT)) <= TOP_LEVEL_MODULES, top_level(ROOT)


def test_no_long_module_without_a_reason(repository) -> None:
    known, _ = repository
    found = too_long(known)
    assert not found, f"over {MAX_LINES} lines without '{REASON}' in the docstring: " + "; ".join(found)


def test_cli_is_thin() -> None:
    found = cli_too_long(ROOT)
    assert found is None, found


# -- the checker on synthetic trees ----------------------------------------------------------
def _tree(root: Path, files: dict[str, str]) -> dict[str, Path]:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return modules(root)


_BASE = {
    "ident/__init__.py": '"""API."""\n',
    "ident/errors.py": '"""Errors."""\n',
    "ident/runtime/__init__.py": "",
    "ident/runtime/threads.py": "import os\n",
    "ident/models/__init__.py": "",
    "ident/models/robot.py": "from ident.errors import X\nfrom ident.runtime import threads\n",
    "ident/dynamics/__init__.py": "",
    "excitation/__init__.py": "",
    "cli.py": "import ident\n",
}


def test_checker_finds_a_circle_through_a_function_level_import(tmp_path: Path) -> None:
    known = _tree(tmp_path, {**_BASE,
                             "ident/dynamics/a.py": "from ident.dynamics import b\n",
                             "ident/dynamics/b.py": "def f():\n    from ident.dynamics.a import g\n"})
    graph = imports(known)
    assert graph["ident.dynamics.a"] == {"ident.dynamics.b"}
    assert circles(graph) == [["ident.dynamics.a", "ident.dynamics.b"]]


def test_checker_follows_relative_imports_and_skips_type_checking(tmp_path: Path) -> None:
    known = _tree(tmp_path, {**_BASE,
                             "ident/dynamics/a.py": "from . import b\nfrom ..models.robot import R\n",
                             "ident/dynamics/b.py": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                                     "    from ident.dynamics.a import A\n")})
    graph = imports(known)
    assert graph["ident.dynamics.a"] == {"ident.dynamics.b", "ident.models.robot"}
    assert graph["ident.dynamics.b"] == set()
    assert circles(graph) == []


def test_checker_finds_an_upward_import(tmp_path: Path) -> None:
    known = _tree(tmp_path, {**_BASE, "ident/runtime/bad.py": "from ident.models.robot import Robot\n",
                             "ident/dynamics/ok.py": "from ident.models import robot\n"})
    graph = imports(known)
    assert upward(graph, known) == ["ident.runtime.bad (ident.runtime) -> ident.models.robot (ident.models)"]
    assert layer("cli", known) == len(LAYERS) - 1 and layer("ident", known) == len(LAYERS) - 2


def test_checker_finds_an_unplaced_package(tmp_path: Path) -> None:
    known = _tree(tmp_path, {**_BASE, "ident/newstage/__init__.py": "", "ident/newstage/thing.py": "",
                             "ident/entry.py": '"""An API entry point."""\n'})
    assert unplaced(known) == ["ident.newstage", "ident.newstage.thing"]
    assert layer("ident.entry", known) == len(LAYERS) - 2


def test_checker_finds_a_long_module_without_a_reason(tmp_path: Path) -> None:
    body = "x = 1\n" * 600
    known = _tree(tmp_path, {**_BASE, "ident/models/short.py": '"""Short."""\n' + "x = 1\n" * 599,
                             "ident/models/long.py": '"""Long."""\n' + body,
                             "ident/models/why.py": f'"""Long.\n\n{REASON} one table of constants.\n"""\n' + body})
    assert too_long(known) == ["ident.models.long: 601 lines"]


def test_checker_counts_the_top_level(tmp_path: Path) -> None:
    _tree(tmp_path, {**_BASE, **{f"ident/m{i}.py": "" for i in range(TOP_LEVEL_MODULES)}})
    assert len(top_level(tmp_path)) == TOP_LEVEL_MODULES + 2  # __init__ and errors as well


def test_checker_finds_a_long_cli(tmp_path: Path) -> None:
    _tree(tmp_path, {**_BASE, "cli.py": "x = 1\n" * MAX_CLI_LINES})
    assert cli_too_long(tmp_path) is None
    (tmp_path / "cli.py").write_text("x = 1\n" * (MAX_CLI_LINES + 1), encoding="utf-8")
    assert cli_too_long(tmp_path) == f"cli.py: {MAX_CLI_LINES + 1} lines (at most {MAX_CLI_LINES})"
