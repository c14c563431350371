"""Output error: transforms, the block-structured Jacobian, and recovery of known joints.

The 20-seed Stribeck sweep is in test_identify_coverage.py.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffsim as ds
from identify import FitOptions, identify, trial_data
from identify import _identify as I
from identify._parameters import parameterise
from identify.initial._starts import start_values
from identify.lsq import _output_error as O
from identify.lsq import _shooting as S

TRUTH = dict(inertia=0.07, damping=0.4, coulomb=0.3, static=0.5, stribeck_velocity=0.05)


def _trial(name, kind, joint, inputs, seed, substeps=10, torque=True):
    sensor = ds.Sensor.encoder(4096 * 4, noise_std=1e-4)
    trajectory = ds.simulate(
        joint,
        ds.controllers.Playback(),
        inputs,
        substeps=substeps,
        sensor=sensor,
        key=jax.random.PRNGKey(seed),
    )
    channels = {"position": ds.Channel(np.asarray(trajectory.measured_position), "rad")}
    if torque:
        channels["torque"] = ds.Channel(np.asarray(inputs.torque), "N m")
    return ds.Trial(name, kind, "rotary", np.asarray(inputs.time), channels)


def test_transforms_round_trip_respect_bounds_and_have_the_right_derivative():
    start = {"inertia": 0.07, "damping": 0.4, "offset": -0.1, "gravity_angle": 0.2}
    param = parameterise(tuple(start), start, bounds={"damping": (0.1, 1.0)})
    x = param.internal(start)
    values = param.physical(jnp.asarray(x))
    for name, value in start.items():
        assert float(values[name]) == pytest.approx(value, rel=1e-9, abs=1e-12)
    far = param.physical(jnp.asarray(x + 50.0))
    assert 0.1 <= float(far["damping"]) <= 1.0
    h = 1e-6
    for i, name in enumerate(param.free):
        step = np.zeros_like(x)
        step[i] = h
        up = float(param.physical(jnp.asarray(x + step))[name])
        down = float(param.physical(jnp.asarray(x - step))[name])
        assert param.jacobian(x)[i] == pytest.approx((up - down) / (2 * h), rel=1e-6)


def _two_trial_problem(substeps=4, delay=False):
    joint = ds.Joint(**TRUTH, friction="stribeck")
    chirp = _trial("chirp", "chirp", joint, ds.torque_chirp(duration=2.0, f1=5.0), 0)
    swings = [
        _trial(
            f"swing{i}",
            "free_swing",
            ds.replace(joint, gravity=2.0),
            ds.free_swing(duration=1.0, initial_position=q0),
            1 + i,
            torque=False,
        )
        for i, q0 in enumerate((1.0, 0.5))
    ]
    data = [trial_data(chirp)] + [trial_data(s) for s in swings]
    options = FitOptions(substeps, segment_duration=0.5, max_steps=5, tolerance=1e-2)
    names = I.physical_names("stribeck", joint="rotary", torque=True, gravity=True)
    start = start_values("stribeck", names, data, {}, None)
    param = parameterise(names, start)
    problems = tuple(I._problems(data, "rotary", options, delay))
    layout = I._layout("stribeck", "rotary", data, options, problems)
    return param, problems, layout, start


@pytest.mark.parametrize("delay", [False, True])
def test_block_normal_equations_equal_those_of_the_dense_forward_jacobian(delay):
    param, problems, layout, start = _two_trial_problem(delay=delay)
    assert [p.segments for p in problems] == [4, 2, 2]
    assert [p.position_offset for p in problems] == [False, False, True]
    assert [p.delay for p in problems] == [delay, False, False]  # swings have no torque
    groups = S.groups(problems)
    assert len(groups) == 1 and groups[0].has_gravity  # one batch: one scan, one compile
    x = jnp.asarray(np.concatenate([param.internal(start), 0.01 * np.ones(sum(layout.sizes))]))
    blocks = S.linearise(x, param, problems, groups, layout)
    cost, g, h = S.normal_equations(blocks, x.size)
    r = O.residuals(x, param, problems, layout)
    jac = jax.jacfwd(O.residuals)(x, param, problems, layout)
    assert float(cost) == pytest.approx(0.5 * float(r @ r), rel=1e-12)
    np.testing.assert_allclose(g, jac.T @ r, rtol=1e-8, atol=1e-9 * np.abs(jac.T @ r).max())
    np.testing.assert_allclose(h, jac.T @ jac, rtol=1e-8, atol=1e-9 * np.abs(jac.T @ jac).max())
    # The dense rows rebuilt from the blocks are J's rows (in the blocks' order).
    dense = np.concatenate([S.dense_rows(b, x.size)[0].reshape(-1, x.size) for b in blocks])
    np.testing.assert_allclose(dense.T @ dense, jac.T @ jac, rtol=1e-8, atol=1e-9 * np.abs(h).max())


def test_equal_fits_reuse_one_compiled_solve_and_report_every_iteration():
    param, problems, layout, start = _two_trial_problem()
    x0 = np.concatenate([param.internal(start), np.zeros(sum(layout.sizes))])
    seen = []
    before = O.TRACES["solve"]
    with O.listening(lambda step, cost, damping: seen.append((step, cost))):
        first = O.fit_output_error(x0, param, problems, layout, max_steps=8)
        heard = len(seen)
        # Other data, start, iteration limit and tolerances of the same shapes: no new trace.
        moved = [dataclasses.replace(p, measured=p.measured + 1e-4) for p in problems]
        O.fit_output_error(x0 + 0.01, param, tuple(moved), layout, max_steps=3, rtol=1e-4)
    assert O.TRACES["solve"] - before == 1
    assert len(seen) - heard <= 4  # max_steps=3 held: step 0 and at most 3 more
    seen = seen[:heard]
    steps = [s for s, _ in seen]
    assert steps == list(range(first.steps + 1))  # step 0 evaluates the start
    costs = [c for _, c in seen]
    assert all(b <= a for a, b in zip(costs, costs[1:], strict=False))  # accepted: never up
    assert costs[-1] == pytest.approx(first.cost)


def test_a_solve_traces_the_trials_simulations_once(monkeypatch):
    # Tracing every trial's simulation is a second of a cold fit: the solver's state shape and
    # its loop body share one trace of the linearisation, and the residuals are not traced.
    param, problems, layout, start = _two_trial_problem(substeps=3)  # no other test's shapes
    x0 = np.concatenate([param.internal(start), np.zeros(sum(layout.sizes))])
    traced = {"linearise": 0, "residuals": 0}

    def counting(name, f):
        def counted(*args, **kwargs):
            traced[name] += 1
            return f(*args, **kwargs)

        return counted

    monkeypatch.setattr(S, "linearise", counting("linearise", S.linearise))
    monkeypatch.setattr(O, "residuals", counting("residuals", O.residuals))
    before = O.TRACES["solve"]
    fit = O.fit_output_error(x0, param, problems, layout, max_steps=2)
    assert O.TRACES["solve"] - before == 1 and fit.steps >= 1
    assert traced == {"linearise": 1, "residuals": 0}


def test_recovers_a_viscous_joint_from_a_noisy_chirp_with_honest_intervals():
    joint = ds.Joint(inertia=0.07, damping=0.4)
    chirp = _trial("chirp", "chirp", joint, ds.torque_chirp(duration=4.0, f1=10.0), 3)
    result = identify([chirp], friction="viscous", options=FitOptions(segment_duration=1.0))
    for name, truth in (("inertia", 0.07), ("damping", 0.4)):
        value, std = result.values[name], result.std[name]
        assert value == pytest.approx(truth, rel=0.01), name
        assert abs(value - truth) < 4 * std + 1e-3 * truth, name  # the interval is honest
    assert result.chosen.optimiser["success"]
    assert result.chosen.trials[0]["segments"] == 4
    # At the optimum the residual is the sensor's noise (1e-4 rad plus quantisation).
    rmse = result.chosen.trials[0]["metrics"]["rmse"]
    assert 0.8e-4 < rmse < 2.5e-4


def _linear_problem():
    """r(x) = A x - b: Gauss-Newton's first step lands on the least-squares solution."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(12, 3))
    solution = np.array([1.3, -0.7, 2.9])
    b = a @ solution + 1e-3 * rng.normal(size=12)
    best = np.linalg.lstsq(a, b, rcond=None)[0]
    seen: list[np.ndarray] = []

    def linearise(x):
        jax.debug.callback(lambda v: seen.append(np.asarray(v)), x)
        r = jnp.asarray(a) @ x - jnp.asarray(b)
        return 0.5 * r @ r, jnp.asarray(a).T @ r, jnp.asarray(a.T @ a), None

    return linearise, best, seen


