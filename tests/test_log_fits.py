"""identify on logs as rigs write them: releases with a hand-held start, jittered clocks,
gravity by flag, external torques. The motion comes from the independent integrator of
tests/make_logs.py; the fits run end to end through the CLI."""

import dataclasses
import json
import math
import shlex

import numpy as np
import pytest

from diffsim import Channel, Trial
from diffsim._cli import main
from diffsim._mcap import read_recording, write_recording
from diffsim._recording import Recording
from identify._data import trial_data
from identify._release import detect_release

from . import make_logs

PENDULUM = {"inertia": 1.0, "damping": 0.3, "coulomb": 0.0, "gravity": 40.0}  # per unit inertia
RATE = 500.0


def _run(command, capsys):
    code = main(shlex.split(command))
    out, err = capsys.readouterr()
    return code, out, err


def _swing_trial(position, time, name="release"):
    return Trial(name, "free_swing", "rotary", time, {"position": Channel(position, "rad")}, {})


def _braked_release(release=0.5, brake=1.0):
    """A swing from rest at 1.2 rad that a hand brakes (1 N m s/rad more damping) until
    `release`, on a 4000-count encoder like the real pendulum's."""
    t = np.arange(int(4 * RATE)) / RATE
    q = make_logs.swing(t, PENDULUM, hand=(release, brake), q0=1.2)
    return t, make_logs.quantise(q, 4000), q


def _first_turn_after(t, q, time):
    dq = np.gradient(q, t)
    turns = np.flatnonzero(np.diff(np.sign(dq)) != 0) + 1
    return t[turns[t[turns] >= time][0]]


def test_a_braked_first_half_swing_is_cut_at_the_next_turning_point():
    t, q, exact = _braked_release()
    release = detect_release(trial_data(_swing_trial(q, t)))
    # The free swing starts at the first turning point after the hand lets go (0.5 s).
    assert release is not None and release.time > 0.5
    assert release.time == pytest.approx(_first_turn_after(t, exact, 0.5), abs=2 / RATE)
    assert "braked by the hand" in release.why


def test_a_raised_arm_is_cut_where_the_hand_lets_go():
    # The hand lifts the arm from 0.2 to 1.2 rad in 0.4 s (smoothly, a forced position), then
    # lets it go at rest: the largest deflection, where the free swing starts.
    t = np.arange(int(5 * RATE)) / RATE
    held = t < 0.4
    q = np.empty_like(t)
    q[held] = 0.2 + 0.5 * (1.2 - 0.2) * (1 - np.cos(np.pi * t[held] / 0.4))
    q[~held] = make_logs.swing(t[~held], PENDULUM, q0=1.2)
    release = detect_release(trial_data(_swing_trial(make_logs.quantise(q, 4000), t)))
    assert release is not None and release.time == pytest.approx(0.4, abs=3 / RATE)
    assert "the hand raised it" in release.why


def test_a_clean_release_cuts_nothing():
    t = np.arange(int(5 * RATE)) / RATE
    q = make_logs.quantise(make_logs.swing(t, PENDULUM, q0=1.2), 4000)
    assert detect_release(trial_data(_swing_trial(q, t))) is None


def test_the_real_pendulum_is_cut_where_the_team_cut_it_by_hand():
    (trial,) = read_recording("recordings/free_swing.mcap").trials
    release = detect_release(trial_data(trial))
    # The project's hand-chosen window was 0.72 s (README: --window 0.72:).
    assert release is not None and release.time == pytest.approx(0.72, abs=0.005)


@pytest.mark.slow  # a fit: 35-60 s on the shared 2-core machine
def test_identify_fits_a_braked_release_from_its_detected_start(tmp_path, capsys):
    t, q, _ = _braked_release()
    rec = tmp_path / "release.mcap"
    write_recording(rec, Recording((_swing_trial(q, t),)))
    model = tmp_path / "m.json"
    code, _, err = _run(f"identify {rec} --friction viscous -o {model}", capsys)
    assert code == 0, err
    assert "free swing released at" in err and "(detected)" in err
    document = json.loads(model.read_text())
    values = {k: v["value"] for k, v in document["parameters"].items()}
    # Quantisation noise 0.09 deg / sqrt 12 over 1700 samples: gravity to 0.1 %, damping to
    # a few %; a fit through the braked half swing would be some 20 % off in damping.
    assert values["gravity"] == pytest.approx(40.0, rel=0.005)
    assert values["damping"] == pytest.approx(0.3, rel=0.05)
    assert document["trials"][0]["start"] > 0.5


