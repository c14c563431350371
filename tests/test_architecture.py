"""Contracts of the code's shape that a review would otherwise have to re-check by hand:
library messages name parameters, not flags (the CLI maps one to the other), and every
dependency pyproject.toml declares is imported by the code it is declared for."""

import ast
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from diffsim import InputError, SimulationError
from diffsim._cli import main

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("diffsim", "identify", "tune")
FLAG = re.compile(r"(?<![\w-])--[a-z]")
# "diffsim import --controller JSON" names a command line to run (or the one that made a
# file: "diffsim simulate --replay" in a recording's provenance): flags after "diffsim CMD" are
# that command's, which no parameter of this one maps to.
COMMAND = re.compile(r"\bdiffsim [a-z]+\b")


def _names_a_flag(text: str) -> bool:
    command = COMMAND.search(text)
    return bool(FLAG.search(text if command is None else text[: command.start()]))


def _is_cli(path: Path) -> bool:
    return "_cli" in path.parts or path.name == "_cli.py"


def _docstrings(tree: ast.Module) -> set[int]:
    scopes = [
        tree,
        *(
            n
            for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
        ),
    ]
    return {
        id(scope.body[0].value)
        for scope in scopes
        if scope.body
        and isinstance(scope.body[0], ast.Expr)
        and isinstance(scope.body[0].value, ast.Constant)
    }


