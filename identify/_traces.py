"""What MODEL.json keeps to re-draw a fit: decimated traces and frequency responses.

The report draws the fit overlays and the Bode plot from these, not by re-simulating: the
traces are what the fit itself produced (the multiple-shooting segments with their fitted
starts, the validation trials with their fitted initial states), the report needs no JAX and
no recording (which may have moved), and a few thousand points per trial keep the file small.
"""

from __future__ import annotations

import math

import numpy as np

MAX_POINTS = 2000


def stride(n: int, max_points: int = MAX_POINTS) -> int:
    """The sample stride that keeps at most `max_points` of `n` samples."""
    return max(1, math.ceil(n / max_points))


def _rounded(x: np.ndarray, digits: int = 9) -> list[float]:
    # Nine significant digits: below any sensor's resolution, a third of the JSON of repr.
    return [float(f"{v:.{digits}g}") for v in np.asarray(x, dtype=np.float64)]


def fit_trace(
    measured: np.ndarray, predicted: np.ndarray, sample_period: float, max_points: int = MAX_POINTS
) -> dict:
    """{"time" [s], "measured", "predicted" [rad or m]} every `stride` samples."""
    k = stride(len(measured), max_points)
    return {
        "time": _rounded(np.arange(0, len(measured), k) * sample_period),
        "measured": _rounded(measured[::k]),
        "predicted": _rounded(predicted[::k]),
        "stride": k,
    }


def response_trace(
    frequency: np.ndarray, response: np.ndarray, coherence: np.ndarray, max_points: int = 400
) -> dict:
    """A measured frequency response at up to `max_points` log-spaced frequencies above 0 Hz:
    {"frequency" [Hz], "magnitude_db", "phase_deg", "coherence"}."""
    keep = (frequency > 0) & np.isfinite(response)
    f, h, c = frequency[keep], response[keep], coherence[keep]
    if f.size > max_points:
        grid = np.unique(
            np.searchsorted(f, np.geomspace(f[0], f[-1], max_points)).clip(0, f.size - 1)
        )
        f, h, c = f[grid], h[grid], c[grid]
    return {
        "frequency": _rounded(f, 6),
        "magnitude_db": _rounded(20 * np.log10(np.abs(h)), 6),
        "phase_deg": _rounded(np.degrees(np.angle(h)), 6),
        "coherence": _rounded(c, 4),
    }
