"""Small errors of a new user's first runs: each is one line
``error: ...`` on stderr with exit code 2, never a box, a traceback or a silently wrong result.

* Argument-parser errors (unknown option or command, missing argument or option value, bad
  value, extra argument) of every command, through ``CliRunner`` and through ``main()``.
* URDF files that are not one tree: a link that is the child of two joints, joints forming a
  loop (also one apart from the tree, formerly "no moving joints"), a joint connecting a link to
  itself, several roots, no link, a joint whose parent or child link does not exist, doubled
  names; a xacro file, lower > upper, a negative effort or velocity limit.
* Figure options (``--plot``): a name whose extension matplotlib cannot write is refused before
  any work; the others are written in the format the extension says.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cli_checks import one_line_error, run
from ident.errors import FigureFormatError, ModelError

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"






# -- 1. argument-parser errors -------------------------------------------------------------------
#: Per command, arguments that make the parser fail, with what the message must say.
PARSER_ERRORS = [
    (["model"], "Missing argument 'MODEL'"),
    (["model", "m.yaml", "--samples", "abc"], "'--samples'"),
    (["model", "m.yaml", "--samples", "0"], "'--samples'"),  # below its min=1
    (["model", "m.yaml", "--json=yes"], "'--json' does not take a value"),
    (["model", "m.yaml", "extra"], "unexpected extra argument"),
    (["fit", "a.csv"], "Missing option '--model'"),
    (["fit", "a.csv", "--model"], "'--model' requires an argument"),
    (["fit", "a.csv", "--model", "m.yaml", "--cutoff", "fast"], "'--cutoff'"),
    (["fit", "a.csv", "--model", "m.yaml", "--bogus"], "No such option: --bogus"),
    (["simulate", "m.yaml", "--trajectory", "multisine", "--out", "x.csv", "--rate"], "'--rate' requires an argument"),
    (["simulate", "m.yaml", "--trajectory", "multisine", "--out", "x.csv", "--encoder-counts", "1.5"], "'--encoder-counts'"),
    (["design", "m.yaml"], "Missing option '--out'"),
    (["design", "m.yaml", "--out", "d.json", "--duration", "ten"], "'--duration'"),
    (["validate", "fit.json"], "Missing argument 'LOG'"),
    (["report"], "Missing argument 'FIT.json'"),
    (["fleet", "rows.csv", "--out", "o", "--k", "x"], "'--k'"),
    (["export", "fit.json", "--mjcf"], "'--mjcf' requires an argument"),
    (["torque", "fit.json", "--no-such-option"], "No such option: --no-such-option"),
    (["size", "m.yaml"], "Missing option '--trajectory'"),
    (["frame", "--bogus"], "No such option: --bogus"),
]


@pytest.mark.parametrize(("args", "fragment"), PARSER_ERRORS, ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_parser_error_is_one_line(args: list[str], fragment: str) -> None:
    line = one_line_error(run(*args), fragment)
    assert line.endswith(f" {args[0]} --help'"), line  # points to the command's help


@pytest.mark.parametrize("args", [["no-such-command"], ["--bogus"], ["modle", "x"]])
def test_root_parser_error_is_one_line(args: list[str]) -> None:
    line = one_line_error(run(*args))
    assert line.endswith(" --help'") and ("No such command" in line or "No such option" in line), line


def test_help_and_version_unchanged() -> None:
    res = run()  # no arguments: the help, on stdout, with click's exit code for a usage error
    assert res.exit_code == 2 and res.stderr == "" and "Usage:" in res.stdout and "simulate" in res.stdout
    for args in (["--help"], ["fit", "--help"], ["validate", "--help"]):
        res = run(*args)
        assert res.exit_code == 0 and res.stderr == "" and "Usage:" in res.stdout and "╭" in res.stdout, res.output
    res = run("--version")
    assert res.exit_code == 0 and res.stdout.startswith("ident ")


def test_parser_error_through_main() -> None:
    """The installed entry point (``cli:main``) gives the same line, with the program's name."""
    cmd = [sys.executable, str(ROOT / "cli.py"), "simulate", "m.yaml", "--rate"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert res.returncode == 2 and res.stdout == "", (res.returncode, res.stdout, res.stderr)
    assert res.stderr.splitlines() == [
        "error: cli.py simulate: Option '--rate' requires an argument; see 'cli.py simulate --help'"
    ]


# -- 2. URDF that is not one tree ----------------------------------------------------------------
def _link(name: str) -> str:
    return f'<link name="{name}"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1"/></inertial></link>'


def _joint(name: str, parent: str, child: str, kind: str = "revolute") -> str:
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')


#: URDF bodies (links and joints) and fragments of the one-line error each must give.
BAD_TREES = {
    "two_parents": ([*map(_link, "base a b c".split()), _joint("j1", "base", "a"), _joint("j2", "base", "b"),
                     _joint("j3", "a", "c"), _joint("j4", "b", "c")],
                    ["link 'c' is the child of two joints, 'j3' (parent link 'a') and 'j4' (parent link 'b')",
                     "closed chain", "loops:", "datasets/five_bar/urdf_overlay.yaml"]),
    # a loop apart from the tree's root: used to end as "no moving joints"
    "loop_apart": ([*map(_link, "base a b".split()), _joint("j1", "a", "b"), _joint("j2", "b", "a")],
                   ["joints 'j2', 'j1' form a loop (links b → a → b)", "loops:"]),
    "loop_everything": ([*map(_link, "a b c".split()), _joint("j1", "a", "b"), _joint("j2", "b", "c"),
                         _joint("j3", "c", "a")],
                        ["joints 'j2', 'j3', 'j1' form a loop (links b → c → a → b)"]),
    # a loop beside a valid tree: used to be read silently, the loop's joints dropped
    "loop_beside_tree": ([*map(_link, "base x a b".split()), _joint("j0", "base", "x"), _joint("j1", "a", "b"),
                          _joint("j2", "b", "a")],
                         ["joints 'j2', 'j1' form a loop"]),
    "self_loop": ([*map(_link, "base a".split()), _joint("j1", "base", "a"), _joint("j2", "a", "a")],
                  ["joint 'j2' connects link 'a' to itself"]),
    "two_roots": ([*map(_link, "base a stray".split()), _joint("j1", "base", "a")],
                  ["2 root links (the child of no joint): 'base', 'stray'", "connect each extra root"]),
    "no_link": ([], ["no <link> element"]),
    "missing_child": ([_link("base"), _joint("j1", "base", "arm")],
                      ["joint 'j1' <child link=\"arm\">: no <link> of that name (links: 'base')", "add the link"]),
    "missing_parent": ([_link("a"), _joint("j1", "world", "a")],
                       ["joint 'j1' <parent link=\"world\">: no <link> of that name"]),
    # a doubled link name used to be read silently, the second <link> replacing the first
    "doubled_link": ([*map(_link, "base a a".split()), _joint("j1", "base", "a")],
                     ["two <link> elements named 'a'"]),
    "doubled_joint": ([*map(_link, "base a b".split()), _joint("j1", "base", "a"), _joint("j1", "a", "b")],
                      ["two <joint> elements named 'j1'"]),
    "fixed_only": ([*map(_link, "base a".split()), _joint("j1", "base", "a", "fixed")],
                   ["no moving (revolute, continuous or prismatic) joint"]),
}


#: Found by the sweep: URDF inputs that were read without a word (a xacro file ended as "no moving
#: joints"; lower > upper and a negative effort meant "no limit").
BAD_URDFS = {
    "xacro": ('<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r"><xacro:property name="l" value="1"/>'
              + _link("base") + '<xacro:macro name="seg" params="n"><link name="${n}"/></xacro:macro></robot>',
              ["has xacro macros", "xacro FILE > robot.urdf"]),
    "lower_above_upper": ('<robot name="r">' + _link("base") + _link("a")
                          + _joint("j1", "base", "a").replace('lower="-1" upper="1"', 'lower="1" upper="-1"') + "</robot>",
                          ['joint \'j1\' <limit lower="1" upper="-1">: lower > upper']),
    "negative_effort": ('<robot name="r">' + _link("base") + _link("a")
                        + _joint("j1", "base", "a").replace('effort="1"', 'effort="-5"') + "</robot>",
                        ['joint \'j1\' <limit effort="-5">: must be ≥ 0']),
}


@pytest.mark.parametrize("case", sorted(BAD_URDFS))
def test_urdf_sweep_findings(tmp_path: Path, case: str) -> None:
    path = tmp_path / f"{case}.urdf"
    path.write_text(BAD_URDFS[case][0], encoding="utf-8")
    one_line_error(run("model", path), *BAD_URDFS[case][1])


def _urdf(tmp_path: Path, case: str) -> Path:
    path = tmp_path / f"{case}.urdf"
    path.write_text('<robot name="r">' + "".join(BAD_TREES[case][0]) + "</robot>", encoding="utf-8")
    return path


@pytest.mark.parametrize("case", sorted(BAD_TREES))
def test_urdf_not_one_tree(tmp_path: Path, case: str) -> None:
    from ident.models.urdf import read_urdf

    path = _urdf(tmp_path, case)
    with pytest.raises(ModelError) as info:
        read_urdf(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    for fragment in BAD_TREES[case][1]:
        assert fragment in message, (fragment, message)


@pytest.mark.parametrize("case", ["two_parents", "loop_apart"])
def test_urdf_loop_from_the_command_line(tmp_path: Path, case: str) -> None:
    one_line_error(run("model", _urdf(tmp_path, case)), *BAD_TREES[case][1])


def test_urdf_tree_still_read(tmp_path: Path) -> None:
    """The same links as a tree (j4 left out, as a loop closure would be) is read."""
    from ident.models.urdf import read_urdf

    path = tmp_path / "tree.urdf"
    path.write_text('<robot name="r">' + "".join(BAD_TREES["two_parents"][0][:-1]) + "</robot>", encoding="utf-8")
    assert [j.name for j in read_urdf(path).joints] == ["j1", "j2", "j3"]


# -- 3. figure formats ---------------------------------------------------------------------------
@pytest.mark.parametrize(("name", "fmt"), [("a.png", "png"), ("b.PDF", "pdf"), ("c.svg", "svg"), ("d e/ü.jpg", "jpg")])
def test_figure_format_from_extension(name: str, fmt: str) -> None:
    from ident.files.figures import figure_format

    assert figure_format(name) == fmt


@pytest.mark.parametrize(("name", "fragment"), [("x.txt", "'.txt' is not a figure format"), ("x", "no extension"),
                                                ("x.png.bak", "'.bak'")])
def test_figure_format_refused(name: str, fragment: str) -> None:
    from ident.files.figures import figure_format

    with pytest.raises(FigureFormatError) as info:
        figure_format(name)
    assert str(info.value).startswith(f"{name}: ") and fragment in str(info.value) and ".png, .ps" in str(info.value)


def test_pgf_only_with_its_tex() -> None:
    """matplotlib's pgf writer runs TeX: offered only when that program is installed."""
    import matplotlib

    from ident.files.figures import figure_formats

    assert ("pgf" in figure_formats()) == (shutil.which(matplotlib.rcParams["pgf.texsystem"]) is not None)


@pytest.mark.parametrize(("name", "magic"), [("f.pdf", b"%PDF"), ("f.svg", b"<svg"), ("f.png", b"\x89PNG")])
def test_save_figure_writes_the_extensions_format(tmp_path: Path, name: str, magic: bytes) -> None:
    import matplotlib.pyplot as plt

    from ident.files.figures import save_figure

    fig = plt.figure()
    fig.gca().plot([0, 1], [1, 0])
    path = save_figure(fig, tmp_path / name, force=False, dpi=50)
    assert magic in path.read_bytes()[:400] and not plt.get_fignums()


@pytest.mark.parametrize("args", [
    # the inputs do not exist: the figure's name is refused first, before any work
    ["validate", "missing_fit.json", "missing.csv", "--plot", "{tmp}/v.txt"],
    ["design", str(MODEL), "--out", "{tmp}/d.json", "--plot", "{tmp}/d.txt"],
    ["size", str(MODEL), "--trajectory", "missing.csv", "--plot", "{tmp}/s"],
])
def test_plot_extension_refused_before_work(tmp_path: Path, args: list[str]) -> None:
    one_line_error(run(*(a.format(tmp=tmp_path) for a in args)), "error: --plot ", "end the name with one of", ".pdf")
    assert list(tmp_path.iterdir()) == []


def test_validate_plot_as_svg(tmp_path: Path) -> None:
    log = tmp_path / "log.csv"
    assert run("simulate", MODEL, "--trajectory", "multisine", "--duration", "8", "--out", log).exit_code == 0
    assert run("fit", log, "--model", MODEL, "--out", tmp_path / "fit.json").exit_code == 0
    res = run("validate", tmp_path / "fit.json", log, "--plot", tmp_path / "figure dir" / "v.svg")
    assert res.exit_code == 0, res.output
    assert b"<svg" in (tmp_path / "figure dir" / "v.svg").read_bytes()[:400]


# -- 4. found by the sweep -----------------------------------------------------------------------
def test_log_given_as_model_is_a_short_line(tmp_path: Path) -> None:
    """A CSV log passed as the model file is read as one YAML string: the error quotes its start
    and its length, not the whole file (it used to print all of a 2.5 MB log as the line)."""
    log = tmp_path / "log.csv"
    log.write_text("t,q_a,tau_a\n" + "".join(f"{k / 1000},{k},{k}\n" for k in range(20000)), encoding="utf-8")
    line = one_line_error(run("model", log), "top level: expected a mapping of fields, got 't,q_a,tau_a", "characters)")
    assert len(line) < 300, len(line)


@pytest.mark.parametrize("command", [["model"], ["fit", str(MODEL), "--model"], ["frame"]])
def test_a_directory_where_a_file_is_expected(tmp_path, command) -> None:
    """A directory given for a model file or a points CSV is named as such, not as a missing
    file or Python's ``[Errno 21]``."""
    one_line_error(run(*command, tmp_path), str(tmp_path), "is a directory")


@pytest.mark.parametrize("command", ["model", "simulate", "design"])
def test_negative_seed_is_a_parser_error(tmp_path, command) -> None:
    """numpy refuses negative seeds deep inside the work; the parser refuses them up front."""
    one_line_error(run(command, MODEL, "--seed", -1, "--out", tmp_path / "x.csv"), "'--seed'", f"{command} --help")
