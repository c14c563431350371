"""Nested friction models in the Stribeck fit's compiled program (`identify.lsq._shared`): the
held terms are inert to the bit, `friction="auto"` compiles the fit once for viscous, Coulomb
and Stribeck, and each of its fits equals a lone fit of that model (in that model's own
program); a lone Stribeck fit starts from a Coulomb fit as auto's does."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffsim as ds
from identify import FitOptions, identify, trial_data
from identify import _identify as I
from identify._parameters import embed, parameterise
from identify.lsq import _output_error as O
from tests.conftest import simulated_chirp_trial

TRUTH = {"inertia": 0.07, "damping": 0.4, "coulomb": 0.3, "static": 0.45, "stribeck_velocity": 0.05}


def _chirp_inputs(duration=1.0):
    return ds.torque_chirp(duration=duration, rate=500.0, f1=8.0, amplitude=1.0)


@pytest.fixture(scope="module")
def chirp():
    return simulated_chirp_trial(ds.Joint(**TRUTH, friction="stribeck"), _chirp_inputs())


def test_a_stribeck_law_with_the_dip_held_simulates_as_coulomb_and_viscous_to_the_bit():
    # The claim the shared program rests on: F_c + (F_s - F_c) exp(.) with F_s = F_c is the
    # Coulomb magnitude exactly (and 0 + 0 exp(.) no friction), through stick and slip.
    inputs = _chirp_inputs(0.4)
    playback = ds.controllers.Playback()
    base = {"inertia": 0.07, "damping": 0.4, "coulomb": 0.3}
    for friction, values in (("coulomb", base), ("viscous", dict(base, coulomb=0.0))):
        alone = ds.simulate(ds.Joint(**values, friction=friction), playback, inputs, substeps=10)
        held = ds.Joint(**values, static=values["coulomb"], stribeck_velocity=1.0,
                        friction="stribeck")  # fmt: skip
        inside = ds.simulate(held, playback, inputs, substeps=10)
        np.testing.assert_array_equal(np.asarray(inside.position), np.asarray(alone.position))
        # The chirp sticks and slips (the test covers the set-valued branch), and moves.
        assert np.ptp(np.asarray(alone.position)) > 1e-2


def test_held_coordinates_have_zero_jacobian_columns_and_ties_follow():
    names = ("inertia", "damping", "coulomb", "static", "stribeck_velocity", "offset")
    start = {"inertia": 0.1, "damping": 0.5, "coulomb": 0.2, "offset": 0.0}
    lone = parameterise(("inertia", "damping", "coulomb", "offset"), start)
    host, index = embed(lone, names, {"static": "coulomb", "stribeck_velocity": 1.0})
    assert host.free == names and list(index) == [0, 1, 2, 5]
    x_lone = np.array([0.3, -0.2, 0.7, 0.1])
    x = np.zeros(6)
    x[index] = x_lone
    x[3], x[4] = 5.0, -3.0  # held: whatever x says there is ignored
    got, want = host.physical(jnp.asarray(x)), lone.physical(jnp.asarray(x_lone))
    for n in want:
        assert float(got[n]) == float(want[n]), n
    assert float(got["static"]) == float(want["coulomb"]) and float(got["stribeck_velocity"]) == 1.0
    assert host.values(x) == {**lone.values(x_lone), "static": float(want["coulomb"]),
                              "stribeck_velocity": 1.0}  # fmt: skip
    jac = jax.jit(jax.jacfwd(lambda x: jnp.stack([host.physical(x)[n] for n in names])))(x)
    jac = np.asarray(jac)
    assert np.all(jac[:, 3] == 0) and np.all(jac[:, 4] == 0)  # no column: no step, no covariance
    assert jac[3, 2] == jac[2, 2] != 0  # static moves with coulomb
    # An unheld parameterisation is the plain one: same values, same program structure.
    plain = parameterise(names, dict(start, static=0.3, stribeck_velocity=0.05))
    assert plain.values(x) == {n: float(v) for n, v in plain.physical(jnp.asarray(x)).items()}
    assert jax.tree.structure(plain) == jax.tree.structure(host)


def test_auto_compiles_the_fit_once_and_each_model_equals_its_lone_fit(chirp):
    traces = []  # TRACES["solve"] as each stage starts: what the stage before it compiled
    result = identify([chirp], friction="auto",
                      progress=lambda stage: traces.append((stage, O.TRACES["solve"])))  # fmt: skip
    at = {stage.split()[1]: n for stage, n in traces if stage.startswith("fitting")}
    assert at["coulomb"] - at["viscous"] == 1  # the one Stribeck-structured program
    assert at["stribeck"] == at["coulomb"] and at["lugre"] == at["stribeck"]  # reused
    after = O.TRACES["solve"]
    data, alone = [trial_data(chirp)], I._Setup("rotary", {}, {}, {}, FitOptions(), False, 0)
    lone = {m: I._fit_model(m, data, alone) for m in ("viscous", "coulomb")}  # own programs
    assert O.TRACES["solve"] - after == 2
    stribeck = identify([chirp], friction="stribeck")
    assert O.TRACES["solve"] - after == 2  # alone, Stribeck reuses auto's program
    lone["stribeck"] = stribeck.chosen
    for model, fit in lone.items():
        auto = result.fits[model]
        assert auto.names == fit.names and set(auto.values) == set(fit.values), model
        for name in auto.names:
            # The same optimum to a thousandth of its std, reached in two programs (and, for
            # Coulomb, also from the viscous optimum under auto).
            assert auto.values[name] == pytest.approx(fit.values[name], abs=1e-3 * fit.std[name]), (model, name)  # fmt: skip
            assert auto.std[name] == pytest.approx(fit.std[name], rel=1e-2), (model, name)
        assert auto.criteria["bic"] == pytest.approx(fit.criteria["bic"], abs=1e-2), model
    # The richer nested models never end higher; here the lone Stribeck fit needs its Coulomb
    # start: from its own equation-error start alone it stops in a far basin.
    cost = {m: result.fits[m].optimiser["cost"] for m in ("viscous", "coulomb", "stribeck")}
    assert cost["stribeck"] <= cost["coulomb"] * (1 + 1e-9) <= cost["viscous"] * (1 + 1e-9)
    assert set(stribeck.fits) == {"stribeck"}  # the Coulomb fit is a start, not a result
    log = [r for r in stribeck.chosen.optimiser["restarts"] if r.get("start") == "coulomb"]
    assert log and log[0]["accepted"]
    assert stribeck.values["static"] == pytest.approx(TRUTH["static"], rel=0.05)
    own = I._fit_model("stribeck", data, alone)
    assert own.optimiser["cost"] > 10 * cost["coulomb"]
    assert O.TRACES["solve"] - after == 2
