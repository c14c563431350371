"""Ticks a loop iteration (`diffsim.simulate(..., unroll=N)`) against the batch, on this machine.

    python benchmarks/loop_shapes.py [--batches 1,2,8,64,128,512] [--unroll 1,4] [--repeats 3]

The trial is the main job's EMPS-like loop: a closed-loop prismatic Coulomb joint (inertia 95 kg,
damping 200 N s/m, coulomb 20 N, each spread +-10 % over the batch) under a PD controller
tracking a 0.5 Hz sine, 24 841 ticks at 1 kHz, 10 substeps, float64:
`jax.jit(jax.vmap(lambda j: diffsim.simulate(j, controller, inputs, substeps=10, unroll=N)))`.
Each shape is compiled once, then timed `--repeats` times (the best kept); the table gives the
time per tick and the ratio to unroll 1 at the same batch. `diffsim.loop_unroll(batch)` is the
choice these numbers made for the CPU.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np


def ints(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(","))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=ints, default=(1, 2, 8, 64, 128, 512))
    parser.add_argument("--unroll", type=ints, default=(1, 4))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    import diffsim

    ticks, rate = 24841, 1000.0
    t = np.arange(ticks) / rate
    inputs = diffsim.trial_inputs(1 / rate, reference=0.1 * np.sin(2 * np.pi * 0.5 * t))
    controller = diffsim.controllers.PD(kp=2000.0, kd=50.0)
    base = diffsim.Joint(friction="coulomb", kind="prismatic", terms=())
    print(f"`python benchmarks/{shlex.join(['loop_shapes.py', *sys.argv[1:]])}`\n")
    print(f"{jax.devices()[0].platform}, {ticks} ticks, 10 substeps, best of {args.repeats}\n")
    print("| batch | unroll | per tick [us] | call [ms] | compile [s] | vs unroll 1 |")
    print("|---:|---:|---:|---:|---:|---:|")
    for batch in args.batches:
        scale = jnp.linspace(0.9, 1.1, batch)
        joints = jax.vmap(
            lambda s: diffsim.replace(base, inertia=95.0 * s, damping=200.0 * s, coulomb=20.0 * s)
        )(scale)
        plain = None
        for unroll in args.unroll:
            run = jax.jit(
                jax.vmap(
                    lambda j, u=unroll: (
                        diffsim.simulate(j, controller, inputs, substeps=10, unroll=u).position
                    )
                )
            )
            start = time.perf_counter()
            run(joints).block_until_ready()
            first = time.perf_counter() - start
            best = np.inf
            for _ in range(args.repeats):
                start = time.perf_counter()
                run(joints).block_until_ready()
                best = min(best, time.perf_counter() - start)
            plain = best if plain is None else plain
            print(
                f"| {batch} | {unroll} | {best / ticks * 1e6:.3f} | {best * 1e3:.2f} "
                f"| {first - best:.2f} | {plain / best:.2f}x |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
