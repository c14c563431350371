"""Robust tuning over posterior samples vs a grid search reaching the same objective.

    /work/venv/bin/python benchmarks/tune_speed.py [--samples 1000] [--duration 0.5]

Task: render k* = 100 N m/rad and c* = 0.5 N m s/rad to an external torque chirp (0.2 -> 3 Hz,
10 N m) with a PD (the objective is the mean relative impedance error) on a joint like
Elery's knee (I = 0.0696 kg m^2, b = 0.4169 N m s/rad, T = 1 ms), a posterior of damping and
inertia (normal, 5 % and 3 %), passivity margin 0.02 N m s/rad for 99 % of samples. The grid
search covers the same feasible box (points outside the passivity polyhedron are dropped) at
doubling resolution until its best mean objective is within 0.1 % of the gradient result.
Prints a markdown table. Times include compilation (first call) and are wall-clock.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import diffsim  # noqa: E402
import tune  # noqa: E402
from tune._optimise import _batch_terms  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--samples", type=int, default=1000)
    p.add_argument("--duration", type=float, default=0.5)
    p.add_argument("--substeps", type=int, default=2)
    p.add_argument("--maxiter", type=int, default=100)
    p.add_argument("--max-grid", type=int, default=129)
    args = p.parse_args()
    rate, b, inertia, margin = 1000.0, 0.4169, 0.0696, 0.02
    rng = np.random.default_rng(0)
    n = args.samples
    samples = np.stack([rng.normal(b, 0.05 * b, n), rng.normal(inertia, 0.03 * inertia, n)], 1)
    names = ("damping", "inertia")
    joint = diffsim.Joint(inertia=inertia, damping=b)
    task = tune.Task(
        tune.impedance_chirp(rate, 10.0, duration=args.duration),
        "impedance",
        100.0,
        0.5,
        substeps=args.substeps,
    )

    t0 = time.perf_counter()
    result = tune.tune(
        joint, task, samples=samples, names=names, margin=margin, maxiter=args.maxiter
    )
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = tune.tune(
        joint, task, samples=samples, names=names, margin=margin, maxiter=args.maxiter
    )
    t_tune = time.perf_counter() - t0
    target = result.performance["mean_objective"]
    bound = result.optimiser["passivity_damping_used"] - margin
    joints = tune.batch_joints(joint, samples, names)

    def mean_objective(kp, kd):
        terms = _batch_terms("pd", {"kp": kp, "kd": kd}, joints, task)
        return jnp.mean(terms["objective"])

    grid_eval = jax.jit(jax.vmap(mean_objective))
    grid_rows = []
    t0 = time.perf_counter()
    evaluated, m, best = 0, 5, np.inf
    while m <= args.max_grid:
        kp = np.linspace(0.0, 2 * bound / task.inputs.sample_period, m)
        kd = np.linspace(0.0, bound, m)
        P, D = (a.ravel() for a in np.meshgrid(kp, kd))
        keep = P * task.inputs.sample_period / 2 + D <= bound
        P, D = P[keep], D[keep]
        values = np.concatenate(
            [
                np.asarray(grid_eval(jnp.asarray(P[i : i + 64]), jnp.asarray(D[i : i + 64])))
                for i in range(0, P.size, 64)
            ]
        )
        evaluated += P.size
        best = min(best, float(np.min(values)))
        grid_rows.append((m, P.size, best, time.perf_counter() - t0))
        if best <= target * (1 + 1e-3):
            break
        m = 2 * m - 1
    t_grid = time.perf_counter() - t0

    print(
        f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}, "
        f"{n} samples, {args.duration} s trial at {rate:g} Hz, {args.substeps} substeps"
    )
    print()
    print("| method | mean objective (relative impedance error) | evaluations | wall time [s] |")
    print("|---|---|---|---|")
    print(
        f"| projected gradient ({result.optimiser['iterations']} iterations), first call incl. compile | {target:.6g} | {result.optimiser['iterations']} iterations | {t_first:.2f} |"
    )
    print(
        f"| projected gradient, compiled | {target:.6g} | {result.optimiser['iterations']} iterations | {t_tune:.2f} |"
    )
    for m, count, value, elapsed in grid_rows:
        print(f"| grid {m} x {m} (feasible {count}) | {value:.6g} | {count} | {elapsed:.2f} |")
    reached = best <= target * (1 + 1e-3)
    print()
    print(
        f"gains: kp = {result.gains['kp']:.6g} N m/rad, kd = {result.gains['kd']:.6g} N m s/rad; "
        f"baseline objective {result.baseline_performance['mean_objective']:.6g}; "
        f"passivity holds for {100 * result.robust['fractions']['passivity']:.1f} % of samples; "
        f"grid {'reached' if reached else 'did not reach'} the gradient objective in {t_grid:.2f} s "
        f"({evaluated} points)"
    )


if __name__ == "__main__":
    main()
