"""A joint simulated by an integrator that is not diffsim's: data where the model is not exact.

Written for the interval-coverage tests (issue 14): a plain-Python loop at 20 kHz (20 substeps of
a 1 kHz log), explicit in the friction, with Karnopp's (1985) stick-slip model instead of
diffsim's located-reversal proximal step:

    J dv/dt = e - damping v - f,        e = torque - offset - gravity sin(q - gravity_angle)
    sliding (|v| >= band):   f = sign(v) (coulomb + (static - coulomb) exp(-(v / vs)^2))
    in the band (|v| < band): stuck, f = e and v = 0, while |e| <= static;
                              breaking away, f = sign(e) static, once |e| > static

with semi-implicit Euler (v first, then q with the new v), a velocity band of 1e-3 rad/s, and a
crossing of zero within a step stopping the joint at 0 (where it sticks or breaks away at the
next step). The torque is the log's zero-order hold. The log is the position at each tick, plus
Gaussian noise, rounded to the encoder's resolution.

Nothing here calls diffsim's integrator; only the torque chirp (an input, not a model) comes from
diffsim's generator, so the trials carry the channels and metadata identify expects.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

BAND = 1e-3  # rad/s
SUBSTEPS = 20


def karnopp(
    params: dict[str, float], torque: np.ndarray, period: float, *, initial=(0.0, 0.0)
) -> np.ndarray:
    """The position at each of the len(torque) ticks [time] (the first is `initial`'s)."""
    j, b = params["inertia"], params["damping"]
    fc, fs, vs = params["coulomb"], params["static"], params["stribeck_velocity"]
    g, angle, offset = params.get("gravity", 0.0), params.get("gravity_angle", 0.0), 0.0
    h = period / SUBSTEPS
    q, v = float(initial[0]), float(initial[1])
    out = np.empty(len(torque))
    for k, u in enumerate(np.asarray(torque, dtype=float)):
        out[k] = q
        for _ in range(SUBSTEPS):
            e = u - offset - g * math.sin(q - angle)
            if abs(v) < BAND:
                if abs(e) <= fs:
                    v = 0.0
                    continue
                f = math.copysign(fs, e)
            else:
                f = math.copysign(fc + (fs - fc) * math.exp(-((v / vs) ** 2)), v)
            new = v + h * (e - b * v - f) / j
            if abs(v) >= BAND and new * v < 0:
                new = 0.0  # crossed zero within the step: the joint stops there
            v = new
            q += h * v
    return out


def measured(clean: np.ndarray, resolution: float, noise: float, seed: int) -> np.ndarray:
    """The encoder's reading: noise added, then rounded to the resolution."""
    noisy = clean + noise * np.random.default_rng(seed).standard_normal(clean.size)
    return np.round(noisy / resolution) * resolution


def replace_position(trial, position: np.ndarray, **metadata):
    """`trial` (a diffsim Trial) with its position channel replaced and its metadata updated."""
    from diffsim._recording import Channel

    channels = dict(trial.channels)
    channels["position"] = Channel(np.asarray(position, dtype=float), channels["position"].unit)
    return dataclasses.replace(
        trial, channels=channels, metadata={**trial.metadata, "source": "karnopp", **metadata}
    )