def _flag_strings(path: Path) -> list[tuple[int, str]]:
    """(line, text) of each string literal (f-string parts included, docstrings not) that
    names a command-line flag."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _docstrings(tree)
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in skip
        and _names_a_flag(node.value)
    ]


def test_no_library_string_names_a_command_line_flag():
    # The library cannot know the flags (a Python caller has none): its errors name the
    # parameter (`InputError(..., parameter="window")`) and the CLI shows the flag.
    found = [
        f"{path.relative_to(ROOT)}:{line}: {text!r}"
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
        if not _is_cli(path)
        for line, text in _flag_strings(path)
    ]
    assert not found, "library strings naming flags:\n" + "\n".join(found)


def test_the_check_sees_a_flag_in_an_f_string(tmp_path):
    # The test above must be able to fail: an f-string part and a plain string are both seen.
    probe = tmp_path / "probe.py"
    probe.write_text(
        '"""doc --fine"""\nx = f"{1} try --substeps"\ny = "--force"\n'
        'z = "re-import it (diffsim import --controller JSON)"\nw = "--x; diffsim tune --y"\n'
    )
    assert sorted(line for line, _ in _flag_strings(probe)) == [2, 3, 5]


def test_render_writes_the_flag_where_the_message_names_the_parameter():
    flags = {"bootstrap": "--bootstrap", "delay": "--delay", "window": "--window"}
    e = InputError("bootstrap with delay: no delays", parameter=("bootstrap", "delay"))
    assert e.render(flags) == "--bootstrap with --delay: no delays"
    assert str(e) == "bootstrap with delay: no delays"  # the library's own words
    # Not mentioned: pointed to; unknown to this command: left in library terms.
    assert InputError("too short", parameter="window").render(flags) == "too short (see --window)"
    assert InputError("seed 1.5", parameter="seed").render(flags) == "seed 1.5"
    # The path is not searched: a folder named like the parameter stays as it is.
    e = InputError("window 3: no", path="/window/a.mcap", parameter="window")
    assert e.render(flags) == "/window/a.mcap: --window 3: no"
    # A whole word only: "delays" is not the parameter "delay".
    assert (
        InputError("delays: none", parameter="delay").render(flags) == "delays: none (see --delay)"
    )


@pytest.fixture
def fake_command(tmp_path, monkeypatch):
    """A subcommand `fake` whose run raises the error given to it in `RAISE`."""
    (tmp_path / "fake_command.py").write_text(
        "HELP = 'a test command'\n"
        "RAISE = None\n"
        "def add_arguments(p):\n"
        "    p.add_argument('--bootstrap-block', type=float)\n"
        "    p.add_argument('-o', '--output')\n"
        "def run(args):\n"
        "    raise RAISE\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import diffsim._cli as cli

    real = cli.commands
    monkeypatch.setattr(cli, "commands", lambda: {**real(), "fake": "fake_command"})
    module = __import__("fake_command")
    yield module
    sys.modules.pop("fake_command", None)


def test_the_cli_prints_a_parameter_as_its_flag(fake_command, capsys):
    fake_command.RAISE = InputError(
        "bootstrap_block 0: give a duration > 0 s", parameter="bootstrap_block"
    )
    assert main(["fake", "--bootstrap-block", "0"]) == 2
    err = capsys.readouterr().err
    assert err == "diffsim fake: error: --bootstrap-block 0: give a duration > 0 s\n"
    fake_command.RAISE = SimulationError("diverged; try smaller steps", parameter="output")
    assert main(["fake"]) == 2
    assert capsys.readouterr().err.endswith("try smaller steps (see --output)\n")


def test_a_real_library_error_reaches_the_user_with_its_flag(tmp_path, capsys):
    # diffsim/_files.py says "pass force"; `diffsim import` prints "--force".
    log, out = tmp_path / "log.csv", tmp_path / "out.mcap"
    log.write_text("t,q\n0,0\n0.001,0.1\n")
    out.write_text("old")
    argv = [
        "import",
        str(log),
        "-o",
        str(out),
        "--kind",
        "step",
        "--channel",
        "time=t",
        "--channel",
        "position=q",
    ]
    assert main(argv) == 2
    assert f"{out}: exists; pass --force to replace it" in capsys.readouterr().err
    assert out.read_text() == "old"


# -- dependencies ------------------------------------------------------------------------------

# distribution name -> the module its users import (where the two differ).
IMPORT_NAME = {"mujoco-mjx": "mujoco.mjx", "mcap-ros2-support": "mcap_ros2"}
# Declared but run, not imported: the linter (configured in [tool.ruff], run by CI and by hand).
COMMANDS = {"ruff", "pytest-xdist"}  # run, not imported: a command and a pytest plugin


def _distribution(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[]", requirement.strip(), maxsplit=1)[0].lower()


def _imported(folders) -> set[str]:
    """Dotted names of the modules imported anywhere under `folders` (relative to the root):
    `import a.b` gives a.b, `from a import b` gives a and a.b (b may be a module)."""
    names = set()
    for folder in folders:
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                if isinstance(node, ast.Import):
                    names |= {alias.name for alias in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    names |= {node.module, *(f"{node.module}.{a.name}" for a in node.names)}
    return names


def _unused(requirements, imported: set[str]) -> list[str]:
    out = []
    for distribution in map(_distribution, requirements):
        module = IMPORT_NAME.get(distribution, distribution.replace("-", "_"))
        used = any(name == module or name.startswith(module + ".") for name in imported)
        if not used and distribution not in COMMANDS:
            out.append(distribution)
    return out


def test_every_dependency_is_imported_by_the_packages():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    unused = _unused(project["dependencies"], _imported(PACKAGES))
    assert not unused, f"declared in pyproject.toml, imported by none of {PACKAGES}: {unused}"


def test_every_optional_dependency_is_imported_by_tests_or_benchmarks():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    imported = _imported((*PACKAGES, "tests", "benchmarks"))
    unused = {
        extra: _unused(requirements, imported)
        for extra, requirements in project.get("optional-dependencies", {}).items()
    }
    assert not any(unused.values()), f"optional dependencies imported nowhere: {unused}"


def test_the_dependency_check_can_fail():
    imported = {"numpy", "mujoco", "jax.numpy"}
    assert _unused(["numpy>=2", "jax", "mujoco-mjx>=3", "ruff"], imported) == ["mujoco-mjx"]


# -- the top level -----------------------------------------------------------------------------

TOP_LEVEL = {"pyproject.toml", "README.md", "diffsim", "identify", "tune", "recordings", "tests"}
TOP_LEVEL |= {"benchmarks", "docs", ".ci", ".gitignore"}


def test_the_top_level_is_the_contract():
    # The repository's top level is a contract (issue 16): a new folder (tools/, scripts/)
    # means a file without a home; a script that makes a recording sits in recordings/.
    tracked = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=False
    )
    if tracked.returncode:
        pytest.skip("not a git checkout")
    top = {line.split("/")[0] for line in tracked.stdout.splitlines()}
    assert top <= TOP_LEVEL, f"not in the top-level contract: {sorted(top - TOP_LEVEL)}"
