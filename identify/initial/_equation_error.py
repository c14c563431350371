"""Equation error: the inverse model on filtered derivatives, by linear least squares.

The IDIM-LS method of the EMPS benchmark (Janot, Gautier and Brunot, 2019, section 3):

1. the measured position is low-pass filtered by a zero-phase Butterworth filter (order 4,
   applied forwards and backwards: no lag), and differentiated twice by central differences;
2. the inverse model, linear in the parameters,

       tau = J ddq + b dq + F_c sign(dq) + offset + g cos(a) sin q - g sin(a) cos q

   (Stribeck: F_c sign(dq) (1 - e) + F_s sign(dq) e, e = exp(-(dq/v_s)^2), linear for a fixed
   v_s, which a grid search picks) gives one row per sample;
3. every column and the torque go through the same low-pass and decimation ("parallel
   filtering": the torque ripple the controller rejects is removed alike from both sides);
4. ordinary least squares; standard deviations std(e) sqrt(diag((X^T X)^-1)).

Rows of several trials are stacked; columns a trial cannot tell (gravity in a horizontal
chirp) are zero in its rows. A trial without torque (a free swing) contributes tau = 0 rows,
so the fit is homogeneous; a fixed parameter (inertia = 1) moves its column to the left side.

It is an initialiser for the output-error fit and a method in its own right (EMPS).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np
import scipy.signal

from .._data import TrialData

_BORDER = 50  # samples dropped at each end: filtfilt and central differences ring there


@dataclasses.dataclass(frozen=True)
class EquationErrorResult:
    """Values and standard deviations of the fitted parameters (SI units).

    `relative_error` is 100 ||y - X theta|| / ||y|| [%] (eq. 11 of the EMPS paper) on the
    filtered, decimated torque; `condition` the condition number of the observation matrix.
    """

    values: dict[str, float]
    std: dict[str, float]
    relative_error: float
    condition: float
    rows: int


def filtered_states(
    position: np.ndarray, sample_period: float, cutoff: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero-phase Butterworth (order 4, `cutoff` [Hz]) then central differences: q, dq, ddq."""
    nyquist = 0.5 / sample_period
    b, a = scipy.signal.butter(4, min(cutoff / nyquist, 0.99))
    q = scipy.signal.filtfilt(b, a, position)
    dq = np.gradient(q, sample_period)
    ddq = np.gradient(dq, sample_period)
    return q, dq, ddq


def decimation_factor(sample_period: float, cutoff: float) -> int:
    """The EMPS rule: keep the band below 0.4 `cutoff`; factor round(0.8 f_nyq / (0.4 cutoff))."""
    return max(1, round(0.8 * 0.5 / sample_period / (0.4 * cutoff)))


def default_cutoff(sample_period: float) -> float:
    """100 Hz (EMPS: 5 x the 20 Hz closed-loop bandwidth), at most a fifth of the rate."""
    return min(100.0, 0.2 / sample_period)


def _decimate(x: np.ndarray, factor: int) -> np.ndarray:
    if factor == 1:
        return x
    # Chebyshev I of order 8 at 0.8 f_nyq / factor, forwards and backwards, as MATLAB's decimate
    # (scipy's `decimate`, written out so that a trial shorter than its 27-sample edge padding,
    # 50 to 127 samples at high factors, pads by what it has instead of raising).
    sos = scipy.signal.cheby1(8, 0.05, 0.8 / factor, output="sos")
    zeros = min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    padlen = min(3 * (2 * len(sos) + 1 - zeros), x.shape[0] - 1)  # sosfiltfilt's own, or less
    return scipy.signal.sosfiltfilt(sos, x, axis=0, padlen=padlen)[::factor]


def _friction_columns(model: str, dq: np.ndarray, stribeck_velocity) -> dict:
    """Friction regressors [time, grid] for each Stribeck velocity of `stribeck_velocity`."""
    s = np.sign(dq)[:, None]
    if model == "viscous":
        return {}
    if model == "coulomb":
        return {"coulomb": s}
    e = np.exp(-np.square(dq[:, None] / np.atleast_1d(stribeck_velocity)[None, :]))
    return {"coulomb": s * (1 - e), "static": s * e}


