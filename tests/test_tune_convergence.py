"""The constrained tuner reaches a KKT point, checked against a minimum found without it: a
brute-force grid of the same objective on a two-gain impedance case, and a binding torque
limit that holds in a fresh simulation with the constraint active (small, CI-fast cases)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffsim
import tune

RATE = 1000.0
JOINT = diffsim.Joint(inertia=0.0696, damping=0.4169)
NO_HUMAN = tune.Constraints(stability=tune.StabilityRequirement(human_stiffness=()))


def _grid_objective(task, kp, kd):
    """The task's objective at every (kp, kd) of a grid, one vmapped batch of simulations."""

    def one(p, d):
        controller = tune.build_controller("pd", {"kp": p, "kd": d})
        return tune.evaluate(JOINT, controller, task)["objective"]

    grid_p, grid_d = jnp.meshgrid(jnp.asarray(kp), jnp.asarray(kd), indexing="ij")
    return np.asarray(jax.jit(jax.vmap(one))(grid_p.ravel(), grid_d.ravel())).reshape(grid_p.shape)


@pytest.mark.slow  # 79 s on the shared 2 cores at load 2-4, ~55 % of it XLA compiles
def test_impedance_tuning_converges_to_the_brute_force_minimum():
    # Render k* = 50 N m/rad, c* = 0.52 N m s/rad on a linear joint: in box units K_p's
    # curvature is ~450 times K_d's, and the tuner used to stop at maxiter with K_d far off.
    chirp = tune.impedance_chirp(RATE, 1.0, duration=0.5)
    task = tune.Task(chirp, "impedance", 50.0, 0.52, substeps=1)
    result = tune.tune(JOINT, task, constraints=NO_HUMAN, solver=tune.Solver(maxiter=40))
    o = result.optimiser
    assert o["converged"] is True and o["stop"].startswith("converged")
    assert o["residual"] < 1e-3 and o["iterations"] < 40
    kp, kd = result.gains["kp"], result.gains["kd"]
    # The minimum by brute force, in two passes (coarse, then around the coarse minimum),
    # away from every constraint (passivity: K_p T/2 + K_d <= 0.9 b = 0.375).
    p1, d1 = np.linspace(20.0, 80.0, 31), np.linspace(0.0, 0.3, 31)
    f1 = _grid_objective(task, p1, d1)
    i, j = np.unravel_index(np.argmin(f1), f1.shape)
    p2 = np.linspace(p1[i] - 2.0, p1[i] + 2.0, 21)
    d2 = np.linspace(d1[j] - 0.01, d1[j] + 0.01, 21)
    f2 = _grid_objective(task, p2, d2)
    i, j = np.unravel_index(np.argmin(f2), f2.shape)
    assert 0 < i < 20 and 0 < j < 20  # an interior minimum of the fine grid
    assert abs(kp - p2[i]) <= 2 * (p2[1] - p2[0]) and abs(kd - d2[j]) <= 2 * (d2[1] - d2[0])
    # No grid point beats the tuned gains (beyond the objective's rounding).
    assert result.performance["objective"] <= f2.min() * (1 + 1e-6)


@pytest.mark.slow  # 60 s on the shared 2 cores at load 2-4 (after the test above)
def test_gains_within_a_binding_torque_limit():
    # Half the passive stiffness on a 0.5 rad chirp commands well over 3 N m: the limit
    # binds, so the tuned gains sit on it (peak within a few % of 3 N m, never above).
    reference = tune.default_reference(RATE, duration=0.2, amplitude=0.5)
    task = tune.Task(reference, "track", torque_limit=3.0, substeps=1)
    result = tune.tune(JOINT, task, constraints=NO_HUMAN, solver=tune.Solver(maxiter=30))
    assert result.baseline_performance["peak_torque"] > 2 * 3.0
    assert result.status == "feasible" and result.binding is None
    controller = tune.build_controller("pd", {k: jnp.asarray(v) for k, v in result.gains.items()})
    fresh = diffsim.simulate(JOINT, controller, reference, substeps=1)
    peak = float(jnp.max(jnp.abs(fresh.command)))
    assert 0.95 * 3.0 <= peak <= 3.0
    assert result.constraints["torque_limit"]["ok"] is True
    # Better than holding still (RMSE of the reference itself) by a wide margin.
    still = float(np.sqrt(np.mean(np.asarray(reference.reference) ** 2)))
    assert result.performance["rmse"] < 0.6 * still


def test_the_torque_an_impedance_target_takes_is_its_steady_state_amplitude():
    # The warning's estimate against the closed form: under tau = A sin(w t) the target
    # impedance (I, c*, k*) moves with amplitude A / |k* - I w^2 + j c* w|, and the command
    # k* q + (c* - b) q' that renders it on the plant has |k* + j (c* - b) w| times that.
    # Overdamped (poles -12 and -59 /s): the start's transient is gone within the 4 s.
    from tune._optimise import _impedance_torque

    inertia, b, k, c, amplitude, w = 0.07, 0.4, 50.0, 5.0, 2.0, 2 * np.pi * 1.5
    t = np.arange(4000) / RATE
    inputs = diffsim.trial_inputs(1 / RATE, external=amplitude * np.sin(w * t))
    task = tune.Task(inputs, "impedance", k, c, torque_limit=3.0)
    steady = amplitude * np.hypot(k, (c - b) * w) / np.hypot(k - inertia * w * w, c * w)
    need = _impedance_torque(diffsim.Joint(inertia=inertia, damping=b), task)
    assert need == pytest.approx(steady, rel=1e-2)
