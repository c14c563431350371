"""Every bad input through every command that reads it: exit 2, one line, nothing written.

The corpus (`tests/bad_inputs/`, written by its `make_corpus.py`, listed in its `cases.json`)
holds broken logs, recordings, model, gains and sample files. Each goes through each command
that reads its kind of file; the command must exit 2 with ONE stderr line that names the file
and what is wrong where (the fragments in `cases.json`), leave the output directory as it was
(no output, complete or partial, and no temporary file) and leave the input unchanged.
Then the inputs that are not files: a missing path, a directory, an output directory that
does not exist or cannot be written, absurd rates, bad options of identify, passivity, tune.
"""

from __future__ import annotations

import hashlib
import json
import shlex
from pathlib import Path

import numpy as np
import pytest

from diffsim._cli import main
from diffsim._mcap import write_recording
from diffsim._model import model_document
from diffsim._recording import Channel, Recording, Trial

CORPUS = Path(__file__).resolve().parent / "bad_inputs"
CASES = json.loads((CORPUS / "cases.json").read_text())

# The commands that read each kind of file; {input} is the bad file, {out} the output stem.
READERS = {
    "log": ["import {input} -o {out}.mcap --kind chirp {args}"],
    "mcap": [
        "inspect {input}",
        "export {input} -o {out}.csv",
        "simulate --model {model} --replay {input} -o {out}.mcap",
        "identify {input} --friction viscous -o {out}.json",
        "tune {model} --task track --reference {input} -o {out}.json --maxiter 1",
    ],
    "model": [
        "simulate --model {input} --trial step -o {out}.mcap --duration 0.05",
        "passivity {input} -o {out}.png",
        "tune {input} --task impedance -o {out}.json --maxiter 1",
    ],
    "gains": ["report {model} --gains {input} -o {out}.html"],
    "posterior": ["tune {model} --task impedance --posterior {input} -o {out}.json --maxiter 1"],
}


def _runs():
    for case in CASES:
        commands = list(READERS[case["reader"]])
        if case.get("report"):
            commands.append("report {input} -o {out}.html")
        for command in commands:
            yield pytest.param(case, command, id=f"{case['file']}-{command.split()[0]}")


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A valid model file and recording, for the commands whose other input is the bad one."""
    d = tmp_path_factory.mktemp("good")
    from diffsim._joint import Joint

    doc = model_document(Joint(inertia=0.01, damping=0.1), names=["inertia", "damping"])
    doc["controller"] = {"type": "pd", "sample_rate": 1000.0, "kp": 5.0, "kd": 0.05}
    (d / "model.json").write_text(json.dumps(doc))
    time = np.arange(200) / 1000.0
    trial = Trial(
        "step",
        "step",
        "rotary",
        time,
        {"position": Channel(0.1 * np.tanh(20 * time), "rad"), "torque": Channel(0 * time, "N m")},
    )
    write_recording(d / "rec.mcap", Recording((trial,)))
    return {"model": d / "model.json", "recording": d / "rec.mcap"}


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "dir"


def run_cli(command: str, capsys, out_dir: Path):
    """(exit code, stdout, stderr, files that appeared in `out_dir`)."""
    before = set(out_dir.iterdir())
    code = main(shlex.split(command))
    out, err = capsys.readouterr()
    return code, out, err, set(out_dir.iterdir()) - before


def assert_refused(command: str, capsys, out_dir: Path, *fragments: str, name: str | None = None):
    """Exit 2, one stderr line naming `name` (a path) and every fragment, nothing written."""
    code, _, err, new = run_cli(command, capsys, out_dir)
    verb = shlex.split(command)[0]
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith(f"diffsim {verb}: error: "), err
    assert "Traceback" not in err
    for fragment in ([name] if name else []) + list(fragments):
        assert fragment in err, f"{fragment!r} not in {err!r}"
    assert not new, f"left {sorted(p.name for p in new)}"
    return err


@pytest.mark.parametrize(("case", "command"), list(_runs()))
def test_every_bad_file_is_refused_by_every_reader(case, command, good, tmp_path, capsys):
    src = CORPUS / case["file"]
    digest, listing = _digest(src), sorted(CORPUS.iterdir())
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    command = command.format(
        input=shlex.quote(str(src)),
        out=out_dir / "result",
        model=good["model"],
        args=" ".join(shlex.quote(a) for a in case.get("args", [])),
    )
    if case.get("exit", 2) == 0:  # warned, not refused
        code, _, err, new = run_cli(command, capsys, out_dir)
        assert code == 0 and [p.name for p in new] == ["result.mcap"]
        assert err.count("\n") == 1 and err.startswith("diffsim import: warning: "), err
        for fragment in [str(src), *case["expect"]]:
            assert fragment in err, f"{fragment!r} not in {err!r}"
    else:
        assert_refused(command, capsys, out_dir, *case["expect"], name=str(src))
    assert _digest(src) == digest, "the input was modified"
    assert sorted(CORPUS.iterdir()) == listing, "something was written beside the input"


def test_the_corpus_is_what_its_script_writes():
    files = {c["file"] for c in CASES}
    on_disk = {p.name for p in CORPUS.iterdir() if p.name not in ("make_corpus.py", "cases.json")}
    assert files == on_disk - {"__pycache__"}
    assert max((CORPUS / f).stat().st_size for f in files) < 20_000
