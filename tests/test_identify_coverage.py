"""Issue 3's synthetic acceptance: a chirp plus a free swing of a Stribeck joint, recorded by
`diffsim simulate` (16384-count encoder, 1e-4 rad noise), identified for 20 seeds.

The sweep is `slow` (a few minutes on two cores); the fast test checks what makes it pass:
the cost has no washboard of local minima about the truth (the integrator locates friction
reversals within a step, `diffsim._integrator`), so one Levenberg-Marquardt run ends where a
run started at the truth ends, and the intervals reported (HAC, `identify.lsq._covariance`)
describe its scatter. The restarts along `stribeck_velocity` (`identify.lsq._multistart`) stay as
a guard for costs that do have neighbouring minima; the first test checks their move.
"""

import time

import numpy as np
import pytest

import diffsim as ds
from diffsim._synthetic import synthetic_recording
from diffsim.documents.model import Model
from identify import FitOptions, identify
from identify._parameters import parameterise
from identify.lsq import _multistart as M
from identify.lsq import _output_error as O

TRUTH = dict(inertia=0.07, damping=0.4, coulomb=0.3, static=0.5, stribeck_velocity=0.05)
SWING_GRAVITY = 2.0  # [N m]
TIGHT = ("inertia", "damping", "coulomb", "static")  # within 3 %; stribeck_velocity 15 %
SEEDS = 20
Z95 = 1.959963984540054


def _recordings(seed: int):
    """A 20 s torque chirp (horizontal) and a 6 s free swing (gravity 2 N m) of one joint."""

    def model(gravity):
        joint = ds.Joint(**TRUTH, gravity=gravity, friction="stribeck")
        return Model(joint, None, 1000.0, ds.Sensor.encoder(16384, noise_std=1e-4), {})

    chirp = synthetic_recording(
        model(0.0), ["chirp"], seed=2 * seed, options={"duration": 20.0, "f1": 10.0}
    )
    swing = synthetic_recording(
        model(SWING_GRAVITY),
        ["free_swing"],
        seed=2 * seed + 1,
        options={"duration": 6.0, "initial_position": 1.5},
    )
    return [*chirp.trials, *swing.trials]


def _solver(problem):
    def solve(x):
        return O.fit_output_error(
            x, problem.param, problem.problems, problem.layout, rtol=1e-6, atol=1e-2,
            max_steps=200,
        )  # fmt: skip

    return solve


def _errors(param, x) -> dict[str, float]:
    values = param.values(x[: len(param.free)])
    return {n: values[n] / v - 1 for n, v in TRUTH.items()}


def test_shifted_moves_one_parameter_by_its_factor_and_keeps_bounds():
    start = {"inertia": 0.07, "stribeck_velocity": 0.05, "static": 0.5}
    param = parameterise(tuple(start), start, bounds={"static": (0.4, 0.6)})
    x = np.concatenate([param.internal(start), [0.3, -0.2]])  # two nuisance coordinates kept
    moved = M.shifted(param, x, "stribeck_velocity", 1.1)
    values = param.values(moved[:3])
    assert values["stribeck_velocity"] == pytest.approx(0.055, rel=1e-12)
    assert values["inertia"] == pytest.approx(0.07, rel=1e-12)
    np.testing.assert_array_equal(moved[3:], x[3:])
    clipped = param.values(M.shifted(param, x, "static", 1.5)[:3])["static"]
    assert 0.6 - 1e-5 < clipped < 0.6  # pushed to (inside) its upper bound, not past it


def test_one_fit_ends_where_a_fit_from_the_truth_ends():
    # With a whole step of friction applied against the end velocity, seed 0's fit stopped
    # one rung of a washboard away (stribeck_velocity 9 % low), and fits started at the truth
    # slid 5 to 15 std to a neighbouring rung.
    single = identify(_recordings(0), friction="stribeck", options=FitOptions(restarts=False))
    problem = single.chosen.problem
    param, solve = problem.param, _solver(problem)
    fit = solve(problem.x)
    values = param.values(fit.x[: len(param.free)]) | TRUTH
    at_truth = fit.x.copy()
    at_truth[: len(param.free)] = param.internal(values)
    from_truth = solve(at_truth)
    assert from_truth.cost == pytest.approx(fit.cost, rel=1e-6)
    std = np.sqrt(np.diag(np.linalg.inv(fit.hessian)))[: len(param.free)]
    k = len(param.free)
    assert np.max(np.abs(from_truth.x[:k] - fit.x[:k]) / std) < 0.05
    errors = _errors(param, fit.x)
    assert max(abs(errors[n]) for n in TIGHT) < 2e-3
    assert abs(errors["stribeck_velocity"]) < 0.02


@pytest.fixture(scope="module")
def sweep():
    rows, started = [], time.perf_counter()
    for seed in range(SEEDS):
        result = identify(_recordings(seed), friction="stribeck")
        rows.append((result.values, result.std))
    seconds = time.perf_counter() - started
    truth = dict(TRUTH, gravity=SWING_GRAVITY)
    errors = {n: [v[n] / t - 1 for v, _ in rows] for n, t in truth.items()}
    ratios = {n: [(v[n] - t) / s[n] for v, s in rows] for n, t in truth.items()}
    covered = np.mean([abs(r) <= Z95 for rs in ratios.values() for r in rs])
    print(
        f"\n{SEEDS} seeds in {seconds:.0f} s; worst |error| %: "
        + ", ".join(f"{n} {100 * max(map(abs, e)):.3f}" for n, e in errors.items())
        + f"; the HAC 95 % intervals cover {100 * covered:.0f} % of (parameter, seed); worst "
        "|error| / std: " + ", ".join(f"{n} {max(map(abs, r)):.1f}" for n, r in ratios.items())
    )
    for name in ("stribeck_velocity", "coulomb"):
        print(f"{name} error % by seed:", " ".join(f"{100 * e:+.2f}" for e in errors[name]))
    return errors, covered


@pytest.mark.slow
def test_acceptance_every_seed_within_3_percent_and_stribeck_velocity_within_15(sweep):
    errors, _ = sweep
    for name in TIGHT:
        assert max(map(abs, errors[name])) < 0.03, name
    assert max(map(abs, errors["stribeck_velocity"])) < 0.15


@pytest.mark.slow
def test_acceptance_95_percent_intervals_cover_the_truth_in_85_percent_of_cases(sweep):
    _, covered = sweep
    assert covered >= 0.85
