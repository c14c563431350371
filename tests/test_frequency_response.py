"""Frequency response of a chirp: the knee-ankle paper's Appendix A numbers, within 2 %."""

import math

import numpy as np
import pytest
import scipy.signal

import diffsim as ds
from identify import fit_first_order, frequency_response

INERTIA, DAMPING = 0.0696, 0.4169  # Elery et al., Appendix A


def _chirp(noise=0.0, seed=0):
    joint = ds.Joint(inertia=INERTIA, damping=DAMPING)
    # A logarithmic sweep dwells on the low frequencies that set the damping.
    t = np.arange(60000) * 1e-3
    torque = scipy.signal.chirp(t, 0.1, t[-1], 35.0, method="logarithmic")
    inputs = ds.trial_inputs(1e-3, torque=torque)
    trajectory = ds.simulate(joint, ds.controllers.Playback(), inputs, substeps=10)
    position = np.asarray(trajectory.position)
    position = position + noise * np.random.default_rng(seed).standard_normal(position.size)
    return np.asarray(inputs.torque), np.gradient(position, 1e-3)


def test_h1_of_a_first_order_plant_matches_its_transfer_function():
    torque, velocity = _chirp()
    fr = frequency_response(torque, velocity, 1e-3)
    band = (fr.frequency > 1.5) & (fr.frequency < 20)
    s = 2j * math.pi * fr.frequency[band]
    expected = 1 / (INERTIA * s + DAMPING)
    np.testing.assert_allclose(np.abs(fr.response[band]), np.abs(expected), rtol=0.03)
    assert np.all(fr.coherence[band] > 0.99)


def test_first_order_fit_reports_the_appendix_a_dc_gain_and_corner():
    torque, velocity = _chirp(noise=1e-4)
    fr = frequency_response(torque, velocity, 1e-3)
    fit = fit_first_order(fr, band=(0.2, 30.0), sample_period=1e-3)
    assert fit.inertia == pytest.approx(INERTIA, rel=0.02)
    assert fit.damping == pytest.approx(DAMPING, rel=0.02)
    assert fit.dc_gain_db == pytest.approx(7.6, abs=0.1)  # -20 log10 0.4169
    assert fit.corner_frequency == pytest.approx(6.0, rel=0.02)  # b / J rad/s


def test_fit_refuses_data_without_coherence():
    rng = np.random.default_rng(1)
    fr = frequency_response(rng.standard_normal(20000), rng.standard_normal(20000), 1e-3)
    with pytest.raises(ValueError, match="coherence"):
        fit_first_order(fr)