@pytest.mark.slow  # a fit: 35-60 s on the shared 2-core machine
def test_a_jittered_harmonic_pendulum_log_fits_with_gravity_on(tmp_path, capsys):
    # A pendulum driven by a chirp (a "sine"-kind trial: horizontal by default), logged on a
    # 500 Hz clock with 1.2 % jitter, header lines starting with '#'; angle in degrees.
    joint = {"inertia": 0.05, "damping": 0.02, "coulomb": 0.0, "gravity": 0.8}
    t = make_logs.jittered_times(RATE, 3.0, 0.012)
    torque = lambda s: float(make_logs.chirp(s, amplitude=0.3, f0=0.3, f1=4.0, duration=3.0))
    q = make_logs.quantise(make_logs.swing(t, joint, torque=torque), 16384)
    log = tmp_path / "harmonic.csv"
    u = np.array([torque(s) for s in t])
    make_logs.write_csv(log, ["t", "angle", "u"], [t, np.degrees(q), u], comments=["bench"])
    rec, model = tmp_path / "h.mcap", tmp_path / "h.json"
    command = (
        f"import {log} -o {rec} --kind sine --gravity on --channel time=t "
        "--channel position=angle:deg --channel torque=u"
    )
    assert _run(command, capsys)[0] == 0
    code, _, err = _run(f"identify {rec} --friction viscous -o {model}", capsys)
    assert code == 0, err
    assert "fitted on an even" in err and "not on the recorded time stamps" in err
    values = {k: v["value"] for k, v in json.loads(model.read_text())["parameters"].items()}
    assert values["gravity"] == pytest.approx(0.8, rel=0.02)
    assert values["inertia"] == pytest.approx(0.05, rel=0.02)
    assert values["damping"] == pytest.approx(0.02, rel=0.1)


def _pulses(s, phase=0.0):
    """An external load: +-1 N m pulses of 0.15 s, one every 0.5 s."""
    k = math.floor((s + phase) / 0.5)
    return (1.0 if k % 2 else -1.0) if (s + phase) - 0.5 * k < 0.15 else 0.0


@pytest.mark.slow  # a fit: 35-60 s on the shared 2-core machine
def test_external_torque_is_used_in_the_fit_and_the_validation(tmp_path, capsys):
    joint = {"inertia": 0.05, "damping": 0.2, "coulomb": 0.0, "gravity": 0.0}
    t = np.arange(int(2 * RATE)) / RATE
    torque = lambda s: float(make_logs.chirp(s, amplitude=0.3, f0=0.5, f1=5.0, duration=2.0))
    paths = []
    for name, phase in (("fit", 0.0), ("held_out", 0.2)):
        external = lambda s, p=phase: _pulses(s, p)
        q = make_logs.quantise(make_logs.swing(t, joint, torque=torque, external=external))
        log = tmp_path / f"{name}.csv"
        u = [torque(s) for s in t]
        w = [external(s) for s in t]
        make_logs.write_csv(log, ["t", "q", "u", "load"], [t, q, np.array(u), np.array(w)])
        rec = tmp_path / f"{name}.mcap"
        command = (
            f"import {log} -o {rec} --kind open_loop --channel time=t --channel position=q "
            "--channel torque=u --channel external=load*1.0"
        )
        assert _run(command, capsys)[0] == 0
        paths.append(rec)
    model = tmp_path / "m.json"
    code, _, err = _run(f"identify {paths[0]} --validate {paths[1]} --friction viscous -o {model}", capsys)  # fmt: skip
    assert code == 0, err
    document = json.loads(model.read_text())
    values = {k: v["value"] for k, v in document["parameters"].items()}
    assert values["inertia"] == pytest.approx(0.05, rel=0.01)
    assert values["damping"] == pytest.approx(0.2, rel=0.02)
    # The held-out trial replays its own pulses: its error is the encoder's quantisation
    # (2 pi / 16384 / sqrt 12 = 1.1e-4 rad) and the inputs held over each 2 ms sample (the
    # pulse edges fall between samples), far below the response to a pulse left out
    # (1 N m for 0.15 s on 0.05 kg m^2: some 0.2 rad).
    assert document["validation"][0]["metrics"]["rmse"] < 1e-3


