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
