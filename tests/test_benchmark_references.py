"""The numpy loop that benchmarks/core_speed.py times diffsim against is the same model.

If the reference drifted from diffsim (a term dropped, a friction law changed), the speed ratio
would compare different work; these checks pin it to diffsim to 1e-10 in float64, through
sticking and sliding, for one parameter set (the plain Python loop) and a batch (numpy arrays).
"""

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffsim

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "_numpy_reference.py"
_spec = importlib.util.spec_from_file_location("_numpy_reference", _PATH)
reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reference)

PARAMS = dict(
    inertia=0.05, damping=0.1, coulomb=0.3, static=0.45, stribeck_velocity=0.05, offset=0.02
)
KP, KD, T = 20.0, 0.5, 1e-3


def _inputs():
    return diffsim.torque_chirp(duration=0.6, rate=1 / T, f0=1.0, f1=15.0, amplitude=0.8)


def _diffsim(joint, inputs, substeps):
    controller = diffsim.controllers.PD(kp=KP, kd=KD)
    return diffsim.simulate(joint, controller, inputs, substeps=substeps)


def _assert_close(ours: dict, theirs) -> None:
    for name in ("position", "velocity", "command"):
        np.testing.assert_allclose(ours[name], getattr(theirs, name), rtol=0, atol=1e-10)


@pytest.mark.parametrize("substeps", [1, 10])
def test_plain_loop_matches_diffsim_through_stick_and_slip(substeps):
    inputs = _inputs()
    trajectory = _diffsim(diffsim.Joint(friction="stribeck", **PARAMS), inputs, substeps)
    ours = reference.simulate(
        PARAMS, KP, KD, np.asarray(inputs.torque), sample_period=T, substeps=substeps
    )
    # The trial must exercise both branches of the implicit friction step.
    stuck = np.mean(np.asarray(trajectory.velocity) == 0.0)
    assert 0.05 < stuck < 0.95
    assert np.ptp(np.asarray(trajectory.position)) > 1e-2
    _assert_close(ours, trajectory)


def test_vectorised_loop_matches_vmapped_diffsim():
    inputs = _inputs()
    rng = np.random.default_rng(1)
    batch = {k: v * rng.uniform(0.5, 1.5, 4) for k, v in PARAMS.items()}
    batch["static"] = np.maximum(batch["static"], batch["coulomb"])
    joints = diffsim.replace(
        diffsim.Joint(friction="stribeck"), **{k: jnp.asarray(v) for k, v in batch.items()}
    )
    axes = jax.tree.map(lambda x: 0 if jnp.ndim(x) else None, joints)
    trajectory = jax.vmap(lambda j: _diffsim(j, inputs, 2), in_axes=(axes,))(joints)
    ours = reference.simulate(batch, KP, KD, np.asarray(inputs.torque), sample_period=T, substeps=2)
    assert ours["position"].shape == trajectory.position.shape == (4, 600)
    _assert_close(ours, trajectory)
