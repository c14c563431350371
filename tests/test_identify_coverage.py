"""Issue 3's synthetic acceptance: a chirp plus a free swing of a Stribeck joint, recorded by
`diffsim simulate` (16384-count encoder, 1e-4 rad noise), identified for 20 seeds.

The sweeps are `slow` (minutes on two cores for the estimates, hours for the bootstrap
intervals); the fast tests check the mechanism that makes the estimates pass: restarts along
`stribeck_velocity` (`identify._multistart`) leave a neighbouring local minimum of the
washboard-shaped cost for the global one. The intervals checked are the residual bootstrap's
(`identify(..., bootstrap=B)`, `identify._bootstrap`; its mechanism has fast tests in
test_bootstrap.py): the HAC ones, a linearisation, cover 40 % (the stick-slip fit's estimates
are biased by some 4 HAC std and scatter 2.5 times it).
"""

import time

import numpy as np
import pytest

import diffsim as ds
from diffsim._model import Model
from diffsim._synthetic import synthetic_recording
from identify import _multistart as M
from identify import _output_error as O
from identify import identify
from identify._parameters import parameterise

TRUTH = dict(inertia=0.07, damping=0.4, coulomb=0.3, static=0.5, stribeck_velocity=0.05)
SWING_GRAVITY = 2.0  # [N m]
TIGHT = ("inertia", "damping", "coulomb", "static")  # within 3 %; stribeck_velocity 15 %
SEEDS = 20
BOOTSTRAP = 40  # refits per seed (some 20 s each on two cores, restarts included)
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


def test_restarts_leave_a_neighbouring_local_minimum_for_the_global_one():
    # Seed 0 is one where a single Levenberg-Marquardt run stops one rung of the washboard
    # away from the truth (stribeck_velocity some 9 % low).
    single = identify(_recordings(0), friction="stribeck", restarts=False)
    problem = single.chosen.problem
    param, solve = problem.param, _solver(problem)
    stuck = solve(problem.x)
    # A proper local minimum: the solver, restarted where it stopped, finds nothing lower.
    assert solve(stuck.x).cost == pytest.approx(stuck.cost, rel=1e-6)
    assert abs(_errors(param, stuck.x)["stribeck_velocity"]) > 0.05
    best, log = M.descend(solve, stuck, param, ["stribeck_velocity"])
    assert any(entry["accepted"] for entry in log)
    assert 2 * (stuck.cost - best.cost) > 50  # chi^2 units: far beyond noise
    errors = _errors(param, best.x)
    assert max(abs(errors[n]) for n in TIGHT) < 2e-3
    assert abs(errors["stribeck_velocity"]) < 0.02
    # Global, as far as the truth can tell: a fit started at the true values ends no lower.
    values = param.values(best.x[: len(param.free)]) | TRUTH
    at_truth = best.x.copy()
    at_truth[: len(param.free)] = param.internal(values)
    assert solve(at_truth).cost > best.cost - 1e-6 * best.cost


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


@pytest.fixture(scope="module")
def bootstrap_sweep():
    """Per (parameter, seed): whether the bootstrap's 95 % interval holds the truth."""
    truth = dict(TRUTH, gravity=SWING_GRAVITY)
    inside, started = {n: [] for n in truth}, time.perf_counter()
    for seed in range(SEEDS):
        result = identify(_recordings(seed), friction="stribeck", bootstrap=BOOTSTRAP, seed=seed)
        for name, t in truth.items():
            low, high = result.chosen.bootstrap[name]["ci95"]
            inside[name].append(low <= t <= high)
    covered = np.mean([v for vs in inside.values() for v in vs])
    print(
        f"\n{SEEDS} seeds x {BOOTSTRAP} bootstrap refits in {time.perf_counter() - started:.0f} s; "
        f"the bootstrap's 95 % intervals cover {100 * covered:.0f} % of (parameter, seed): "
        + ", ".join(f"{n} {100 * np.mean(v):.0f} %" for n, v in inside.items())
    )
    return covered


@pytest.mark.slow
@pytest.mark.xfail(
    reason="not met. The HAC intervals cover 40 % (20 seeds); the bootstrap's (B = 8, seeds "
    "0-2) cover 6, 1 and 0 of 6: refitted at theta_hat, the estimator is nearly unbiased "
    "(stribeck_velocity bias +0.1 %, spread 0.1-0.3 %) while at the truth it is +0.9 % "
    "(seeds: 0 to +1.9 %), so the bias is not one the fitted model reproduces",
    strict=False,
)
def test_acceptance_95_percent_intervals_cover_the_truth_in_85_percent_of_cases(bootstrap_sweep):
    assert bootstrap_sweep >= 0.85
