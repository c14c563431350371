"""Attacks through the files and names a user may be handed: no code from the working
directory, no device or FIFO replaced, no terminal escapes or rich markup obeyed, no pickles."""

from __future__ import annotations

import json
import os
import shlex
import stat

import numpy as np
import pytest
import scipy.io

from diffsim._cli import main
from diffsim._mcap import write_recording
from diffsim._recording import Channel, Recording, Trial


def _run(command, capsys):
    code = main(shlex.split(command) if isinstance(command, str) else command)
    out, err = capsys.readouterr()
    return code, out, err


def _recording(path, name="step", metadata=None):
    time = np.arange(50) / 100.0
    trial = Trial(
        name,
        "step",
        "rotary",
        time,
        {"position": Channel(0.1 * np.tanh(time), "rad")},
        metadata=metadata or {},
    )
    write_recording(path, Recording((trial,)))
    return path


def test_the_mat_reader_imports_nothing_from_the_working_directory(tmp_path, monkeypatch, capsys):
    """A `pickle.py` or a `scipy/` beside the data would run in a child started with `-c` in
    the current directory; the child is isolated."""
    marker = tmp_path / "ran"
    planted = f"open({str(marker)!r}, 'w').write('pwned')\nraise SystemExit(3)\n"
    (tmp_path / "pickle.py").write_text(planted)
    (tmp_path / "scipy").mkdir()
    (tmp_path / "scipy" / "__init__.py").write_text(planted)
    time = np.arange(40) / 100.0
    scipy.io.savemat(tmp_path / "log.mat", {"t": time, "q": np.sin(time)})
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    command = "import log.mat -o out.mcap --kind step --channel time=t --channel position=q"
    code, _, err = _run(command, capsys)
    assert code == 0, err
    assert not marker.exists()


def _device(tmp_path):
    """A character device like /dev/null, in tmp_path: a test of a broken writer must not
    replace the machine's /dev/null (as root, the old writer did)."""
    node = tmp_path / "null"
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("making a device node needs root")
    return node


@pytest.mark.parametrize("kind", ["device", "fifo"])
def test_an_output_onto_a_device_or_fifo_is_refused_even_with_force(kind, tmp_path, capsys):
    recording = _recording(tmp_path / "rec.mcap")
    if kind == "fifo":
        node = tmp_path / "fifo"
        os.mkfifo(node)
    else:
        node = _device(tmp_path)
    mode = os.stat(node).st_mode
    code, _, err = _run(f"export {recording} -o {node} --force", capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "not a regular file" in err and str(node) in err
    assert os.stat(node).st_mode == mode  # still the device / FIFO


def test_an_output_symlink_to_a_device_is_refused(tmp_path, capsys):
    recording = _recording(tmp_path / "rec.mcap")
    device = _device(tmp_path)
    (tmp_path / "link").symlink_to(device)
    code, _, err = _run(f"export {recording} -o {tmp_path / 'link'} --force", capsys)
    assert code == 2 and f"symbolic link to {device}, a character device" in err, err
    assert stat.S_ISCHR(os.stat(device).st_mode) and (tmp_path / "link").is_symlink()


def test_an_output_symlink_to_a_regular_file_replaces_that_file_and_says_so(tmp_path, capsys):
    recording = _recording(tmp_path / "rec.mcap")
    target = tmp_path / "real.csv"
    target.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    code, _, err = _run(f"export {recording} -o {link} --force", capsys)
    assert code == 0, err
    assert link.is_symlink() and target.read_text().startswith("time")
    assert err.count("\n") == 1 and f"writing the file it points to, {target}" in err
    code, _, err = _run(f"export {recording} -o {link}", capsys)  # no --force: refused
    assert code == 2 and "exists; pass --force" in err


HOSTILE = "\x1b]0;owned\x07\x1b[2J[/][bold]x\u202e\x9b31m"


def test_inspect_shows_escape_sequences_and_markup_instead_of_obeying_them(tmp_path, capsys):
    path = _recording(tmp_path / "rec.mcap", name=HOSTILE, metadata={"source": HOSTILE})
    code, out, err = _run(f"inspect {path}", capsys)
    assert code == 0, err
    assert not any(c in out for c in "\x1b\x07\x9b\u202e")
    assert "\\x1b]0;owned\\x07" in out and "[/][bold]x" in out  # shown, as text
    code, out, _ = _run(f"inspect {path} --json", capsys)  # JSON escapes them itself
    assert code == 0 and json.loads(out)[0]["name"] == HOSTILE and "\x1b" not in out


def test_a_non_utf8_file_name_is_printed_not_a_crash(tmp_path, capsys):
    name = os.fsdecode(b"caf\xe9.mcap")  # Latin-1: a lone surrogate in Python
    recording = _recording(tmp_path / "rec.mcap")
    out = tmp_path / name
    code, printed, err = _run(
        ["export", str(recording), "-o", str(tmp_path / "caf\xe9.csv")], capsys
    )
    assert code == 0, err
    code, _, err = _run(["inspect", str(out)], capsys)  # missing: the error names it
    assert code == 2 and "caf\\udce9.mcap" in err, err
    err.encode("utf-8")


def test_pickles_in_posterior_samples_are_refused(tmp_path, capsys):
    from diffsim._joint import Joint
    from diffsim.documents.model import model_document

    model = tmp_path / "model.json"
    doc = model_document(Joint(inertia=0.01, damping=0.1), names=["inertia", "damping"])
    doc["controller"] = {"type": "pd", "sample_rate": 1000.0, "kp": 5.0, "kd": 0.05}
    model.write_text(json.dumps(doc))
    samples = tmp_path / "s.npz"
    np.savez(samples, samples=np.array([{"x": 1}] * 3, dtype=object), names=np.array(["inertia"]))
    command = f"tune {model} --task impedance --posterior {samples} -o {tmp_path / 'g.json'}"
    code, _, err = _run(command, capsys)
    assert code == 2 and str(samples) in err and "pickle" in err.lower(), err
