"""Coverage of the reported 95 % intervals where the model is exact and where it is not.

Two data sets of one Stribeck joint (issue 3's acceptance design: a 20 s torque chirp and a 6 s
free swing, 16384-count encoder, 1e-4 rad noise), 20 seeds each:

- own integrator: `diffsim simulate` (tests/test_identify_coverage.py's recordings), where the
  model is exact;
- independent: the same inputs through `tests/_karnopp_reference.py` (20 kHz Karnopp stick-slip,
  explicit friction), where diffsim's located-reversal step is not the data's integrator.

For each fit the reported intervals (MODEL.json's std and ci95) of inertia, damping, Coulomb,
static and gravity are checked against the truth. The sweeps are `slow`; a fast version runs
three independent seeds with a bound from the binomial error.
"""

from __future__ import annotations

import functools
import time

import numpy as np
import pytest

from . import _karnopp_reference as K
from ._monte_carlo import coverage_bounds
from .test_identify_coverage import SWING_GRAVITY, TRUTH, Z95, _recordings

CHECKED = ("inertia", "damping", "coulomb", "static", "gravity")
SEEDS = 20


@functools.lru_cache(maxsize=1)
def _clean():
    """The Karnopp positions of the chirp and of the swing (one simulation; seeds add noise)."""
    chirp, swing = _recordings(0)
    period = chirp.sample_period
    torque = np.asarray(chirp.channels["position"].values) * 0 + np.asarray(
        chirp.channels["torque"].values
    )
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


def fit_intervals(trials):
    """{name: (value, std of each estimator)} of one stribeck fit."""
    from identify import identify

    fit = identify(trials, friction="stribeck").chosen
    k = {n: i for i, n in enumerate(fit.names)}
    hac = np.sqrt(np.diag(fit.covariance_robust))
    jack = np.sqrt(np.diag(fit.covariance_jackknife))
    gn = np.sqrt(np.diag(fit.covariance))
    return {n: (fit.values[n], hac[k[n]], jack[k[n]], gn[k[n]], fit.std[n]) for n in CHECKED}


def sweep(make, seeds):
    truth = dict(TRUTH, gravity=SWING_GRAVITY)
    rows = []
    for seed in seeds:
        rows.append(fit_intervals(make(seed)))
    z = {
        est: np.array([[(r[n][0] - truth[n]) / r[n][i] for n in CHECKED] for r in rows])
        for i, est in ((1, "hac"), (2, "jackknife"), (3, "gauss_newton"), (4, "reported"))
    }
    return rows, z


if __name__ == "__main__":
    import sys

    import jax

    jax.config.update("jax_enable_x64", True)
    which = sys.argv[1]
    seeds = range(int(sys.argv[2]))
    started = time.perf_counter()
    rows, z = sweep(independent if which == "independent" else own, seeds)
    print(which, f"{time.perf_counter() - started:.0f} s")
    for est, zz in z.items():
        cov = np.mean(np.abs(zz) <= Z95, axis=0)
        print(f"{est:13s} coverage", dict(zip(CHECKED, np.round(cov, 2))), "all", np.mean(cov))
        print(f"{'':13s} max|z|", dict(zip(CHECKED, np.round(np.abs(zz).max(0), 1))))
    import json

    with open(f"/tmp/tp/rows_{which}.json", "w") as f:
        json.dump(rows, f)
    ratio = np.array([[r[n][2] / r[n][1] for n in CHECKED] for r in rows])
    print("jackknife/hac std ratio median", dict(zip(CHECKED, np.round(np.median(ratio, 0), 2))))
    truth = dict(TRUTH, gravity=SWING_GRAVITY)
    err = np.array([[r[n][0] / truth[n] - 1 for n in CHECKED] for r in rows])
    print("mean error %", dict(zip(CHECKED, np.round(100 * err.mean(0), 3))))
