"""The finite-state impedance controller (Elery Tables IV-V), its spline transitions, and the
ankle testbed's piecewise-linear law (Caputo)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from diffsim import InputError
from diffsim.leg import AnkleLaw, WalkingController, table_gains
from diffsim.leg._ankle_law import DORSIFLEXION, PLANTARFLEXION, SWING
from diffsim.leg._splines import blend, smoothstep, smoothstep_slope
from diffsim.leg._walking_controller import (
    ANKLE,
    EARLY_STANCE,
    KNEE,
    MID_STANCE,
    PUSH_OFF,
    TOUCHDOWN,
)

T = 1e-3


def test_spline_ends_are_continuous_and_c1():
    ds = jax.vmap(jax.grad(smoothstep))
    tau = jnp.array([0.0, 1.0])
    np.testing.assert_allclose(smoothstep(tau), [0.0, 1.0])
    np.testing.assert_allclose(ds(tau), [0.0, 0.0], atol=1e-12)
    # Outside the spline the value is held: slope 0 on both sides of each end.
    np.testing.assert_allclose(ds(jnp.array([-1e-6, 1 + 1e-6])), [0.0, 0.0])
    inside = jnp.linspace(0.01, 0.99, 50)
    np.testing.assert_allclose(ds(inside), smoothstep_slope(inside), rtol=1e-12)
    assert float(smoothstep(0.5)) == pytest.approx(0.5)
    assert float(blend(2.0, 6.0, 0.025, 0.05)) == pytest.approx(4.0)


def test_table_v_rows_and_interpolation():
    g = table_gains(1.1)
    assert float(g.stiffness[PUSH_OFF, ANKLE]) == 401.0
    assert float(g.stiffness[MID_STANCE, ANKLE]) == 992.0
    assert (float(g.push_off_angle), float(g.push_off_time)) == (0.13, 0.47)
    assert (float(g.swing_time), float(g.touchdown_time)) == (0.74, 0.82)
    mid = table_gains(1.2)
    assert float(mid.stiffness[PUSH_OFF, ANKLE]) == pytest.approx(429.5)
    assert float(mid.touchdown_time) == pytest.approx(0.76)
    assert float(table_gains(1.3, "amputee").push_off_time) == 0.35
    with pytest.raises(InputError, match="speed 2.0 m/s"):
        table_gains(2.0)


def _controller(**overrides):
    phase = np.arange(1000) / 1000
    knee = 0.6 * np.sin(np.pi * phase) ** 2
    ankle = 0.25 * np.sin(2 * np.pi * phase)  # reaches any q_a,po in the first half
    return WalkingController(table_gains(1.1, **overrides), jnp.stack([knee, ankle], -1))


def _run(controller, ankle, knee=0.1):
    """Feed a prescribed ankle angle; returns states, times, gains in use, torques."""
    ankle = jnp.asarray(ankle)
    velocity = jnp.gradient(ankle, T)
    position = jnp.stack([jnp.full_like(ankle, knee), ankle], -1)
    speed = jnp.stack([jnp.zeros_like(ankle), velocity], -1)
    state = controller.init(position[0])

    def tick(state, x):
        state, torque = controller.step(state, x[0], x[1], T)
        return state, (state.state, state.time, state.current, torque)

    _, out = jax.lax.scan(tick, state, (position, speed))
    return out


def test_states_follow_in_order_at_the_expected_times():
    c = _controller()
    g = c.gains
    t = np.arange(3000) * T
    ankle = 0.2 * t  # dorsiflexes at 0.2 rad/s: q_a,ms at 0.35 s, q_a,po at 0.65 s
    states, _, _, _ = _run(c, ankle)
    states = np.asarray(states)
    switches = np.flatnonzero(np.diff(states)) + 1
    order = states[np.concatenate([[0], switches])]
    np.testing.assert_array_equal(order[:6], [0, 1, 2, 3, 4, 0])
    times = switches * T
    # Each threshold is checked on the tick's measured angle, so a switch lands within one
    # tick of the crossing.
    assert times[0] == pytest.approx(0.07 / 0.2, abs=1.5 * T)
    assert times[1] == pytest.approx(0.13 / 0.2, abs=1.5 * T)
    push = times[1]
    assert times[2] - push == pytest.approx(float(g.push_off_time), abs=1.5 * T)
    assert times[3] - push == pytest.approx(float(g.swing_time), abs=1.5 * T)
    assert times[4] - push == pytest.approx(float(g.touchdown_time), abs=1.5 * T)


def test_gains_change_continuously_and_settle_on_the_targets():
    c = _controller()
    g = c.gains
    t = np.arange(3000) * T
    states, _, current, _ = _run(c, 0.2 * t)
    states, kp = np.asarray(states), np.asarray(current[:, 0])
    # Largest jump a smoothstep of duration d allows per tick: 1.5 |delta| T / d.
    jump = np.abs(np.diff(kp, axis=0)).max(axis=0)
    delta = np.ptp(np.asarray(g.stiffness), axis=0)
    shortest = min(float(g.transition_time), float(g.touchdown_time - g.swing_time))
    assert np.all(jump <= 1.5 * delta * T / shortest + 1e-9)
    # 50 ms after entering mid-stance the ankle K_p is Table IV's 992.
    enter_mid = np.argmax(states == MID_STANCE)
    settled = enter_mid + int(round(float(g.transition_time) / T)) + 1
    assert kp[settled, ANKLE] == pytest.approx(992.0)
    # Touchdown blends to early stance's gains over its whole duration (to within the one
    # tick the switch can lag; early stance's own spline finishes the last 0.1 %).
    end_td = np.flatnonzero((states[:-1] == TOUCHDOWN) & (states[1:] == EARLY_STANCE))[0]
    np.testing.assert_allclose(kp[end_td], g.stiffness[EARLY_STANCE], rtol=2e-3)


def test_stance_torque_is_the_impedance_law():
    c = _controller()
    g = c.gains
    ankle = jnp.full(200, 0.02)  # stays in early stance
    states, _, _, torque = _run(c, ankle, knee=0.3)
    assert np.all(np.asarray(states) == EARLY_STANCE)
    kp, kd, theta_d = g.stiffness[0], g.damping[0], g.equilibrium[0]
    expected = kp * (theta_d - jnp.array([0.3, 0.02]))
    np.testing.assert_allclose(torque[-1], expected, rtol=1e-9)
    assert float(kd[KNEE]) == 11.0


def test_gains_are_differentiable_leaves():
    c = _controller()

    def torque(stiffness):
        import dataclasses

        gains = dataclasses.replace(c.gains, stiffness=stiffness)
        ctrl = WalkingController(gains, c.trajectory)
        _, _, _, tq = _run(ctrl, jnp.full(100, 0.02), knee=0.3)
        return tq[-1, KNEE]

    grad = jax.grad(torque)(c.gains.stiffness)
    # d tau / d K_p(early, knee) = theta_d - theta once the spline has settled.
    assert float(grad[EARLY_STANCE, KNEE]) == pytest.approx(0.09 - 0.3)
    assert float(grad[MID_STANCE, KNEE]) == 0.0


# --- the ankle testbed's law -------------------------------------------------------------


def test_ankle_law_is_a_continuous_stiffening_spring():
    law = AnkleLaw()
    phase = jnp.asarray(DORSIFLEXION)
    k1, k2 = law.stiffness[0]
    brk, theta0 = law.break_angle[0], law.equilibrium[0]
    eps = 1e-7
    below = law.torque(phase, brk - eps, 0.0)
    above = law.torque(phase, brk + eps, 0.0)
    assert float(above) == pytest.approx(float(below), abs=1e-4)
    slope = jax.grad(law.torque, argnums=1)
    assert float(slope(phase, brk - 0.05, 0.0)) == pytest.approx(-float(k1))
    assert float(slope(phase, brk + 0.05, 0.0)) == pytest.approx(-float(k2))
    assert float(law.torque(phase, theta0, 0.0)) == 0.0


def test_ankle_law_prediction_term():
    law = AnkleLaw()
    phase = jnp.asarray(PLANTARFLEXION)
    theta, velocity = 0.05, -2.0
    predicted = theta + float(law.prediction_time) * velocity
    assert float(law.torque(phase, theta, velocity)) == pytest.approx(
        float(law.torque(phase, predicted, 0.0))
    )


def test_ankle_law_phase_order():
    law = AnkleLaw()
    phase = law.init()
    sequence = [
        (0.0, 0.0, True),  # touch down -> dorsiflexion
        (0.1, 1.0, True),  # dorsiflexing
        (0.2, -0.5, True),  # starts to plantarflex -> plantarflexion
        (0.0, -3.0, True),
        (-0.2, -1.0, False),  # toe off -> swing
    ]
    phases = []
    for angle, velocity, contact in sequence:
        phase, _ = law.step(phase, angle, velocity, jnp.asarray(contact))
        phases.append(int(phase))
    assert phases == [DORSIFLEXION, DORSIFLEXION, PLANTARFLEXION, PLANTARFLEXION, SWING]
