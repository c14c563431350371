"""Equation error (IDIM-LS): exact on noise-free synthetic data, and the published EMPS values."""

import numpy as np
import pytest
import scipy.io

import diffsim as ds
from identify import equation_error, filtered_states, trial_data
from identify._data import TrialData

EMPS_IDIM_LS = {"inertia": 95.1089, "damping": 203.5034, "coulomb": 20.3935, "offset": -3.1648}


def test_filtered_derivatives_of_a_sine_are_exact_in_band():
    period = 1e-3
    t = np.arange(5000) * period
    w = 2 * np.pi * 2.0
    q, dq, ddq = filtered_states(np.sin(w * t), period, cutoff=100.0)
    inner = slice(200, -200)
    np.testing.assert_allclose(dq[inner], w * np.cos(w * t[inner]), atol=1e-3 * w)
    np.testing.assert_allclose(ddq[inner], -(w**2) * np.sin(w * t[inner]), atol=2e-3 * w**2)


def test_recovers_the_inverse_model_of_a_simulated_coulomb_joint():
    truth = ds.Joint(inertia=0.07, damping=0.4, coulomb=0.3, offset=0.05, friction="coulomb")
    inputs = ds.torque_chirp(duration=10.0, f0=0.2, f1=5.0, amplitude=1.5)
    trajectory = ds.simulate(truth, ds.controllers.Playback(), inputs, substeps=20)
    trial = TrialData(
        "chirp", "chirp", "rotary", 1e-3, np.asarray(trajectory.position), np.asarray(inputs.torque)
    )
    fit = equation_error(
        [trial], friction="coulomb", free=("inertia", "damping", "coulomb", "offset")
    )
    expected = {"inertia": 0.07, "damping": 0.4, "coulomb": 0.3, "offset": 0.05}
    for name, value in expected.items():
        assert fit.values[name] == pytest.approx(value, rel=0.03, abs=0.005), name


def test_emps_matches_the_published_idim_ls_estimates(emps_mat):
    d = scipy.io.loadmat(emps_mat)
    position = d["qm"].ravel()
    force = d["gtau"].item() * d["vir"].ravel()
    trial = TrialData("emps", "closed_loop", "prismatic", 1e-3, position, force)
    fit = equation_error([trial], friction="coulomb", free=tuple(EMPS_IDIM_LS))
    assert fit.values["inertia"] == pytest.approx(95.1089, rel=0.01)
    assert fit.values["damping"] == pytest.approx(203.5034, rel=0.02)
    assert fit.values["coulomb"] == pytest.approx(20.3935, rel=0.03)
    assert fit.values["offset"] == pytest.approx(-3.1648, abs=0.2)
    # The published standard deviations and relative force error (4.08 %).
    assert fit.std["inertia"] == pytest.approx(0.1085, rel=0.1)
    assert fit.std["damping"] == pytest.approx(1.1460, rel=0.1)
    assert fit.relative_error == pytest.approx(4.08, abs=0.3)


def test_a_free_swing_alone_gives_ratios_to_a_fixed_inertia(pendulum_txt):
    degrees = np.loadtxt(pendulum_txt, skiprows=2)
    trial = ds.Trial(
        "swing",
        "free_swing",
        "rotary",
        np.arange(degrees.size) * 1e-3,
        {"position": ds.Channel(np.deg2rad(degrees), "rad")},
    )
    data = trial_data(trial)
    assert data.gravity
    fit = equation_error(
        [data], friction="viscous", free=("damping", "gravity"), fixed={"inertia": 1.0}
    )
    # Small-angle period ~0.6 s at these amplitudes: g / J of order (2 pi / 0.6)^2 ~ 110 s^-2.
    assert 60 < fit.values["gravity"] < 200
    assert fit.values["damping"] > 0
