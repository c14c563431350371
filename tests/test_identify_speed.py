"""benchmarks/identify_speed.py compares like with like.

Its competitors must fit the same model to the same data: the numpy loop with gravity is
diffsim's integrator (to 1e-10 in float64, through sticking and the swing), the MJCF's mapped
parameters are the joint's (a frictionless hinge swings as diffsim's does), and the `--quick`
run, end to end, recovers the truth with diffsim and lets MuJoCo's mapped inertia and gravity
land on it too (its dry friction is not Stribeck, so its damping and Coulomb are not checked).
"""

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import diffsim
from identify import trial_data

_BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name):
    # The benchmarks import each other by bare name (`import _numpy_reference`).
    if str(_BENCH) not in sys.path:
        sys.path.insert(0, str(_BENCH))
    return importlib.import_module(name)


ref = _load("_identify_reference")
TRUTH = dict(
    inertia=0.07, damping=0.4, coulomb=0.3, static=0.5, stribeck_velocity=0.05, offset=0.02,
    gravity=2.0, gravity_angle=0.1,
)  # fmt: skip


def _trial(kind, inputs, joint, substeps):
    tr = diffsim.simulate(joint, diffsim.controllers.Playback(), inputs, substeps=substeps)
    channels = {"position": diffsim.Channel(np.asarray(tr.position), "rad")}
    if kind == "chirp":
        channels["torque"] = diffsim.Channel(np.asarray(inputs.torque), "N m")
    trial = diffsim.Trial(kind, kind, "rotary", np.asarray(inputs.time), channels)
    return trial_data(trial), tr


@pytest.mark.parametrize("substeps", [1, 10])
def test_numpy_loop_with_gravity_is_diffsims_integrator(substeps):
    joint = diffsim.Joint(**TRUTH, friction="stribeck")
    swing = diffsim.free_swing(duration=1.5, initial_position=1.2, initial_velocity=-0.5)
    data, tr = _trial("free_swing", swing, joint, substeps)
    ours = ref.numpy_positions(TRUTH, data, substeps, (1.2, -0.5))
    # The swing must stick at its end (static 0.5 holds against gravity 2 sin(q - 0.1) near
    # the bottom) and slide before it: both branches of the friction step are compared.
    velocity = np.asarray(tr.velocity)
    assert np.mean(velocity == 0.0) > 0.05 and np.ptp(np.asarray(tr.position)) > 1.0
    np.testing.assert_allclose(ours, np.asarray(tr.position), rtol=0, atol=1e-10)


def test_numpy_loop_drops_gravity_where_the_trial_has_none():
    # A chirp is horizontal: the same joint's gravity term must not act in it.
    joint = diffsim.Joint(**dict(TRUTH, gravity=0.0), friction="stribeck")
    chirp = diffsim.torque_chirp(duration=1.0, f1=10.0)
    data, tr = _trial("chirp", chirp, joint, 2)
    assert not data.gravity
    ours = ref.numpy_positions(TRUTH, data, 2, (0.0, 0.0))
    np.testing.assert_allclose(ours, np.asarray(tr.position), rtol=0, atol=1e-10)


def test_mapped_mjcf_hinge_swings_like_the_joint():
    """Frictionless, MuJoCo's hinge with the mapped armature and mass is diffsim's pendulum:
    inertia = armature + m LEVER^2 + LINK_INERTIA and gravity = m g LEVER, else the
    periods differ by the mismatch."""
    values = dict(inertia=0.07, damping=0.05, coulomb=0.0, gravity=2.0)
    joint = diffsim.Joint(**values, friction="coulomb")
    swing = diffsim.free_swing(duration=2.0, initial_position=0.3)
    data, tr = _trial("free_swing", swing, joint, 10)
    rmse = ref.mujoco_rmse([data], values, 10)
    # Against the same swing with 1 % more inertia: the mapping must be far better than that.
    wrong = diffsim.simulate(
        diffsim.replace(joint, inertia=0.0707), diffsim.controllers.Playback(), swing, substeps=10
    )
    off = float(np.sqrt(np.mean((np.asarray(wrong.position) - np.asarray(tr.position)) ** 2)))
    assert rmse < 0.05 * off, (rmse, off)


