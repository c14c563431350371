"""README.md's examples, run as written: every ```sh and ```python block, top to bottom, in a
temporary copy of the repository, with `diffsim` on PATH being `python -m diffsim` of that copy.

A block is left out only where the line right above its opening fence is an HTML comment
`<!-- readme-test: skip: WHY -->` (never run here: a virtual environment, the test suite
itself) or `<!-- readme-test: slow: WHY -->` (run by `pytest -m slow` only); WHY is required.
New blocks need nothing: they run in their place in the sequence. A slow block must not make
a file that a later default block reads (the default run would miss it).
"""

from __future__ import annotations

import dataclasses
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
RUN = ("sh", "python")
_MARK = re.compile(r"<!--\s*readme-test:\s*(skip|slow)\s*:\s*(\S.*?)\s*-->")
_BLOCK_TIMEOUT = 1800  # seconds: a hang, not load (the MCMC block took over 900 s at load 17)


@dataclasses.dataclass(frozen=True)
class Block:
    line: int  # README line of the opening fence (1-based)
    language: str
    code: str
    mark: str | None  # None, "skip" or "slow"
    why: str | None


def blocks(text: str) -> list[Block]:
    """The fenced blocks of a markdown text, with the mark above each (if any)."""
    found, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        fence = re.fullmatch(r"```(\S*)\s*", lines[i])
        if not fence:
            i += 1
            continue
        start, language = i, fence.group(1)
        end = next((j for j in range(i + 1, len(lines)) if lines[j].strip() == "```"), None)
        assert end is not None, f"README.md:{start + 1}: a code block is never closed"
        above = lines[start - 1].strip() if start else ""
        mark = _MARK.fullmatch(above)
        if above.startswith("<!--") and "readme-test" in above:
            assert mark, (
                f"README.md:{start}: {above!r} is not `<!-- readme-test: skip|slow: WHY -->`"
            )
        found.append(
            Block(
                start + 1,
                language,
                "\n".join(lines[start + 1 : end]) + "\n",
                mark.group(1) if mark else None,
                mark.group(2) if mark else None,
            )
        )
        i = end + 1
    return found


def _runnable(include_slow: bool) -> list[Block]:
    return [
        b
        for b in blocks(README.read_text())
        if b.language in RUN and (b.mark is None or (include_slow and b.mark == "slow"))
    ]


def _copy_repository(destination: Path) -> None:
    """The files a fresh clone of this checkout would hold (tracked, and new files git does
    not ignore), so outputs, caches and virtual environments do not travel."""
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.decode()
    for name in filter(None, listed.split("\0")):
        source = ROOT / name
        if source.is_file():  # a file deleted but not yet staged is listed too
            target = destination / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)


def _environment(clone: Path, bin_dir: Path) -> dict[str, str]:
    bin_dir.mkdir()
    shim = bin_dir / "diffsim"
    shim.write_text(f'#!/bin/sh\nexec {shlex.quote(sys.executable)} -m diffsim "$@"\n')
    shim.chmod(0o755)
    python = bin_dir / "python"  # blocks that run a script say `python`, as in a venv
    python.write_text(f'#!/bin/sh\nexec {shlex.quote(sys.executable)} "$@"\n')
    python.chmod(0o755)
    env = dict(os.environ)
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = str(clone)
    env["MPLBACKEND"] = "Agg"
    # A user's first session: the compilation cache on (the default), and empty.
    env["DIFFSIM_COMPILATION_CACHE"] = str(bin_dir.parent / "jax-cache")
    env.pop("PYTHONSTARTUP", None)
    return env


