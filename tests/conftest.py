"""Tests run in float64 with strict dtype promotion; the package itself never sets either."""

import os
from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
# The CLI keeps compiled programs in the user's cache dir; tests that run it in-process must
# neither write there nor change the process's JAX settings for the tests after them.
os.environ.setdefault("DIFFSIM_COMPILATION_CACHE", "0")

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "real"
SOURCE = ROOT / "recordings" / "source"  # the shipped copies of two of them (NOTICE.md)


@pytest.fixture
def emps_mat() -> Path:
    return SOURCE / "DATA_EMPS.mat"


@pytest.fixture
def pendulum_txt() -> Path:
    return SOURCE / "free_swing_01.txt"


# The viscous joint behind the synthetic chirp of the CLI end-to-end tests (identify, the MCMC
# resume and Ctrl-C paths, the documents they write).
VISCOUS_CHIRP_TRUTH = {"inertia": 0.05, "damping": 0.2}


def write_viscous_chirp(path: Path, *, duration: float, rate: float, f0: float = 0.2):
    """A synthetic chirp (0.5 N m, f0 to 10 Hz, seed 1) of the viscous joint
    `VISCOUS_CHIRP_TRUTH` measured with 1e-3 rad noise, written to `path`; the Recording."""
    import diffsim

    model = diffsim.parse_model(
        {
            "version": 1,
            "joint": "rotary",
            "friction": "viscous",
            "parameters": {n: {"value": v} for n, v in VISCOUS_CHIRP_TRUTH.items()},
            "sensor": {"resolution": 0.0, "noise_std": 1e-3},
        }
    )
    options = {"duration": duration, "rate": rate, "amplitude": 0.5, "f0": f0, "f1": 10.0}
    recording = diffsim.synthetic_recording(model, ["chirp"], seed=1, options=options)
    diffsim.write_recording(path, recording)
    return recording


def readme_knee_model() -> dict:
    """README's knee.json model (`benchmarks/_readme.py` reads it from README's own block)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_readme", ROOT / "benchmarks" / "_readme.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.knee_model()


def simulated_chirp_trial(joint, inputs, *, seed: int = 0):
    """A "chirp" trial of `joint` played `inputs` (10 substeps), read by a 16384-count encoder
    with 1e-4 rad noise: position and torque channels."""
    import numpy as np

    import diffsim as ds

    trajectory = ds.simulate(
        joint, ds.controllers.Playback(), inputs, substeps=10,
        sensor=ds.Sensor.encoder(16384, noise_std=1e-4), key=jax.random.PRNGKey(seed),
    )  # fmt: skip
    channels = {
        "position": ds.Channel(np.asarray(trajectory.measured_position), "rad"),
        "torque": ds.Channel(np.asarray(inputs.torque), "N m"),
    }
    return ds.Trial("chirp", "chirp", "rotary", np.asarray(inputs.time), channels)


def write_knee_model(tmp_path: Path) -> Path:
    """MODEL.json of an identified knee (link inertia included) that on the leg is Elery's knee
    again (damping 0.4169 N m s/rad): the walking tuning's CLI tests tune it."""
    import json

    import diffsim

    joint = diffsim.Joint(inertia=0.0696, damping=0.4169, coulomb=0.2, friction="coulomb")
    doc = diffsim.model_document(joint, names=["inertia", "damping", "coulomb"])
    path = tmp_path / "KNEE.json"
    path.write_text(json.dumps(doc))
    return path
