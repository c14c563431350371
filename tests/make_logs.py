"""Logs as other people's rigs write them, for the importer and identify tests (issue 15).

The motion comes from an integrator written here (scipy's adaptive RK45 at tight
tolerances), not from diffsim, of

    J q'' = u(t) + w(t) - b q' - c tanh(q' / 1e-3) - g sin(q)   (g = 0: horizontal)

with u the actuator's torque and w an external one.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.integrate
import scipy.io

JOINT = {"inertia": 0.05, "damping": 0.2, "coulomb": 0.0, "gravity": 0.0}
_TANH = 1e-3  # rad/s: the smoothing of sign(q') (stiction is not what these tests are about)


def swing(times, joint, *, torque=None, external=None, hand=None, q0=0.0, dq0=0.0):
    """Position [rad] at `times` [s] of the joint above; `torque`, `external`: functions of t
    [N m]; `hand`: (t_release, damping [N m s/rad]) a hand braking the arm until t_release."""
    J, b, c, g = (joint[k] for k in ("inertia", "damping", "coulomb", "gravity"))
    u = torque or (lambda t: 0.0)
    w = external or (lambda t: 0.0)

    def rhs(t, y):
        q, dq = y
        brake = hand[1] * dq if hand is not None and t < hand[0] else 0.0
        ddq = (u(t) + w(t) - b * dq - c * math.tanh(dq / _TANH) - g * math.sin(q) - brake) / J
        return [dq, ddq]

    times = np.asarray(times, dtype=float)
    solution = scipy.integrate.solve_ivp(
        rhs, (times[0], times[-1]), [q0, dq0], t_eval=times, rtol=1e-10, atol=1e-12,
        max_step=1e-3,
    )  # fmt: skip
    return solution.y[0]


def jittered_times(rate: float, duration: float, jitter: float, seed: int = 0) -> np.ndarray:
    """A `rate` Hz clock whose ticks come early or late by `jitter` (a fraction of a period,
    rms), starting at 0."""
    n = int(round(rate * duration))
    offset = jitter / rate * np.random.default_rng(seed).standard_normal(n)
    offset[0] = 0.0
    return np.arange(n) / rate + offset


def chirp(t, amplitude=0.5, f0=0.2, f1=6.0, duration=4.0):
    return amplitude * np.sin(2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t**2))


def quantise(angle, counts=16384):
    step = 2 * math.pi / counts
    return np.round(angle / step) * step


def write_csv(path, header: list[str], columns: list[np.ndarray], comments=()) -> None:
    lines = [f"# {c}" for c in comments] + [",".join(header)]
    lines += [",".join(repr(float(v)) for v in row) for row in zip(*columns, strict=True)]
    path.write_text("\n".join(lines) + "\n")


def write_mat(path, **variables) -> None:
    scipy.io.savemat(path, variables)
