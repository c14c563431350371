"""`tune --task walking`: per-state passive projection, constraint margins, the
central-difference gradient, the model-to-leg mapping, and tuning end to end."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffsim
import tune
from diffsim import leg
from diffsim._cli import main
from tests.conftest import write_knee_model
from tune import passivity_margin, spectral_radius
from tune._document import gains_from_document
from tune._walking import (
    STATES,
    _space,
    central_difference_gradient,
    leg_joints,
    walking_constraints,
    walking_errors,
    walking_start,
)

T = 1e-3
B = 0.4169  # Elery's drive damping [N m s/rad], knee and ankle
MARGIN = 0.1 * B


@pytest.fixture(scope="module")
def space():
    return _space(leg.elery_joints(), leg.table_gains(1.1), T, MARGIN)


def _passivity(space, x):
    """b - K_p T/2 - K_d per (state, joint) pair [8] of scaled coordinates x."""
    g = space.gains(jnp.asarray(x))
    return np.asarray(passivity_margin(g.stiffness, g.damping, B, T)).ravel()


def test_projection_keeps_infeasible_starts_feasible(space):
    rng = np.random.default_rng(0)
    project = jax.jit(jax.vmap(space.project))
    table = space.coordinates(leg.table_gains(1.1))
    assert np.all(_passivity(space, table) < 0)  # Table IV's K_d is 30-55 x the passive room
    starts = np.concatenate([table[None], rng.uniform(-3.0, 30.0, size=(20, 20))])
    projected = np.asarray(project(jnp.asarray(starts)))
    feasible = np.asarray(project(jnp.asarray(rng.uniform(0.0, 1.0, size=(50, 20)))))
    for x, p in zip(starts, projected, strict=True):
        assert np.all(_passivity(space, p) >= MARGIN - 1e-12)
        assert np.all(p >= space.lower) and np.all(p <= space.upper)
        # The nearest feasible point: (x - p) . (y - p) <= 0 for every feasible y.
        assert np.all((feasible - p) @ (x - p) <= 1e-7)
    # Idempotent on feasible points.
    np.testing.assert_allclose(project(jnp.asarray(projected)), projected, atol=1e-9)


def test_passive_start_keeps_stiffness_and_cuts_damping(space):
    table = leg.table_gains(1.1)
    g = space.gains(jnp.asarray(space.passive_start(table)))
    kp_max = 2 * (B - MARGIN) / T
    expected_kp = np.minimum(np.asarray(table.stiffness), kp_max)
    np.testing.assert_allclose(g.stiffness, expected_kp, rtol=1e-12)
    np.testing.assert_allclose(g.damping, B - MARGIN - expected_kp * T / 2, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(g.equilibrium, table.equilibrium)


def test_walking_at_1_6_starts_from_the_leg_s_adapted_gains_not_table_v():
    # Up to 1.3 m/s the start is Table IV/V; at 1.6 m/s what `simulate --trial walking`
    # walks: push-off 0.04 s later, swing 0.02 s earlier, early-stance ankle at 0.045 rad
    # (the numbers of diffsim.leg's adaptation, written out here).
    assert _same(walking_start(1.1), leg.table_gains(1.1))
    table, start = leg.table_gains(1.6), walking_start(1.6)
    space = _space(leg.elery_joints(), start, T, MARGIN)
    tuned = space.gains(jnp.asarray(space.passive_start(start)))
    assert float(tuned.push_off_time) == pytest.approx(float(table.push_off_time) + 0.04)
    assert float(tuned.swing_time) == pytest.approx(float(table.swing_time) - 0.02)
    assert float(tuned.equilibrium[0, 1]) == pytest.approx(float(table.equilibrium[0, 1]) + 0.045)


def test_table_gains_are_stable_but_not_passive():
    table = leg.table_gains(1.1)
    c = walking_constraints(table, leg.elery_joints(), T, MARGIN, (100.0, 10000.0))
    for s, state in enumerate(STATES):
        for j, joint in enumerate(("knee", "ankle")):
            kp, kd = float(table.stiffness[s, j]), float(table.damping[s, j])
            entry = c[f"passivity.{state}.{joint}"]
            assert entry["margin"] == pytest.approx(B - kp * T / 2 - kd - MARGIN, rel=1e-12)
            assert entry["ok"] is False
            for kh in (100.0, 10000.0):  # Elery's Appendix B region holds them
                stability = c[f"stability.{state}.{joint}.kh_{kh:g}"]
                assert stability["ok"] and 0 < stability["margin"] < 1
    assert c["stability.blends.knee"]["ok"] and c["stability.blends.ankle"]["ok"]


def test_passive_gains_are_coupled_stable():
    """Colgate: a passive sampled PD on a damped joint against a passive human spring is
    stable, so inside the projection the stability constraint never binds."""
    rng = np.random.default_rng(1)
    joint = leg.elery_joints().knee
    for _ in range(30):
        kp = rng.uniform(0, 2 * B / T)
        kd = rng.uniform(0, B - kp * T / 2)
        for kh in (100.0, 1000.0, 10000.0):
            rho = spectral_radius(
                kp, kd, joint.total_inertia, joint.total_damping, T, human_stiffness=kh
            )
            assert float(rho) < 1.0


def test_central_difference_gradient_is_exact_for_a_quadratic_and_one_sided_at_bounds():
    a = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.3], [0.0, 0.3, 3.0]])

    def batch(xs):
        return 0.5 * jnp.einsum("ni,ij,nj->n", xs, a, xs) + xs @ jnp.array([1.0, -2.0, 0.5])

    lower, upper = np.zeros(3), np.ones(3)
    x = np.array([0.3, 0.6, 0.45])
    g = central_difference_gradient(batch, x, 0.1, lower, upper)
    np.testing.assert_allclose(g, a @ x + np.array([1.0, -2.0, 0.5]), rtol=1e-12)
    # At the lower bound: a one-sided slope over [0, h], exact for the quadratic's secant.
    x0 = np.array([0.0, 0.6, 0.45])
    g0 = central_difference_gradient(batch, x0, 0.1, lower, upper)
    exact = (a @ x0 + np.array([1.0, -2.0, 0.5]))[0] + 0.5 * a[0, 0] * 0.1
    assert g0[0] == pytest.approx(exact, rel=1e-12)


def test_leg_joints_take_the_knee_model_but_not_the_link(tmp_path):
    joint = diffsim.Joint(inertia=2.5, damping=0.9, coulomb=0.7, gravity=12.0, friction="coulomb")
    doc = diffsim.model_document(joint, names=["inertia", "damping", "coulomb", "gravity"])
    joints = leg_joints(diffsim.parse_model(doc))
    elery = leg.elery_joints()
    assert float(joints.knee.damping) == 0.9 and float(joints.knee.coulomb) == 0.7
    assert float(joints.knee.inertia) == float(elery.knee.inertia)  # MuJoCo's shank has it
    assert float(joints.knee.gravity) == 0.0
    assert _same(joints.knee.drive, elery.knee.drive) and _same(joints.ankle, elery.ankle)
    delayed = diffsim.model_document(
        diffsim.replace(joint, delay=2), names=["inertia", "damping", "delay"]
    )
    with pytest.raises(diffsim.InputError, match="delay"):
        leg_joints(diffsim.parse_model(delayed))


def _same(a, b) -> bool:
    leaves = zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    return all(np.array_equal(x, y) for x, y in leaves)


def test_cli_walking_bad_speed_is_an_input_error(tmp_path, capsys):
    out = tmp_path / "GAINS.json"
    args = ["tune", str(write_knee_model(tmp_path)), "--task", "walking", "--speed", "2.5"]
    assert main([*args, "-o", str(out)]) == 2
    assert "Table V" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("flag", ["--min-gain-margin", "--min-phase-margin"])
def test_cli_walking_refuses_the_margins_it_does_not_check(tmp_path, capsys, flag):
    # The leg's requirement is coupled stability alone: a margin given there would be dropped.
    out = tmp_path / "GAINS.json"
    args = ["tune", str(write_knee_model(tmp_path)), "--task", "walking", flag, "10"]
    assert main([*args, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{flag} 10" in err and "--human-stiffness" in err and not out.exists()


@pytest.mark.slow  # 154 s on the loaded 2 cores (three MJX compiles), ~50 s quiet?
def test_cli_walking_tunes_end_to_end(tmp_path, capsys):
    """A short walk (0.3 stride: heel strike to mid-stance) and two iterations: the error
    falls below the passive start's (over so short a walk not below the table gains', whose
    large K_d is not passive; the slow test compares a whole stride), every constraint holds, and a fresh simulation of the written gains reproduces the
    recorded errors."""
    model = write_knee_model(tmp_path)
    out = tmp_path / "GAINS.json"
    args = ["tune", str(model), "--task", "walking", "--strides", "0.3", "--maxiter", "2"]
    assert main([*args, "--human-stiffness", "100,10000", "-o", str(out)]) == 0
    assert "tuned walking gains" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["version"] == 1 and doc["task"] == "walking"
    assert doc["gains"]["swing.knee.kp"]["unit"] == "N m/rad"
    assert doc["baseline"]["swing.knee.kd"]["value"] == 23.0  # Table IV
    assert all(c["ok"] for c in doc["constraints"].values())
    assert {f"stability.{s}.ankle.kh_10000" for s in STATES} <= set(doc["constraints"])
    assert not doc["baseline_constraints"]["passivity.swing.knee"]["ok"]
    p, start = doc["performance"], doc["start_performance"]
    assert p["objective"] < start["objective"]
    assert doc["baseline_performance"]["rms_knee_deg"] > 0  # the table's, for the record
    # A fresh simulation through diffsim.leg of the gains read back from the file, on the
    # converged contact the tuner walks (`leg.walking_loss` takes the one-iteration solver
    # of reverse-mode gradients: another walk, 0.0259 against 0.0154 rad here).
    gains = gains_from_document(doc)
    reference = leg.load_reference_gait()
    trial = leg.walking_trial(reference, speed=1.1, strides=0.3)
    model = leg.leg_mjx_model(T, iterations=leg.CONVERGED_ITERATIONS)
    controller = leg.walking_controller(gains, reference)
    walk = leg.simulate_leg(leg.elery_joints(), controller, trial, model=model)
    error = np.asarray(walk.qpos[:, 3:5] - walk.reference)  # columns knee, ankle
    loss = np.sqrt(np.mean(error * error))
    assert float(loss) == pytest.approx(p["objective"], rel=1e-6)
    # The file is not replaced without --force.
    assert main([*args, "-o", str(out)]) == 2


@pytest.mark.slow
def test_tuning_a_stride_lowers_knee_and_ankle_errors():
    joints, reference = leg.elery_joints(), leg.load_reference_gait()
    task = tune.WalkingTask(speed=1.1, strides=1.0)
    result = tune.tune(joints, task, solver=tune.Solver(maxiter=20))
    assert all(c["ok"] for c in result.constraints.values())
    for name in ("rms_knee", "rms_ankle"):  # the baseline is the table gains
        assert result.performance[name] < result.baseline_performance[name]
    assert result.performance["objective"] < result.walking.start_performance["objective"]
    # A fresh simulation, compiled apart from the tuner's: over a whole stride with contact
    # the walk is sensitive at the last ulp (the RMS moves by up to ~35 %), so the check is
    # that the tuned gains still beat the table's in it, not bit equality.
    trial = leg.walking_trial(reference, speed=1.1, strides=1.0)
    fresh = np.asarray(walking_errors(result.walking.gains, joints, reference, trial))
    table = np.asarray(walking_errors(leg.table_gains(1.1), joints, reference, trial))
    assert np.all(fresh < table)
