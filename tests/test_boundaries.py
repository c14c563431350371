"""Issue 20's classes at their boundaries, without a fit: each was a traceback (exit 1) or a
silent wrong answer before."""

from __future__ import annotations

import json
import math
import os
import shlex

import numpy as np
import pytest
import scipy.signal

from diffsim import InputError
from diffsim._cli import main
from diffsim._files import parse_json, write_json
from diffsim._recording import Channel, Trial


def _run(argv, capsys):
    code = main(shlex.split(argv) if isinstance(argv, str) else [str(a) for a in argv])
    return (code, *capsys.readouterr())


@pytest.fixture
def log(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t,q\n" + "".join(f"{k / 100},{0.01 * k}\n" for k in range(50)))
    return path


@pytest.mark.parametrize(
    ("controller", "fragment"),
    [
        ('{"type": "pd", "kp": NaN}', "--controller: kp is nan, not a finite number"),
        ('{"kp": ' + "[" * 5000 + "]" * 5000 + "}", "nested too deeply"),
    ],
)
def test_a_bad_controller_is_one_line_and_nothing_written(controller, fragment, log, tmp_path, capsys):  # fmt: skip
    out = tmp_path / "o.mcap"
    argv = ["import", log, "-o", out, "--kind", "step", "--channel", "time=t", "--channel", "position=q", "--controller", controller]  # fmt: skip
    code, _, err = _run(argv, capsys)
    assert code == 2 and err.count("\n") == 1 and fragment in err, err
    assert not out.exists()


def test_a_latin1_file_name_imports(tmp_path, capsys):
    src = tmp_path / os.fsdecode(b"caf\xe9.csv")
    src.write_text("t,q\n" + "".join(f"{k / 100},{0.01 * k}\n" for k in range(50)))
    out = tmp_path / "o.mcap"
    code, printed, err = _run(["import", src, "-o", out, "--kind", "step", "--channel", "time=t", "--channel", "position=q"], capsys)  # fmt: skip
    assert code == 0 and out.exists(), err
    assert "trial 'caf\ufffd'" in printed  # the name's Latin-1 byte as U+FFFD: UTF-8 text


def test_json_numbers_and_nesting():
    assert parse_json('{"a": ' + "9" * 400 + "}") == {"a": math.inf}  # not an int to overflow
    assert parse_json('{"a": 12345678901234567890}')["a"] == 1.2345678901234567e19
    assert parse_json('{"a": -123}') == {"a": -123}
    with pytest.raises(ValueError, match="nested too deeply"):
        parse_json("[" * 100_000 + "]" * 100_000)


def test_nothing_non_finite_is_written(tmp_path):
    with pytest.raises(InputError, match=r"cannot write: metrics\[1\]\.rmse is nan"):
        write_json(tmp_path / "m.json", {"metrics": [{"rmse": 1.0}, {"rmse": math.nan}]})
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("[likelihood]\nnoise = 'student-t'\ndof = 1e-300\n", "must be a number from 0.1 to"),
        (
            "[inertia]\ndistribution = 'normal'\nmean = " + "9" * 400 + "\nstd = 1\n",
            "is not a finite number",
        ),  # fmt: skip
        ("[damping]\ndistribution = 'uniform'\nlow = -1e308\nhigh = 1e308\n", "overflows"),
        ("x = " + "[" * 5000 + "]" * 5000 + "\n", "nested too deeply"),
    ],
)
def test_priors_are_refused_when_read_before_any_fit(text, fragment, tmp_path):
    from identify.bayes._request import mcmc_request

    priors = tmp_path / "priors.toml"
    priors.write_text(text)
    with pytest.raises(InputError, match=None) as e:
        mcmc_request(tmp_path / "m.json", priors=priors)
    assert fragment in str(e.value) and str(priors) in str(e.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["priors.toml"]


def _trial(position, n=200):
    t = np.arange(n) / 1000.0
    return Trial("a", "chirp", "rotary", t, {"position": Channel(position, "rad"), "torque": Channel(np.sin(t), "N m")})  # fmt: skip


@pytest.mark.parametrize(
    ("position", "fragment"),
    [
        (np.zeros(200), "constant (0) over the whole trial"),
        (1e300 * np.sign(np.sin(np.arange(200)) + 0.1), "1e+300 is beyond +-1e+06"),
    ],
)
def test_a_trial_without_motion_or_with_absurd_values_is_refused(position, fragment):
    from identify._data import trial_data

    with pytest.raises(InputError, match=None) as e:
        trial_data(_trial(position))
    assert fragment in str(e.value)


@pytest.mark.parametrize("n", [50, 90, 127])
def test_the_equation_error_start_takes_short_trials(n):
    """scipy's decimate pads 27 samples at each end: 50 to 127-sample trials raised; the
    rows are now made, and a long signal decimates bit for bit as scipy does."""
    from identify._data import trial_data
    from identify.initial._equation_error import _decimate, _trial_rows

    x = np.random.default_rng(0).standard_normal((1000, 3))
    expected = scipy.signal.decimate(x, 5, ftype="iir", zero_phase=True, axis=0)
    np.testing.assert_array_equal(_decimate(x, 5), expected)
    t = np.arange(n) / 1000.0
    data = trial_data(_trial(0.1 * np.sin(40 * t), n))
    X, y = _trial_rows(data, "viscous", np.array([1.0]), 20.0, ["inertia", "damping"], {}, 0.0)
    assert X.shape[0] == y.shape[0] > 0 and np.all(np.isfinite(X))


def test_every_stderr_line_is_sanitised(tmp_path, capsys):
    evil = tmp_path / "a\x1b[2Jb.mcap"
    code, _, err = _run(["inspect", evil], capsys)
    assert code == 2 and "\x1b" not in err and "a\\x1b[2Jb.mcap" in err
    assert json.dumps(err)  # one line of printable text


def test_an_epoch_millisecond_time_column_imports_and_reads_back(tmp_path, capsys):
    # Milliseconds since 1970 taken as seconds: 1.7e12 s, whose log times in ns overflow a
    # uint64 (mcap's struct.error). The writer shifts the log times to start at the first
    # sample; the times themselves are kept to the bit.
    src = tmp_path / "epoch.csv"
    t = 1.7e12 + np.arange(50) * 1.0
    src.write_text("t,q\n" + "".join(f"{float(v)!r},{0.01 * k}\n" for k, v in enumerate(t)))
    out = tmp_path / "o.mcap"
    code, printed, err = _run(["import", src, "-o", out, "--kind", "step", "--channel", "time=t", "--channel", "position=q"], capsys)  # fmt: skip
    assert code == 0, err
    from diffsim._mcap import read_recording

    assert np.array_equal(read_recording(out).trials[0].time, t)
    code, printed, err = _run(["inspect", out], capsys)
    assert code == 0 and "50 samples, 49 s at 1 Hz" in printed, err


def test_a_recording_of_more_messages_than_diffsim_reads_is_refused(tmp_path, monkeypatch):
    # 10 M tiny messages in a 32 KB file took 182 s and 2.4 GB: the count is bounded as the
    # messages come, by read_recording and by inspect's summary alike.
    from diffsim import _mcap
    from diffsim._recording import Recording

    path = tmp_path / "r.mcap"
    t = np.arange(300) / 1000
    _mcap.write_recording(path, Recording((Trial("a", "chirp", "rotary", t, {"position": Channel(t, "rad")}),)))  # fmt: skip
    monkeypatch.setattr(_mcap, "MAX_MESSAGES", 299)
    for read in (_mcap.read_recording, _mcap.summarise_recording):
        with pytest.raises(InputError, match="more than 3e\\+02 messages"):
            read(path)


def test_a_posterior_past_the_sample_bound_or_inflating_past_the_byte_bound_is_refused(tmp_path, monkeypatch):  # fmt: skip
    from diffsim._files import read_npz
    from diffsim.documents import posterior

    path = tmp_path / "p.npz"
    np.savez(path, samples=np.full((101, 2), 0.5), names=["damping", "inertia"])
    monkeypatch.setattr(posterior, "MAX_SAMPLES", 100)
    with pytest.raises(InputError, match="holds 101 samples; tuning takes at most 100"):
        posterior.load_posterior(path, {"damping": {}, "inertia": {}})
    bomb = tmp_path / "bomb.npz"
    np.savez_compressed(bomb, samples=np.zeros((1_000_000, 2)))  # 16 MB of zeros in 16 KB
    assert bomb.stat().st_size < 100_000
    with pytest.raises(InputError, match="would inflate to 0.016 GB.*a zip bomb"):
        read_npz(bomb, "posterior", max_bytes=10**6)  # read from the zip directory alone


def test_a_short_reference_spanning_1e7_s_is_refused_before_any_work(tmp_path, capsys):
    # Four samples, 1 kHz median spacing, then a jump to t = 1e7 s: as `tune --reference` it
    # asks for 1e10 samples (OOM-killed at 23 GB before the bound).
    import diffsim
    from diffsim._mcap import write_recording
    from diffsim._recording import Recording

    t = np.array([0.0, 0.001, 0.002, 1e7])
    zeros = {r: Channel(np.zeros(4), "rad") for r in ("position", "reference")}
    ref = tmp_path / "ref.mcap"
    write_recording(ref, Recording((Trial("r", "chirp", "rotary", t, zeros),)))
    model = tmp_path / "m.json"
    joint = diffsim.Joint(inertia=0.07, damping=0.4)
    document = diffsim.model_document(joint, controller=diffsim.controllers.PD(30.0, 0.1), sample_rate=1000.0)  # fmt: skip
    model.write_text(json.dumps(document))
    out = tmp_path / "g.json"
    code, _, err = _run(["tune", model, "--rate", 1000, "--task", "track", "--reference", ref, "-o", out], capsys)  # fmt: skip
    assert code == 2 and err.count("\n") == 1 and "1e+10 integrator steps, beyond" in err, err
    assert not out.exists()
