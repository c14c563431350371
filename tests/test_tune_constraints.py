"""Limits that hold or a clear no: the phase-margin root test against the loop's crossovers,
gains that meet a binding torque limit and the clinician's margins in a fresh simulation, an
infeasible problem answered with status and exit 3, and one loop for passivity and report."""

import dataclasses
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

import diffsim
import tune
from diffsim._cli import main

RATE, PERIOD = 1000.0, 1e-3


@pytest.mark.parametrize(
    ("kp", "kd", "kh"), [(300.0, 0.1, 1000.0), (50.0, 0.3, 100.0), (120.0, 0.25, 100.0)]
)
def test_turning_the_loop_by_its_phase_margin_puts_a_pole_on_the_unit_circle(kp, kd, kh):
    # margins() reads the phase margin off the frequency response's crossovers; the tuner's
    # constraint turns the controller by e^{-j psi} and root-tests: the two must agree.
    loop = tune.SampledLoop.from_joint(diffsim.Joint(inertia=0.0696, damping=0.4169), PERIOD)
    pm = loop.margins(kp, kd, kh)["phase_margin_deg"]
    below = float(loop.spectral_radius(kp, kd, kh, rotation=math.radians(pm - 0.5)))
    above = float(loop.spectral_radius(kp, kd, kh, rotation=math.radians(pm + 0.5)))
    assert below < 1 < above, (pm, below, above)


def _fresh(joint, task, gains, substeps):
    controller = tune.build_controller("pd", {k: jnp.asarray(v) for k, v in gains.items()})
    return diffsim.simulate(joint, controller, task.inputs, substeps=substeps)


@pytest.mark.slow  # minutes of first-order iterations: the suite stays under 30 min
def test_a_binding_torque_limit_holds_in_a_fresh_simulation_with_the_margins():
    joint = diffsim.Joint(inertia=0.0696, damping=0.4169)
    reference = tune.default_reference(RATE, duration=0.4, amplitude=0.5)
    task = tune.Task(reference, "track", torque_limit=3.0, substeps=2)
    result = tune.tune(joint, task, solver=tune.Solver(maxiter=60))
    print(result.gains, result.optimiser["stop"], result.optimiser["residual"], result.warnings)
    baseline_peak = result.baseline_performance["peak_torque"]
    assert baseline_peak > 3.0  # the start violates the limit: the constraint has work to do
    assert result.status == "feasible" and result.binding is None
    # The limit holds in the task's own discretisation by construction; twice the substeps
    # moves the peak by the integrator's error only (about 0.1 % here).
    peak = float(jnp.max(jnp.abs(_fresh(joint, task, result.gains, task.substeps).command)))
    assert peak <= 3.0
    finer = float(jnp.max(jnp.abs(_fresh(joint, task, result.gains, 2 * task.substeps).command)))
    assert finer <= 3.0 * (1 + 2e-3)
    # Not the no-gain corner (where inflated multipliers once made a stationary point of
    # residual 0): well better than holding still, which the phase margin at K_h = 100
    # N m/rad and the 3 N m limit leave as the only bound on how bad it may be.
    still = float(np.sqrt(np.mean(np.asarray(reference.reference) ** 2)))
    assert result.gains["kp"] > 1.0
    assert result.performance["rmse"] < 0.6 * still
    assert result.optimiser["complementarity"] >= 0
    # The clinician's margins, recomputed here from the crossovers for every K_h.
    loop = tune.SampledLoop.from_joint(joint, PERIOD)
    for kh in tune.HUMAN_STIFFNESS:
        m = loop.margins(result.gains["kp"], result.gains["kd"], kh)
        assert m["spectral_radius"] < 1
        assert m["phase_margin_deg"] is None or m["phase_margin_deg"] >= 30 - 0.5
        assert m["gain_margin_db"] is None or m["gain_margin_db"] >= 6
    assert result.optimiser["residual"] >= 0 and result.optimiser["iterations"] <= 60


def _model(tmp_path, **drive):
    joint = diffsim.Joint(inertia=0.05, damping=0.3, drive=diffsim.Drive(**drive))
    path = tmp_path / "MODEL.json"
    path.write_text(json.dumps(diffsim.model_document(joint, sample_rate=RATE)))
    return path