def test_bounded_steps_move_no_coordinate_further_than_the_bound_and_reach_the_optimum():
    from identify.lsq._levenberg_marquardt import levenberg_marquardt

    linearise, best, seen = _linear_problem()
    free = levenberg_marquardt(linearise, jnp.zeros(3), residuals=12, max_steps=50,
                               xtol=1e-6, ftol=1e-12)  # fmt: skip
    np.testing.assert_allclose(free.x, best, rtol=1e-9)
    seen.clear()
    bound = jnp.array([0.25, 0.25, jnp.inf])  # the last coordinate unbounded (a nuisance one)
    capped = levenberg_marquardt(linearise, jnp.zeros(3), residuals=12, max_steps=50,
                                 xtol=1e-6, ftol=1e-12, max_move=bound)  # fmt: skip
    np.testing.assert_allclose(capped.x, best, rtol=1e-9)
    assert bool(capped.converged)
    # Every step is the evaluated point minus the one before it (all accepted: r is linear).
    steps = np.diff(np.stack(seen), axis=0)
    assert np.all(np.abs(steps[:, :2]) <= 0.25 + 1e-12)
    # Shortened along its direction: the first step is the damped Gauss-Newton step scaled
    # so its largest bounded coordinate is exactly 0.25; the unbounded one follows that scale.
    assert np.max(np.abs(steps[0, :2])) == pytest.approx(0.25, rel=1e-12)
    needed = int(np.ceil(np.max(np.abs(best[:2])) / 0.25))  # 6
    assert int(free.accepted) < needed <= int(capped.accepted)


