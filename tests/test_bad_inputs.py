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
import os
import shlex
from pathlib import Path

import numpy as np
import pytest

from diffsim._cli import main
from diffsim._mcap import write_recording
from diffsim._recording import Channel, Recording, Trial
from diffsim.documents.model import model_document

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
    "report": ["report {input} -o {out}.html"],  # MODEL.json fine for a model, not a report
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


# -- inputs that are not files ------------------------------------------------------------------

# Every argument that names an input file; {path} is the bad path.
INPUT_ARGUMENTS = [
    "import {path} -o {out}.mcap --kind step --channel time=0 --channel position=1",
    "inspect {path}",
    "export {path} -o {out}.csv",
    "simulate --model {path} --trial step -o {out}.mcap",
    "simulate --model {model} --replay {path} -o {out}.mcap",
    "identify {path} --friction viscous -o {out}.json",
    "identify {recording} --validate {path} --friction viscous -o {out}.json",
    "passivity {path}",
    "tune {path} --task impedance -o {out}.json",
    "tune {model} --task track --reference {path} -o {out}.json",
    "tune {model} --task impedance --posterior {path} -o {out}.json",
    "report {path} -o {out}.html",
    "report {model} --gains {path} -o {out}.html",
]


def _format(command: str, good, out_dir: Path, **paths) -> str:
    return command.format(
        out=out_dir / "result", model=good["model"], recording=good["recording"], **paths
    )


@pytest.mark.parametrize(
    "command", INPUT_ARGUMENTS, ids=[f"{i}-{c.split()[0]}" for i, c in enumerate(INPUT_ARGUMENTS)]
)
@pytest.mark.parametrize(("what", "fragment"), [("missing", "no such file"), ("dir", "directory")])
def test_a_missing_path_or_a_directory_is_refused(command, what, fragment, good, tmp_path, capsys):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    path = tmp_path / ("nothing.here" if what == "missing" else "a_directory")
    if what == "dir":
        path.mkdir()
    err = assert_refused(
        _format(command, good, out_dir, path=path), capsys, out_dir, name=str(path)
    )
    assert fragment in err.lower()


# Every command that writes a file; {o} is the output path.
OUTPUT_COMMANDS = [
    "import {log} -o {o} --kind step --channel time=t --channel position=q",
    "export {recording} -o {o}",
    "simulate --model {model} --trial step --duration 0.05 -o {o}",
    "identify {recording} --friction viscous -o {o}",
    "passivity {model} -o {o}",
    "tune {model} --task impedance --maxiter 1 -o {o}",
    "report {model} -o {o}",
]


