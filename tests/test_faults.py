"""Faults: a simulation that blows up, and writes that fail, end in one line and no output.

A joint thrown at 5 rad/s between two hard stops far too stiff for the step (sqrt(k/J) T =
100 at one substep of 1 ms; the semi-implicit Euler step is stable only below 2) must
diverge, be caught, and be reported with the time, the sample and the parameter values,
exit 2, nothing written; with 100 substeps the same model bounces as the closed form says. A write that fails (full disk) or is interrupted (Ctrl-C)
leaves no output, complete or partial, no temporary file, and an older output intact.
"""

from __future__ import annotations

import errno
import json
import os
import shlex
import time

import numpy as np
import pytest

from diffsim import _trials
from diffsim._cli import main
from diffsim._errors import InputError, SimulationError
from diffsim._files import write_json
from diffsim._mcap import write_recording
from diffsim._recording import Channel, Recording, Trial
from diffsim._simulate import simulate
from diffsim._synthetic import synthetic_recording
from diffsim.controllers import Playback
from diffsim.documents.model import load_model

STIFF = {"inertia": 0.001, "damping": 0.01, "lower_limit": -0.1, "upper_limit": 0.1}
STIFF["stop_stiffness"] = 1e7  # sqrt(k / J) = 1e5 rad/s: needs a substep below 2e-5 s


@pytest.fixture
def stiff_model(tmp_path):
    path = tmp_path / "stiff.json"
    parameters = {n: {"value": v} for n, v in STIFF.items()}
    path.write_text(json.dumps({"version": 1, "friction": "viscous", "parameters": parameters}))
    return path


def _run(command: str, capsys, directory):
    before = set(directory.iterdir())
    code = main(shlex.split(command))
    out, err = capsys.readouterr()
    return code, out, err, set(directory.iterdir()) - before


def _first_non_finite(model, substeps):
    inputs = _trials.free_swing(
        duration=0.2, rate=1000.0, initial_position=0.0, initial_velocity=5.0
    )
    trajectory = simulate(model.joint, Playback(), inputs, substeps=substeps)
    finite = np.isfinite(np.asarray(trajectory.position)) & np.isfinite(
        np.asarray(trajectory.velocity)
    )
    return (None if finite.all() else int(np.argmin(finite))), trajectory


def test_a_stop_too_stiff_for_the_step_diverges_and_more_substeps_fix_it(stiff_model):
    model = load_model(stiff_model)
    k, trajectory = _first_non_finite(model, substeps=1)
    assert k is not None and k > 1  # it starts finite and blows up a few ticks in
    options = {"duration": 0.2, "rate": 1000.0, "initial_position": 0.0, "initial_velocity": 5.0}
    with pytest.raises(SimulationError) as e:
        synthetic_recording(model, ["free_swing"], substeps=1, options=options)
    t = float(trajectory.time[k])
    assert f"diverged at t = {t:.6g} s (sample {k})" in str(e.value)
    assert k_over_rate_is(t, k)
    # 100 substeps: sqrt(k/J) T / 100 = 1 < 2, stable. Contacts last pi sqrt(J/k) = 31 us,
    # so between the stops v = v0 exp(-b t / J), and the path unfolded is v0 J/b (1 - exp(-bt/J)).
    k, trajectory = _first_non_finite(model, substeps=100)
    assert k is None
    decay = np.exp(-STIFF["damping"] / STIFF["inertia"] * 0.2)
    path = 5.0 * STIFF["inertia"] / STIFF["damping"] * (1 - decay)  # 0.43 rad: 0.1 + 0.2 + 0.13
    assert float(trajectory.velocity[-1]) == pytest.approx(5.0 * decay, rel=0.03)
    assert float(trajectory.position[-1]) == pytest.approx(path - 0.4, abs=0.005)
    assert np.abs(np.asarray(trajectory.position)).max() < 0.1 + 1e-3


def k_over_rate_is(t: float, k: int) -> bool:
    return abs(t - k / 1000.0) < 1e-12


