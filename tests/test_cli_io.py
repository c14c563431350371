"""End to end: `diffsim import` -> `inspect` -> `export`, and how bad input is refused."""

import csv
import json
import shlex
from pathlib import Path

import numpy as np
import pytest

from diffsim._cli import main
from diffsim._mcap import read_recording, write_recording
from diffsim._recording import Channel, Recording, Trial

ROOT = Path(__file__).resolve().parents[1]

EMPS_CONTROLLER = (
    '{"type": "cascade", "kp": 160.18, "kv": 243.45, "drive_gain": 35.15065188, "saturation": 10.0}'
)


def _emps_command(src, out):
    # As README writes it: a closed-loop log with the controller that made it.
    return (
        f"import {src} -o {out} --kind closed_loop --joint prismatic --channel time=t "
        "--channel position=qm --channel reference=qg --channel torque=vir*gtau "
        f"--controller '{EMPS_CONTROLLER}'"
    )


def _pendulum_command(src, out):
    return f"import {src} -o {out} --kind free_swing --skip-rows 2 --rate 1000 --channel position=0:deg"


def _run(command, capsys):
    code = main(shlex.split(command) if isinstance(command, str) else command)
    out, err = capsys.readouterr()
    return code, out, err


def test_import_inspect_export_round_trip(tmp_path, emps_mat, capsys):
    rec = tmp_path / "emps.mcap"
    code, out, err = _run(_emps_command(emps_mat, rec), capsys)
    assert (code, err) == (0, "") and "24841 samples" in out

    code, out, _ = _run(["inspect", str(rec), "--json"], capsys)
    (summary,) = json.loads(out)
    trial = read_recording(rec).trials[0]
    assert (summary["name"], summary["kind"], summary["joint"]) == (
        "DATA_EMPS",
        "closed_loop",
        "prismatic",
    )
    assert summary["samples"] == 24841 and summary["gaps"] == []
    assert summary["rate"] == pytest.approx(1000, rel=1e-4)
    assert summary["duration"] == pytest.approx(24.84, abs=1e-3)
    assert summary["channels"]["torque"] == {
        "unit": "N",
        "min": float(trial["torque"].min()),
        "max": float(trial["torque"].max()),
    }

    code, out, _ = _run(["inspect", str(rec)], capsys)
    assert code == 0 and "torque" in out and "24841 samples" in out

    exported = tmp_path / "emps.csv"
    assert _run(["export", str(rec), "-o", str(exported)], capsys)[0] == 0
    with open(exported) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", "position", "reference", "torque"]
    table = np.array(rows[1:], dtype=np.float64)
    assert np.array_equal(table[:, 0], trial.time) and np.array_equal(table[:, 3], trial["torque"])

    # the exported CSV imports back to the same signals, bit for bit
    again = tmp_path / "again.mcap"
    command = (
        f"import {exported} -o {again} --kind closed_loop --joint prismatic --channel time=time "
        "--channel position=position --channel reference=reference --channel torque=torque"
    )
    assert _run(command, capsys)[0] == 0
    back = read_recording(again).trials[0]
    assert np.array_equal(back.time, trial.time)
    assert dict(back.channels) == dict(trial.channels)


def test_shipped_recordings_are_what_their_commands_make(tmp_path, emps_mat, pendulum_txt, capsys):
    emps = tmp_path / "emps.mcap"
    command = _emps_command(emps_mat, emps) + " --name emps"
    assert _run(command, capsys)[0] == 0
    shipped = read_recording(ROOT / "recordings" / "emps.mcap")
    assert shipped == read_recording(emps)
    assert shipped.trials[0].metadata["controller"]["kp"] == 160.18

    swing = tmp_path / "swing.mcap"
    assert _run(_pendulum_command(pendulum_txt, swing) + " --name free_swing_01", capsys)[0] == 0
    assert read_recording(ROOT / "recordings" / "free_swing.mcap") == read_recording(swing)


def test_the_documented_commands_work_from_the_repo_root(tmp_path, emps_mat, monkeypatch, capsys):
    # Exactly as written in the docs, with relative paths; the outputs land in a copy of the
    # layout (tmp/main beside tmp/shared -> the real data).
    (tmp_path / "main").mkdir()
    (tmp_path / "shared").symlink_to(ROOT.parent / "shared")
    monkeypatch.chdir(tmp_path / "main")
    code, _, err = _run(
        _emps_command("../shared/data/real/emps/DATA_EMPS.mat", "emps.mcap"), capsys
    )
    assert (code, err) == (0, "")
    src = "../shared/data/real/rotary_pendulum/free_swing_01.txt"
    assert _run(_pendulum_command(src, "swing.mcap"), capsys)[:1] == (0,)
    assert read_recording("swing.mcap").trials[0].time.size == 5000


