"""Walking the knee-ankle leg: the reference stride, the Table IV/V walk, batching,
gradients and friction identification through the MJX simulation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from diffsim import InputError, replace
from diffsim.leg import (
    elery_joints,
    load_reference_gait,
    simulate_leg,
    simulate_walking,
    stride_figures,
    table_gains,
    trial_loss,
    trial_stride_figures,
    walking_controller,
    walking_gains,
    walking_trial,
)
from diffsim.leg._leg_gains import ADAPTATION
from diffsim.leg._model import KNEE, sole_points
from diffsim.leg._stride_figures import heel_strikes
from diffsim.leg._walking_controller import ANKLE, EARLY_STANCE, PUSH_OFF, TOUCHDOWN
from diffsim.leg._walking_controller import KNEE as KNEE_ROW
from diffsim.leg._walking_trial import stride_period

DEG = np.pi / 180


@pytest.fixture(scope="module")
def reference():
    return load_reference_gait()


def test_reference_stride(reference):
    # Gait2354 subject01_walk1: a 1.22 s stride, 64 % stance, knee flexion up to ~69 deg in
    # swing, ankle plantarflexion moment peaking near 1.6 N m/kg in push-off.
    assert reference.period == pytest.approx(1.224, abs=0.002)
    assert reference.stance_fraction == pytest.approx(0.64, abs=0.01)
    swing = reference.phase > reference.stance_fraction
    assert np.max(reference.knee[swing]) / DEG == pytest.approx(69.3, abs=0.5)
    assert np.min(reference.ankle_moment) / 75.0 == pytest.approx(-1.6, abs=0.1)
    assert np.max(reference.grf) / (75 * 9.81) == pytest.approx(1.1, abs=0.05)
    # The reference fits this leg: the sole stays on the ground through stance to 5 mm
    # (the smoothing rounds off the corner at heel strike), but for toe-off's corner, where
    # the fit lifts the rigid toe tip early, and the toe clears the ground in mid-swing by
    # about 7 mm (people: ~1.5 cm; bridging toe-off's corner across swing left 0.2 mm).
    stance = reference.grf > 20.0
    toe_off = reference.phase[np.flatnonzero(stance[:-1] & ~stance[1:])[0]]
    height = reference.pelvis_height_fit()
    gap = -reference.sole_height() - height
    assert np.max(np.abs(gap[stance & (reference.phase < toe_off - 0.025)])) < 5e-3
    assert np.max(np.abs(gap[stance])) < 1.5e-2
    _, toe = sole_points(reference.hip, reference.knee, reference.ankle)
    mid_swing = (reference.phase > toe_off + 0.05) & (reference.phase < 0.95)
    assert 5e-3 < np.min(height[mid_swing] + toe[mid_swing, 1]) < 2e-2
    assert reference.belt_speed() == pytest.approx(1.03, abs=0.02)


def test_pelvis_surge_fit_keeps_the_stance_foot_planted(reference):
    # With the recorded surge this leg's stance foot drifts back by centimetres over stance;
    # with the fitted surge its lowest sole point stays put (up to the smoothed corners),
    # and the fit only redistributes progression within the stride (periodic, mean kept).
    length = reference.belt_speed() * reference.period
    heel, toe = sole_points(reference.hip, reference.knee, reference.ankle)
    phase = reference.phase

    def ground_x(surge):
        point = np.where(toe[:, 1] < heel[:, 1], toe[:, 0], heel[:, 0])
        return point + length * phase + surge

    # Flat foot (heel on the ground, 5-25 %) and forefoot (toe, 35-60 %) support.
    heel_down = (phase > 0.05) & (phase < 0.25)
    toe_down = (phase > 0.35) & (phase < 0.6)
    fitted = reference.pelvis_forward_fit()
    for support in (heel_down, toe_down):
        assert np.ptp(ground_x(reference.pelvis_forward)[support]) > 0.01
        assert np.ptp(ground_x(fitted)[support]) < 2e-3
    correction = fitted - reference.pelvis_forward
    assert abs(correction[0] - correction[-1]) < 1e-3  # periodic: no net progression
    assert 0.03 < np.max(correction) < 0.08


@pytest.fixture(scope="module")
def walk():
    return simulate_walking(speed=1.1, strides=4).trials[0]


def _strides(trial):
    return heel_strikes(trial["controller.phase"])


def _stride_figures(trial):
    """Per stride: period [s], stance share [1], peak knee flexion [rad]."""
    figures = trial_stride_figures(trial)
    assert len(figures.period) >= 1
    return np.stack([figures.period, figures.stance, figures.peak_knee], axis=-1)


def test_stride_figures_on_a_made_up_trial():
    # Heel strikes at 1.0, 2.0 and 2.8 s (1 kHz): swings (GRF 0) of 0.4 and 0.3 s, a 20 ms
    # chatter gap in stance that must not count as swing, knee peaks 1.0 and 1.1 rad.
    state = np.zeros(2900, dtype=int)
    for strike in (1000, 2000, 2800):
        state[strike - 100 : strike] = TOUCHDOWN
    grf = np.full(2900, 700.0)
    grf[1600:2000] = 0.0
    grf[2500:2800] = 0.0
    grf[1200:1220] = 5.0
    knee = np.zeros(2900)
    knee[1700], knee[2600] = 1.0, 1.1
    figures = stride_figures(state, grf, knee, 1e-3)
    np.testing.assert_allclose(figures.start, [1.0, 2.0])
    np.testing.assert_allclose(figures.period, [1.0, 0.8])
    np.testing.assert_allclose(figures.stance, [0.6, 0.625])
    np.testing.assert_allclose(figures.peak_knee, [1.0, 1.1])
    assert figures.table().splitlines()[2] == "| 1 | 1.000 | 1.000 | 0.600 | 57.3 |"


def _check_gait(trial, reference, speed):
    """The acceptance: stance about 60 % of the cycle, peak knee flexion 50 to 70 deg,
    strides near the nominal Table V stride time (the hip waits when push-off is late)."""
    period, stance, knee = _stride_figures(trial).T
    assert np.all((stance > 0.55) & (stance < 0.70))
    assert abs(np.mean(stance) - 0.60) < 0.05
    assert np.all(np.abs(period - stride_period(reference, speed)) < 0.15)
    return knee


def test_table_gains_walk(walk, reference):
    # Measured: stance 0.630-0.633 (mean 0.632), peak knee 69.1 deg, strides 1.122 s (Table
    # V: 1.167 s). The converged contact makes the walk a limit cycle: the strides agree to
    # a few thousandths (the one-iteration solver's chatter spread them by 0.05 in stance).
    knee = _check_gait(walk, reference, 1.1)
    _, stance, _ = _stride_figures(walk).T
    assert np.ptp(stance[1:]) < 0.01
    assert np.all((knee > 50 * DEG) & (knee < 70 * DEG))
    assert walk.kind == "walking"
    assert walk.channels["grf"].unit == "N" and walk.channels["phase"].unit == "1"
    assert walk.channels["knee.torque"].unit == "N m"
    assert walk.channels["pelvis_x.position"].unit == "m"
    assert np.max(np.abs(walk["knee.torque"])) <= 120.0 + 1e-9


@pytest.fixture(scope="module")
def fast_walks():
    """Ten nominal strides at each faster Table V speed (slow tests only)."""
    return {speed: simulate_walking(speed=speed, strides=10).trials[0] for speed in (1.3, 1.6)}


@pytest.mark.slow
def test_table_gains_walk_at_1_3_m_s(reference, fast_walks):
    # The acceptance over ten strides. Measured: stance 0.627-0.629 (mean 0.627), peak knee
    # 69.6 deg, strides 0.944-0.946 s (Table V: 0.967 s).
    trial = fast_walks[1.3]
    assert len(_strides(trial)) >= 9
    knee = _check_gait(trial, reference, 1.3)
    assert np.all((knee > 50 * DEG) & (knee < 70 * DEG))
    assert np.max(np.abs(trial["knee.velocity"])) < 20.0


@pytest.mark.slow
def test_walk_at_1_6_m_s_does_not_stall(fast_walks):
    # The hip's clock slows, never stops, while it waits for push-off (HIP_CREEP): with it
    # stopped, the ankle stood 1 deg short of q_a,po and the leg stood still from 2.3 s on.
    trial = fast_walks[1.6]
    periods = np.diff(_strides(trial)) * trial.sample_period
    assert len(periods) >= 3 and np.all(periods < 1.1)
    assert np.all(np.isfinite(trial["knee.position"]))


@pytest.mark.slow
def test_walk_at_1_6_m_s_meets_the_acceptance(reference, fast_walks):
    # With Table V alone: stance 0.735, strides 1.052 s (Table V: 0.807), peak knee 73.8 deg,
    # the ankle at its 130 N m limit 56 ms a stride. With this leg's adaptation (walking_gains),
    # measured over 8 strides: stance 0.639-0.646 (mean 0.640), peak knee 68.9-69.0 deg,
    # strides 0.822-0.837 s, peak ankle torque 123.1 N m.
    trial = fast_walks[1.6]
    assert len(_strides(trial)) >= 9
    knee = _check_gait(trial, reference, 1.6)
    assert np.all((knee > 50 * DEG) & (knee < 70 * DEG))
    # The constraint the adaptation was searched under: the ankle never reaches its limit.
    assert np.max(np.abs(trial["ankle.torque"])) < 130.0 - 1e-6
    assert trial.metadata["controller"]["adaptation"] == pytest.approx(
        {name: change[-1] for name, change in ADAPTATION.items()}
    )


def test_walking_gains_are_the_table_up_to_1_3_m_s_and_adapted_at_1_6():
    leaves = lambda g: [np.asarray(x) for x in jax.tree.leaves(g)]
    for speed in (0.9, 1.1, 1.3):
        for a, b in zip(leaves(walking_gains(speed)), leaves(table_gains(speed)), strict=True):
            np.testing.assert_array_equal(a, b)
    table, adapted = table_gains(1.6), walking_gains(1.6)
    assert float(adapted.stiffness[PUSH_OFF, ANKLE]) == pytest.approx(300.0)
    assert float(adapted.stiffness[PUSH_OFF, KNEE_ROW]) == pytest.approx(700.0)
    assert float(adapted.push_off_time) == pytest.approx(0.34)
    assert float(adapted.swing_time) == pytest.approx(0.52)
    assert float(adapted.equilibrium[EARLY_STANCE, ANKLE]) == pytest.approx(0.045)
    # t_td and q_a,po are the table's, so the nominal stride is Table V's.
    assert float(adapted.touchdown_time) == float(table.touchdown_time)
    assert float(adapted.push_off_angle) == float(table.push_off_angle)
    # Push-off now ends after the reference's toe-off (phase 0.64), near where it ends at 1.1
    # and 1.3 m/s (0.68-0.70), instead of before it.
    reference = load_reference_gait()

    def push_off_end(g):
        phase_po = reference.push_off_phase(float(g.push_off_angle))
        return phase_po + (1 - phase_po) * float(g.push_off_time / g.touchdown_time)

    ends = [push_off_end(table_gains(v)) for v in (1.1, 1.3)] + [push_off_end(adapted)]
    assert np.ptp(ends) < 0.03 and min(ends) > 0.64 > push_off_end(table)
    # Halfway between the 1.3 and 1.6 rows, half the change; amputee gains are the table's.
    half = walking_gains(1.45)
    assert float(half.swing_time) == pytest.approx(float(table_gains(1.45).swing_time) - 0.01)
    ours, theirs = leaves(walking_gains(1.6, "amputee")), leaves(table_gains(1.6, "amputee"))
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_unknown_gain_change_names_the_change():
    from diffsim.leg._leg_gains import adapted

    with pytest.raises(InputError, match="'push_off_knee'"):
        adapted(table_gains(1.6), {"push_off_knee": 1.0})


def test_speed_outside_table_v_is_an_input_error():
    with pytest.raises(InputError, match="Table V"):
        simulate_walking(speed=2.5, strides=1)


@pytest.fixture(scope="module")
def short(reference):
    """A 0.15 s trial from heel strike: heel contact, loading, early-stance impedance, and
    no event (state switch, new contact) whose timing a small parameter change could move."""
    trial = walking_trial(reference, speed=1.1, strides=0.15 / 1.167)
    return trial, walking_controller(table_gains(1.1), reference)


def _loss(short, reference):
    trial, controller = short
    base = elery_joints()

    def loss(params):
        damping, kp = params
        joints = dataclasses.replace(base, knee=replace(base.knee, damping=damping))
        stiffness = controller.gains.stiffness.at[0, 0].set(kp)
        gains = dataclasses.replace(controller.gains, stiffness=stiffness)
        return trial_loss(gains, joints, reference, trial)

    return loss


X = jnp.array([0.4169, 284.0])  # knee damping [N m s/rad], early-stance knee K_p [N m/rad]


def test_derivatives_match_finite_differences(short, reference):
    loss = _loss(short, reference)
    both = jax.jit(lambda x, t: jax.jvp(loss, (x,), (t,)))  # one compile: value and jvp
    f = lambda x: both(x, jnp.zeros(2))[0]
    jvp = lambda x, t: both(x, t)[1]
    # Small steps: the loss is smooth only piecewise. Contact chatter makes kinks (in K_p
    # about 0.1 N m/rad apart here), so a step of 0.1 N m/rad already differs from the
    # derivative by a factor 40; the derivative is exact between the kinks.
    for i, h in enumerate([1e-4, 1e-3]):
        tangent = jnp.zeros(2).at[i].set(1.0)
        fd = (f(X + h * tangent) - f(X - h * tangent)) / (2 * h)
        assert float(jvp(X, tangent)) == pytest.approx(float(fd), rel=1e-5)
        assert abs(float(fd)) > 1e-6  # the loss does depend on it


@pytest.mark.slow
def test_reverse_mode_equals_forward_mode(short, reference):
    loss = _loss(short, reference)
    grad = jax.jit(jax.grad(loss))(X)
    forward = jax.jit(jax.jacfwd(loss))(X)
    np.testing.assert_allclose(grad, forward, rtol=1e-8)


@pytest.mark.slow
def test_vmap_over_knee_damping_equals_a_loop(short):
    trial, controller = short
    dampings = jnp.array([0.3, 0.9])
    base = elery_joints()

    def knee_angle(damping):
        joints = dataclasses.replace(base, knee=replace(base.knee, damping=damping))
        return simulate_leg(joints, controller, trial).qpos[:, KNEE]

    batched = jax.jit(jax.vmap(knee_angle))(dampings)
    single = jax.jit(knee_angle)
    for k in range(2):
        np.testing.assert_allclose(batched[k], single(dampings[k]), rtol=1e-9, atol=1e-12)
    assert float(jnp.max(jnp.abs(batched[0] - batched[1]))) > 1e-5  # damping matters


@pytest.mark.slow
def test_ten_strides_do_not_blow_up(reference):
    trial = simulate_walking(speed=1.1, strides=10).trials[0]
    starts = _strides(trial)
    assert len(starts) >= 8
    # The acceptance in every stride (measured: stance 0.630-0.633, peak knee 69.1 deg,
    # strides 1.122 s), no blow-up.
    knee = _check_gait(trial, reference, 1.1)
    assert np.all((knee > 50 * DEG) & (knee < 70 * DEG))
    assert np.all(np.isfinite(trial["knee.position"]))
    assert np.max(np.abs(trial["knee.velocity"])) < 20.0