def _run_sequence(tmp_path: Path, sequence: list[Block]) -> list[tuple[Block, float]]:
    clone = tmp_path / "clone"
    clone.mkdir()
    _copy_repository(clone)
    env = _environment(clone, tmp_path / "bin")
    timings = []
    for block in sequence:
        if block.language == "sh":
            command = ["bash", "-euo", "pipefail", "-c", block.code]
        else:
            command = [sys.executable, "-c", block.code]
        started = time.perf_counter()
        done = subprocess.run(
            command,
            cwd=clone,
            env=env,
            capture_output=True,
            text=True,
            timeout=_BLOCK_TIMEOUT,
        )
        elapsed = time.perf_counter() - started
        assert done.returncode == 0, (
            f"README.md:{block.line}: the {block.language} block exited {done.returncode} "
            f"after {elapsed:.0f} s\n--- stdout\n{done.stdout[-4000:]}\n"
            f"--- stderr\n{done.stderr[-4000:]}"
        )
        assert "Traceback (most recent call last)" not in done.stderr, (
            f"README.md:{block.line}: a traceback on stderr\n{done.stderr[-4000:]}"
        )
        timings.append((block, elapsed))
        print(f"README.md:{block.line}: {block.language} block {elapsed:6.1f} s", flush=True)
    return timings


def test_readme_marks_are_well_formed_and_the_examples_use_only_shipped_files():
    """Checked without running anything: each mark has its reason; no block reads the
    developers' ../shared data; no two blocks write the same file unless the later one says
    --force (the `-o swing.mcap` collision)."""
    every = blocks(README.read_text())
    assert [b for b in every if b.language in RUN and b.mark is None], "no README block runs"
    written: dict[str, int] = {}
    for block in every:
        if block.language not in RUN:
            continue
        assert "../shared" not in block.code, (
            f"README.md:{block.line}: ../shared is not in a user's clone; ship the file in "
            "recordings/ or make it in an earlier block"
        )
        if block.mark is not None:
            continue
        for command in re.split(r"(?<!\\)\n", block.code):
            flat = command.replace("\\\n", " ")
            for output in re.findall(r"(?:^|\s)(?:-o|--output)\s+(\S+)", flat):
                assert output not in written or "--force" in flat, (
                    f"README.md:{block.line}: {output} was written by the block at line "
                    f"{written[output]} already; name it differently (or say --force)"
                )
                written[output] = block.line


def test_readme_mark_parser_reads_marks_and_reasons():
    text = (
        "<!-- readme-test: skip: makes a venv -->\n```sh\nfalse\n```\n\n"
        "```sh\ntrue\n```\n<!-- readme-test: slow: ten strides -->\n```python\npass\n```\n"
    )
    got = [(b.line, b.language, b.mark, b.why) for b in blocks(text)]
    assert got == [
        (2, "sh", "skip", "makes a venv"),
        (6, "sh", None, None),
        (10, "python", "slow", "ten strides"),
    ]
    with pytest.raises(AssertionError, match="not `<!-- readme-test"):
        blocks("<!-- readme-test: skip -->\n```sh\ntrue\n```\n")


def test_readme_examples_run_top_to_bottom(tmp_path):
    """Every unmarked block of README.md, in order, in a fresh copy of the repository: exit 0
    and no traceback. Some minutes on the shared 2-core machine (the blocks use small
    --steps, --maxiter and --strides for that)."""
    _run_sequence(tmp_path, _runnable(include_slow=False))


@pytest.mark.slow
def test_readme_examples_with_the_slow_ones_run_top_to_bottom(tmp_path):
    sequence = _runnable(include_slow=True)
    if all(b.mark is None for b in sequence):
        pytest.skip("README.md marks no block slow")
    _run_sequence(tmp_path, sequence)


def test_the_shipped_source_logs_are_the_reference_data_unchanged():
    from tests.conftest import SHARED, SOURCE

    pairs = [
        (SOURCE / "DATA_EMPS.mat", SHARED / "emps" / "DATA_EMPS.mat"),
        (SOURCE / "free_swing_01.txt", SHARED / "rotary_pendulum" / "free_swing_01.txt"),
    ]
    if not all(shared.exists() for _, shared in pairs):
        pytest.skip("the reference data (../shared) is not beside this checkout")
    for shipped, shared in pairs:
        assert shipped.read_bytes() == shared.read_bytes(), shipped