@pytest.fixture
def log(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t,q\n0,0\n0.001,0.1\n0.002,0.2\n")
    return path


@pytest.mark.parametrize("command", OUTPUT_COMMANDS, ids=lambda c: c.split()[0])
@pytest.mark.parametrize(
    ("where", "fragment"),
    [
        ("missing_dir/out.x", "directory {parent} does not exist"),
        ("log.csv/out.x", "{parent} is not a directory"),
        ("a_directory", "is a directory; give a file name"),
    ],
)
def test_an_output_that_cannot_be_written_is_refused_before_any_work(
    command, where, fragment, good, log, tmp_path, capsys
):
    (tmp_path / "a_directory").mkdir()
    out = tmp_path / where
    digest = _digest(log)
    full = _format(command, good, tmp_path, o=out, log=log) + " --force"
    assert_refused(full, capsys, tmp_path, fragment.format(parent=out.parent), name=str(out))
    assert _digest(log) == digest and not list((tmp_path / "a_directory").iterdir())


QUICK_WRITERS = [c for c in OUTPUT_COMMANDS if c.split()[0] in ("import", "export", "report")]


@pytest.mark.parametrize("command", QUICK_WRITERS, ids=lambda c: c.split()[0])
def test_a_directory_that_refuses_the_file_is_one_line(
    command, good, log, tmp_path, capsys, monkeypatch
):
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    out = tmp_path / "out.x"
    full = _format(command, good, tmp_path, o=out, log=log)
    assert_refused(full, capsys, tmp_path, "Permission denied", name=str(out))


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes in read-only dirs"
)
def test_a_read_only_directory_is_refused_before_any_work(good, tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        command = f"export {good['recording']} -o {locked / 'out.csv'}"
        assert_refused(command, capsys, locked, f"directory {locked} is not writable")
    finally:
        locked.chmod(0o700)


# -- absurd numbers -----------------------------------------------------------------------------

RATE_COMMANDS = [
    "import {log} -o {out}.mcap --kind step --channel position=q --rate {rate}",
    "simulate --model {model} --trial step --duration 0.05 -o {out}.mcap --rate {rate}",
    "passivity {model} --rate {rate}",
    "tune {model} --task impedance --maxiter 1 -o {out}.json --rate {rate}",
]


@pytest.mark.parametrize("command", RATE_COMMANDS, ids=lambda c: c.split()[0])
@pytest.mark.parametrize("rate", ["0", "-1000", "1e12", "nan", "inf"])
def test_absurd_rates_are_refused(command, rate, good, log, tmp_path, capsys):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    full = _format(command, good, out_dir, log=log, rate=rate)
    err = assert_refused(full, capsys, out_dir)
    assert "rate" in err and (rate in err or str(float(rate)) in err or "1e+12" in err)


SIMULATE = "simulate --model {model} --trial {trial} -o {out}.mcap "
TUNE = "tune {model} -o {out}.json --task "
FIT = "identify {recording} --friction viscous -o {out}.json "
OPTIONS = [
    (SIMULATE + "--duration 0", "--duration 0.0 must be a finite number > 0"),
    (SIMULATE + "--duration -2", "--duration -2.0 must be"),
    (SIMULATE + "--duration nan", "--duration nan"),
    (SIMULATE + "--duration 0.0005", "fewer than 2"),
    (SIMULATE + "--duration 1e9", "more than 1e+08 samples"),
    (SIMULATE + "--substeps 0", "--substeps 0 must be 1 or more"),
    (SIMULATE + "--noise -0.1", "--noise -0.1 must be a finite number >= 0"),
    (SIMULATE + "--counts 0", "--counts 0 must be > 0"),
    (SIMULATE + "--amplitude inf", "--amplitude inf is not finite"),
    (SIMULATE + "--f0 -1", "--f0 -1.0"),
    (SIMULATE + "--frequency 0", "--frequency 0.0"),
    (SIMULATE + "--initial-position nan", "--initial-position nan is not finite"),
    ("simulate --model {model} --replay {nopos} -o {out}.mcap", "trial 'a' has no position"),
    ("passivity {model} --kp nan", "--kp nan is not finite"),
    ("passivity {model} --quantisation -1", "--quantisation -1.0 must be"),
    ("passivity {model} --delay -0.001", "--delay -0.001"),
    (TUNE + "impedance --margin -1", "--margin -1.0 must be"),
    (TUNE + "impedance --torque-limit 0", "--torque-limit 0.0"),
    (TUNE + "track --velocity-limit nan", "--velocity-limit nan"),
    (TUNE + "track --duration nan", "--duration"),
    (TUNE + "track --reference {nopos}", "no 'reference' or 'position'"),
    (TUNE + "track --reference {recording} --trial x", "no trial named 'x'"),
    ("identify {nopos} --friction viscous -o {out}.json", "no 'position' channel"),
    (FIT + "--fix intertia=1", "unknown parameter 'intertia'"),
    (FIT + "--fix inertia", "--fix 'inertia' is not NAME=VALUE"),
    (FIT + "--fix inertia=nan", "not finite"),
    (FIT + "--bounds inertia=3:1", "LO must be below HI"),
    (FIT + "--bounds inertia=3", "--bounds 'inertia=3' is not NAME=LO:HI"),
    (FIT + "--bounds bogus=1:2", "unknown parameter 'bogus'"),
    (FIT + "--fix inertia=1 --bounds inertia=0.5:2", "both fixed and bounded"),
    (FIT + "--trial zz", "--trial 'zz': no such trial"),
    (FIT + "--mcmc --walkers 0", "--walkers 0 must be an even number"),
    (FIT + "--mcmc --steps 0", "--steps 0 must be at least 1"),
    (FIT + "--mcmc --steps abc", "--steps 'abc' is not a whole number"),
    (FIT + "--mcmc --resume", "--resume: no checkpoint"),
    (FIT + "--mcmc --priors {missing}", "{missing}: no such file"),
]
OPTIONS += [  # non-physical --fix / --bounds values: refused before any recording is read
    (FIT + "--fix inertia=-1", "--fix inertia=-1: parameter 'inertia'"),
    (FIT.replace("viscous", "stribeck") + "--fix stribeck_velocity=0", "stribeck_velocity"),
    (FIT + "--fix damping=-0.1", "--fix damping=-0.1: parameter 'damping'"),
    (FIT + "--bounds inertia=-2:-1", "--bounds inertia=-2:-1: inertia must be > 0"),
    (FIT + "--bounds coulomb=0:inf", "--bounds coulomb=0:inf: LO and HI must be finite"),
    (FIT + "--bounds damping=nan:1", "--bounds damping=nan:1"),
    (FIT + "--fix inertia=1 --fix inertia=2", "--fix inertia is given twice"),
]
OPTIONS += [  # issue 20: bounds and ranges checked before any work
    ("passivity {model} --human-stiffness 1e308", "spectral_radius is nan, not a finite number"),
    ("passivity {model} --rate 1e-9", "below 0.001 Hz"),
    ("passivity {model} --delay 10", "10000 samples at 1000 Hz"),
    (TUNE + "impedance --duration 1e7", "integrator steps, beyond"),
    (TUNE + "impedance --substeps 100000000", "integrator steps, beyond"),
    (SIMULATE + "--substeps 100000000", "integrator steps, beyond"),
    (FIT + "--seed -1", "--seed -1 must be a whole number from 0 to 2^32 - 1"),
    (FIT + "--mcmc --seed 4294967296", "--seed 4294967296 must be"),
]
# Accepted today (or a traceback); identify/ belongs to the identify work.
# Refused before any fit: the trials are checked as they are read, PRIORS.toml when parsed.
IDENTIFY_EARLY = [
    ("identify {nopos} --friction viscous -o {out}.json", "{nopos}: trial 'a' has no 'position'"),
    (FIT + "--mcmc --priors {dir}", "{dir}: is a directory"),
]
# PRIORS.toml is checked against the sampled parameters, so after the least-squares fit.
PRIORS = [
    ("[inertia]\ndistribution = 'normal'\nmean = 0.01\nstd = -1\n", "the spread must be > 0"),
    ("[inertia]\ndistribution = 'uniform'\nlow = 2.0\nhigh = 1.0\n", "low 2 must be below high 1"),
    ("[intertia]\ndistribution = 'normal'\nmean = 0.01\nstd = 1\n", "is not a sampled parameter"),
    ("[inertia]\ndistribution = 'normal'\nmean = nan\nstd = 1\n", "mean = nan is not a finite"),
    ("inertia = [0.01\n", "not valid TOML"),
]


@pytest.fixture(scope="module")
def nopos(tmp_path_factory):
    path = tmp_path_factory.mktemp("nopos") / "torque_only.mcap"
    time = np.arange(50) / 1000.0
    torque_only = Trial("a", "step", "rotary", time, {"torque": Channel(0 * time, "N m")})
    write_recording(path, Recording((torque_only,)))
    return path


def _option_runs():
    for command, fragment in OPTIONS:
        yield pytest.param(
            command, fragment, id=" ".join(command.split()[:1] + command.split()[-2:])
        )
    for command, fragment in IDENTIFY_EARLY:
        yield pytest.param(command, fragment, id="early " + " ".join(command.split()[-2:]))


@pytest.mark.parametrize(("command", "fragment"), list(_option_runs()))
def test_bad_options_are_refused(command, fragment, good, nopos, tmp_path, capsys):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    paths = {"trial": "step", "nopos": nopos, "missing": tmp_path / "no.toml", "dir": tmp_path}
    full = _format(command, good, out_dir, **paths)
    assert_refused(full, capsys, out_dir, fragment.format(**paths))


def test_the_gap_import_warns_of_is_the_one_inspect_lists(tmp_path, capsys):
    out = tmp_path / "gap.mcap"
    code, _, err, _ = run_cli(
        f"import {CORPUS / 'gap.csv'} -o {out} --kind chirp --channel time=t --channel position=q",
        capsys,
        tmp_path,
    )
    assert code == 0 and "between line 18 (t = 0.16 s) and line 19" in err
    code, printed, _, _ = run_cli(f"inspect {out} --json", capsys, tmp_path)
    (trial,) = json.loads(printed)
    assert trial["gaps"] == [{"time": 0.16, "length": pytest.approx(0.06)}]


@pytest.mark.slow  # each fits first (seconds), then reads the priors
@pytest.mark.parametrize(("text", "fragment"), PRIORS, ids=[f for _, f in PRIORS])
def test_bad_priors_are_refused(text, fragment, good, tmp_path, capsys):
    priors = tmp_path / "priors.toml"
    priors.write_text(text)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    command = FIT.format(recording=good["recording"], out=out_dir / "m")
    command += f"--mcmc --steps 10 --priors {priors}"
    assert_refused(command, capsys, out_dir, fragment, name=str(priors))