def test_the_solve_carries_its_progress_callback_only_while_someone_listens():
    # A program with a host callback cannot go into the persistent compilation cache that the
    # CLI sets up, so the unheard solve must be compiled without it.
    param, problems, layout, start = _two_trial_problem(substeps=1)
    x0 = jnp.asarray(np.concatenate([param.internal(start), np.zeros(sum(layout.sizes))]))
    options = tuple(jnp.asarray(v) for v in (3, 1e-2, 1e-8, 100.0, O.MAX_MOVE))
    groups = S.groups(problems)

    def text(report):
        return O._solve.lower(x0, param, problems, groups, layout, options, report).as_text()

    assert "callback" not in text(False)
    assert "callback" in text(True)


def test_recovers_an_input_delay_and_the_joint_it_hides():
    # The torque acts 4.3 ms after its time stamps (a drive's latency): fitted as a nuisance,
    # the delay comes back to a small fraction of a sample, and the joint with it; ignored,
    # the fit blames the lag on the joint.
    truth = dict(inertia=0.07, damping=0.4, coulomb=0.3)
    joint = ds.Joint(**truth, friction="coulomb")
    inputs = ds.torque_chirp(duration=4.0, f1=8.0, amplitude=1.0)
    t = np.asarray(inputs.time)
    lag = 4.3e-3
    late = dataclasses.replace(inputs, torque=jnp.asarray(np.interp(t - lag, t, inputs.torque)))
    trial = _trial("chirp", "chirp", joint, late, 0)
    trial = ds.Trial(
        "chirp", "chirp", "rotary", trial.time,
        {"position": trial.channels["position"], "torque": ds.Channel(np.asarray(inputs.torque), "N m")},
    )  # fmt: skip
    fitted = identify([trial], friction="coulomb", delay=True)
    report = fitted.chosen.trials[0]
    assert report["delay"] == pytest.approx(lag, abs=5e-5)
    for name, value in truth.items():
        assert fitted.values[name] == pytest.approx(value, rel=5e-3), name
    ignored = identify([trial], friction="coulomb")
    assert "delay" not in ignored.chosen.trials[0]
    worst = max(abs(ignored.values[n] / v - 1) for n, v in truth.items())
    assert worst > 10 * max(abs(fitted.values[n] / v - 1) for n, v in truth.items())
