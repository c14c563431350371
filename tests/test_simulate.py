"""simulate: gradients against finite differences, batching, compilation, drive and sensor."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffsim as ds
from diffsim import controllers as C

PERIOD = 1e-3
N = 400


def sliding_inputs():
    """Torque that keeps the joint sliding one way, so friction never switches sign."""
    t = np.arange(N) * PERIOD
    torque = 1.5 + 0.5 * np.sin(2 * np.pi * 3 * t)
    ref = 0.3 * np.sin(2 * np.pi * 2 * t) + 2.0 * t
    ext = 0.2 * np.sin(2 * np.pi * 5 * t)
    return ds.trial_inputs(PERIOD, torque=torque, reference=ref, external=ext, initial_velocity=0.5)


def loss(joint, controller, inputs):
    tr = ds.simulate(joint, controller, inputs, substeps=4)
    return jnp.sum(tr.position**2) * 1e-3 + jnp.sum(tr.velocity) * 1e-3


def central_difference(f, tree, where, step=1e-6):
    value = where(tree)
    h = step * max(1.0, abs(float(value)))
    up = eqx.tree_at(where, tree, value + h)
    down = eqx.tree_at(where, tree, value - h)
    return (f(up) - f(down)) / (2 * h)


def check(f, tree, where):
    analytic = where(jax.grad(f)(tree))
    numeric = central_difference(f, tree, where)
    np.testing.assert_allclose(analytic, numeric, rtol=2e-4, atol=1e-9)


JOINT = ds.replace(
    ds.Joint(
        inertia=0.07,
        damping=0.3,
        coulomb=0.2,
        static=0.35,
        stribeck_velocity=0.3,
        bristle_stiffness=2e3,
        bristle_damping=1.0,
        offset=0.05,
        gravity=0.4,
        gravity_angle=0.1,
        friction="stribeck",
    ),
    gear_ratio=2.0,
    motor_inertia=0.004,
    motor_damping=0.01,
    motor_coulomb=0.02,
    cogging_amplitude=0.01,
    cogging_periods=3.0,
    torque_limit=1.8,
    lower_limit=-10.0,
    upper_limit=0.9,
    stop_stiffness=300.0,
    stop_damping=2.0,
)
JOINT_FIELDS = [
    "inertia",
    "damping",
    "coulomb",
    "static",
    "stribeck_velocity",
    "offset",
    "gravity",
    "gravity_angle",
]
DRIVE_FIELDS = [
    "gear_ratio",
    "motor_inertia",
    "motor_damping",
    "motor_coulomb",
    "cogging_amplitude",
    "cogging_periods",
    "torque_limit",
]
STOP_FIELDS = ["upper_limit", "stop_stiffness", "stop_damping"]


@pytest.mark.parametrize("name", JOINT_FIELDS + DRIVE_FIELDS + STOP_FIELDS)
def test_gradient_of_every_joint_parameter_matches_finite_differences(name):
    inputs = sliding_inputs()
    f = jax.jit(lambda j: loss(j, C.Playback(), inputs))
    holder = (lambda j: j.drive) if name in DRIVE_FIELDS else (lambda j: j.stops)
    holder = (lambda j: j) if name in JOINT_FIELDS else holder
    check(f, JOINT, lambda j: getattr(holder(j), name))


@pytest.mark.parametrize("name", ["bristle_stiffness", "bristle_damping", "coulomb", "static"])
def test_gradient_of_lugre_parameters_matches_finite_differences(name):
    inputs = sliding_inputs()
    joint = dataclasses.replace(JOINT, friction="lugre")
    f = jax.jit(lambda j: loss(j, C.Playback(), inputs))
    check(f, joint, lambda j: getattr(j, name))


PD = C.PD(kp=20.0, kd=0.5, velocity=C.BackwardDifference(80.0))
CONTROLLERS = {
    "pd": PD,
    "pi": C.PI(kp=20.0, ki=40.0, saturation=50.0),
    "cascade": C.Cascade(kp=10.0, kv=2.0, drive_gain=1.5, saturation=40.0),
    "admittance": C.Admittance(stiffness=5.0, damping=0.6, inner=PD),
    "friction_feedforward": C.FrictionFeedforward(kf=0.15, inner=PD),
    "torque": C.TorqueControl(kp=30.0, spring_stiffness=40.0, prediction_time=0.016, stiffness=2.0),
}


def getter(path):
    def where(tree):
        for name in path:
            tree = getattr(tree, name)
        return tree

    return where


def gain_paths(controller, prefix=()):
    for field in dataclasses.fields(controller):
        value = getattr(controller, field.name)
        if isinstance(value, eqx.Module):
            yield from gain_paths(value, prefix + (field.name,))
        else:
            yield prefix + (field.name,)


CASES = [
    (k, p)
    for k, c in CONTROLLERS.items()
    for p in gain_paths(c)
    if np.isfinite(float(getter(p)(c))) and p[-1] != "saturation"
]


@pytest.mark.parametrize(("kind", "path"), CASES, ids=[f"{k}-{'.'.join(p)}" for k, p in CASES])
def test_gradient_of_every_gain_matches_finite_differences(kind, path):
    inputs = sliding_inputs()
    joint = ds.Joint(inertia=0.07, damping=0.3)  # smooth plant: the gains' own gradients
    f = jax.jit(lambda c: loss(joint, c, inputs))
    check(f, CONTROLLERS[kind], getter(path))


def batch_of_joints(size):
    rng = np.random.default_rng(0)
    return jax.vmap(lambda i, b, c: ds.Joint(inertia=i, damping=b, coulomb=c, friction="coulomb"))(
        jnp.asarray(rng.uniform(0.05, 0.1, size)),
        jnp.asarray(rng.uniform(0.1, 0.5, size)),
        jnp.asarray(rng.uniform(0.0, 0.3, size)),
    )


def test_vmap_equals_loop():
    inputs = ds.torque_chirp(duration=0.5, amplitude=1.0)
    joints = batch_of_joints(5)
    batched = jax.vmap(lambda j: ds.simulate(j, C.Playback(), inputs))(joints)
    for i in range(5):
        one = ds.simulate(jax.tree.map(lambda a, i=i: a[i], joints), C.Playback(), inputs)
        np.testing.assert_array_equal(batched.position[i], one.position)


@pytest.mark.parametrize("unroll", [2, 4, 7])
def test_unrolled_loop_gives_the_same_trajectory_and_gradient(unroll):
    """`unroll` changes the loop's shape, not its arithmetic: a trial whose length is no
    multiple of it (the scan's remainder), closed loop with Coulomb friction reversing."""
    joint = ds.Joint(inertia=0.07, damping=0.3, coulomb=0.2, friction="coulomb")
    inputs = ds.trial_inputs(
        PERIOD, reference=0.2 * np.sin(2 * np.pi * 3 * np.arange(203) * PERIOD)
    )
    controller = C.PD(kp=40.0, kd=0.5)

    def run(k, u):
        return ds.simulate(joint, C.PD(kp=k, kd=0.5), inputs, substeps=5, unroll=u)

    plain, unrolled = (jax.jit(run, static_argnums=1)(controller.kp, u) for u in (1, unroll))
    np.testing.assert_allclose(unrolled.position, plain.position, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(unrolled.command, plain.command, rtol=1e-13, atol=1e-12)
    grads = [
        jax.jit(jax.grad(lambda k, u=u: jnp.sum(run(k, u).position ** 2)))(controller.kp)
        for u in (1, unroll)
    ]
    np.testing.assert_allclose(grads[1], grads[0], rtol=1e-12)


def test_loop_unroll_is_a_valid_unroll_for_every_batch():
    for batch in (1, 2, 8, 128, 129, 10**6):
        u = ds.loop_unroll(batch)
        assert isinstance(u, int) and u >= 1
    if jax.default_backend() == "cpu":  # measured there (the function's docstring)
        assert ds.loop_unroll(1) == 1 and ds.loop_unroll(8) == 4 and ds.loop_unroll(512) == 1


def test_vmap_over_gains_and_trials_equals_loop():
    joint = ds.Joint(inertia=0.07, damping=0.3)
    gains = jax.vmap(lambda kp, kd: C.PD(kp=kp, kd=kd))(
        jnp.array([5.0, 10.0]), jnp.array([0.1, 0.2])
    )
    inputs = jax.vmap(lambda a: ds.trial_inputs(PERIOD, reference=a * jnp.ones(200)))(
        jnp.array([0.1, -0.3])
    )
    batched = jax.vmap(lambda c, i: ds.simulate(joint, c, i))(gains, inputs)
    for k in range(2):
        pick = lambda tree, k=k: jax.tree.map(lambda a: a[k], tree)
        one = ds.simulate(joint, pick(gains), pick(inputs))
        np.testing.assert_allclose(batched.position[k], one.position, rtol=1e-12, atol=1e-15)


def test_jit_equals_eager_and_does_not_recompile_for_new_values():
    inputs = ds.torque_chirp(duration=0.3)
    traces = []

    @jax.jit
    def run(joint):
        traces.append(1)
        return ds.simulate(joint, C.Playback(), inputs).position

    a = run(ds.Joint(inertia=0.07, damping=0.3, friction="coulomb", coulomb=0.1))
    b = run(ds.Joint(inertia=0.09, damping=0.2, friction="coulomb", coulomb=0.2))
    assert len(traces) == 1
    eager = ds.simulate(
        ds.Joint(inertia=0.09, damping=0.2, friction="coulomb", coulomb=0.2), C.Playback(), inputs
    )
    np.testing.assert_allclose(b, eager.position, rtol=1e-12)
    assert not np.allclose(a, b)


def test_reverse_mode_through_20_s_at_1_khz():
    inputs = ds.torque_chirp(duration=20.0, amplitude=1.0)
    joint = ds.Joint(inertia=0.07, damping=0.3, coulomb=0.1, static=0.2, friction="stribeck")
    g = jax.jit(jax.grad(lambda j: jnp.mean(ds.simulate(j, C.Playback(), inputs).position ** 2)))
    grads = g(joint)
    assert all(np.isfinite(v) for v in jax.tree.leaves(grads))
    assert grads.inertia != 0.0


def test_delay_shifts_the_command_by_whole_samples():
    torque = jnp.zeros(50).at[10].set(1.0)
    inputs = ds.trial_inputs(PERIOD, torque=torque)
    delayed = ds.replace(ds.Joint(inertia=1.0), delay=3)
    tr = ds.simulate(delayed, C.Playback(), inputs)
    assert int(jnp.argmax(tr.command)) == 13


def test_torque_limit_saturates_the_command():
    inputs = ds.trial_inputs(PERIOD, torque=jnp.linspace(-5, 5, 100))
    tr = ds.simulate(ds.replace(ds.Joint(), torque_limit=2.0), C.Playback(), inputs)
    assert float(jnp.max(jnp.abs(tr.command))) == 2.0


def test_reflected_inertia_and_damping_follow_the_gear_ratio():
    n, im, bm = 22.0, 1e-4, 2e-4
    joint = ds.replace(
        ds.Joint(inertia=0.01, damping=0.1), gear_ratio=n, motor_inertia=im, motor_damping=bm
    )
    assert float(joint.total_inertia) == pytest.approx(0.01 + n**2 * im)
    assert float(joint.total_damping) == pytest.approx(0.1 + n**2 * bm)


def test_hard_stop_holds_the_joint_near_its_limit():
    joint = ds.replace(
        ds.Joint(inertia=0.07, damping=0.5), upper_limit=0.5, stop_stiffness=2e3, stop_damping=5.0
    )
    inputs = ds.trial_inputs(PERIOD, torque=jnp.full(2000, 2.0))
    tr = ds.simulate(joint, C.Playback(), inputs, substeps=10)
    # Static deflection into the stop: 2 N m / 2000 N m/rad = 1 mrad.
    assert float(tr.position[-1]) == pytest.approx(0.5 + 2.0 / 2e3, abs=1e-5)


def test_encoder_quantises_and_noise_has_its_std():
    sensor = ds.Sensor.encoder(4000, noise_std=0.0)
    q = jnp.linspace(-1, 1, 1001)
    reading = sensor.measure(q)
    counts = reading / (2 * jnp.pi / 4000)
    np.testing.assert_allclose(counts, jnp.round(counts), atol=1e-9)
    assert float(jnp.max(jnp.abs(reading - q))) <= np.pi / 4000 + 1e-12
    noisy = ds.Sensor(0.0, 1e-3).measure(jnp.zeros(20000), jax.random.key(0))
    assert float(jnp.std(noisy)) == pytest.approx(1e-3, rel=0.03)


def test_running_cost_equals_the_sum_over_the_stored_trajectory():
    joint = ds.Joint(inertia=0.07, damping=0.3, coulomb=0.1, static=0.2, friction="stribeck")
    inputs = ds.position_chirp(duration=1.0, amplitude=0.3)
    pd = C.PD(kp=20.0, kd=0.5)
    tr = ds.simulate(joint, pd, inputs)
    expected = jnp.sum((tr.position - inputs.reference) ** 2 + 1e-3 * tr.command**2)
    cost = lambda tick: (tick.position - tick.reference) ** 2 + 1e-3 * tick.command**2
    total = ds.simulate_cost(joint, pd, inputs, cost)
    np.testing.assert_allclose(total, expected, rtol=1e-12)
    grad = jax.grad(lambda c: ds.simulate_cost(joint, c, inputs, cost))(pd)
    check(lambda c: ds.simulate_cost(joint, c, inputs, cost), pd, lambda c: c.kp)
    assert np.isfinite(float(grad.kd))


def test_terms_switched_off_statically_change_nothing_when_their_values_are_zero():
    inputs = sliding_inputs()
    full = ds.Joint(inertia=0.07, damping=0.3, coulomb=0.1, static=0.2, friction="stribeck")
    lean = dataclasses.replace(full, terms=())
    a = ds.simulate(full, C.Playback(), inputs).position
    b = ds.simulate(lean, C.Playback(), inputs).position
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
    with pytest.raises(ValueError, match="terms"):
        ds.Joint(terms=("gravity", "magnetism"))
