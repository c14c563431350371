"""Batched walking simulations per second: the knee-ankle leg under the finite-state
impedance controller with the diffsim joint models, side by side with plain MJX stepping the
same model (no controller, no joint models, no prescribed hip), one 1.2 s stride at 1 kHz.

    python benchmarks/walking_speed.py [--batch 1 4 8] [--repeats 3] [--float32] [--iterations N]

Prints a markdown table. Each batch is a vmap over knee damping values (diffsim) or initial
knee angles (plain MJX); compile time is excluded and reported separately. Both solve the
contact with `--iterations` constraint-solver iterations a step: by default the converged
solve `diffsim simulate --trial walking` and `diffsim tune --task walking` use
(`diffsim.leg.CONVERGED_ITERATIONS`); 1 is the reverse-differentiable model.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np


def _timed(fn, *args, repeats):
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_and_run = time.perf_counter() - start
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - start)
    return best, compile_and_run - best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--float32", action="store_true", help="default: float64")
    parser.add_argument("--iterations", type=int, default=None, help="default: converged")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", not args.float32)

    from mujoco import mjx

    from diffsim import replace
    from diffsim.leg import (
        CONVERGED_ITERATIONS,
        elery_joints,
        leg_mjx_model,
        load_reference_gait,
        simulate_leg,
        table_gains,
        walking_controller,
        walking_trial,
    )
    from diffsim.leg._model import KNEE

    reference = load_reference_gait()
    period = 1.2
    trial = walking_trial(reference, speed=1.1, strides=1.0, period=period)
    controller = walking_controller(table_gains(1.1), reference)
    base = elery_joints()
    steps = trial.length
    iterations = args.iterations or CONVERGED_ITERATIONS
    model = leg_mjx_model(trial.sample_period, iterations=iterations)

    def walk(damping):
        joints = dataclasses.replace(base, knee=replace(base.knee, damping=damping))
        return simulate_leg(joints, controller, trial, model=model).qpos[-1]

    def plain(knee):
        with jax.numpy_dtype_promotion("standard"):
            data = mjx.make_data(model)
            data = data.replace(qpos=trial.qpos.at[KNEE].set(knee).astype(data.qpos.dtype))

            def step(data, _):
                return mjx.step(model, data), None

            return jax.lax.scan(step, data, None, length=steps)[0].qpos

    dtype = "float32" if args.float32 else "float64"
    device = jax.devices()[0].device_kind
    print(
        f"\nWalking: {period} s stride, {steps} steps at 1 kHz, {dtype}, {device}, "
        f"{iterations} solver iterations\n"
    )
    print(
        "| batch | diffsim walking (sims/s) | plain MJX (sims/s) | cost ratio | compile (s) diffsim / MJX |"
    )
    print("|---|---|---|---|---|", flush=True)
    # A row is printed as soon as it is measured: a run cut off by a time limit keeps its rows.
    for batch in args.batch:
        values = jnp.linspace(0.3, 0.6, batch)
        t_walk, c_walk = _timed(jax.jit(jax.vmap(walk)), values, repeats=args.repeats)
        t_plain, c_plain = _timed(jax.jit(jax.vmap(plain)), values, repeats=args.repeats)
        print(
            f"| {batch} | {batch / t_walk:.2f} | {batch / t_plain:.2f} | {t_walk / t_plain:.2f} | "
            f"{c_walk:.1f} / {c_plain:.1f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
