"""The reference stride: knee and ankle angles and moments, hip angle, vertical GRF and pelvis
motion over one stride (heel strike to heel strike) at 1 kHz, SI units.

Shipped as `recordings/reference_gait.csv`, derived by `recordings/make_reference_gait.py` from
the OpenSim Gait2354 example subject01_walk1 (opensim-org/opensim-models); see that script
for the method. Conventions: hip = thigh angle from the vertical, flexion positive; knee
flexion positive; ankle dorsiflexion positive [rad]; moments positive in the positive
angle's direction [N m]; grf = vertical force under this foot [N], scaled to 75 kg.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .._errors import InputError
from ._model import sole_points

REFERENCE_PATH = Path(__file__).resolve().parents[2] / "recordings" / "reference_gait.csv"
COLUMNS = (
    "time",
    "phase",
    "hip",
    "knee",
    "ankle",
    "knee_moment",
    "ankle_moment",
    "grf",
    "pelvis_height",
    "pelvis_forward",
)
STANCE_FORCE = 20.0  # N: the foot is on the ground above this vertical force
ATTRIBUTION = "OpenSim Gait2354 example subject01_walk1, opensim-org/opensim-models"


@dataclasses.dataclass(frozen=True)
class ReferenceGait:
    """One stride sampled at uniform phase (numpy arrays of shape [phase]).

    Attributes:
        period: stride time [s].
        hip, knee, ankle: angles [rad].
        knee_moment, ankle_moment: net joint moments [N m].
        grf: vertical ground reaction force on this foot [N].
        pelvis_height, pelvis_forward: pelvis excursions about their means [m].
    """

    period: float
    hip: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    knee_moment: np.ndarray
    ankle_moment: np.ndarray
    grf: np.ndarray
    pelvis_height: np.ndarray
    pelvis_forward: np.ndarray

    @property
    def phase(self) -> np.ndarray:
        """Uniform phase grid in [0, 1) [1]."""
        return np.arange(len(self.knee)) / len(self.knee)

    def at(self, name: str, phase) -> np.ndarray:
        """A column at arbitrary phases (periodic linear interpolation)."""
        return np.interp(np.mod(phase, 1.0), self.phase, getattr(self, name), period=1.0)

    @property
    def stance_fraction(self) -> float:
        """Share of the stride with the foot on the ground [1]."""
        return float(np.mean(self.grf > STANCE_FORCE))

    def sole_height(self) -> np.ndarray:
        """Lowest sole point below the hip during the stride [m] (negative), for this
        package's leg (`diffsim.leg._model`)."""
        heel, toe = sole_points(self.hip, self.knee, self.ankle)
        return np.minimum(heel[:, 1], toe[:, 1])

    def hip_height(self) -> float:
        """Mean hip height above the ground [m] that puts the sole of the reference leg on
        the ground in stance, given the recorded pelvis excursion."""
        stance = self.grf > STANCE_FORCE
        return float(np.mean(-self.sole_height()[stance] - self.pelvis_height[stance]))

    def pelvis_height_fit(self, window: float = 0.05) -> np.ndarray:
        """Pelvis height above the ground [m] over the stride that keeps this leg's lowest
        sole point on the ground through stance: the recorded height (mean `hip_height`)
        plus a correction (about 1 cm: the subject's segments are not Winter's) equal to
        the stance mismatch, interpolated linearly across swing and smoothed by a circular
        moving average over `window` of the stride.

        The bridge across swing starts before toe-off's corner (the last `window` / 2 of
        stance), where this rigid foot's toe tip stands in for toes that bend and asks for
        a pelvis up to 1.7 cm lower: carried into swing, it left the toe 0.2 mm of
        clearance in mid-swing (people: about 1.5 cm)."""
        recorded = self.hip_height() + self.pelvis_height
        stance = self.grf > STANCE_FORCE
        mismatch = -self.sole_height() - recorded
        phase = self.phase
        toe_off = phase[np.flatnonzero(stance[:-1] & ~stance[1:])[0]]
        anchors = stance & ((phase < toe_off - window / 2) | (phase > toe_off))
        bridged = np.where(
            stance, mismatch, np.interp(phase, phase[anchors], mismatch[anchors], period=1.0)
        )
        return recorded + _circular_mean(bridged, window)

    def pelvis_forward_fit(
        self, hip: np.ndarray | None = None, stride_length: float | None = None
    ) -> np.ndarray:
        """Pelvis surge about the mean progression [m] that keeps this leg's stance foot
        where it landed, for this package's leg walking `stride_length` [m] per stride
        (default the reference's belt speed x period) with thigh angle `hip` [rad] (default
        the reference's): the recorded surge plus a correction equal to the foot's drift,
        tracked through stance on its lowest sole point (heel, then toe), bridged linearly
        across swing back to zero (so the mean speed is kept) and smoothed like
        `pelvis_height_fit`.

        With the recorded surge the reference's foot, on this leg's segments, drifts back
        2.0 cm by phi_po (q_a,po = 0.13 rad) and 5.2 cm by toe-off: the simulated leg's
        planted foot then stood ahead of the reference's, its ankle reached q_a,po 0.05 s
        late (0.39 s after heel strike against 0.35 s at 1.1 m/s) and stance took 0.66 of
        the stride (0.63 with the fit)."""
        hip = self.hip if hip is None else np.asarray(hip)
        length = self.belt_speed() * self.period if stride_length is None else stride_length
        n = len(hip)
        heel, toe = sole_points(hip, self.knee, self.ankle)
        progression = length * self.phase + self.pelvis_forward
        ground = np.stack([heel[:, 0], toe[:, 0]], axis=-1) + progression[:, None]
        ahead = np.roll(ground, -1, axis=0)
        ahead[-1] += length  # the next stride's first sample
        lowest = (toe[:, 1] < heel[:, 1]).astype(int)
        rows = np.arange(n)
        stance = self.grf > STANCE_FORCE
        # The drift of one sole point over each sample, the point held fixed (no jump when
        # the lowest point changes from heel to toe).
        rate = np.where(stance, ahead[rows, lowest] - ground[rows, lowest], 0.0)
        drift = np.concatenate([[0.0], np.cumsum(rate)[:-1]])
        toe_off = int(np.flatnonzero(stance[:-1] & ~stance[1:])[0]) + 1
        bridge = drift[toe_off] * (n - rows) / (n - toe_off)
        correction = -np.where(rows >= toe_off, bridge, drift)
        return self.pelvis_forward + _circular_mean(correction, 0.05)

    def belt_speed(self) -> float:
        """Walking (treadmill) speed [m/s]: how fast the flat stance foot moves backwards
        relative to the hip, between 15 and 45 % of the stride, for this package's leg."""
        heel, _ = sole_points(self.hip, self.knee, self.ankle)
        flat = (self.phase > 0.15) & (self.phase < 0.45)
        slope = np.polyfit(self.phase[flat] * self.period, heel[flat, 0], 1)[0]
        return float(-slope)

    def push_off_phase(self, push_off_angle: float) -> float:
        """First phase of the stride's first half where the ankle reaches `push_off_angle`
        [1] (the rule `WalkingController.push_off_phase` applies)."""
        n = len(self.ankle)
        reached = (self.ankle >= push_off_angle) & (np.arange(n) < n // 2)
        return float(np.argmax(reached) / n)


def _circular_mean(signal: np.ndarray, window: float) -> np.ndarray:
    """Circular moving average of a periodic signal over `window` of its period."""
    width = max(1, int(round(window * len(signal))))
    kernel = np.ones(width) / width
    padded = np.concatenate([signal[-width:], signal, signal[:width]])
    return np.convolve(padded, kernel, mode="same")[width:-width]


def load_reference_gait(path: str | Path | None = None) -> ReferenceGait:
    """Read the shipped reference stride (or a CSV with the same columns)."""
    path = REFERENCE_PATH if path is None else Path(path)
    if not path.exists():
        raise InputError("reference gait file not found", path=path)
    table = np.loadtxt(path, delimiter=",", comments="#")
    if table.ndim != 2 or table.shape[1] != len(COLUMNS):
        raise InputError(f"expected {len(COLUMNS)} columns {COLUMNS}", path=path)
    bad = np.argwhere(~np.isfinite(table))
    if len(bad):
        row, col = bad[0]
        raise InputError(f"column {COLUMNS[col]!r} is not finite at sample {row}", path=path)
    columns = dict(zip(COLUMNS, table.T, strict=True))
    period = float(columns["time"][-1] + columns["time"][1] - columns["time"][0])
    return ReferenceGait(period, **{k: columns[k] for k in COLUMNS[2:]})
