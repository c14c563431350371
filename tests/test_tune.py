"""Gain tuning through the simulator: projection, constraints, baseline, damping, robustness."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffsim
import tune

RATE = 1000.0
PERIOD = 1 / RATE
# Passivity and stability only: what these tests compare against was tuned without the
# clinician's gain and phase margins (test_tune_constraints requires those).
NO_MARGINS = tune.StabilityRequirement(min_gain_margin_db=0.0, min_phase_margin_deg=0.0)


def test_projection_is_the_nearest_feasible_point():
    a = jnp.array([0.5, 1.0])
    c, lo, hi = 0.6, jnp.zeros(2), jnp.ones(2)
    rng = np.random.default_rng(0)
    # Dense feasible points to compare distances against.
    g = np.stack(np.meshgrid(np.linspace(0, 1, 401), np.linspace(0, 1, 401)), -1).reshape(-1, 2)
    g = g[g @ np.asarray(a) <= c]
    for x in rng.uniform(-0.5, 1.5, size=(20, 2)):
        y = np.asarray(tune.project_halfspace_box(jnp.asarray(x), a, c, lo, hi))
        assert y @ np.asarray(a) <= c + 1e-12 and np.all(y >= 0) and np.all(y <= 1)
        best = np.min(np.linalg.norm(g - x, axis=1))
        assert np.linalg.norm(y - x) <= best + 1e-12


def test_batched_evaluation_equals_a_loop():
    joint = diffsim.Joint(inertia=0.07, damping=0.4)
    task = tune.Task(tune.default_reference(RATE, duration=0.3), "track", substeps=2)
    samples = np.array([[0.3, 0.06], [0.4, 0.07], [0.5, 0.08]])
    joints = tune.batch_joints(joint, samples, ("damping", "inertia"))
    controller = tune.build_controller("pd", {"kp": jnp.asarray(300.0), "kd": jnp.asarray(0.05)})
    batched = jax.vmap(lambda j: tune.evaluate(j, controller, task)["rmse"])(joints)
    for row, value in zip(samples, np.asarray(batched), strict=True):
        one = diffsim.replace(joint, damping=row[0], inertia=row[1])
        assert float(tune.evaluate(one, controller, task)["rmse"]) == pytest.approx(
            value, rel=1e-12
        )


def test_tracking_gains_are_safe_in_a_fresh_simulation_and_beat_the_baseline():
    joint = diffsim.Joint(inertia=0.07, damping=0.42, coulomb=0.15, friction="coulomb")
    task = tune.Task(
        tune.default_reference(RATE, duration=0.6), "track", torque_limit=20.0, substeps=2
    )
    result = tune.tune(
        joint,
        task,
        structure="friction_feedforward",
        constraints=tune.Constraints(margin=0.04, stability=NO_MARGINS),
    )
    g = result.gains
    print(
        "tuned",
        g,
        "rmse",
        result.performance["rmse"],
        "baseline",
        result.baseline_performance["rmse"],
    )
    # Every constraint, re-checked here independently of the tuner's own report.
    assert g["kp"] * PERIOD / 2 + abs(g["kd"]) <= 0.42 - 0.04 + 1e-12
    for kh in (100.0, 1000.0, 10000.0):
        assert (
            float(tune.spectral_radius(g["kp"], g["kd"], 0.07, 0.42, PERIOD, human_stiffness=kh))
            < 1
        )
    controller = tune.build_controller(
        "friction_feedforward", {k: jnp.asarray(v) for k, v in g.items()}
    )
    traj = diffsim.simulate(joint, controller, task.inputs, substeps=10)
    assert float(jnp.max(jnp.abs(traj.command))) <= 20.0
    rmse = float(jnp.sqrt(jnp.mean((traj.position - task.inputs.reference) ** 2)))
    assert all(c["ok"] for c in result.constraints.values())
    assert rmse < 0.8 * result.baseline_performance["rmse"]
    assert result.performance["objective"] < result.baseline_performance["objective"]


def _impedance_kd(damping):
    joint = diffsim.Joint(inertia=0.05, damping=damping)
    task = tune.Task(
        tune.impedance_chirp(RATE, 5.0, duration=0.6), "impedance", 100.0, 0.5, substeps=2
    )
    result = tune.tune(joint, task, constraints=tune.Constraints(margin=0.01, stability=NO_MARGINS))
    assert result.performance["impedance_error"] < result.baseline_performance["impedance_error"]
    return result


def test_more_physical_damping_needs_less_damping_gain():
    low, high = _impedance_kd(0.35), _impedance_kd(0.45)
    print("kd(b=0.35)", low.gains, "kd(b=0.45)", high.gains)
    # The simulator, not a formula, sees the plant's damping: the gain makes up the rest.
    assert high.gains["kd"] - low.gains["kd"] == pytest.approx(-0.1, abs=0.02)
    for r in (low, high):
        assert r.performance["rendered_stiffness"] == pytest.approx(100.0, rel=0.05)
        assert r.performance["rendered_damping"] == pytest.approx(0.5, rel=0.05)


def test_robust_constraints_hold_for_99_percent_of_samples():
    joint = diffsim.Joint(inertia=0.07, damping=0.42)
    rng = np.random.default_rng(1)
    damping = rng.normal(0.42, 0.03, size=200)
    samples = np.stack([damping, rng.normal(0.07, 0.003, size=200)], axis=1)
    task = tune.Task(tune.default_reference(RATE, duration=0.5), "track", substeps=2)
    result = tune.tune(
        joint,
        task,
        samples=samples,
        names=("damping", "inertia"),
        constraints=tune.Constraints(margin=0.02, stability=NO_MARGINS),
        solver=tune.Solver(maxiter=40),
    )
    r = result.robust
    assert r["samples"] == 200
    assert r["fractions"]["passivity"] >= 0.99
    # Tuned to the 1 % quantile: the bound is active and no more conservative than it must be.
    margin = damping - result.gains["kp"] * PERIOD / 2 - result.gains["kd"]
    assert np.mean(margin >= 0.02) >= 0.99 and np.mean(margin >= 0.02) < 1.0
    assert sorted(r["violations"]["passivity"]) == np.flatnonzero(margin < 0.02).tolist()
    assert result.performance["mean_objective"] < result.baseline_performance["mean_objective"]


def test_objective_derivatives_by_forward_mode_equal_reverse_mode_and_differences():
    """The tuner's simulated terms are differentiated by one forward pass per gain (a custom
    JVP rule); what `jax.grad`, `jax.jacrev` and the curvature's forward-over-reverse get must
    be the derivative of the plain simulation, and agree with central differences."""
    from tune import _objectives as O
    from tune import _problem as P

    joint = diffsim.Joint(inertia=0.07, damping=0.4, coulomb=0.1, friction="coulomb")
    task = tune.Task(tune.default_reference(RATE, duration=0.4), "track", substeps=3)
    samples = np.array([[0.3, 0.06], [0.4, 0.07], [0.5, 0.09]])
    joints = tune.batch_joints(joint, samples, ("damping", "inertia"))
    weights = jnp.array([1.0, 2.0, 1.0])
    static = P.Static("pd", NO_MARGINS, 1.0, 3, 5.0, float("inf"))
    scale = jnp.array([400.0, 2.0])
    problem = P.Problem(
        joints, weights, task, scale, jnp.zeros(2), jnp.zeros(()), (jnp.zeros(2), jnp.ones(2)),
        jnp.asarray(0.02),
    )  # fmt: skip

    def plain(x):  # the same mean cost and peak torque without the custom rule
        controller = O.build_controller("pd", P.gains_of(x, problem, static))
        out = jax.vmap(lambda j: O.evaluate(j, controller, task))(joints)
        f = jnp.sum(weights * out["cost"]) / jnp.sum(weights) / problem.reference
        return f, out["peak_torque"]

    def ours(x):
        f, out = P._objective(x, problem, static)
        return f, out["peak_torque"]

    ours, plain = jax.jit(ours), jax.jit(plain)  # eagerly, every primitive would compile
    x = jnp.array([0.6, 0.3])
    grad = jax.jit(jax.grad(lambda y: ours(y)[0]))(x)
    np.testing.assert_allclose(grad, jax.jit(jax.grad(lambda y: plain(y)[0]))(x), rtol=1e-10)
    np.testing.assert_allclose(
        jax.jit(jax.jacrev(lambda y: ours(y)[1]))(x),
        jax.jit(jax.jacrev(lambda y: plain(y)[1]))(x),
        rtol=1e-10,
    )
    h = 1e-6
    central = [(ours(x + h * e)[0] - ours(x - h * e)[0]) / (2 * h) for e in jnp.eye(2)]
    np.testing.assert_allclose(grad, np.array(central), rtol=1e-5)
    # Forward over reverse (the curvature that stretches the coordinates) through the rule.
    hessian = jax.jit(jax.hessian(lambda y: plain(y)[0]))(x)
    np.testing.assert_allclose(P.curvature(x, problem, static), jnp.diag(hessian), rtol=1e-8)