def test_relative_errors_are_absolute_where_the_truth_is_zero():
    e = ref.relative_errors({"inertia": 0.077, "offset": -0.01}, {"inertia": 0.07, "offset": 0.0})
    assert e == pytest.approx({"inertia": 0.1, "offset": 0.01})


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "rows.json"
    command = [sys.executable, str(_BENCH / "identify_speed.py"), "--quick", "--skip", "scipy",
               "--json", str(out)]  # fmt: skip
    subprocess.run(command, check=True, capture_output=True, timeout=600)
    return json.loads(out.read_text())


@pytest.mark.slow  # the benchmark's own quick run (a minute on 2 cores): run by hand
def test_quick_run_recovers_the_truth_with_diffsim_and_mujoco(quick):
    rows = {(r["engine"], r["start"]): r for r in quick["rows"]}
    assert quick["substeps"] == 1 and quick["case"]["chirp"] == 3.0
    own = rows[("diffsim", "equation error")]["errors"]
    # Nearly noise-free (1e-6 rad) and the fit's own model: the truth to 0.1 %.
    for name in ("inertia", "damping", "coulomb", "static", "gravity"):
        assert own[name] < 1e-3, (name, own[name])
    far = rows[("diffsim", "2x")]["errors"]
    for name in ("inertia", "damping", "coulomb", "gravity"):
        assert far[name] < 0.05, (name, far[name])
    mujoco = rows[("mujoco.sysid (MJCF hinge)", "2x")]
    assert set(mujoco["errors"]) == {"inertia", "damping", "coulomb", "gravity"}
    for name in ("inertia", "gravity"):
        assert mujoco["errors"][name] < 0.05, (name, mujoco["errors"][name])
    base = rows[("diffsim", "2x")]
    assert base["wall_incl"] > base["wall_excl"] > 0  # the first call compiles


def test_scipy_fit_moves_to_the_truth_from_nearby():
    """scipy's least squares on the numpy loop has its minimum at the truth of data diffsim
    made (same model, same residuals): from 10 % off it lands within 2 % (the chirp's initial
    state is held at its Savitzky-Golay estimate, not fitted, which biases it slightly)."""
    bench = _load("identify_speed")
    rec = bench.recording(chirp=2.0, swing=1.5, noise=1e-6, counts=0, seed=0, substeps=1)
    data = [trial_data(t) for t in rec.trials]
    start = dict(bench.start_values(1.1), offset=0.0, gravity_angle=0.0)
    fit = ref.fit_scipy(data, start, substeps=1)
    errors = ref.relative_errors(fit.values, bench.TRUTH)
    for name in ("inertia", "damping", "coulomb", "gravity"):
        assert errors[name] < 0.02, (name, errors[name])
    assert fit.evaluations > len(fit.fitted)  # it did take finite-difference steps


def test_the_cli_runs_openblas_on_one_thread_unless_told_otherwise():
    # In a fresh process: the setting is the process's own.
    probe = (
        "import ctypes, glob, os, numpy\n"
        "from identify._cli import single_threaded_blas\n"
        "print(single_threaded_blas())\n"
        "lib = glob.glob(os.path.join(os.path.dirname(numpy.__file__), '..', 'numpy.libs',"
        " 'libscipy_openblas*'))[0]\n"
        "print(ctypes.CDLL(lib).scipy_openblas_get_num_threads64_())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    run = lambda env: subprocess.run(  # noqa: E731
        [sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert run(env) == ["True", "1"]
    assert run(dict(env, OPENBLAS_NUM_THREADS="2")) == ["False", "2"]  # the user's choice holds
