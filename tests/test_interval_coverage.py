"""Coverage of the reported 95 % intervals where the model is exact and where it is not.

Two data sets of one Stribeck joint (issue 3's acceptance design: a 20 s torque chirp and a 6 s
free swing, 16384-count encoder, 1e-4 rad noise), 20 seeds each:

- own integrator: `diffsim simulate` (tests/test_identify_coverage.py's recordings), where the
  model is exact;
- independent: the same inputs through `tests/_karnopp_reference.py` (20 kHz Karnopp stick-slip,
  explicit friction), where diffsim's located-reversal step is not the data's integrator.

For each fit the reported intervals (MODEL.json's std and ci95) of inertia, damping, Coulomb,
static and gravity are checked against the truth; the targets (issue 14) are for inertia,
damping, Coulomb and gravity (`TARGET`): static's error on the independent data (-0.45 %, every
seed) comes from Karnopp's velocity band, which no estimate from diffsim's model sees. The sweeps are `slow` (about 30 min each on
the loaded two cores); `python -m tests.test_interval_coverage {own|independent} SEEDS` prints
the table of benchmarks/RESULTS.md. The fast test fits one independent seed.
"""

from __future__ import annotations

import functools
import json
import sys
import time

import numpy as np
import pytest

from . import _karnopp_reference as K
from ._monte_carlo import coverage_bounds
from .test_identify_coverage import SWING_GRAVITY, TRUTH, Z95, _recordings

CHECKED = ("inertia", "damping", "coulomb", "static", "gravity")
TARGET = [CHECKED.index(n) for n in ("inertia", "damping", "coulomb", "gravity")]
SEEDS = 20


@functools.lru_cache(maxsize=1)
def _clean():
    """The Karnopp positions of the chirp and of the swing (one simulation; seeds add noise)."""
    chirp, swing = _recordings(0)
    period = chirp.sample_period
    torque = np.asarray(chirp.channels["torque"].values)
    q_chirp = K.karnopp(dict(TRUTH), torque, period)
    swing_torque = np.zeros(len(swing.time))
    start = float(swing.metadata.get("initial_position", 1.5))
    q_swing = K.karnopp(
        dict(TRUTH, gravity=SWING_GRAVITY), swing_torque, period, initial=(start, 0.0)
    )
    return chirp, swing, q_chirp, q_swing


def independent(seed: int):
    chirp, swing, q_chirp, q_swing = _clean()
    resolution = 2 * np.pi / 16384
    return [
        K.replace_position(chirp, K.measured(q_chirp, resolution, 1e-4, 2 * seed), seed=seed),
        K.replace_position(swing, K.measured(q_swing, resolution, 1e-4, 2 * seed + 1), seed=seed),
    ]


def own(seed: int):
    return _recordings(seed)


def fit_intervals(trials) -> dict[str, tuple[float, ...]]:
    """name -> (value, HAC std, jackknife std, Gauss-Newton std, reported std, the std before
    the step's bias: max(HAC, jackknife)) of one fit."""
    from identify import identify

    fit = identify(trials, friction="stribeck").chosen
    k = {n: i for i, n in enumerate(fit.names)}
    hac = np.sqrt(np.diag(fit.covariance_hac))
    jack = np.sqrt(np.diag(fit.covariance_jackknife))
    gn = np.sqrt(np.diag(fit.covariance))
    before = fit.uncertainty["std_before_step_bias"]
    return {
        n: (fit.values[n], hac[k[n]], jack[k[n]], gn[k[n]], fit.std[n], before[n]) for n in CHECKED
    }


ESTIMATORS = {"hac": 1, "jackknife": 2, "gauss_newton": 3, "max(hac, jackknife)": 5, "reported": 4}


def z_scores(rows) -> dict[str, np.ndarray]:
    """estimator -> (estimate - truth) / std [seeds, parameters]."""
    truth = dict(TRUTH, gravity=SWING_GRAVITY)
    return {
        est: np.array([[(r[n][0] - truth[n]) / r[n][i] for n in CHECKED] for r in rows])
        for est, i in ESTIMATORS.items()
    }


def table(which: str, rows) -> str:
    lines = [
        f"{which}, {len(rows)} seeds: coverage of 95 % intervals ({', '.join(CHECKED)}; "
        "the four targets; all)"
    ]
    for est, z in z_scores(rows).items():
        cover = np.mean(np.abs(z) <= Z95, axis=0)
        lines.append(
            f"  {est:20s} " + " ".join(f"{c:5.2f}" for c in cover)
            + f"  targets {np.mean(cover[TARGET]):.3f}  all {np.mean(cover):.3f}"
        )  # fmt: skip
    for label, i in (("HAC", 1), ("max(HAC, jackknife)", 5)):
        ratio = np.median(np.array([[r[n][4] / r[n][i] for n in CHECKED] for r in rows]), 0)
        lines.append(f"  reported / {label} std, median " + " ".join(f"{x:5.2f}" for x in ratio))
    return "\n".join(lines)


def test_reported_intervals_widen_where_the_model_is_not_exact():
    """One independent seed (fast): the reported std is at least the HAC's, wider where the
    data's integrator is not diffsim's, and covers at least 3 of the 4 target truths: at the
    target coverage 0.85 a correct method fails this 11 % of the time (binomial, 4 cases; the
    20-seed sweep measured 0.97, where it fails 0.5 %)."""
    row = fit_intervals(independent(0))
    truth = dict(TRUTH, gravity=SWING_GRAVITY)
    assert all(row[n][4] >= row[n][5] >= row[n][1] * (1 - 1e-9) for n in CHECKED)
    assert np.median([row[n][4] / row[n][1] for n in CHECKED]) > 1.5
    covered = sum(abs(row[n][0] - truth[n]) <= Z95 * row[n][4] for n in np.take(CHECKED, TARGET))
    assert covered >= 3, row


def _sweep(make):
    rows = [fit_intervals(make(seed)) for seed in range(SEEDS)]
    print("\n" + table(make.__name__, rows))
    return rows


@pytest.mark.slow
def test_coverage_on_own_integrator_data_20_seeds():
    rows = _sweep(own)
    z = z_scores(rows)["reported"][:, TARGET]
    low, _ = coverage_bounds(0.95, z.size)
    assert np.mean(np.abs(z) <= Z95) >= min(0.85, low)
    # At most 3x the intervals before the step's bias (HAC widened by the jackknife) where
    # the model is exact.
    ratio = np.array([[r[n][4] / r[n][5] for n in CHECKED] for r in rows])
    assert np.all(np.median(ratio, 0) <= 3.0)


@pytest.mark.slow
def test_coverage_on_independent_integrator_data_20_seeds():
    z = z_scores(_sweep(independent))["reported"][:, TARGET]
    assert np.mean(np.abs(z) <= Z95) >= 0.85


if __name__ == "__main__":
    import jax

    jax.config.update("jax_enable_x64", True)
    which, seeds = sys.argv[1], int(sys.argv[2])
    started = time.perf_counter()
    rows = [fit_intervals((own if which == "own" else independent)(s)) for s in range(seeds)]
    print(table(which, rows), f"\n  ({time.perf_counter() - started:.0f} s)")
    if len(sys.argv) > 3:
        with open(sys.argv[3], "w") as f:
            json.dump(rows, f)
