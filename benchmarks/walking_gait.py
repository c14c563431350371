"""The walking gait per stride, and the search that adapted Table IV/V to this leg at 1.6 m/s.

    python benchmarks/walking_gait.py [--speeds 1.1 1.3 1.6] [--strides 10]
    python benchmarks/walking_gait.py --search [--speed 1.6] [--strides 4]

The first prints, per speed, one line per stride of `diffsim.leg.simulate_walking` with its
default gains (`diffsim.leg.walking_gains`): stride time, stance share and peak knee flexion
(`diffsim.leg.trial_stride_figures`), with the nominal stride time and the peak ankle torque
against its limit. The second walks, at one speed, the table gains, the adapted ones and the
adapted ones with each change left out (one vmapped batch of short walks on the converged
contact), ranked by the gait acceptance of tests/test_walking.py with the ankle's torque
limit as a constraint: a candidate whose ankle command reaches the limit (the drive
saturates) is infeasible whatever its gait. The adaptation itself was found by batches like
these over one or two changes at a time (diffsim.leg._leg_gains says which and why).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from diffsim import leg
from diffsim.leg._leg_gains import ADAPTATION, adaptation, adapted
from diffsim.leg._model import KNEE
from diffsim.leg._walking_trial import stride_period


def candidates(speed: float) -> list[dict[str, float]]:
    """What --search walks: the table, the adaptation (`walking_gains`' changes at `speed`),
    and the adaptation with each change left out in turn (so each is seen to matter)."""
    full = adaptation(speed) or {k: v[-1] for k, v in ADAPTATION.items()}
    ablations = [{k: v for k, v in full.items() if k != name} for name in full]
    return [{}, full, *ablations]


def acceptance_violation(figures: leg.StrideFigures, nominal: float) -> float:
    """How far the strides fall outside tests/test_walking.py's acceptance (0 inside it):
    stance 0.55-0.70 with mean 0.60 +- 0.05, peak knee 50-70 deg, strides within 0.15 s of
    `nominal` [s]; summed in units of the band's own scale."""
    if len(figures.period) < 2:
        return np.inf
    knee = np.rad2deg(figures.peak_knee)
    terms = [
        np.maximum(0.0, np.abs(figures.stance - 0.625) - 0.075) / 0.075,
        np.maximum(0.0, abs(np.mean(figures.stance) - 0.60) - 0.05) / 0.05,
        np.maximum(0.0, np.abs(knee - 60.0) - 10.0) / 10.0,
        np.maximum(0.0, np.abs(figures.period - nominal) - 0.15) / 0.15,
    ]
    return float(sum(np.sum(t) for t in terms))


def search(speed: float, strides: float) -> None:
    reference = leg.load_reference_gait()
    joints = leg.elery_joints()
    limit = float(joints.ankle.drive.torque_limit)
    table = leg.table_gains(speed)
    tried = candidates(speed)
    batch = jax.tree.map(lambda *a: jnp.stack(a), *(adapted(table, c) for c in tried))
    trial = leg.walking_trial(reference, speed=speed, strides=strides)
    model = leg.leg_mjx_model(trial.sample_period, iterations=leg.CONVERGED_ITERATIONS)

    def walk(gains):
        controller = leg.walking_controller(gains, reference)
        out = leg.simulate_leg(joints, controller, trial, model=model)
        return out.state, out.grf, out.qpos[:, KNEE], jnp.max(jnp.abs(out.torque[:, 1]))

    start = time.perf_counter()
    state, grf, knee, ankle = jax.tree.map(np.asarray, jax.jit(jax.vmap(walk))(batch))
    print(f"{len(tried)} walks of {strides} strides in {time.perf_counter() - start:.0f} s")
    nominal = stride_period(reference, speed)
    rows = []
    for k in range(len(tried)):
        figures = leg.stride_figures(state[k], grf[k], knee[k], trial.sample_period)
        feasible = ankle[k] < limit - 1e-6
        rows.append((not feasible, acceptance_violation(figures, nominal), k, figures))
    print(f"nominal stride {nominal:.3f} s; ankle limit {limit:g} N m; best first")
    for saturated, violation, k, figures in sorted(rows, key=lambda r: r[:2]):
        changes = ", ".join(f"{n} {v:+g}" for n, v in tried[k].items())
        strides_text = " | ".join(
            f"{p:.3f} s {s:.3f} {np.rad2deg(q):.1f} deg"
            for p, s, q in zip(figures.period, figures.stance, figures.peak_knee, strict=True)
        )
        verdict = "SATURATES" if saturated else f"violation {violation:.3f}"
        print(f"[{changes or 'table'}] peak ankle {ankle[k]:.1f} N m, {verdict}: {strides_text}")


def strides_table(speeds, strides: int) -> None:
    reference = leg.load_reference_gait()
    limit = float(leg.elery_joints().ankle.drive.torque_limit)
    for speed in speeds:
        start = time.perf_counter()
        trial = leg.simulate_walking(speed=speed, strides=strides).trials[0]
        figures = leg.trial_stride_figures(trial)
        changes = trial.metadata["controller"]["adaptation"] or "none"
        print(f"\n{speed} m/s, {strides} nominal strides ({time.perf_counter() - start:.0f} s);")
        print(
            f"nominal stride {stride_period(reference, speed):.3f} s; changes to Table IV/V: {changes};"
        )
        peak = np.max(np.abs(trial["ankle.torque"]))
        print(f"peak ankle torque {peak:.1f} N m (limit {limit:g})\n")
        print(figures.table())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speeds", type=float, nargs="+", default=[1.1, 1.3, 1.6])
    parser.add_argument("--strides", type=float, default=None)
    parser.add_argument("--search", action="store_true")
    parser.add_argument("--speed", type=float, default=1.6)
    args = parser.parse_args()
    if args.search:
        search(args.speed, args.strides or 4.0)
    else:
        strides_table(args.speeds, int(args.strides or 10))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
