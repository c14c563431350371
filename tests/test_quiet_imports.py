"""The notices third-party imports print that are no news to a user are gone, and only they:
MJX's "Failed to import warp" (the optional Warp backend absent) and JAXopt's deprecation."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from diffsim.leg._mjx import news, warn_news

ROOT = Path(__file__).resolve().parent.parent


def _python(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-W", "always", "-c", code],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


def test_walking_and_tuning_imports_print_no_warp_or_jaxopt_notice():
    code = (
        "import warnings\n"
        "import diffsim.leg._simulate_walking, tune._optimise, tune._walking\n"
        "warnings.warn('another deprecation', DeprecationWarning)\n"
    )
    done = _python(code)
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""
    assert "Failed to import" not in done.stderr
    assert "JAXopt is no longer maintained" not in done.stderr
    assert "another deprecation" in done.stderr  # the filter is JAXopt's notice alone


def test_only_the_absent_warp_notices_are_dropped():
    printed = (
        "Failed to import warp: No module named 'warp'\n"
        "Failed to import mujoco_warp: No module named 'warp'\n"
        "Failed to import warp: CUDA driver version is insufficient\n"
        "Failed to import mujoco_warp: No module named 'warp.types'\n"
    )
    # Warp installed but failing is news; a submodule of an absent warp is the same absence.
    assert news(printed) == ["Failed to import warp: CUDA driver version is insufficient"]


def test_news_from_the_mjx_import_is_a_warning_not_a_print(capsys, recwarn):
    warn_news("Failed to import warp: No module named 'warp'\n")
    assert not recwarn.list  # the absent backend is no news
    with pytest.warns(UserWarning, match=r"^mujoco\.mjx at import: Failed to import warp: CUDA"):
        warn_news("Failed to import warp: CUDA driver version is insufficient\n")
    assert capsys.readouterr() == ("", "")  # the library prints nothing