def test_simulate_cli_reports_the_divergence_in_one_line(stiff_model, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    command = (
        f"simulate --model {stiff_model} --trial free_swing --initial-position 0 --initial-velocity 5 "
        f"--duration 0.2 --substeps 1 -o {out / 'swing.mcap'}"
    )
    code, _, err, new = _run(command, capsys, out)
    k, _ = _first_non_finite(load_model(stiff_model), substeps=1)
    assert code == 2 and not new
    assert err.count("\n") == 1 and err.startswith("diffsim simulate: error: free_swing: ")
    assert f"diverged at t = {k / 1000:.6g} s (sample {k})" in err
    for name, value in STIFF.items():
        assert f"{name}={value:g}" in err
    assert "--substeps" in err and "Traceback" not in err


def test_a_replay_that_diverges_names_the_trial(stiff_model, tmp_path, capsys):
    time = np.arange(200) / 1000.0
    torque = Channel(np.where(time > 0.05, 2.0, 0.0), "N m")  # drives the joint into the stop
    trial = Trial("push", "step", "rotary", time, {"position": Channel(0 * time, "rad"), "torque": torque})  # fmt: skip
    rec = tmp_path / "push.mcap"
    write_recording(rec, Recording((trial,)))
    out = tmp_path / "out"
    out.mkdir()
    command = f"simulate --model {stiff_model} --replay {rec} --substeps 1 -o {out / 'r.mcap'}"
    code, _, err, new = _run(command, capsys, out)
    assert code == 2 and not new and err.count("\n") == 1
    assert err.startswith("diffsim simulate: error: push: simulation diverged at t = ")
    assert "stop_stiffness=1e+07" in err


def test_tuning_through_a_diverging_simulation_writes_no_nan_gains(stiff_model, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    command = (
        f"tune {stiff_model} --task track --rate 1000 --maxiter 1 --substeps 1 "
        f"--amplitude 0.5 --duration 0.3 -o {out / 'gains.json'}"
    )
    code, _, err, new = _run(command, capsys, out)
    assert code == 2 and not new, err
    assert err.count("\n") == 1 and err.startswith("diffsim tune: error: tuning diverged (")
    assert "stop_stiffness=1e+07" in err


def test_identify_through_a_diverging_simulation_is_one_line(tmp_path, capsys):
    # The fixed stops are simulated (they were dropped), and the start's inertia is a physical
    # one (equation error gave 2e-17: the constant torque is all offset): sqrt(k / J) h = 121
    # at 10 substeps of 0.1 ms, far past the step's limit of 2, so the start's simulation
    # diverges: exit 2, one line with the time and the values, no file.
    time = np.arange(200) / 1000.0
    position = Channel(np.tanh(20 * time), "rad")
    trial = Trial("a", "step", "rotary", time, {"position": position, "torque": Channel(0 * time + 0.1, "N m")})  # fmt: skip
    rec = tmp_path / "a.mcap"
    write_recording(rec, Recording((trial,)))
    out = tmp_path / "out"
    out.mkdir()
    fixes = "--fix stop_stiffness=1e9 --fix upper_limit=0.05 --fix lower_limit=-0.05"
    command = f"identify {rec} --friction viscous {fixes} -o {out / 'm.json'}"
    code, _, err, new = _run(command, capsys, out)
    assert code == 2 and not new and err.strip().count("\n") == 0, err
    assert err.startswith("diffsim identify: error: trial 'a': the simulation diverged at t = ")
    assert "stop_stiffness=1e+09" in err and "inertia=" in err and "Traceback" not in err


# -- writes that fail ---------------------------------------------------------------------------


@pytest.fixture
def recording(tmp_path):
    time = np.arange(100) / 1000.0
    trial = Trial("a", "step", "rotary", time, {"position": Channel(np.sin(time), "rad")})
    path = tmp_path / "in" / "a.mcap"
    path.parent.mkdir()
    write_recording(path, Recording((trial,)))
    return path


@pytest.mark.parametrize(
    ("fault", "code", "message"),
    [
        (OSError(errno.ENOSPC, "No space left on device"), 2, "cannot write: No space left"),
        (OSError(errno.EROFS, "Read-only file system"), 2, "cannot write: Read-only"),
        (KeyboardInterrupt(), 130, "interrupted"),
    ],
    ids=["disk_full", "read_only", "ctrl_c"],
)
@pytest.mark.parametrize("force", [False, True], ids=["new", "replace"])
def test_a_failed_write_leaves_nothing_and_the_old_output(
    fault, code, message, force, recording, tmp_path, capsys, monkeypatch
):
    out = tmp_path / "out"
    out.mkdir()
    target = out / "a.csv"
    if force:
        target.write_text("the old export\n")

    def fail(fd):  # after every byte went to the temporary file, before the rename
        raise fault

    monkeypatch.setattr(os, "fsync", fail)
    command = f"export {recording} -o {target}" + (" --force" if force else "")
    got, _, err, new = _run(command, capsys, out)
    assert got == code and err.count("\n") == 1 and message in err, err
    assert not new  # no temporary file either
    assert [p.name for p in out.iterdir()] == (["a.csv"] if force else [])
    if force:
        assert target.read_text() == "the old export\n"


def test_a_write_removes_what_a_killed_writer_left_but_not_a_live_one(tmp_path):
    target = tmp_path / "gains.json"
    killed = tmp_path / ".gains.json.abc123.tmp"  # SIGKILL between mkstemp and rename
    live = tmp_path / ".gains.json.def456.tmp"  # another writer, mid-write right now
    other = tmp_path / ".model.json.ghi789.tmp"  # a different output's
    for leftover in (killed, live, other):
        leftover.write_text("{")
    an_hour_ago = time.time() - 3600
    for old in (killed, other):
        os.utime(old, (an_hour_ago, an_hour_ago))
    write_json(target, {"kp": 1.0})
    assert json.loads(target.read_text()) == {"kp": 1.0}
    assert not killed.exists() and live.exists() and other.exists()


# -- optimisers and samplers that do not get where they should ---------------------------------


def test_walkers_started_where_the_posterior_is_zero_are_drawn_again(monkeypatch):
    from identify.bayes import _start

    monkeypatch.setattr(_start, "laplace", lambda posterior, theta: np.eye(theta.size))
    calls = []

    def log_prob(ensemble):  # zero posterior (a prior's edge) for a first coordinate above 0.5
        calls.append(ensemble.copy())
        return np.where(ensemble[:, 0] > 0.5, -np.inf, -0.5 * np.sum(ensemble**2, axis=1))

    rng = np.random.default_rng(0)
    ensemble = _start._initial_ensemble(None, np.zeros(3), 64, rng, log_prob)
    assert np.all(ensemble[:, 0] <= 0.5)
    first = calls[0]
    kept = first[:, 0] <= 0.5
    assert 0 < (~kept).sum() < 64  # some had to be drawn again, the rest are untouched
    np.testing.assert_array_equal(ensemble[kept], first[kept])


def test_walkers_that_cannot_start_anywhere_stop_the_run_with_a_clear_error(monkeypatch):
    from identify.bayes import _start

    monkeypatch.setattr(_start, "laplace", lambda posterior, theta: np.eye(theta.size))
    nowhere = lambda ensemble: np.full(len(ensemble), -np.inf)  # noqa: E731
    with pytest.raises(InputError, match="posterior is zero about the least-squares optimum"):
        _start._initial_ensemble(None, np.zeros(2), 8, np.random.default_rng(0), nowhere)


def test_a_fit_stopped_by_its_iteration_limit_says_so_with_its_status():
    import jax

    from diffsim.documents.model import parse_model
    from identify import FitOptions, identify

    document = {"version": 1, "friction": "viscous", "parameters": {
        "inertia": {"value": 0.07}, "damping": {"value": 0.4}}}  # fmt: skip
    trial = synthetic_recording(parse_model(document), ["chirp"], seed=0).trials[0]
    with jax.enable_x64(True):
        stopped = identify([trial], friction="viscous", options=FitOptions(max_steps=1))
        finished = identify([trial], friction="viscous")
    assert not stopped.chosen.optimiser["success"] and finished.chosen.optimiser["success"]
    status = stopped.chosen.optimiser["status"]
    assert status != finished.chosen.optimiser["status"]
    assert any("did not converge" in w and status in w for w in stopped.warnings)
    assert not any("did not converge" in w for w in finished.warnings)
