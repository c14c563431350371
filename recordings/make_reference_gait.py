"""Derive `recordings/reference_gait.csv`: one normative stride of knee and ankle angles and
moments, hip angle, vertical GRF and pelvis motion, at 1 kHz in SI units.

Source: the OpenSim Gait2354 example subject01_walk1 (opensim-org/opensim-models), under
../shared/data/real/gait_opensim: `subject01_walk1_ik.mot` (angles, deg, 60 Hz, 0.4-1.6 s),
`inverse_dynamics.sto` (moments, N m, same times), `subject01_walk1_grf.mot` (GRF, 600 Hz).

Method:
1. Heel strikes of each foot: rising crossings of 20 N of its plate's vertical force. No
   single leg has a whole stride inside the 1.2 s of kinematics, so both legs are pooled on
   a common gait phase (0 at heel strike, 1 at the next): the right leg covers 0-0.80 and
   0.82-1, the left 0.30-1.
2. Angles and moments: a least-squares Fourier series (`HARMONICS` harmonics) through the
   pooled (phase, value) samples: periodic and smooth, evaluated at 1 kHz over the mean stride.
3. Vertical GRF: each foot's whole stride is in the GRF file; the two phase-normalised curves
   are averaged (linear interpolation).
4. Scaled to a 75 kg person by the body-weight ratio (subject weight = mean total vertical
   GRF over a stride); angles are unchanged.

Sign conventions (this file's and diffsim.leg's): hip = thigh angle from the vertical, flexion
(forward) positive = OpenSim hip_flexion + pelvis_tilt; knee flexion positive = -knee_angle;
ankle dorsiflexion positive = ankle_angle; moments positive in the positive angle's direction
(net internal joint moment, as inverse dynamics gives it).

Run from the repository root: python recordings/make_reference_gait.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT.parent / "shared" / "data" / "real" / "gait_opensim"
OUTPUT = ROOT / "recordings" / "reference_gait.csv"
HARMONICS = 15
RATE = 1000.0  # Hz
THRESHOLD = 20.0  # N, heel-strike detection
BODY_MASS = 75.0  # kg
GRAVITY = 9.81


def read_opensim(path: Path) -> dict[str, np.ndarray]:
    lines = path.read_text().splitlines()
    end = next(i for i, line in enumerate(lines) if line.strip() == "endheader")
    names = lines[end + 1].split()
    values = np.loadtxt(lines[end + 2 :])
    return {name: values[:, j] for j, name in enumerate(names)}


def heel_strikes(time, force) -> np.ndarray:
    """Times of rising crossings of THRESHOLD [s], linearly interpolated."""
    above = force > THRESHOLD
    k = np.flatnonzero(~above[:-1] & above[1:])
    frac = (THRESHOLD - force[k]) / (force[k + 1] - force[k])
    return time[k] + frac * (time[k + 1] - time[k])


def gait_phase(time, strikes) -> np.ndarray:
    """Phase in [0, 1) from heel strikes; extrapolated by the nearest stride outside them."""
    phase = np.full_like(time, np.nan)
    for a, b in zip(strikes[:-1], strikes[1:], strict=True):
        inside = (time >= a) & (time < b)
        phase[inside] = (time[inside] - a) / (b - a)
    first, last = strikes[1] - strikes[0], strikes[-1] - strikes[-2]
    before = time < strikes[0]
    phase[before] = 1.0 - (strikes[0] - time[before]) / first
    after = time >= strikes[-1]
    phase[after] = (time[after] - strikes[-1]) / last
    phase[(phase < 0) | (phase >= 1)] = np.nan
    return phase


def fourier_fit(phase, values, harmonics=HARMONICS):
    """Least-squares periodic fit; returns a function of phase."""

    def basis(p):
        k = np.arange(1, harmonics + 1)
        angle = 2 * np.pi * np.outer(p, k)
        return np.hstack([np.ones((len(p), 1)), np.cos(angle), np.sin(angle)])

    ok = np.isfinite(phase) & np.isfinite(values)
    coef, *_ = np.linalg.lstsq(basis(phase[ok]), values[ok], rcond=None)
    return lambda p: basis(np.asarray(p)) @ coef


def main() -> int:
    ik = read_opensim(SOURCE / "subject01_walk1_ik.mot")
    moments = read_opensim(SOURCE / "inverse_dynamics.sto")
    grf = read_opensim(SOURCE / "subject01_walk1_grf.mot")
    # Plate "ground_force" is under the right foot (z > 0), "1_ground_force" under the left.
    plates = {"r": "ground_force_vy", "l": "1_ground_force_vy"}
    strikes = {side: heel_strikes(grf["time"], grf[name]) for side, name in plates.items()}
    period = np.mean([np.mean(np.diff(s)) for s in strikes.values()])

    # Subject weight: mean total vertical force over a right stride (no net vertical impulse).
    t = grf["time"]
    a, b = strikes["r"][:2]
    stride = (t >= a) & (t < b)
    weight = np.mean(grf[plates["r"]][stride] + grf[plates["l"]][stride])
    scale = BODY_MASS * GRAVITY / weight

    phase_out = np.arange(int(round(period * RATE))) / round(period * RATE)
    columns = {"time": phase_out * period, "phase": phase_out}
    deg = np.pi / 180
    pooled = {name: [] for name in ("hip", "knee", "ankle", "knee_moment", "ankle_moment")}
    phases = []
    for side in plates:
        phases.append(gait_phase(ik["time"], strikes[side]))
        hip = ik[f"hip_flexion_{side}"] + ik["pelvis_tilt"]
        pooled["hip"].append(hip * deg)
        pooled["knee"].append(-ik[f"knee_angle_{side}"] * deg)
        pooled["ankle"].append(ik[f"ankle_angle_{side}"] * deg)
        m_time = moments["time"]
        pooled["knee_moment"].append(
            -np.interp(ik["time"], m_time, moments[f"knee_angle_{side}_moment"]) * scale
        )
        pooled["ankle_moment"].append(
            np.interp(ik["time"], m_time, moments[f"ankle_angle_{side}_moment"]) * scale
        )
    phase_in = np.concatenate(phases)
    for name, parts in pooled.items():
        columns[name] = fourier_fit(phase_in, np.concatenate(parts))(phase_out)

    curves = []
    for side, name in plates.items():
        p = gait_phase(t, strikes[side])
        a, b = strikes[side][:2]
        inside = (t >= a) & (t < b)
        curves.append(np.interp(phase_out, p[inside], grf[name][inside], period=1.0))
    columns["grf"] = np.clip(np.mean(curves, axis=0), 0.0, None) * scale

    # Pelvis: vertical and forward excursions about their means (a treadmill trial).
    right = phases[0]
    for name, column in (("pelvis_height", "pelvis_ty"), ("pelvis_forward", "pelvis_tx")):
        fit = fourier_fit(right, ik[column] - np.mean(ik[column]), harmonics=6)
        columns[name] = fit(phase_out)

    units = {
        "time": "s",
        "phase": "1",
        "hip": "rad",
        "knee": "rad",
        "ankle": "rad",
        "knee_moment": "N m",
        "ankle_moment": "N m",
        "grf": "N",
        "pelvis_height": "m",
        "pelvis_forward": "m",
    }
    stance = np.mean(columns["grf"] > THRESHOLD)
    header = [
        "Reference stride derived from the OpenSim Gait2354 example subject01_walk1",
        "(opensim-org/opensim-models); generated by recordings/make_reference_gait.py.",
        "hip: thigh from vertical, flexion +; knee: flexion +; ankle: dorsiflexion +;",
        "moments: net internal joint moments, + in the + angle direction; grf: vertical on this",
        f"foot; scaled to {BODY_MASS:g} kg (subject {weight / GRAVITY:.2f} kg);"
        f" stride {period:.4f} s; stance {stance:.3f} of the cycle.",
        "units: " + ", ".join(f"{k} [{v}]" for k, v in units.items()),
        ",".join(units),
    ]
    table = np.column_stack([columns[k] for k in units])
    OUTPUT.parent.mkdir(exist_ok=True)
    np.savetxt(OUTPUT, table, delimiter=",", fmt="%.6g", header="\n".join(header))
    print(f"wrote {OUTPUT} ({len(table)} rows, stride {period:.4f} s, stance {stance:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