def test_infeasible_velocity_limit_exits_3_with_one_line(tmp_path, capsys):
    # An external torque chirp moves the joint whatever passive gains do: 1e-4 rad/s is
    # out of reach, and the answer says so instead of writing gains.
    model = _model(tmp_path)
    out = tmp_path / "GAINS.json"
    args = ["tune", str(model), "--rate", "1000", "--task", "impedance", "--duration", "0.3"]
    args += ["--substeps", "2"]
    args += ["--velocity-limit", "1e-4", "--maxiter", "6", "-o", str(out)]
    assert main(args) == 3
    err = capsys.readouterr().err.strip().splitlines()
    line = [e for e in err if "infeasible" in e]
    assert len(line) == 1 and "velocity_limit" in line[0] and "nothing written" in line[0]
    assert not out.exists()
    assert main([*args, "--allow-infeasible"]) == 3
    doc = json.loads(out.read_text())
    assert doc["status"] == "infeasible" and doc["binding"]["constraint"] == "velocity_limit"
    assert doc["constraints"]["velocity_limit"]["ok"] is False


def test_the_reports_region_is_the_passivity_commands_for_a_geared_model(tmp_path, capsys):
    from tune.report._gains import regions_loop

    model = _model(tmp_path, gear_ratio=10.0, motor_inertia=1e-4, motor_damping=2e-3, delay=1)
    document = json.loads(model.read_text())
    gains = {"sample_rate": RATE, "gains": {"kp": {"value": 100.0}, "kd": {"value": 0.1}}}
    loop = regions_loop(gains, document)
    assert (
        main(["passivity", str(model), "--rate", "1000", "--kp", "100", "--kd", "0.1", "--json"])
        == 0
    )
    answer = json.loads(capsys.readouterr().out)
    b = 0.3 + 10.0**2 * 2e-3  # link + n^2 motor damping
    assert answer["damping"] == pytest.approx(b) and float(loop.damping) == pytest.approx(b)
    assert float(loop.passivity_limit(0.1)) == pytest.approx(answer["kp_limit_passive"], rel=1e-12)
    # Colgate and Schenkel with one sample of delay: 2 (b - K_d) / (T + 2 T_d).
    assert answer["kp_limit_passive"] == pytest.approx(2 * (b - 0.1) / (3 * PERIOD), rel=1e-12)
    stable = answer["kp_limit_stable"]["1000"]
    assert float(loop.stability_limit(0.1, 1000.0)) == pytest.approx(stable, rel=1e-9)


def test_simulate_and_tune_walk_the_same_knee(tmp_path):
    from diffsim import leg
    from diffsim._cli.simulate import _walking_joints
    from tune._walking import leg_joints

    joint = diffsim.Joint(
        inertia=0.5,
        damping=0.6,
        coulomb=0.25,
        static=0.4,
        stribeck_velocity=0.05,
        offset=0.1,
        gravity=11.0,
        friction="stribeck",
        drive=diffsim.Drive(gear_ratio=22.0, motor_damping=1e-3),
    )
    names = ["inertia", "damping", "coulomb", "static", "stribeck_velocity", "offset"]
    names += ["gravity", "gear_ratio", "motor_damping"]
    model = diffsim.parse_model(diffsim.model_document(joint, names=names))
    a, b = _walking_joints(model, None), leg_joints(model)
    assert jnp.allclose(a.knee.total_damping, b.knee.total_damping)
    assert diffsim.joint_parameters(a.knee) == diffsim.joint_parameters(b.knee)
    assert a.knee.friction == b.knee.friction == "stribeck"
    assert float(a.knee.damping) == 0.6 and float(a.knee.drive.motor_damping) == 1e-3
    assert float(a.knee.inertia) == float(leg.elery_joints().knee.inertia)  # the links' own
    lugre = dataclasses.replace(model, joint=dataclasses.replace(model.joint, friction="lugre"))
    for mapping in (_walking_joints, lambda m, _: leg_joints(m)):
        with pytest.raises(diffsim.InputError, match="lugre"):
            mapping(lugre, None)


@pytest.mark.slow  # minutes of first-order iterations: the suite stays under 30 min
def test_a_joint_that_never_moves_is_a_plateau_not_a_minimum():
    # Breakaway friction above any passive command (K_p <= b / (T/2) = 750 N m/rad on a
    # 5 mrad reference: at most 3.75 N m < 5 N m): the joint sticks, the objective does not
    # change with the gains at all, and the projected-gradient residual is exactly 0. That
    # is reported as a plateau, never as convergence.
    joint = diffsim.Joint(
        inertia=0.0696, damping=0.4169, coulomb=5.0, static=5.0, friction="stribeck"
    )
    reference = tune.default_reference(RATE, duration=0.2, amplitude=0.005)
    task = tune.Task(reference, "track", substeps=2)
    result = tune.tune(joint, task, solver=tune.Solver(maxiter=3))
    assert result.performance["peak_velocity"] == 0.0
    assert result.optimiser["converged"] is False
    assert result.optimiser["stop"].startswith("flat")
    assert any("not converged (flat" in w for w in result.warnings)
