"""Frequency response of a chirp: the H1 estimate and a first-order fit, torque to velocity.

H1(f) = P_uv(f) / P_uu(f) from Welch-averaged cross and auto spectra (scipy.signal.csd,
welch), with the coherence |P_uv|^2 / (P_uu P_vv) saying where the estimate can be trusted.

The fit is G(s) = 1 / (J s + b) (Elery et al., Appendix A): with H G^-1 = 1 it is linear in
(J, b), H(jw) (J jw + b) = 1, solved by weighted least squares over the frequencies of
coherence >= `min_coherence`, iteratively reweighted (Sanathanan-Koerner) so that it
minimises the error in H itself. Reported: the DC gain
-20 log10 b [dB] and the corner frequency b / J [rad/s].
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.signal


@dataclasses.dataclass(frozen=True)
class FrequencyResponse:
    """H1 estimate, torque [N m] to velocity [rad/s], at `frequency` [Hz]."""

    frequency: np.ndarray
    response: np.ndarray  # complex
    coherence: np.ndarray


@dataclasses.dataclass(frozen=True)
class FirstOrderFit:
    """1 / (J s + b): inertia J [kg m^2], damping b [N m s/rad]; DC gain [dB]; corner [rad/s]."""

    inertia: float
    damping: float
    dc_gain_db: float
    corner_frequency: float
    band: tuple[float, float]  # the fitted band [Hz]

    def as_dict(self) -> dict:
        return {
            "inertia": self.inertia,
            "damping": self.damping,
            "dc_gain_db": self.dc_gain_db,
            "corner_frequency": self.corner_frequency,
            "band_hz": list(self.band),
        }


def frequency_response(
    torque: np.ndarray, velocity: np.ndarray, sample_period: float, *, segment: float | None = None
) -> FrequencyResponse:
    """H1 and coherence with Welch segments of `segment` [s] (Hann, half overlap; default a
    quarter of the trial, at most 10 s: the resolution must resolve the corner frequency)."""
    fs = 1.0 / sample_period
    if segment is None:
        segment = min(10.0, 0.25 * len(torque) * sample_period)
    nperseg = min(len(torque), int(round(segment * fs)))
    u = torque - np.mean(torque)
    v = velocity - np.mean(velocity)
    f, puu = scipy.signal.welch(u, fs, nperseg=nperseg)
    _, puv = scipy.signal.csd(u, v, fs, nperseg=nperseg)
    _, coherence = scipy.signal.coherence(u, v, fs, nperseg=nperseg)
    with np.errstate(divide="ignore", invalid="ignore"):
        response = puv / puu
    return FrequencyResponse(f, response, coherence)


def fit_first_order(
    response: FrequencyResponse,
    *,
    band: tuple[float, float] | None = None,
    min_coherence: float = 0.9,
    sample_period: float = 0.0,
) -> FirstOrderFit:
    """Fit 1 / (J s + b) over `band` [Hz] (default: all), on the frequencies whose coherence
    is at least `min_coherence`; `sample_period` [s] of a zero-order-held torque corrects its
    half-sample delay."""
    f = response.frequency
    keep = (f > 0) & np.isfinite(response.response) & (response.coherence >= min_coherence)
    if band is not None:
        keep &= (f >= band[0]) & (f <= band[1])
    if np.count_nonzero(keep) < 3:
        raise ValueError("fewer than 3 frequencies with enough coherence to fit 1/(J s + b)")
    w = 2 * math.pi * f[keep]
    # A zero-order hold delays the applied torque by half a sample against its samples.
    h = response.response[keep] * np.exp(0.5j * w * sample_period)
    coherence = response.coherence[keep]
    model = np.ones_like(h)  # the last iterate's J j w + b
    for _ in range(5):
        # Sanathanan-Koerner: h (J j w + b) = 1 weighted by 1 / |last J j w + b|, so the
        # iterates minimise |h - 1 / (J j w + b)|, not Levy's error (which favours the
        # high frequencies and lets a small phase error there bias b).
        weight = np.sqrt(np.concatenate([coherence, coherence])) / np.abs(
            np.concatenate([model, model])
        )
        a = np.concatenate(
            [
                np.stack([np.real(1j * w * h), np.real(h)], 1),
                np.stack([np.imag(1j * w * h), np.imag(h)], 1),
            ]
        )
        y = np.concatenate([np.ones_like(w), np.zeros_like(w)])
        (inertia, damping), *_ = np.linalg.lstsq(a * weight[:, None], y * weight, rcond=None)
        model = inertia * 1j * w + damping
    return FirstOrderFit(
        float(inertia),
        float(damping),
        -20 * math.log10(abs(damping)),
        float(damping / inertia),
        (float(f[keep].min()), float(f[keep].max())),
    )