def test_external_torque_reaches_the_fit_problem_and_the_equation_error():
    # Without a fit (the slow test above fits): the recorded external torque is what the
    # simulated segments and the equation-error rows see, not zeros.
    from identify.initial._equation_error import equation_error
    from identify.lsq._problem import trial_problem

    t = np.arange(200) / RATE
    external = np.array([_pulses(s) for s in t])
    channels = {
        "position": Channel(0.01 * np.sin(3 * t), "rad"),
        "torque": Channel(0.1 * np.cos(3 * t), "N m"),
        "external": Channel(external, "N m"),
    }
    data = trial_data(Trial("w", "open_loop", "rotary", t, channels, {}))
    assert data.forced and np.array_equal(data.external, external)
    problem = trial_problem(
        data, noise=1e-4, states=(data.position, np.gradient(data.position, 1 / RATE)),
        initial=(0.0, 0.03), segment_ticks=50,
    )  # fmt: skip
    rows = np.asarray(problem.inputs.external)
    assert np.array_equal(np.concatenate([rows[:, :-1].ravel(), rows[-1, -1:]])[:200], external)
    with_load = equation_error([data], friction="viscous", free=("inertia", "damping"), fixed={})
    without = equation_error([dataclasses.replace(data, external=None)], friction="viscous",
                             free=("inertia", "damping"), fixed={})  # fmt: skip
    assert with_load.values != without.values


# The pendulum of recordings/free_swing.mcap as identified from its detected release (coulomb
# friction; per unit inertia): what the simulated third release below swings with.
REAL_PENDULUM = {"inertia": 1.0, "damping": 0.262, "coulomb": 1.744, "gravity": 120.26}


def three_releases(folder):
    """Three releases of the real pendulum, as recordings in `folder`:

    - `release_a`: the real log, recordings/free_swing.mcap, as it is;
    - `release_b`: the same log with its first 0.15 s cut (a recorder triggered later, still
      in the hand-touched half swing): real data, not an independent release;
    - `release_c`: simulated (tests/make_logs.py's integrator) with REAL_PENDULUM from rest at
      -2.37 rad (the real log's first turning point), a hand braking it (5 N m s/rad per unit
      inertia) for its first 0.35 s, 1 kHz, 5 s, through a 4000-count encoder like the real.
    """
    (real,) = read_recording("recordings/free_swing.mcap").trials
    paths = []
    write = lambda name, trial: (
        paths.append(folder / f"{name}.mcap") or write_recording(paths[-1], Recording((trial,)))
    )
    write("release_a", dataclasses.replace(real, name="release_a"))
    k = 150
    channels = {"position": Channel(real["position"][k:], "rad")}
    write("release_b", Trial("release_b", "free_swing", "rotary", real.time[k:] - real.time[k], channels, {}))  # fmt: skip
    t = np.arange(5000) / 1000
    q = make_logs.quantise(make_logs.swing(t, REAL_PENDULUM, hand=(0.35, 5.0), q0=-2.37), 4000)
    write("release_c", _swing_trial(q, t, name="release_c"))
    return paths


@pytest.mark.slow  # three coulomb fits of 5000 samples: minutes on the shared machine
def test_three_releases_agree_within_3_percent_without_a_window(tmp_path, capsys):
    gravity = []
    for path in three_releases(tmp_path):
        model = tmp_path / f"{path.stem}.json"
        code, _, err = _run(f"identify {path} --friction coulomb -o {model}", capsys)
        assert code == 0, err
        gravity.append(json.loads(model.read_text())["parameters"]["gravity"]["value"])
    print("gravity / inertia of the three releases:", gravity)
    assert max(gravity) / min(gravity) < 1.03
