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


@pytest.fixture
def emps_mat() -> Path:
    path = SHARED / "emps" / "DATA_EMPS.mat"
    if not path.exists():
        pytest.skip(f"{path} not present")
    return path


@pytest.fixture
def pendulum_txt() -> Path:
    path = SHARED / "rotary_pendulum" / "free_swing_01.txt"
    if not path.exists():
        pytest.skip(f"{path} not present")
    return path
