"""Where fits start: a user's guesses (`start=`), a batched multi-start that equals its loop,
and nested friction models that never end above the simpler one."""

import numpy as np
import pytest

import diffsim as ds
from identify import FitOptions, identify, trial_data
from identify import _identify as I
from identify._parameters import parameterise
from identify.initial._starts import NESTS, start_values
from identify.lsq import _multistart as M
from identify.lsq import _output_error as O
from tests.conftest import simulated_chirp_trial

TRUTH = {"inertia": 0.07, "damping": 0.4, "coulomb": 0.3}


@pytest.fixture(scope="module")
def chirp():
    return simulated_chirp_trial(
        ds.Joint(**TRUTH, friction="coulomb"),
        ds.torque_chirp(duration=2.0, rate=500.0, f1=8.0, amplitude=1.0),
    )


def _problem(chirp, model="coulomb"):
    data = [trial_data(chirp)]
    names = I._names(model, data, "rotary")
    start = start_values(model, names, data, {}, None)
    param = parameterise(names, start)
    problems = tuple(I._problems(data, "rotary", FitOptions(), False))
    layout = I._layout(model, "rotary", data, FitOptions(), problems)
    x0 = np.concatenate([param.internal(start), np.zeros(sum(layout.sizes))])
    return param, problems, layout, x0, start


def test_sobol_starts_stay_within_the_spread_and_keep_the_signed_terms(chirp):
    param, _, _, x0, start = _problem(chirp)
    starts = M.sobol_starts(param, x0, 8, seed=1)
    k = len(param.free)
    assert starts.shape == (8, x0.size) and np.all(starts[:, k:] == x0[k:])
    values = [param.values(s[:k]) for s in starts]
    for name, kind in zip(param.free, param.kinds, strict=True):
        column = np.array([v[name] for v in values])
        if kind == "linear":  # offset: the data pin it, the search leaves it
            assert np.allclose(column, start[name])
        else:
            ratio = np.log(column / start[name]) / np.log(M.SPREAD)
            assert np.all(np.abs(ratio) <= 1 + 1e-9) and np.ptp(ratio) > 0.5, name


def test_the_batched_solve_equals_a_loop_of_single_solves(chirp):
    param, problems, layout, x0, _ = _problem(chirp)
    starts = M.sobol_starts(param, x0, 2, seed=0)
    # A few iterations: the members are mid-descent, where a batching error would show most.
    solve = {"rtol": 1e-6, "atol": 1e-2, "max_steps": 6}
    best, costs, converged = O.fit_output_error_batch(starts, param, problems, layout, **solve)
    singles = [O.fit_output_error(s, param, problems, layout, **solve) for s in starts]
    np.testing.assert_allclose(costs, [f.cost for f in singles], rtol=1e-9)
    assert list(converged) == [f.success for f in singles]
    i = int(np.argmin(costs))
    np.testing.assert_allclose(best.x, singles[i].x, rtol=1e-8, atol=1e-10)
    assert best.cost == pytest.approx(singles[i].cost, rel=1e-12)


@pytest.mark.slow
def test_a_richer_nested_model_never_ends_with_a_higher_cost(chirp):
    data = [trial_data(chirp)]
    setup = I._Setup("rotary", {}, {}, {}, FitOptions(), False, 0)
    fits = {}
    for model in ("viscous", "coulomb", "stribeck"):
        fits[model] = I._fit_model(model, data, setup, nested=fits.get(NESTS.get(model, "")))
    cost = {m: f.optimiser["cost"] for m, f in fits.items()}
    assert cost["coulomb"] <= cost["viscous"] * (1 + 1e-9)
    assert cost["stribeck"] <= cost["coulomb"] * (1 + 1e-9)
    # Each richer fit was also started from the simpler optimum, and says so.
    for model in ("coulomb", "stribeck"):
        log = [r for r in fits[model].optimiser["restarts"] if r.get("start") == NESTS[model]]
        assert 1 <= len(log) <= 2


def test_a_given_start_is_where_the_fit_starts(chirp):
    result = identify([chirp], friction="viscous", start={"damping": 2.0, "inertia": 0.2})
    assert result.chosen.start["damping"] == 2.0 and result.chosen.start["inertia"] == 0.2
    with pytest.raises(ds.InputError, match="^start static: no parameter of the viscous fit"):
        identify([chirp], friction="viscous", start={"static": 1.0})
    with pytest.raises(ds.InputError, match="^start damping=1: damping is fixed"):
        identify([chirp], friction="viscous", start={"damping": 1.0}, fix={"damping": 1.0})


SWING = {"inertia": 0.27859, "damping": 0.4169, "coulomb": 0.31, "static": 0.52,
         "stribeck_velocity": 0.06, "gravity": 6.99453}  # fmt: skip  # issue 14's sw.json


@pytest.mark.slow
@pytest.mark.parametrize("factor", [2.0, 0.5])
def test_a_multistart_recovers_the_issues_free_swing_from_a_far_start(factor):
    # `diffsim simulate --model sw.json --trial free_swing --initial-position 1.18683
    # --duration 6 --counts 360448 --substeps 20 --seed 3`, fitted from `factor` x the truth.
    from diffsim._synthetic import synthetic_recording
    from diffsim.documents.model import parse_model

    document = {"version": 1, "joint": "rotary", "friction": "stribeck",
                "parameters": {n: {"value": v} for n, v in SWING.items()},
                "sensor": {"resolution": 2 * np.pi / 360448}}  # fmt: skip
    options = {"duration": 6.0, "initial_position": 1.18683}
    trials = synthetic_recording(parse_model(document), ["free_swing"], seed=3, substeps=20,
                                 options=options).trials  # fmt: skip
    start = {n: factor * v for n, v in SWING.items() if n != "inertia"}
    fix = {"inertia": SWING["inertia"]}
    alone = identify(trials, friction="stribeck", fix=fix, start=start)
    found = identify(trials, friction="stribeck", fix=fix, start=start,
                     options=FitOptions(multistart=16))  # fmt: skip
    for name in ("damping", "coulomb", "static", "stribeck_velocity", "gravity"):
        assert found.values[name] == pytest.approx(SWING[name], rel=0.01), name
    # The found fit describes the swing: its free run and residuals pass. The substep check
    # still calls diffsim's step coarse for this 1.7e-5 rad encoder (gravity's step bias 26
    # std even when fitted at the data's own 20 substeps: the estimate overestimates where the
    # data share the step), and that is the one reason it may give.
    found_reasons = _reasons_of(found)
    assert found_reasons in ([], ["step too coarse"]), found.adequacy["verdict"]
    # From the far start alone the fit ends elsewhere (2x: damping +116 %, 31 % free-run
    # fit; 0.5x: stribeck_velocity +311 %, 93.7 %): the adequacy check must say so.
    assert found.chosen.optimiser["cost"] < alone.chosen.optimiser["cost"]
    assert not alone.adequacy["adequate"]
    if factor == 2.0:  # at 0.5x the wrong lone fit's free run (93.7 %) passes the 90 % bar:
        # only its cost, and the step check, tell it apart there
        assert set(_reasons_of(alone)) - {"step too coarse"}, alone.adequacy["verdict"]


def _reasons_of(result) -> list[str]:
    """The failed adequacy checks of the one trial, as the verdict words them: "the model
    does NOT describe 'free_swing' (free-run fit 31.0 %, step too coarse): see the warnings"."""
    if result.adequacy["adequate"]:
        return []
    verdict = result.adequacy["verdict"]
    inside = verdict[verdict.index("(") + 1 : verdict.rindex(")")]
    return [r.strip() for r in inside.split(",") if r.strip()]
