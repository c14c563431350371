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
