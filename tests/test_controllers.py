"""Controllers against their discrete laws and closed-form behaviour."""

import jax.numpy as jnp
import numpy as np
import pytest

import diffsim as ds
from diffsim import controllers as C

T = 1e-3


def sample(position=0.0, reference=0.0, reference_velocity=0.0, torque=0.0, external=0.0):
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)
    return C.Sample(f(position), f(reference), f(reference_velocity), f(torque), f(external))


def run(controller, samples):
    state = controller.init(samples[0])
    out = []
    for s in samples:
        state, command = controller.step(state, s, T)
        out.append(float(command))
    return np.array(out)


def test_pd_backward_difference():
    pd = C.PD(kp=10.0, kd=2.0)
    out = run(pd, [sample(0.0, 1.0), sample(0.01, 1.0)])
    assert out[1] == pytest.approx(10.0 * 0.99 - 2.0 * 0.01 / T)


def test_velocity_filter_is_a_first_order_lag_of_the_difference():
    f = C.BackwardDifference(50.0)
    state = f.init(jnp.asarray(0.0))
    pole = np.exp(-2 * np.pi * 50.0 * T)
    expected = 0.0
    for k in range(1, 20):
        state, v = f.step(state, jnp.asarray(0.002 * k), T)
        expected = pole * expected + (1 - pole) * 2.0
        assert float(v) == pytest.approx(expected)


def test_cascade_is_the_emps_law():
    c = C.Cascade(kp=160.18, kv=243.45, drive_gain=35.15, saturation=10.0)
    q = [0.0, 1e-5, 3e-5]
    out = run(c, [sample(x, 1e-4) for x in q])
    qf = [0.0, 0.5 * (q[1] + q[0]), 0.5 * (q[2] + q[1])]
    nu = 160.18 * 243.45 * (1e-4 - q[2]) - 243.45 * (qf[2] - qf[1]) / T
    assert out[2] == pytest.approx(35.15 * np.clip(nu, -10, 10))
    assert run(c, [sample(0.0, 1.0)])[0] == pytest.approx(351.5)  # saturated at 10 V


def test_pi_integrates_and_does_not_wind_up():
    pi = C.PI(kp=1.0, ki=100.0, saturation=2.0)
    out = run(pi, [sample(0.0, 0.1)] * 300)
    np.testing.assert_allclose(out[:5], 0.1 + 100.0 * 0.1 * T * np.arange(1, 6))
    assert out.max() == pytest.approx(2.0)
    state = pi.init(sample())
    for _ in range(2000):
        state, _ = pi.step(state, sample(0.0, 0.1), T)
    assert 100.0 * float(state) <= 2.0  # the integral stopped near the limit: no wind-up


def test_admittance_deflection_is_the_spring_damper_response():
    """Constant torque T into k, beta: theta_dyn -> T / k with time constant beta / k."""
    k, beta, torque = 4.58, 0.6, 1.0
    adm = C.Admittance(stiffness=k, damping=beta, inner=C.PD(kp=0.0, kd=0.0))
    state = adm.init(sample(external=0.0))
    deflection = []
    for _ in range(2000):
        state, _ = adm.step(state, sample(external=torque), T)
        deflection.append(float(state[1]))
    # The first tick averages T(0) = 0 and T(1): a step half a sample late.
    t = (np.arange(1, 2001) - 0.5) * T
    exact = torque / k * (1 - np.exp(-k * t / beta))
    # Tustin is second-order accurate: error ~ (T k / beta)^2 / 12 of the step.
    np.testing.assert_allclose(deflection, exact, atol=1e-5 * torque / k)


def test_admittance_tustin_recursion_literal():
    k, beta, fs = 9.17, 6e-4, 1 / T
    adm = C.Admittance(stiffness=k, damping=beta, inner=C.PD(kp=0.0, kd=0.0))
    torques = [0.0, 0.3, 0.5, -0.2]
    state = adm.init(sample(external=0.0))
    previous_t, previous_d = 0.0, 0.0
    for tk in torques:
        state, _ = adm.step(state, sample(external=tk), T)
        d = (tk + previous_t) / (2 * fs * beta + k) - previous_d * (k - 2 * fs * beta) / (
            2 * fs * beta + k
        )
        assert float(state[1]) == pytest.approx(d)
        previous_t, previous_d = tk, d


def test_friction_feedforward_adds_kf_sign_of_velocity():
    ff = C.FrictionFeedforward(kf=0.3, deadband=0.01, inner=C.PD(kp=0.0, kd=0.0))
    out = run(ff, [sample(0.0), sample(1e-3), sample(2e-3), sample(2e-3), sample(1e-3)])
    np.testing.assert_allclose(out, [0.0, 0.3, 0.3, 0.0, -0.3])


def test_torque_control_converges_to_the_desired_torque():
    """Joint held still: the spring torque follows tau_d as a first-order lag of rate kp k_s."""
    tc = C.TorqueControl(kp=20.0, spring_stiffness=50.0)
    out = run(tc, [sample(0.0, torque=2.0)] * 300)
    k = np.arange(300)
    np.testing.assert_allclose(out, 2.0 * (1 - (1 - T * 20.0 * 50.0) ** k), rtol=1e-9, atol=1e-12)


def test_torque_control_prediction_uses_theta_plus_t_pred_velocity():
    tc = C.TorqueControl(kp=1.0, spring_stiffness=1.0, prediction_time=0.016, stiffness=10.0)
    state = tc.init(sample(0.0))
    state, _ = tc.step(state, sample(0.0), T)
    state, _ = tc.step(state, sample(0.001), T)
    # motor after tick 2: 0 + T kp (tau_d - tau); tau_d = -10 (0.001 + 0.016 * 1.0)
    tau_d = -10.0 * (0.001 + 0.016 * 0.001 / T)
    measured = 1.0 * (0.0 - 0.001)
    assert float(state[1]) == pytest.approx(T * (tau_d - measured))


def test_closed_loop_pd_reaches_the_reference_with_the_static_error_of_friction():
    joint = ds.Joint(inertia=0.07, damping=0.5, coulomb=0.2, friction="coulomb")
    inputs = ds.trial_inputs(T, reference=jnp.full(3000, 0.5))
    tr = ds.simulate(joint, C.PD(kp=20.0, kd=1.0), inputs)
    final_error = 0.5 - float(tr.position[-1])
    assert abs(final_error) <= 0.2 / 20.0 + 1e-9  # stuck inside the friction band kp |e| < Fc
    assert abs(final_error) > 1e-4  # and really stuck, not converging to zero error
    assert float(tr.velocity[-1]) == 0.0