def _assert_refused_cleanly(command, capsys, directory):
    before = set(directory.iterdir())
    code, _, err = _run(command, capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("diffsim ") and "Traceback" not in err
    assert set(directory.iterdir()) == before  # no output, complete, partial or temporary
    return err


@pytest.mark.parametrize(
    ("body", "channels", "why"),
    [
        ("t,q\n0,1\n1,x\n", "--channel time=t --channel position=q", "column 1 ('q'), line 3"),
        ("t,q\n0,1\n0,2\n", "--channel time=t --channel position=q", "column 0 ('t'), line 3"),
        ("t,q\n0,1\n1,2\n", "--channel time=t --channel position=z", "no column 'z'"),
        ("t,q\n0,1\n1,2\n", "--channel time=t --channel position=q:parsec", "unknown unit"),
        ("", "--channel time=t --channel position=q", "no data"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_no_output(tmp_path, capsys, body, channels, why):
    src = tmp_path / "log.csv"
    src.write_text(body)
    err = _assert_refused_cleanly(
        f"import {src} -o {tmp_path / 'out.mcap'} --kind step {channels}", capsys, tmp_path
    )
    assert why in err
    assert (str(src) in err) == ("unit" not in why)  # a bad spec is not the file's fault


def test_bad_controller_json_exits_2(tmp_path, capsys):
    src = tmp_path / "log.csv"
    src.write_text("0,1\n1,2\n")
    command = ["import", str(src), "-o", str(tmp_path / "o.mcap"), "--kind", "step"]
    command += ["--channel", "time=0", "--channel", "position=1", "--controller", "{kp: 1"]
    assert "--controller is not JSON" in _assert_refused_cleanly(command, capsys, tmp_path)


def test_existing_output_needs_force(tmp_path, capsys):
    src = tmp_path / "log.csv"
    src.write_text("0,1\n1,2\n")
    out = tmp_path / "out.mcap"
    out.write_bytes(b"precious")
    command = f"import {src} -o {out} --kind step --channel time=0 --channel position=1"
    assert "exists; pass --force" in _assert_refused_cleanly(command, capsys, tmp_path)
    assert out.read_bytes() == b"precious"
    assert _run(command + " --force", capsys)[0] == 0
    assert read_recording(out).trials[0]["position"].tolist() == [1.0, 2.0]
    exported = tmp_path / "out.csv"
    exported.write_text("old")
    assert "exists" in _assert_refused_cleanly(f"export {out} -o {exported}", capsys, tmp_path)


def test_degrees_warning_is_one_line_and_the_import_goes_on(tmp_path, pendulum_txt, capsys):
    out = tmp_path / "swing.mcap"
    command = f"import {pendulum_txt} -o {out} --kind free_swing --skip-rows 2 --rate 1000 --channel position=0"
    code, _, err = _run(command, capsys)
    assert code == 0 and out.exists()
    assert err.count("\n") == 1 and err.startswith("diffsim import: warning:") and "deg" in err


def _two_trials(path):
    def trial(name, time):
        return Trial(
            name, "step", "rotary", time, {"position": Channel(np.zeros(len(time)), "rad")}
        )

    # "b" drops two samples after t = 0.2: a gap of 3 periods
    write_recording(
        path, Recording((trial("a", [0.0, 0.1, 0.2]), trial("b", [0.0, 0.1, 0.2, 0.5, 0.6])))
    )


def test_export_of_several_trials_needs_a_name(tmp_path, capsys):
    rec = tmp_path / "two.mcap"
    _two_trials(rec)
    err = _assert_refused_cleanly(f"export {rec} -o {tmp_path / 'x.csv'}", capsys, tmp_path)
    assert "2 trials (a, b): choose one with --trial NAME" in err
    assert "trials: a, b" in _assert_refused_cleanly(
        f"export {rec} -o {tmp_path / 'x.csv'} --trial c", capsys, tmp_path
    )
    assert _run(f"export {rec} -o {tmp_path / 'b.csv'} --trial b", capsys)[0] == 0
    assert (tmp_path / "b.csv").read_text().splitlines()[-1] == "0.6,0.0"


def test_inspect_reports_gaps(tmp_path, capsys):
    rec = tmp_path / "two.mcap"
    _two_trials(rec)
    _, out, _ = _run(["inspect", str(rec), "--json"], capsys)
    a, b = json.loads(out)
    assert a["gaps"] == []
    assert b["gaps"] == [{"time": 0.2, "length": pytest.approx(0.3)}]


def test_inspect_of_a_corrupt_file_exits_2(tmp_path, capsys):
    rec = tmp_path / "two.mcap"
    _two_trials(rec)
    data = bytearray(rec.read_bytes())
    data[len(data) // 2] ^= 0x10
    rec.write_bytes(bytes(data))
    assert str(rec) in _assert_refused_cleanly(f"inspect {rec}", capsys, tmp_path)