def _trial_rows(trial: TrialData, model: str, grid, cutoff, names, fixed, min_speed):
    """Decimated rows of one trial for every Stribeck velocity of `grid`: X [rows, grid,
    names] and y [rows, grid]. The filtering and decimation run once for the whole grid."""
    q, dq, ddq = filtered_states(trial.position, trial.sample_period, cutoff)
    border = min(_BORDER, len(q) // 4)  # a short trial (50 samples) keeps half of itself
    keep = slice(border, len(q) - border)
    q, dq, ddq = q[keep], dq[keep], ddq[keep]
    g = len(grid)
    columns = {"inertia": ddq, "damping": dq, "offset": np.ones_like(q)}
    zero = np.zeros_like(q)
    columns["gravity_cos"] = np.sin(q) if trial.gravity else zero
    columns["gravity_sin"] = -np.cos(q) if trial.gravity else zero
    columns = {n: np.broadcast_to(c[:, None], (len(q), g)) for n, c in columns.items()}
    columns.update(_friction_columns(model, dq, grid))
    columns = {n: np.broadcast_to(c, (len(q), g)) for n, c in columns.items()}
    y = np.zeros_like(q) if trial.torque is None else trial.torque[keep].copy()
    if trial.external is not None:  # a known load or interaction torque acts beside it
        y += trial.external[keep]
    y = np.broadcast_to(y[:, None], (len(q), g)).copy()
    for name, value in fixed.items():
        if name in columns:
            y = y - value * columns[name]
    if trial.gravity and "gravity" in fixed:
        y = y - fixed["gravity"] * np.sin(q - fixed.get("gravity_angle", 0.0))[:, None]
    X = np.stack([columns[n] for n in names], axis=2)
    factor = decimation_factor(trial.sample_period, cutoff)
    X, y, speed = _decimate(X, factor), _decimate(y, factor), _decimate(dq, factor)
    # A joint that sticks has friction equal to the load, not F sign(dq): drop those rows.
    moving = np.abs(speed) > min_speed if min_speed else np.ones(len(speed), bool)
    return X[moving], y[moving]


def _linear_names(model: str, free: Sequence[str]) -> list[str]:
    names = [n for n in ("inertia", "damping", "coulomb", "static", "offset") if n in free]
    present = {"viscous": (), "coulomb": ("coulomb",), "stribeck": ("coulomb", "static")}[model]
    names = [n for n in names if n not in ("coulomb", "static") or n in present]
    if "gravity" in free:
        names += ["gravity_cos", "gravity_sin"]
    return names


def _solve(trials, model, grid, cutoff, names, fixed, min_speed):
    """Least squares at each grid point; the fit of least residual sum of squares."""
    blocks = [_trial_rows(t, model, grid, cutoff, names, fixed, min_speed) for t in trials]
    X = np.concatenate([b[0] for b in blocks])
    y = np.concatenate([b[1] for b in blocks])
    fits = []
    for k in range(len(grid)):
        theta, *_ = np.linalg.lstsq(X[:, k], y[:, k], rcond=None)
        error = y[:, k] - X[:, k] @ theta
        fits.append((float(error @ error), k, theta, error))
    _, k, theta, error = min(fits, key=lambda f: f[0])
    return theta, error, X[:, k], y[:, k], grid[k]


def speed_noise(noise: float, sample_period: float, cutoff: float) -> float:
    """Standard deviation [rad/s or m/s] of `filtered_states`' velocity for white position
    noise of std `noise`: the norm of the filter-and-difference impulse response."""
    impulse = np.zeros(4001)
    impulse[2000] = 1.0
    _, dq, _ = filtered_states(impulse, sample_period, cutoff)
    return noise * float(np.linalg.norm(dq))


def equation_error(
    trials: Sequence[TrialData],
    *,
    friction: str,
    free: Sequence[str],
    fixed: Mapping[str, float] | None = None,
    cutoff: float | None = None,
    min_speed: float | None = None,
) -> EquationErrorResult:
    """Fit the inverse model to the trials (IDIM-LS).

    Args:
        trials: one joint's trials (rows stacked).
        friction: the friction model; LuGre is fitted as its steady state (Stribeck).
        free: the parameters to fit (DESIGN.md names); `stribeck_velocity` by grid search.
        fixed: values of parameters held fixed (their columns move to the torque side).
        cutoff: Butterworth cutoff [Hz]; `default_cutoff` of the first trial if None.
        min_speed: drop rows whose filtered speed is below this [rad/s or m/s] (where the
            joint may stick); none dropped by default (the EMPS method).

    Returns:
        The estimates, with the free parameters not in the linear model (LuGre bristles) absent.
    """
    fixed = dict(fixed or {})
    cutoff = default_cutoff(trials[0].sample_period) if cutoff is None else cutoff
    model = "stribeck" if friction == "lugre" else friction
    names = _linear_names(model, free)
    vs = None
    if model == "stribeck":
        if "stribeck_velocity" in fixed:
            grid = np.array([fixed["stribeck_velocity"]])
        else:
            speed = max(
                np.percentile(np.abs(np.gradient(t.position)), 90) / t.sample_period for t in trials
            )
            grid = np.geomspace(1e-3, 1.0, 31) * speed
        theta, error, X, y, vs = _solve(trials, model, grid, cutoff, names, fixed, min_speed)
    else:
        theta, error, X, y, _ = _solve(trials, model, np.ones(1), cutoff, names, fixed, min_speed)
    inverse = np.linalg.pinv(X.T @ X)
    sigma = float(np.std(error))
    std_theta = sigma * np.sqrt(np.abs(np.diag(inverse)))
    values = dict(zip(names, theta.tolist(), strict=True))
    std = dict(zip(names, std_theta.tolist(), strict=True))
    if vs is not None and "stribeck_velocity" in free and "stribeck_velocity" not in fixed:
        values["stribeck_velocity"] = float(vs)
        std["stribeck_velocity"] = math.nan
    if "gravity_cos" in values:
        gc, gs = values.pop("gravity_cos"), values.pop("gravity_sin")
        sc, ss = std.pop("gravity_cos"), std.pop("gravity_sin")
        values["gravity"] = math.hypot(gc, gs)
        values["gravity_angle"] = math.atan2(gs, gc)
        std["gravity"] = math.hypot(sc, ss)
        std["gravity_angle"] = std["gravity"] / max(values["gravity"], 1e-300)
    norm_y = float(np.linalg.norm(y))
    relative = 100 * float(np.linalg.norm(error)) / norm_y if norm_y > 0 else math.nan
    return EquationErrorResult(values, std, relative, float(np.linalg.cond(X)), len(y))
