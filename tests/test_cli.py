"""The `diffsim` program: one console script, the core's subcommands and those the packages above
it register (entry-point group `diffsim.commands`), in the order of the data flow; a cheap
`--help`; and the layers pointing one way (nothing under diffsim/ imports identify or tune)."""

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from diffsim._cli import ORDER, commands, main

ROOT = Path(__file__).resolve().parents[1]
ALL = ["import", "inspect", "export", "simulate", "identify", "report", "passivity", "tune"]


def test_every_subcommand_is_found_in_the_order_of_the_data_flow():
    # A missing one means the installed metadata is stale: `pip install -e .` registers the group.
    assert list(commands()) == ALL == list(ORDER)


def test_help_lists_all_eight_and_imports_no_jax():
    script = (
        "import sys\n"
        "from diffsim._cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit as e:\n    assert e.code == 0\n"
        "print('JAX LOADED' if 'jax' in sys.modules else 'no jax')\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        check=True,
    ).stdout
    listed = [m[1] for m in re.finditer(r"^    (\S+)", out, re.M)]  # not the wrapped help lines
    assert [name for name in listed if name in ALL] == ALL
    assert out.strip().endswith("no jax")


@pytest.mark.parametrize("name", ALL)
def test_each_subcommand_has_help(name, capsys):
    with pytest.raises(SystemExit) as e:
        main([name, "--help"])
    assert e.value.code == 0
    assert f"usage: diffsim {name}" in capsys.readouterr().out


def _imports(path: Path):
    """Every module a file imports, at the top or inside functions, made absolute."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                yield ".".join(base + ([node.module] if node.module else []))
            else:
                yield node.module


def test_the_core_imports_neither_identify_nor_tune():
    found = [
        f"{path.relative_to(ROOT)}: {name}"
        for path in sorted((ROOT / "diffsim").rglob("*.py"))
        for name in _imports(path)
        if name.split(".")[0] in ("identify", "tune")
    ]
    assert found == []


def test_identify_does_not_import_tune():
    found = [
        f"{path.relative_to(ROOT)}: {name}"
        for path in sorted((ROOT / "identify").rglob("*.py"))
        for name in _imports(path)
        if name.split(".")[0] == "tune"
    ]
    assert found == []


def test_a_bug_of_ours_is_one_line_exit_1_and_a_pointer_to_report_it(tmp_path, monkeypatch, capsys):
    # What no validation layer caught (issue 20: the top-level handler): never a traceback.
    import diffsim._cli.inspect as inspect_command

    def broken(args):
        raise RuntimeError("an invariant of ours failed")

    monkeypatch.setattr(inspect_command, "run", broken)
    monkeypatch.delenv("DIFFSIM_TRACEBACK", raising=False)
    assert main(["inspect", str(tmp_path / "x.mcap")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("diffsim inspect: internal error: RuntimeError: an invariant of ours")
    assert "This is a bug in diffsim" in err and "please report it" in err
